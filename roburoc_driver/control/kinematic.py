"""Kinematic path follower (pure pursuit with a speed-scheduled lookahead) in cyclic
synchronous velocity mode: the baseline every dynamic controller is measured against."""

from __future__ import annotations

import math

from roburoc_driver.model.params import Params
from roburoc_driver.planning.paths import Path
from roburoc_driver.vocabulary import Command, DriveMode, Estimate, Reference


class KinematicController:
    mode = DriveMode.CSV

    def __init__(self, params: Params, path: Path) -> None:
        self.p = params
        self.path = path
        self.v_cmd = 0.0  # rate-limited speed command (explicit state)
        self.dt = 1.0 / params.loop.rate_hz

    def step(self, est: Estimate, ref: Reference) -> Command:
        k, g = self.p.kinematic, self.p.geometry
        if ref.done:
            self.v_cmd = 0.0
            return Command(DriveMode.CSV, (0.0,) * 6, info={"v": 0.0, "omega": 0.0})
        dv = k.accel * self.dt
        self.v_cmd += max(-dv, min(dv, ref.speed - self.v_cmd))
        lookahead = k.lookahead + k.lookahead_gain * abs(self.v_cmd)
        lx, ly, _, _ = self.path.point(ref.s + lookahead)
        dx, dy = lx - est.x, ly - est.y
        alpha = math.atan2(dy, dx) - est.yaw
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        dist = max(math.hypot(dx, dy), 1e-3)
        curvature = 2.0 * math.sin(alpha) / dist
        omega = self.v_cmd * curvature
        if abs(self.v_cmd) < 0.1:  # turning on the spot toward the path at very low speed
            omega += k.heading_gain * alpha
        omega = max(-k.yaw_rate_max, min(k.yaw_rate_max, omega))
        half = g.track * k.skid_factor / 2
        left = (self.v_cmd - omega * half) / g.wheel_radius
        right = (self.v_cmd + omega * half) / g.wheel_radius
        wmax = self.p.drive.max_speed
        scale = max(1.0, abs(left) / wmax, abs(right) / wmax)
        left, right = left / scale, right / scale
        return Command(
            DriveMode.CSV, (left, right) * 3, info={"v": self.v_cmd, "omega": omega, "alpha": alpha}
        )
