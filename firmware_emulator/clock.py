"""Emulator clocks.

``realtime``: physics paced by the wall clock; nodes answer SYNC with their latest state, as
hardware does.  ``lockstep``: physics advances exactly one SYNC period per SYNC, so a run is
deterministic and as fast as the machine allows.
"""

from __future__ import annotations

import queue
import time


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


class LockstepGate:
    """SYNCs queued by the bus thread, consumed by the physics thread."""

    def __init__(self) -> None:
        self.q: queue.Queue[int | None] = queue.Queue()

    def post(self, counter: int | None) -> None:
        self.q.put(counter)

    def get(self, timeout: float) -> int | None | bool:
        """The SYNC counter (None: SYNC without counter); False when none came."""
        try:
            return self.q.get(timeout=timeout)
        except queue.Empty:
            return False
