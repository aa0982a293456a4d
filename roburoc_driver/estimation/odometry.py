"""Wheel odometry and inclinometers -> the estimate.  Skid-steer yaw rate uses an effective
track (track x skid factor) because the wheels slip sideways when the robot turns."""

from __future__ import annotations

import math

from roburoc_driver.control.types import LEFT, RIGHT, Estimate
from roburoc_driver.devices.proxies import Snapshot
from roburoc_driver.model.params import Params


class Odometry:
    def __init__(self, params: Params) -> None:
        self.r = params.geometry.wheel_radius
        self.track_eff = params.geometry.track * params.kinematic.skid_factor
        self.x = self.y = self.yaw = 0.0
        self.t = 0.0

    def update(self, snap: Snapshot, t: float, dt: float) -> Estimate:
        w = tuple(d.velocity for d in snap.drives)
        v_left = self.r * sum(w[i] for i in LEFT) / 3
        v_right = self.r * sum(w[i] for i in RIGHT) / 3
        u = (v_left + v_right) / 2
        yaw_rate = (v_right - v_left) / self.track_eff
        pitch_mid = snap.inclinometers[1][1]
        # Midpoint integration; the ground distance projects by the middle module's pitch.
        mid = self.yaw + yaw_rate * dt / 2
        step = u * dt * math.cos(pitch_mid)
        self.x += step * math.cos(mid)
        self.y += step * math.sin(mid)
        self.yaw += yaw_rate * dt
        self.t = t
        return Estimate(
            t=t,
            x=self.x,
            y=self.y,
            yaw=self.yaw,
            u=u,
            yaw_rate=yaw_rate,
            roll=tuple(r for r, _ in snap.inclinometers),
            pitch=tuple(p for _, p in snap.inclinometers),
            wheel_speeds=w,
            wheel_torques=tuple(d.torque for d in snap.drives),
            joint_pitch=snap.pump_pitch,
            ranges=snap.ranges,
            bumpers=snap.bumpers,
        )
