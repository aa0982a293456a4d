"""The driver's MCAP: every frame in and out, device states, estimate, reference, command,
loop timing, events, and the pose in Foxglove's well-known schemas."""

from __future__ import annotations

import math
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

from roburoc_driver.devices.proxies import Snapshot
from roburoc_driver.logs import schemas as S
from roburoc_driver.logs.mcap_log import McapLog, read_messages
from roburoc_driver.logs.schemas import BOOL, INT, NUM, NUM_OR_NULL, STR, nums, obj
from roburoc_driver.protocol.nodes import BUMPER_IDS, INCLINOMETER_IDS, ULTRASONIC_IDS
from roburoc_driver.vocabulary import Command, Estimate, Reference

_ESTIMATE_FIELDS = tuple(f.name for f in fields(Estimate))
_REFERENCE_FIELDS = tuple(f.name for f in fields(Reference))

# --- the records: schema and JSON side by side, in topic order ---------------------------------

FRAME_SCHEMA = obj({"t": NUM, "dir": {"enum": ["rx", "tx"]}, "id": INT, "dlc": INT, "data": STR})


def frame_json(direction: str, can_id: int, data: bytes, t: float) -> dict[str, Any]:
    return {"t": t, "dir": direction, "id": can_id, "dlc": len(data), "data": data.hex()}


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


def devices_json(snap: Snapshot, t: float) -> dict[str, Any]:
    return {
        "t": t,
        "drives": [
            {"node": d.node, "state": d.state.value, "torque": d.torque, "velocity": d.velocity}
            for d in snap.drives
        ],
        "pump": {
            "front_pitch": snap.pump_pitch[0],
            "rear_pitch": snap.pump_pitch[1],
            "pressure_bar": snap.pump_pressure,
            "mode": snap.pump_mode,
        },
        "inclinometers": [
            {"node": n, "roll": r, "pitch": p}
            for n, (r, p) in zip(INCLINOMETER_IDS, snap.inclinometers, strict=True)
        ],
        "ultrasonic": [
            {"node": n, "range": r if e else None, "echo": e}
            for n, r, e in zip(ULTRASONIC_IDS, snap.ranges, snap.echoes, strict=True)
        ],
        "bumpers": [
            {"node": n, "pressed": p} for n, p in zip(BUMPER_IDS, snap.bumpers, strict=True)
        ],
        "imu": {"yaw_rate": snap.imu_yaw_rate, "accel": list(snap.imu_accel)},
        "gnss": None if snap.gnss is None else {"east": snap.gnss[0], "north": snap.gnss[1]},
    }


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


def estimate_json(est: Estimate) -> dict[str, Any]:
    e = {f: getattr(est, f) for f in _ESTIMATE_FIELDS}  # asdict() deep-copies: slow
    e["ranges"] = [r if math.isfinite(r) else None for r in est.ranges]
    return e


def read_estimates(path: str | Path) -> list[dict[str, Any]]:
    """The ``/driver/estimate`` records of a driver log, in log order."""
    return [m for _, _, m in read_messages(path, {"/driver/estimate"})]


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


def filter_json(t: float, fusion: Any) -> dict[str, Any]:
    sx, sy, syaw = fusion.std()
    return {
        "t": t,
        "std_x": sx,
        "std_y": sy,
        "std_yaw": syaw,
        "gyro_bias": fusion.bias,
        "fixes": fusion.fixes,
        "rejected": fusion.rejected,
    }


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


def reference_json(t: float, ref: Reference) -> dict[str, Any]:
    return {"t": t, **{f: getattr(ref, f) for f in _REFERENCE_FIELDS}}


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


def command_json(t: float, cmd: Command) -> dict[str, Any]:
    return {
        "t": t,
        "mode": cmd.mode.name,
        "wheels": list(cmd.wheels),
        "pump_mode": cmd.pump_mode.name,
        "pump_target": cmd.pump_target,
        "info": {k: float(v) for k, v in cmd.info.items()},
    }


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


def event_json(t: float, kind: str, text: str, node: str | None) -> dict[str, Any]:
    return {"t": t, "kind": kind, "node": node, "text": text}


TOPICS = {
    "/can/frames": ("roburoc.CanFrame", FRAME_SCHEMA),
    "/driver/devices": ("roburoc.Devices", DEVICES_SCHEMA),
    "/driver/estimate": ("roburoc.Estimate", ESTIMATE_SCHEMA),
    "/driver/filter": ("roburoc.Filter", FILTER_SCHEMA),
    "/driver/reference": ("roburoc.Reference", REFERENCE_SCHEMA),
    "/driver/command": ("roburoc.Command", COMMAND_SCHEMA),
    "/driver/timing": ("roburoc.LoopTiming", TIMING_SCHEMA),
    "/driver/events": ("roburoc.Event", EVENT_SCHEMA),
    "/driver/pose": ("foxglove.PoseInFrame", S.FOXGLOVE_POSE_IN_FRAME),
    "/tf": ("foxglove.FrameTransform", S.FOXGLOVE_FRAME_TRANSFORM),
}


def _quat(roll: float, pitch: float, yaw: float) -> dict[str, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return {
        "x": sr * cp * cy - cr * sp * sy,
        "y": cr * sp * cy + sr * cp * sy,
        "z": cr * cp * sy - sr * sp * cy,
        "w": cr * cp * cy + sr * sp * sy,
    }


class DriverLog:
    def __init__(self, path: str | Path) -> None:
        self.log = McapLog(path, profile="roburoc-driver")
        for topic, (name, schema) in TOPICS.items():
            self.log.channel(topic, name, schema)

    def frame(self, direction: str, can_id: int, data: bytes, t: float) -> None:
        self.log.write("/can/frames", frame_json(direction, can_id, data, t), int(t * 1e9))

    def event(self, t: float, kind: str, text: str, node: str | None = None) -> None:
        self.log.write("/driver/events", event_json(t, kind, text, node))

    def tick(
        self,
        t: float,
        snap: Snapshot,
        est: Estimate,
        ref: Reference | None,
        cmd: Command,
        timing: dict,
    ) -> None:
        now = time.time_ns()
        w = self.log.write
        w("/driver/devices", devices_json(snap, t), now)
        w("/driver/estimate", estimate_json(est), now)
        if ref is not None:
            w("/driver/reference", reference_json(t, ref), now)
        w("/driver/command", command_json(t, cmd), now)
        w("/driver/timing", timing, now)
        stamp = {"sec": now // 1_000_000_000, "nsec": now % 1_000_000_000}
        q = _quat(est.roll[1], est.pitch[1], est.yaw)
        pos = {"x": est.x, "y": est.y, "z": 0.0}
        w(
            "/driver/pose",
            {"timestamp": stamp, "frame_id": "odom", "pose": {"position": pos, "orientation": q}},
            now,
        )
        w(
            "/tf",
            {
                "timestamp": stamp,
                "parent_frame_id": "odom",
                "child_frame_id": "base_link",
                "translation": pos,
                "rotation": q,
            },
            now,
        )

    def filter(self, t: float, fusion: Any) -> None:
        self.log.write("/driver/filter", filter_json(t, fusion))

    def close(self) -> None:
        self.log.close()
