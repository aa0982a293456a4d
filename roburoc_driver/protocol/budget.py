"""Bus budget from the EDS PDO layouts: worst-case bits per frame and load at a loop rate."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from roburoc_driver.errors import ProtocolError
from roburoc_driver.protocol.nodes import NODES
from roburoc_driver.protocol.pdo import pdo_layouts
from roburoc_driver.protocol.schedule import SYNCHRONOUS, SyncSchedule


def frame_bits_worst(dlc: int) -> int:
    """Bits on the wire of a classical 11-bit-id data frame with worst-case bit stuffing.

    47 fixed bits (SOF..IFS) + 8n data bits + at most one stuff bit per 4 bits over the
    34 + 8n stuffable bits (SOF through CRC): the 135-bit 8-byte frame of the design
    notes (shared/DESIGN.md).
    """
    if not 0 <= dlc <= 8:
        raise ProtocolError(f"classical CAN carries 0-8 bytes, not {dlc}")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True)
class BudgetLine:
    what: str
    frames_per_s: float
    bits_per_frame: int

    @property
    def bits_per_s(self) -> float:
        return self.frames_per_s * self.bits_per_frame


def traffic(
    rate_hz: float, own_rates: Mapping[str, float], heartbeat_ms: float
) -> list[BudgetLine]:
    """Every periodic frame on the bus at loop rate ``rate_hz`` (SYNC, PDOs, heartbeats);
    ``own_rates``: device type -> Hz of the sensors with a rate of their own
    (``Sensors.own_rates()``), ``heartbeat_ms``: every node's and the master's heartbeat."""
    schedule = SyncSchedule.build(rate_hz, own_rates)
    lines = [BudgetLine("SYNC", rate_hz, frame_bits_worst(1))]  # with the SYNC counter
    for node in NODES:
        for name, layout in pdo_layouts(node.device_type, node.node_id).items():
            ttype = schedule.tpdo1_type[node.node_id] if name == "tpdo1" else None
            ttype = layout.transmission_type if ttype is None else ttype
            if ttype == 0 or ttype in SYNCHRONOUS:
                per_s = rate_hz / max(ttype, 1)
            else:  # event-driven: the event timer, plus changes (rare, not budgeted)
                per_s = 1000.0 / layout.event_timer_ms if layout.event_timer_ms else 0.0
            lines.append(BudgetLine(f"{node.name}.{name}", per_s, frame_bits_worst(layout.dlc)))
    # Heartbeats of every node and the master, one byte each.
    beats = (len(NODES) + 1) * 1000.0 / heartbeat_ms
    lines.append(BudgetLine("heartbeats", beats, frame_bits_worst(1)))
    return lines


def load_percent(
    rate_hz: float, own_rates: Mapping[str, float], heartbeat_ms: float, bitrate: int
) -> float:
    """Worst-case bus load at loop rate ``rate_hz``, % of ``bitrate``."""
    total = sum(line.bits_per_s for line in traffic(rate_hz, own_rates, heartbeat_ms))
    return 100.0 * total / bitrate


def measured_load_percent(
    frames_by_dlc: list[int], seconds: float, bitrate: int = 1_000_000
) -> float:
    """Bus load of the frames actually seen (``frames_by_dlc[n]`` frames of n bytes) over
    ``seconds``, worst-case stuffing."""
    if seconds <= 0:
        return 0.0
    bits = sum(frame_bits_worst(d) * n for d, n in enumerate(frames_by_dlc))
    return 100.0 * bits / seconds / bitrate
