"""JSON Schema building blocks and the Foxglove well-known schemas.

Each record's own schema stands with its writer and reader: the driver's in
``logs/driver_log.py``, the emulator's ground truth in ``logs/truth.py`` (topic by topic
in docs/topics.md)."""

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
