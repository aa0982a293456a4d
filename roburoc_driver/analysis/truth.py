"""Ground-truth metrics from the emulator's MCAP (never from the bus)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path as FsPath

import numpy as np

from roburoc_driver.logs.mcap_log import LogReadResult, read_messages
from roburoc_driver.planning.paths import Path


@dataclass(frozen=True)
class Truth:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    u: np.ndarray
    wheel_speeds: np.ndarray  # (n, 6)
    log_time_ns: np.ndarray
    normal: np.ndarray  # (n, 6)
    tangential: np.ndarray  # (n, 6)
    truncated: bool


def load_truth(path: str | FsPath) -> Truth:
    res = LogReadResult()
    rows = [(lt, m) for _, lt, m in read_messages(path, {"/truth/state"}, res)]

    def col(key: str) -> np.ndarray:
        return np.array([m[key] for _, m in rows], dtype=float)

    return Truth(
        t=col("t"),
        x=col("x"),
        y=col("y"),
        yaw=col("yaw"),
        u=col("u"),
        wheel_speeds=np.array([m["wheel_speeds"] for _, m in rows], dtype=float).reshape(-1, 6),
        log_time_ns=np.array([lt for lt, _ in rows], dtype=np.int64),
        normal=np.array([[c["normal_N"] for c in m["contacts"]] for _, m in rows]).reshape(-1, 6),
        tangential=np.array([[c["tangential_N"] for c in m["contacts"]] for _, m in rows]).reshape(
            -1, 6
        ),
        truncated=res.truncated,
    )


def tracking_metrics(truth: Truth, path: Path) -> dict[str, float]:
    """Lateral error of the true trajectory against the path while the robot moved."""
    if len(truth.t) == 0:
        return {"distance_m": 0.0, "lateral_error_rms_m": math.nan, "lateral_error_max_m": math.nan}
    # Truth starts at the emulator's origin, the path too: both in the same world frame.
    steps = np.hypot(np.diff(truth.x), np.diff(truth.y))
    distance = float(steps.sum())
    lat = []
    s = 0.0
    for x, y in zip(truth.x, truth.y, strict=True):
        s, e = path.project(float(x), float(y), s)
        s = min(max(s, 0.0), path.length)
        lat.append(e)
    lat_a = np.abs(np.array(lat))
    return {
        "distance_m": distance,
        "final_x_m": float(truth.x[-1]),
        "final_y_m": float(truth.y[-1]),
        "lateral_error_rms_m": float(np.sqrt(np.mean(lat_a**2))),
        "lateral_error_max_m": float(lat_a.max()),
    }
