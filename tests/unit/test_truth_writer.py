"""The emulator's truth writers (thread; child process, lockstep's): every record reaches the
file, in order, events between the states where they were written."""

from __future__ import annotations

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
