"""A node's heartbeat producer (0x1017) keeps its period: the emulator's service thread
calls it every ~5 ms with jitter, and each beat is due one period after the previous beat
was due, not after it went out.  Sent late by the step, a beat once pushed every later one
(~103 ms a period): the third heartbeat after a last received one then came past 3 periods,
and two lost heartbeats in a row read as a silent node (issue 12, drop:p=0.01)."""

from __future__ import annotations

import random

from firmware_emulator.context import EmulatorContext
from firmware_emulator.nodes.sensors import GnssFirmware
from roburoc_driver.model.params import load_params
from roburoc_driver.protocol.nmt import COB_HEARTBEAT
from roburoc_driver.protocol.nodes import NODES


class _Wire:
    def __init__(self, clock: list[float]) -> None:
        self.clock, self.beats = clock, []

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if can_id & ~0x7F == COB_HEARTBEAT:
            self.beats.append(self.clock[0])

    def subscribe(self, *a: object) -> None:
        pass


def test_heartbeat_period_does_not_drift_with_the_service_step():
    spec = next(s for s in NODES if s.device_type == "gnss")
    fw = GnssFirmware(spec, EmulatorContext(load_params(), "realtime"))
    clock = [1000.0]
    fw.network = _Wire(clock)
    fw.heartbeat_ms = 100
    rng = random.Random(3)
    while clock[0] < 1030.0:  # 30 s of a 5 ms service step, 0-3 ms late each time
        fw.service(clock[0])
        clock[0] += 0.005 + rng.uniform(0.0, 0.003)
    beats = fw.network.beats
    gaps = [
        b - a for a, b in zip(beats[:-3], beats[3:], strict=True)
    ]  # a beat to the third next one
    assert 0.0995 < (beats[-1] - beats[0]) / (len(beats) - 1) < 0.1005
    assert max(gaps) < 0.300 + 0.010  # within bus.heartbeat_margin_ms of 3 periods
