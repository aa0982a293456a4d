"""JSON Schemas of every MCAP channel (documented topic by topic in docs/topics.md)."""

from __future__ import annotations

from typing import Any


def _obj(props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {"type": "object", "properties": props, "required": required or list(props)}


NUM = {"type": "number"}
NUM_OR_NULL = {"type": ["number", "null"]}  # null: not available (no echo)
INT = {"type": "integer"}
STR = {"type": "string"}
BOOL = {"type": "boolean"}


def _nums(n: int) -> dict[str, Any]:
    return {"type": "array", "items": NUM, "minItems": n, "maxItems": n}


CONTACT = _obj({"normal_N": NUM, "tangential_N": NUM})

TRUTH_SCHEMA = _obj(
    {
        "t": NUM,
        "x": NUM,
        "y": NUM,
        "z": NUM,
        "roll": NUM,
        "pitch": NUM,
        "yaw": NUM,
        "u": NUM,
        "wheel_speeds": _nums(6),
        "wheel_torques": _nums(6),
        "pitch_joints": _nums(2),
        "roll_joints": _nums(2),
        "coupling_torque": NUM,
        "contacts": {"type": "array", "items": CONTACT, "minItems": 6, "maxItems": 6},
    }
)
EMULATOR_EVENT_SCHEMA = _obj({"t": NUM, "kind": STR, "text": STR})

FRAME_SCHEMA = _obj({"t": NUM, "dir": {"enum": ["rx", "tx"]}, "id": INT, "dlc": INT, "data": STR})
DEVICES_SCHEMA = _obj(
    {
        "t": NUM,
        "drives": {
            "type": "array",
            "items": _obj({"node": INT, "state": STR, "torque": NUM, "velocity": NUM}),
        },
        "pump": _obj({"front_pitch": NUM, "rear_pitch": NUM, "pressure_bar": NUM, "mode": INT}),
        "inclinometers": {"type": "array", "items": _obj({"node": INT, "roll": NUM, "pitch": NUM})},
        "ultrasonic": {
            "type": "array",
            "items": _obj({"node": INT, "range": NUM_OR_NULL, "echo": BOOL}),
        },
        "bumpers": {"type": "array", "items": _obj({"node": INT, "pressed": BOOL})},
        "imu": _obj({"yaw_rate": NUM, "accel": _nums(3)}),
        "gnss": {"type": ["object", "null"]},
    }
)
ESTIMATE_SCHEMA = _obj(
    {
        "t": NUM,
        "x": NUM,
        "y": NUM,
        "yaw": NUM,
        "u": NUM,
        "yaw_rate": NUM,
        "roll": _nums(3),
        "pitch": _nums(3),
        "wheel_speeds": _nums(6),
        "wheel_torques": _nums(6),
        "joint_pitch": _nums(2),
        "ranges": {"type": "array", "items": NUM_OR_NULL, "minItems": 2, "maxItems": 2},
        "bumpers": {"type": "array", "items": BOOL},
    }
)
FILTER_SCHEMA = _obj(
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
REFERENCE_SCHEMA = _obj(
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
COMMAND_SCHEMA = _obj(
    {
        "t": NUM,
        "mode": STR,
        "wheels": _nums(6),
        "pump_mode": STR,
        "pump_target": NUM,
        "info": {"type": "object", "additionalProperties": NUM},
    }
)
TIMING_SCHEMA = _obj(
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
EVENT_SCHEMA = _obj({"t": NUM, "kind": STR, "node": {"type": ["string", "null"]}, "text": STR})

_VEC3 = _obj({"x": NUM, "y": NUM, "z": NUM})
_QUAT = _obj({"x": NUM, "y": NUM, "z": NUM, "w": NUM})
_TIME = _obj({"sec": INT, "nsec": INT})
# Foxglove well-known schemas (JSON encoding), so the run opens in Foxglove's 3D panel.
FOXGLOVE_POSE_IN_FRAME = _obj(
    {"timestamp": _TIME, "frame_id": STR, "pose": _obj({"position": _VEC3, "orientation": _QUAT})}
)
FOXGLOVE_FRAME_TRANSFORM = _obj(
    {
        "timestamp": _TIME,
        "parent_frame_id": STR,
        "child_frame_id": STR,
        "translation": _VEC3,
        "rotation": _QUAT,
    }
)
