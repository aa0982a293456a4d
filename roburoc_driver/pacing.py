"""How the loop waits for its next tick: one strategy per clock.

``realtime``: absolute deadlines ``t0 + n T`` on the monotonic clock; a loop more than a
period behind skips the deadlines it missed (counted) instead of running late forever;
lateness is the tick's start past its deadline; TPDOs are awaited for half a period.
``lockstep``: the emulator advances one period per SYNC, so the loop runs as fast as the
pair allows, waits for every TPDO, and is never late.  Over the batched link the emulator
says when it has answered a SYNC in full, so a missing TPDO is known without a timeout and a
loaded machine cannot turn a slow answer into a missing one: the wait is then bounded only by
``LOCKSTEP_ANSWER_TIMEOUT_S`` (an emulator that stopped).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from roburoc_driver.protocol.clock import Clock

LOCKSTEP_TPDO_TIMEOUT_S = 0.2
LOCKSTEP_ANSWER_TIMEOUT_S = 10.0


@dataclass
class Slot:
    n: int  # deadline slot of this tick (n >= ticks run once deadlines are skipped)
    deadline: float  # monotonic s
    start: float  # monotonic s, when the tick began
    lateness_ms: float


class _Clocked:
    """What both pacers keep: the period, the start time, the deadlines skipped."""

    def __init__(self, period_s: float) -> None:
        self.T = period_s
        self.t0 = 0.0
        self.skipped = 0

    def start(self) -> float:
        self.t0 = time.monotonic()
        return self.t0


class RealtimePacer(_Clocked):
    def wait(self, n: int) -> Slot:
        deadline = self.t0 + n * self.T
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif -delay > self.T:
            behind = int(-delay / self.T)
            self.skipped += behind
            n += behind
            deadline = self.t0 + n * self.T
        start = time.monotonic()
        return Slot(n, deadline, start, (start - deadline) * 1e3)

    def tpdo_timeout(self, slot: Slot, answered: bool = False) -> float:
        return max(0.0, slot.deadline + 0.5 * self.T - time.monotonic())

    def overran(self, end: float, slot: Slot) -> bool:
        """The tick finished after the next deadline."""
        return end > self.t0 + (slot.n + 1) * self.T


class LockstepPacer(_Clocked):
    def wait(self, n: int) -> Slot:
        return Slot(n, self.t0 + n * self.T, time.monotonic(), 0.0)

    def tpdo_timeout(self, slot: Slot, answered: bool = False) -> float:
        """``answered``: the bus reports complete answers (the batched link)."""
        return LOCKSTEP_ANSWER_TIMEOUT_S if answered else LOCKSTEP_TPDO_TIMEOUT_S

    def overran(self, end: float, slot: Slot) -> bool:
        return False


Pacer = RealtimePacer | LockstepPacer


def make_pacer(clock: str, period_s: float) -> Pacer:
    return LockstepPacer(period_s) if Clock(clock) is Clock.LOCKSTEP else RealtimePacer(period_s)
