"""Ground-truth metrics from the emulator's MCAP (never from the bus); the record and its
reader are in ``logs/truth.py``."""

from __future__ import annotations

import math

import numpy as np

from roburoc_driver.logs.truth import Truth, load_truth
from roburoc_driver.planning.paths import Path

__all__ = ["Truth", "load_truth", "tracking_metrics"]


def tracking_metrics(truth: Truth, path: Path) -> dict[str, float]:
    """Path-tracking quality of the true trajectory, over the samples where the robot moved
    (standing still at the start or the end would dilute the errors)."""
    nan = math.nan
    out = {
        "distance_m": 0.0,
        "final_x_m": nan,
        "final_y_m": nan,
        "lateral_error_rms_m": nan,
        "lateral_error_max_m": nan,
        "heading_error_rms_rad": nan,
        "torque_total_variation": nan,
        "goal_distance_m": nan,
    }
    if len(truth.t) == 0:
        return out
    # Truth starts at the emulator's origin, the path too: both in the same world frame.
    out["distance_m"] = float(np.hypot(np.diff(truth.x), np.diff(truth.y)).sum())
    out["final_x_m"], out["final_y_m"] = float(truth.x[-1]), float(truth.y[-1])
    ex, ey = path.xy[-1]
    out["goal_distance_m"] = float(math.hypot(truth.x[-1] - ex, truth.y[-1] - ey))
    lat, head = [], []
    s = 0.0
    for x, y, yaw, u in zip(truth.x, truth.y, truth.yaw, truth.u, strict=True):
        s, e = path.project(float(x), float(y), s)
        s = min(max(s, 0.0), path.length)
        if abs(u) > 0.05:
            lat.append(e)
            d = yaw - path.point(s)[2]
            head.append(math.atan2(math.sin(d), math.cos(d)))
    if lat:
        lat_a = np.abs(np.array(lat))
        out["lateral_error_rms_m"] = float(np.sqrt(np.mean(lat_a**2)))
        out["lateral_error_max_m"] = float(lat_a.max())
        out["heading_error_rms_rad"] = float(np.sqrt(np.mean(np.square(head))))
    if len(truth.t) > 1:
        # Chattering: total variation of the applied wheel torques per second, per wheel.
        tv = np.abs(np.diff(truth.wheel_torques, axis=0)).sum()
        out["torque_total_variation"] = float(tv / 6 / (truth.t[-1] - truth.t[0]))
    return out
