"""The two time bases both processes agree on (DESIGN.md, Time)."""

from __future__ import annotations

from enum import StrEnum


class Clock(StrEnum):
    REALTIME = "realtime"  # physics paced by the wall clock; nodes answer with their latest
    LOCKSTEP = "lockstep"  # physics advances one SYNC period per SYNC; the driver waits


CLOCKS: tuple[str, ...] = tuple(c.value for c in Clock)
