"""The node table of RobuROC6: node id, name, device type."""

from __future__ import annotations

from dataclasses import dataclass

from roburoc_driver.errors import ConfigError


@dataclass(frozen=True)
class NodeSpec:
    node_id: int
    name: str
    device_type: str  # one of protocol.od.DEVICE_TYPES
    index: int = 0  # place among the devices of its type: wheel FL..RR, module F M R, front 0

    @property
    def front(self) -> bool:
        return self.index == 0


NODES: tuple[NodeSpec, ...] = (
    NodeSpec(1, "drive_FL", "drive", 0),
    NodeSpec(2, "drive_FR", "drive", 1),
    NodeSpec(3, "drive_ML", "drive", 2),
    NodeSpec(4, "drive_MR", "drive", 3),
    NodeSpec(5, "drive_RL", "drive", 4),
    NodeSpec(6, "drive_RR", "drive", 5),
    NodeSpec(7, "pump", "pump"),
    NodeSpec(8, "inclinometer_front", "inclinometer", 0),
    NodeSpec(9, "inclinometer_middle", "inclinometer", 1),
    NodeSpec(10, "inclinometer_rear", "inclinometer", 2),
    NodeSpec(11, "ultrasonic_front", "ultrasonic", 0),
    NodeSpec(12, "ultrasonic_rear", "ultrasonic", 1),
    NodeSpec(13, "bumper_front", "bumper", 0),
    NodeSpec(14, "bumper_rear", "bumper", 1),
    NodeSpec(15, "imu", "imu"),  # issue 4: yaw rate and accelerations of the middle module
    NodeSpec(16, "gnss", "gnss"),  # issue 4: RTK position at 10 Hz
)

BY_ID = {n.node_id: n for n in NODES}
BY_NAME = {n.name: n for n in NODES}


def ids_of(device_type: str) -> tuple[int, ...]:
    """Node ids of every device of a type, in ``index`` order."""
    specs = sorted((n for n in NODES if n.device_type == device_type), key=lambda n: n.index)
    return tuple(n.node_id for n in specs)


DRIVE_IDS = ids_of("drive")  # wheel order FL FR ML MR RL RR
(PUMP_ID,) = ids_of("pump")
INCLINOMETER_IDS = ids_of("inclinometer")  # front, middle, rear
ULTRASONIC_IDS = ids_of("ultrasonic")  # front, rear
BUMPER_IDS = ids_of("bumper")  # front, rear
(IMU_ID,) = ids_of("imu")
(GNSS_ID,) = ids_of("gnss")


def node_name(node_id: int) -> str:
    spec = BY_ID.get(node_id)
    return spec.name if spec else f"node_{node_id}"


def resolve_node(text: str) -> NodeSpec:
    """A node given by id ('9') or name ('inclinometer_middle')."""
    if text.isascii() and text.isdigit() and int(text) in BY_ID:
        return BY_ID[int(text)]
    if text in BY_NAME:
        return BY_NAME[text]
    names = ", ".join(n.name for n in NODES)
    raise ConfigError(f"unknown node {text!r}: give an id 1-{len(NODES)} or one of {names}")
