"""Real-time priority: threads started after it inherit it, leaving restores everything,
the opt-out is honoured (realtime.py)."""

from __future__ import annotations

import gc
import os
import threading

import pytest

from roburoc_driver.realtime import OPT_OUT_ENV, enter_realtime


def _policy_in_new_thread() -> int:
    out: list[int] = []
    t = threading.Thread(target=lambda: out.append(os.sched_getscheduler(0)))
    t.start()
    t.join()
    return out[0]


def test_threads_started_after_inherit_fifo_and_leave_restores(monkeypatch):
    monkeypatch.delenv(OPT_OUT_ENV, raising=False)
    rt = enter_realtime(10, lock_memory=False)
    try:
        if rt.priority == 0:
            pytest.skip(f"SCHED_FIFO not permitted here: {rt.message()}")
        assert _policy_in_new_thread() == os.SCHED_FIFO
        assert not gc.isenabled()
        assert "SCHED_FIFO 10" in rt.message()
    finally:
        rt.leave()
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert _policy_in_new_thread() == os.SCHED_OTHER
    assert gc.isenabled()


def test_opt_out_leaves_the_process_alone(monkeypatch):
    monkeypatch.setenv(OPT_OUT_ENV, "1")
    rt = enter_realtime(10)
    assert rt.priority == 0 and gc.isenabled()
    assert rt.message() == "real-time priority off"
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
