"""Real-time priority: threads started after it inherit it, leaving restores everything,
the opt-out is honoured (realtime.py)."""

from __future__ import annotations

import gc
import os
import threading

import pytest

from roburoc_driver.realtime import OPT_OUT_ENV, enter_realtime, thread_policies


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


def test_threads_started_before_are_raised_and_restored(monkeypatch):
    """A thread already running (a child's output reader, a parent watcher) would hold the
    GIL at normal priority: it is put at FIFO too, and back by leave()."""
    monkeypatch.delenv(OPT_OUT_ENV, raising=False)
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert os.sched_getscheduler(t.native_id) == os.SCHED_OTHER
        rt = enter_realtime(10, lock_memory=False, manage_gc=False)
        try:
            if rt.priority == 0:
                pytest.skip(f"SCHED_FIFO not permitted here: {rt.message()}")
            assert os.sched_getscheduler(t.native_id) == os.SCHED_FIFO
            assert (t.native_id, t.name, "FIFO", 10) in thread_policies()
        finally:
            rt.leave()
        assert os.sched_getscheduler(t.native_id) == os.SCHED_OTHER
    finally:
        stop.set()
        t.join()
