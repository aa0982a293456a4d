"""The node table of RobuROC6: node id, name, device type."""

from __future__ import annotations

from dataclasses import dataclass

from roburoc_driver.errors import ConfigError


@dataclass(frozen=True)
class NodeSpec:
    node_id: int
    name: str
    device_type: str  # one of protocol.od.DEVICE_TYPES


NODES: tuple[NodeSpec, ...] = (
    NodeSpec(1, "drive_FL", "drive"),
    NodeSpec(2, "drive_FR", "drive"),
    NodeSpec(3, "drive_ML", "drive"),
    NodeSpec(4, "drive_MR", "drive"),
    NodeSpec(5, "drive_RL", "drive"),
    NodeSpec(6, "drive_RR", "drive"),
    NodeSpec(7, "pump", "pump"),
    NodeSpec(8, "inclinometer_front", "inclinometer"),
    NodeSpec(9, "inclinometer_middle", "inclinometer"),
    NodeSpec(10, "inclinometer_rear", "inclinometer"),
    NodeSpec(11, "ultrasonic_front", "ultrasonic"),
    NodeSpec(12, "ultrasonic_rear", "ultrasonic"),
    NodeSpec(13, "bumper_front", "bumper"),
    NodeSpec(14, "bumper_rear", "bumper"),
    NodeSpec(15, "imu", "imu"),  # issue 4: yaw rate and accelerations of the middle module
    NodeSpec(16, "gnss", "gnss"),  # issue 4: RTK position at 10 Hz
)

BY_ID = {n.node_id: n for n in NODES}
BY_NAME = {n.name: n for n in NODES}
DRIVE_IDS = tuple(n.node_id for n in NODES if n.device_type == "drive")
PUMP_ID = 7
INCLINOMETER_IDS = (8, 9, 10)
ULTRASONIC_IDS = (11, 12)
BUMPER_IDS = (13, 14)
IMU_ID = 15
GNSS_ID = 16


def node_name(node_id: int) -> str:
    spec = BY_ID.get(node_id)
    return spec.name if spec else f"node_{node_id}"


def resolve_node(text: str) -> NodeSpec:
    """A node given by id ('9') or name ('inclinometer_middle')."""
    if text.isdigit() and int(text) in BY_ID:
        return BY_ID[int(text)]
    if text in BY_NAME:
        return BY_NAME[text]
    names = ", ".join(n.name for n in NODES)
    raise ConfigError(f"unknown node {text!r}: give an id 1-{len(NODES)} or one of {names}")
