"""The emulator's truth writers (thread; child process, lockstep's): every record reaches the
file, in order, events between the states where they were written."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from firmware_emulator.truth_writer import BATCH, TruthWriter, TruthWriterProcess
from roburoc_driver.errors import ConfigError
from roburoc_driver.logs.mcap_log import read_messages
from roburoc_driver.logs.truth import EVENTS_TOPIC, TOPIC, EmulatorEvent, TruthLog
from tests.unit.test_truth_log import state

WRITERS = {
    "thread": lambda path: TruthWriter(TruthLog(path)),
    "process": lambda path: TruthWriterProcess(str(path)),
}


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_no_record_is_lost_and_the_order_is_kept(tmp_path, kind):
    path = tmp_path / "emulator.mcap"
    w = WRITERS[kind](path)
    n = 3 * BATCH + 7  # full batches and a partial one, flushed at close
    w.event(EmulatorEvent(0.0, "boot", "start"), 0)
    for i in range(n):
        w.state(state(i * 0.004), 4_000_000 * (i + 1))
        if i == BATCH + 3:
            w.event(EmulatorEvent(i * 0.004, "fault", "mid"), 4_000_000 * (i + 1))
    w.close()
    msgs = list(read_messages(path, {TOPIC, EVENTS_TOPIC}))
    states = [m["t"] for topic, _, m in msgs if topic == TOPIC]
    assert len(states) == n
    assert states == sorted(states)
    kinds = [(i, m["kind"]) for i, (topic, _, m) in enumerate(msgs) if topic == EVENTS_TOPIC]
    assert kinds == [(0, "boot"), (BATCH + 5, "fault")]


def test_the_writer_process_refuses_a_path_it_cannot_write_at_once(tmp_path):
    with pytest.raises(ConfigError, match="cannot write log"):
        TruthWriterProcess(str(tmp_path / "no" / "such" / "dir" / "emulator.mcap"))


def test_a_batch_crosses_the_pipe_as_it_was_and_a_cut_one_is_a_clear_error():
    import io

    from firmware_emulator.physics.truth_sample import TruthSample
    from firmware_emulator.truth_writer import _decode, _encode

    point = (0, 1, 2, 3, -1, (0.1, 0.2, 0.3), (0.1, 0.2, 0.0), (0.0, 0.0, 1.0), -1e-4, 250.5)
    point += (3.0, (1.0, 0.0, 0.0), -2.0, (0.0, 1.0, 0.0))
    sample = TruthSample(
        0.004, (1.0, 2.0, 0.3), (0.0, 0.01, 0.2), (0.5, 0.0, 0.0), [1.0] * 6, [2.0] * 6,
        [False, True] * 3, [0.1, -0.1, 0.0, 0.0], 12.5, (point, point), (1, 2, 3, 4, 5, 6),
        (0,), ((0.0,) * 3,) * 6, (0.01,) * 6, [0.8, None] * 3,
    )  # fmt: skip
    samples = [("sample", sample, 4_000_000), ("sample", sample._replace(t=0.008), 8_000_000)]
    mixed = [*samples, ("event", EmulatorEvent(0.008, "fault", "x"), 8_000_000)]
    wire = _encode(samples) + _encode(mixed)
    inp = io.BytesIO(wire)
    assert _decode(inp) == samples
    assert _decode(inp) == mixed
    assert _decode(inp) is None  # end of input
    cut = io.BytesIO(wire[:-3])
    assert _decode(cut) == samples
    with pytest.raises(EOFError, match="inside a batch"):
        _decode(cut)
    with pytest.raises(ValueError, match="tagged"):
        _decode(io.BytesIO(b"X" + wire[1:]))


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="Linux scheduling policies")
def test_a_writer_process_that_falls_behind_leaves_idle_priority_and_loses_nothing(tmp_path):
    """The writer held still (SIGSTOP: a machine with no idle CPU for it) until its pipe is
    full: the emulator's hand-over waits, the writer gets the normal policy until it has
    caught up, and every record reaches the file."""
    path = tmp_path / "emulator.mcap"
    w = TruthWriterProcess(str(path))
    pid = w._proc.pid
    deadline = time.monotonic() + 10
    while os.sched_getscheduler(pid) != os.SCHED_IDLE:  # set by the child as it starts
        assert time.monotonic() < deadline, "the writer never went to SCHED_IDLE"
        time.sleep(0.01)
    os.kill(pid, signal.SIGSTOP)
    n = 3000  # ~2 MB of records: twice the widened pipe
    done = threading.Event()

    def feed() -> None:
        for i in range(n):
            w.state(state(i * 0.004), 4_000_000 * (i + 1))
        done.set()

    threading.Thread(target=feed, daemon=True).start()
    try:
        while os.sched_getscheduler(pid) == os.SCHED_IDLE:
            assert not done.is_set(), "the pipe never filled"
            assert time.monotonic() < deadline + 20, "a full pipe left the writer idle"
            time.sleep(0.01)
        assert not done.is_set()  # the hand-over waits for room
    finally:
        os.kill(pid, signal.SIGCONT)
    assert done.wait(60)
    assert os.sched_getscheduler(pid) == os.SCHED_IDLE  # caught up: back to idle time
    w.close()
    states = [m["t"] for topic, _, m in read_messages(path, {TOPIC}) if topic == TOPIC]
    assert len(states) == n and states == sorted(states)
