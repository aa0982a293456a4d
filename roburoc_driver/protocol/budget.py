"""Bus budget from the EDS PDO layouts: worst-case bits per frame and load at a loop rate."""

from __future__ import annotations

from dataclasses import dataclass

from roburoc_driver.model.params import Params, Sensors, load_params
from roburoc_driver.protocol.nodes import NODES
from roburoc_driver.protocol.pdo import pdo_layouts


def frame_bits_worst(dlc: int) -> int:
    """Bits on the wire of a classical 11-bit-id data frame with worst-case bit stuffing.

    47 fixed bits (SOF..IFS) + 8n data bits + at most one stuff bit per 4 bits over the
    34 + 8n stuffable bits (SOF through CRC): the 135-bit 8-byte frame of DESIGN.md.
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"classical CAN carries 0-8 bytes, not {dlc}")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True)
class BudgetLine:
    what: str
    frames_per_s: float
    bits_per_frame: int

    @property
    def bits_per_s(self) -> float:
        return self.frames_per_s * self.bits_per_frame


def own_rates(sensors: Sensors) -> dict[str, float]:
    """Sensors with a rate of their own; the driver sets their TPDO to every Nth SYNC."""
    return {"ultrasonic": sensors.ultrasonic_rate_hz, "gnss": sensors.gnss_rate_hz}


def every_nth_sync(own_hz: float, rate_hz: float) -> int:
    """Transmission type (every Nth SYNC) closest to a sensor's own rate at ``rate_hz``."""
    return min(max(1, round(rate_hz / own_hz)), 240)


def traffic(rate_hz: float, params: Params | None = None) -> list[BudgetLine]:
    """Every periodic frame on the bus at loop rate ``rate_hz`` (SYNC, PDOs, heartbeats)."""
    p = params if params is not None else load_params()
    own = own_rates(p.sensors)
    lines = [BudgetLine("SYNC", rate_hz, frame_bits_worst(1))]  # with the SYNC counter
    for node in NODES:
        for name, layout in pdo_layouts(node.device_type, node.node_id).items():
            if layout.transmission_type == 0 or 1 <= layout.transmission_type <= 240:
                if node.device_type in own and name.startswith("tpdo"):
                    per_s = rate_hz / every_nth_sync(own[node.device_type], rate_hz)
                else:
                    per_s = rate_hz / max(layout.transmission_type, 1)
            else:  # event-driven: the event timer, plus changes (rare, not budgeted)
                per_s = 1000.0 / layout.event_timer_ms if layout.event_timer_ms else 0.0
            lines.append(BudgetLine(f"{node.name}.{name}", per_s, frame_bits_worst(layout.dlc)))
    # Heartbeats of every node and the master, one byte each.
    beats = (len(NODES) + 1) * 1000.0 / p.bus.heartbeat_ms
    lines.append(BudgetLine("heartbeats", beats, frame_bits_worst(1)))
    return lines


def load_percent(rate_hz: float, params: Params | None = None) -> float:
    """Worst-case bus load at loop rate ``rate_hz``, % of the parameter file's bitrate."""
    p = params if params is not None else load_params()
    return 100.0 * sum(line.bits_per_s for line in traffic(rate_hz, p)) / p.bus.bitrate


def measured_load_percent(
    frames_by_dlc: list[int], seconds: float, bitrate: int = 1_000_000
) -> float:
    """Bus load of the frames actually seen (``frames_by_dlc[n]`` frames of n bytes) over
    ``seconds``, worst-case stuffing."""
    if seconds <= 0:
        return 0.0
    bits = sum(frame_bits_worst(d) * n for d, n in enumerate(frames_by_dlc))
    return 100.0 * bits / seconds / bitrate
