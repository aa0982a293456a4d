"""The emulator's ground-truth records: schema, writer and reader side by side.

``/truth/state`` (:class:`TruthState`, written every ``physics.truth_decimation`` physics
steps) and ``/truth/events`` (:class:`EmulatorEvent`).  Log time: simulated time in
lockstep, wall time in realtime.  docs/topics.md documents the fields.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from roburoc_driver.logs.mcap_log import LogReadResult, McapLog, read_messages
from roburoc_driver.logs.schemas import NUM, STR, nums, obj

TOPIC = "/truth/state"
EVENTS_TOPIC = "/truth/events"

CONTACT = obj({"normal_N": NUM, "tangential_N": NUM})

TRUTH_SCHEMA = obj(
    {
        "t": NUM,
        "x": NUM,
        "y": NUM,
        "z": NUM,
        "roll": NUM,
        "pitch": NUM,
        "yaw": NUM,
        "u": NUM,
        "wheel_speeds": nums(6),
        "wheel_torques": nums(6),
        "pitch_joints": nums(2),
        "roll_joints": nums(2),
        "coupling_torque": NUM,
        "contacts": {"type": "array", "items": CONTACT, "minItems": 6, "maxItems": 6},
    }
)
EMULATOR_EVENT_SCHEMA = obj({"t": NUM, "kind": STR, "text": STR})


@dataclass(frozen=True)
class Contact:
    normal_N: float
    tangential_N: float


@dataclass(frozen=True)
class TruthState:
    """The true state after one physics step."""

    t: float
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    u: float  # forward speed, m/s
    wheel_speeds: tuple[float, ...]  # rad/s, FL..RR
    wheel_torques: tuple[float, ...]  # N m applied (0 while braking)
    pitch_joints: tuple[float, float]
    coupling_torque: float
    roll_joints: tuple[float, float]
    contacts: tuple[Contact, ...]  # per wheel, FL..RR

    def to_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "x": self.x,
            "y": self.y,
            "z": self.z,
            "roll": self.roll,
            "pitch": self.pitch,
            "yaw": self.yaw,
            "u": self.u,
            "wheel_speeds": list(self.wheel_speeds),
            "wheel_torques": list(self.wheel_torques),
            "pitch_joints": list(self.pitch_joints),
            "coupling_torque": self.coupling_torque,
            "roll_joints": list(self.roll_joints),
            "contacts": [
                {"normal_N": c.normal_N, "tangential_N": c.tangential_N} for c in self.contacts
            ],
        }


@dataclass(frozen=True)
class EmulatorEvent:
    t: float
    kind: str  # boot, fault, stop
    text: str

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "kind": self.kind, "text": self.text}


class TruthLog:
    """Writer of the emulator's MCAP."""

    def __init__(self, path: str | FsPath) -> None:
        self.log = McapLog(path, profile="roburoc-emulator")
        self.log.channel(TOPIC, "roburoc.TruthState", TRUTH_SCHEMA)
        self.log.channel(EVENTS_TOPIC, "roburoc.EmulatorEvent", EMULATOR_EVENT_SCHEMA)

    def state(self, state: TruthState, log_time_ns: int) -> None:
        self.log.write(TOPIC, state.to_json(), log_time_ns)

    def event(self, event: EmulatorEvent, log_time_ns: int) -> None:
        self.log.write(EVENTS_TOPIC, event.to_json(), log_time_ns)

    def close(self) -> None:
        self.log.close()


# --- reader ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Truth:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    u: np.ndarray
    wheel_speeds: np.ndarray  # (n, 6)
    wheel_torques: np.ndarray  # (n, 6) applied motor torque, N m
    log_time_ns: np.ndarray
    normal: np.ndarray  # (n, 6)
    tangential: np.ndarray  # (n, 6)
    truncated: bool


def load_truth(path: str | FsPath) -> Truth:
    res = LogReadResult()
    rows = [(lt, m) for _, lt, m in read_messages(path, {TOPIC}, res)]

    def col(key: str) -> np.ndarray:
        return np.array([m[key] for _, m in rows], dtype=float)

    return Truth(
        t=col("t"),
        x=col("x"),
        y=col("y"),
        yaw=col("yaw"),
        u=col("u"),
        wheel_speeds=np.array([m["wheel_speeds"] for _, m in rows], dtype=float).reshape(-1, 6),
        wheel_torques=np.array([m["wheel_torques"] for _, m in rows], dtype=float).reshape(-1, 6),
        log_time_ns=np.array([lt for lt, _ in rows], dtype=np.int64),
        normal=np.array([[c["normal_N"] for c in m["contacts"]] for _, m in rows]).reshape(-1, 6),
        tangential=np.array([[c["tangential_N"] for c in m["contacts"]] for _, m in rows]).reshape(
            -1, 6
        ),
        truncated=res.truncated,
    )
