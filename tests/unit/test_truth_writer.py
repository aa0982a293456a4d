"""The emulator's truth writer thread: every record reaches the file, in order, events
between the states where they were written."""

from __future__ import annotations

from firmware_emulator.truth_writer import BATCH, TruthWriter
from roburoc_driver.logs.mcap_log import read_messages
from roburoc_driver.logs.truth import EVENTS_TOPIC, TOPIC, EmulatorEvent, TruthLog
from tests.unit.test_truth_log import state


def test_no_record_is_lost_and_the_order_is_kept(tmp_path):
    path = tmp_path / "emulator.mcap"
    w = TruthWriter(TruthLog(path))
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
