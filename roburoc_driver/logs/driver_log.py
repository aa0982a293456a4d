"""The driver's MCAP: every frame in and out, device states, estimate, reference, command,
loop timing, events, and the pose in Foxglove's well-known schemas."""

from __future__ import annotations

import math
import time
from dataclasses import fields
from pathlib import Path

from roburoc_driver.devices.proxies import Snapshot
from roburoc_driver.logs import schemas as S
from roburoc_driver.logs.mcap_log import McapLog
from roburoc_driver.vocabulary import Command, Estimate, Reference

_ESTIMATE_FIELDS = tuple(f.name for f in fields(Estimate))
_REFERENCE_FIELDS = tuple(f.name for f in fields(Reference))

TOPICS = {
    "/can/frames": ("roburoc.CanFrame", S.FRAME_SCHEMA),
    "/driver/devices": ("roburoc.Devices", S.DEVICES_SCHEMA),
    "/driver/estimate": ("roburoc.Estimate", S.ESTIMATE_SCHEMA),
    "/driver/filter": ("roburoc.Filter", S.FILTER_SCHEMA),
    "/driver/reference": ("roburoc.Reference", S.REFERENCE_SCHEMA),
    "/driver/command": ("roburoc.Command", S.COMMAND_SCHEMA),
    "/driver/timing": ("roburoc.LoopTiming", S.TIMING_SCHEMA),
    "/driver/events": ("roburoc.Event", S.EVENT_SCHEMA),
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
        self.log.write(
            "/can/frames",
            {"t": t, "dir": direction, "id": can_id, "dlc": len(data), "data": data.hex()},
            int(t * 1e9),
        )

    def event(self, t: float, kind: str, text: str, node: str | None = None) -> None:
        self.log.write("/driver/events", {"t": t, "kind": kind, "node": node, "text": text})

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
        w("/driver/devices", snap.to_json(t), now)
        e = {f: getattr(est, f) for f in _ESTIMATE_FIELDS}  # asdict() deep-copies: slow
        e["ranges"] = [r if math.isfinite(r) else None for r in est.ranges]
        w("/driver/estimate", e, now)
        if ref is not None:
            r = {f: getattr(ref, f) for f in _REFERENCE_FIELDS}
            w("/driver/reference", {"t": t, **r}, now)
        w(
            "/driver/command",
            {
                "t": t,
                "mode": cmd.mode.name,
                "wheels": list(cmd.wheels),
                "pump_mode": cmd.pump_mode.name,
                "pump_target": cmd.pump_target,
                "info": {k: float(v) for k, v in cmd.info.items()},
            },
            now,
        )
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

    def filter(self, t: float, fusion: object) -> None:
        sx, sy, syaw = fusion.std()
        self.log.write(
            "/driver/filter",
            {
                "t": t,
                "std_x": sx,
                "std_y": sy,
                "std_yaw": syaw,
                "gyro_bias": fusion.bias,
                "fixes": fusion.fixes,
                "rejected": fusion.rejected,
            },
        )

    def close(self) -> None:
        self.log.close()
