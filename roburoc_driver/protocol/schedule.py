"""The SYNC schedule: which synchronous TPDO is due at which SYNC.

Computed once here and used by the bus budget, the NMT master (the transmission types it
writes), the loop (the TPDOs it waits for) and the firmware (the TPDOs it sends).
A synchronous TPDO of transmission type N (1-240) is sent at every Nth SYNC: with a SYNC
counter, at the SYNCs where ``(counter - 1) % N == 0``; a sensor with a rate of its own gets
the N closest to that rate at the loop rate.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from roburoc_driver.protocol.nodes import NODES
from roburoc_driver.protocol.pdo import pdo_layouts

SYNC_COUNTER_MAX = 240  # CiA 301 synchronous counter overflow value
SYNCHRONOUS = range(1, 241)  # transmission types 1-240: every Nth SYNC


def every_nth_sync(own_hz: float, rate_hz: float) -> int:
    """Transmission type (every Nth SYNC) closest to a sensor's own rate at ``rate_hz``."""
    return min(max(1, round(rate_hz / own_hz)), SYNC_COUNTER_MAX)


def sync_counter(tick: int) -> int:
    """The SYNC counter (1..240) the master sends at tick ``tick`` (0-based)."""
    return tick % SYNC_COUNTER_MAX + 1


def sync_due(transmission_type: int, counter: int | None, count: int) -> bool:
    """Device side: is a TPDO of ``transmission_type`` due at this SYNC?  ``counter`` is the
    SYNC's counter (None: a SYNC without one, then ``count``, the SYNCs seen, decides)."""
    if transmission_type not in SYNCHRONOUS:
        return False
    n = counter - 1 if counter is not None else count
    return n % transmission_type == 0


@dataclass(frozen=True)
class SyncSchedule:
    """Transmission type of every node's TPDO1 at one loop rate."""

    rate_hz: float
    tpdo1_type: Mapping[int, int]  # node id -> transmission type of its TPDO1

    @classmethod
    def build(cls, rate_hz: float, own_rates: Mapping[str, float]) -> SyncSchedule:
        """EDS transmission types, with the sensors that have ``own_rates`` (device type ->
        Hz) set to the every-Nth-SYNC closest to their rate."""
        types = {}
        for spec in NODES:
            layout = pdo_layouts(spec.device_type, spec.node_id).get("tpdo1")
            if layout is None:
                continue
            ttype = layout.transmission_type
            if spec.device_type in own_rates:
                ttype = every_nth_sync(own_rates[spec.device_type], rate_hz)
            types[spec.node_id] = ttype
        return cls(rate_hz, types)

    def frames_per_s(self, node_id: int) -> float:
        """TPDO1 frames per second of a synchronous node (0 for an event-driven one)."""
        ttype = self.tpdo1_type.get(node_id, 0)
        return self.rate_hz / ttype if ttype in SYNCHRONOUS else 0.0

    def expected(self, counter: int) -> frozenset[int]:
        """Nodes whose synchronous TPDO1 answers the SYNC with this counter."""
        return frozenset(n for n, ttype in self.tpdo1_type.items() if sync_due(ttype, counter, 0))
