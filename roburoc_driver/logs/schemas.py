"""JSON Schemas of the driver's MCAP channels (documented topic by topic in docs/topics.md);
the emulator's ground-truth records stand with their writer and reader in ``logs/truth.py``."""

from __future__ import annotations

from typing import Any


def obj(props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {"type": "object", "properties": props, "required": required or list(props)}


NUM = {"type": "number"}
NUM_OR_NULL = {"type": ["number", "null"]}  # null: not available (no echo)
INT = {"type": "integer"}
STR = {"type": "string"}
BOOL = {"type": "boolean"}


def nums(n: int) -> dict[str, Any]:
    return {"type": "array", "items": NUM, "minItems": n, "maxItems": n}


FRAME_SCHEMA = obj({"t": NUM, "dir": {"enum": ["rx", "tx"]}, "id": INT, "dlc": INT, "data": STR})
DEVICES_SCHEMA = obj(
    {
        "t": NUM,
        "drives": {
            "type": "array",
            "items": obj({"node": INT, "state": STR, "torque": NUM, "velocity": NUM}),
        },
        "pump": obj({"front_pitch": NUM, "rear_pitch": NUM, "pressure_bar": NUM, "mode": INT}),
        "inclinometers": {"type": "array", "items": obj({"node": INT, "roll": NUM, "pitch": NUM})},
        "ultrasonic": {
            "type": "array",
            "items": obj({"node": INT, "range": NUM_OR_NULL, "echo": BOOL}),
        },
        "bumpers": {"type": "array", "items": obj({"node": INT, "pressed": BOOL})},
        "imu": obj({"yaw_rate": NUM, "accel": nums(3)}),
        "gnss": {"type": ["object", "null"]},
    }
)
ESTIMATE_SCHEMA = obj(
    {
        "t": NUM,
        "x": NUM,
        "y": NUM,
        "yaw": NUM,
        "u": NUM,
        "yaw_rate": NUM,
        "roll": nums(3),
        "pitch": nums(3),
        "wheel_speeds": nums(6),
        "wheel_torques": nums(6),
        "joint_pitch": nums(2),
        "ranges": {"type": "array", "items": NUM_OR_NULL, "minItems": 2, "maxItems": 2},
        "bumpers": {"type": "array", "items": BOOL},
    }
)
FILTER_SCHEMA = obj(
    {
        "t": NUM,
        "std_x": NUM,
        "std_y": NUM,
        "std_yaw": NUM,
        "gyro_bias": NUM,
        "fixes": INT,
        "rejected": INT,
    }
)
REFERENCE_SCHEMA = obj(
    {
        "t": NUM,
        "s": NUM,
        "x": NUM,
        "y": NUM,
        "heading": NUM,
        "curvature": NUM,
        "speed": NUM,
        "lateral_error": NUM,
        "done": BOOL,
    }
)
COMMAND_SCHEMA = obj(
    {
        "t": NUM,
        "mode": STR,
        "wheels": nums(6),
        "pump_mode": STR,
        "pump_target": NUM,
        "info": {"type": "object", "additionalProperties": NUM},
    }
)
TIMING_SCHEMA = obj(
    {
        "tick": INT,
        "t": NUM,
        "lateness_ms": NUM,
        "work_ms": NUM,
        "wait_ms": NUM,
        "overrun": BOOL,
        "missing": {"type": "array", "items": INT},
    }
)
EVENT_SCHEMA = obj({"t": NUM, "kind": STR, "node": {"type": ["string", "null"]}, "text": STR})

_VEC3 = obj({"x": NUM, "y": NUM, "z": NUM})
_QUAT = obj({"x": NUM, "y": NUM, "z": NUM, "w": NUM})
_TIME = obj({"sec": INT, "nsec": INT})
# Foxglove well-known schemas (JSON encoding), so the run opens in Foxglove's 3D panel.
FOXGLOVE_POSE_IN_FRAME = obj(
    {"timestamp": _TIME, "frame_id": STR, "pose": obj({"position": _VEC3, "orientation": _QUAT})}
)
FOXGLOVE_FRAME_TRANSFORM = obj(
    {
        "timestamp": _TIME,
        "parent_frame_id": STR,
        "child_frame_id": STR,
        "translation": _VEC3,
        "rotation": _QUAT,
    }
)
