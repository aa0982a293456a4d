"""Emulator clocks.

``realtime``: physics paced by the wall clock; nodes answer SYNC with their latest state, as
hardware does.  ``lockstep``: physics advances exactly one SYNC period per SYNC, on the
thread that received the SYNC (no hand-over), so a run is deterministic and as fast as the
machine allows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass


class RealtimePacer:
    """Absolute step deadlines on the monotonic clock."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.t0 = time.monotonic()
        self.n = 0

    def wait(self) -> None:
        deadline = self.t0 + (self.n + 1) * self.dt
        now = time.monotonic()
        if deadline > now:
            time.sleep(deadline - now)
        else:
            lag = now - deadline
            if lag > 0.5:  # hopelessly behind (machine suspended): resynchronise
                self.t0 = now - (self.n + 1) * self.dt
        self.n += 1


@dataclass
class TickSplit:
    """Where the emulator's time goes, summed over the SYNCs it answered (``bench loop``)."""

    ticks: int = 0
    physics_s: float = 0.0  # World.step
    firmware_s: float = 0.0  # nodes: SYNC handling, TPDO encoding, actuators and sensors
    logging_s: float = 0.0  # sampling the truth and queueing it for the writer
    link_s: float = 0.0  # handing the tick's TPDOs to the bus (batched link, clients)

    def per_tick_ms(self) -> dict[str, float]:
        n = max(self.ticks, 1)
        return {
            "ticks": self.ticks,
            "physics_ms": 1e3 * self.physics_s / n,
            "firmware_ms": 1e3 * self.firmware_s / n,
            "logging_ms": 1e3 * self.logging_s / n,
            "link_ms": 1e3 * self.link_s / n,
        }
