"""Kinematic path follower in cyclic synchronous velocity mode: the baseline every dynamic
controller is measured against, made a fair opponent (issue 13).

Pure pursuit with a speed-scheduled lookahead gives the yaw rate the path asks for,
omega_ref = v * 2 sin(alpha) / distance.  Two additions close what the open-loop version
left open:

* **yaw-rate loop**: a PI on omega_ref minus the estimate's yaw rate (the IMU, through the
  filter) adds to the commanded rate, so a skid factor that is off, a slope or a patch of
  other ground no longer turns into a steady heading error;
* **scheduled skid factor**: the wheel-speed difference for a yaw rate is
  omega * track * k(v), k(v) interpolated in the parameter file's table (``[kinematic]
  skid_speeds``/``skid_factors``, identified by ``roburoc analyze tyre --skid``).

The lookahead ``lookahead + lookahead_gain * v`` is tuned by ``roburoc analyze tune``
(docs/tuning.md).
"""

from __future__ import annotations

import math

from roburoc_driver.model.params import Params
from roburoc_driver.planning.paths import Path
from roburoc_driver.vocabulary import Command, DriveMode, Estimate, Reference


def yaw_rate_loop(
    omega_ref: float,
    omega_meas: float,
    integral: float,
    kp: float,
    ki: float,
    dt: float,
    limit: float,
) -> tuple[float, float]:
    """(commanded yaw rate, new integral) of the PI yaw-rate loop.

    omega_cmd = omega_ref + kp e + ki I, e = omega_ref - omega_meas, I the integral of e.
    The command is clipped to +-``limit``; the integral does not grow while the command is
    clipped in the direction of e (anti-windup) and never beyond what ``limit`` can use."""
    e = omega_ref - omega_meas
    cmd = omega_ref + kp * e + ki * integral
    saturated = abs(cmd) >= limit and cmd * e > 0
    if ki > 0 and not saturated:
        cap = limit / ki
        integral = max(-cap, min(cap, integral + e * dt))
    cmd = omega_ref + kp * e + ki * integral
    return max(-limit, min(limit, cmd)), integral


def wheel_rates(
    v: float, omega: float, track: float, skid: float, radius: float, max_rate: float
) -> tuple[float, float]:
    """(left, right) wheel rates, rad/s, for forward speed ``v`` and yaw rate ``omega`` of a
    skid-steer whose effective track is ``track * skid``; scaled down together (the turn kept)
    when one would exceed ``max_rate``."""
    half = track * skid / 2
    left, right = (v - omega * half) / radius, (v + omega * half) / radius
    scale = max(1.0, abs(left) / max_rate, abs(right) / max_rate)
    return left / scale, right / scale


class KinematicController:
    mode = DriveMode.CSV

    def __init__(self, params: Params, path: Path) -> None:
        self.p = params
        self.path = path
        self.v_cmd = 0.0  # rate-limited speed command (explicit state)
        self.integral = 0.0  # yaw-rate loop integral, rad (explicit state)
        self.dt = 1.0 / params.loop.rate_hz

    def step(self, est: Estimate, ref: Reference) -> Command:
        k, g = self.p.kinematic, self.p.geometry
        if ref.done:
            self.v_cmd, self.integral = 0.0, 0.0
            return Command(DriveMode.CSV, (0.0,) * 6, info={"v": 0.0, "omega": 0.0})
        dv = k.accel * self.dt
        self.v_cmd += max(-dv, min(dv, ref.speed - self.v_cmd))
        lookahead = k.lookahead + k.lookahead_gain * abs(self.v_cmd)
        lx, ly, _, _ = self.path.point(ref.s + lookahead)
        dx, dy = lx - est.x, ly - est.y
        alpha = math.atan2(dy, dx) - est.yaw
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        dist = max(math.hypot(dx, dy), 1e-3)
        omega_ref = self.v_cmd * 2.0 * math.sin(alpha) / dist
        if abs(self.v_cmd) < 0.1:  # turning on the spot toward the path at very low speed
            omega_ref += k.heading_gain * alpha
        omega_ref = max(-k.yaw_rate_max, min(k.yaw_rate_max, omega_ref))
        omega, self.integral = yaw_rate_loop(
            omega_ref,
            est.yaw_rate,
            self.integral,
            k.yaw_rate_kp,
            k.yaw_rate_ki,
            self.dt,
            2.0 * k.yaw_rate_max,
        )
        skid = k.skid_at(self.v_cmd)
        left, right = wheel_rates(
            self.v_cmd, omega, g.track, skid, g.wheel_radius, self.p.drive.max_speed
        )
        info = {
            "v": self.v_cmd,
            "omega": omega,
            "omega_ref": omega_ref,
            "yaw_rate_integral": self.integral,
            "skid_factor": skid,
            "alpha": alpha,
        }
        return Command(DriveMode.CSV, (left, right) * 3, info=info)
