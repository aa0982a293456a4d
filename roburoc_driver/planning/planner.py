"""The planner: a speed profile along the path (cruise, bounded by lateral acceleration and
yaw rate, braking ahead of curves and the end, ramping up from standstill and out of
curves) and the ultrasonic
rangers, which slow the robot and stop it before an obstacle; its output is the
reference the controllers follow."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from roburoc_driver.planning.crossing import CrossingPlanner
from roburoc_driver.planning.paths import Path
from roburoc_driver.vocabulary import Estimate, Reference

if TYPE_CHECKING:
    from roburoc_driver.model.params import Params


@dataclass(frozen=True)
class SpeedProfile:
    cruise: float
    accel: float
    lateral_accel: float = 1.0  # m/s^2
    stop_distance: float = 0.6  # m, from the ultrasonic ranger to an obstacle, standing
    creep: float = 0.05  # m/s, the last centimetres to the goal
    yaw_rate_max: float = math.inf  # rad/s: |curvature| x speed never above it

    @classmethod
    def from_params(cls, params: Params, cruise: float) -> SpeedProfile:
        """The profile every controller's reference follows ([kinematic] bounds)."""
        k = params.kinematic
        return cls(cruise, k.accel, k.lateral_accel, k.stop_distance, yaw_rate_max=k.yaw_rate_max)

    def table(self, path: Path) -> np.ndarray:
        """Largest speed at each path point: cruise, lateral acceleration and yaw rate
        (v <= sqrt(lateral_accel / |kappa|), v <= yaw_rate_max / |kappa|), then a backward
        pass so that every curve and the end are reached braking at ``accel``.  The forward
        pass (speeding up at ``accel`` from standstill and out of a curve) is the ramp in
        time of :meth:`Planner.reference`; a second one along the path here would change
        the profile after curves where no bound binds (lane-change at 3 m/s: 0.12 m/s)."""
        kappa = np.maximum(np.abs(path.curvature), 1e-9)
        v = np.minimum(self.cruise, np.sqrt(self.lateral_accel / kappa))
        # The reference interpolates the speed between points but takes the curvature of the
        # segment's start (Path.point): bound each point by its neighbours' curvature too.
        near = np.maximum(kappa, np.maximum(np.roll(kappa, 1), np.roll(kappa, -1)))
        v = np.minimum(v, self.yaw_rate_max / near)
        v[-1] = 0.0
        ds = np.diff(path.s)
        for i in range(len(v) - 2, -1, -1):
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * self.accel * ds[i]))
        return v

    def obstacle_limit(self, range_m: float) -> float:
        """Speed from which the robot still stops ``stop_distance`` before an echo."""
        if not math.isfinite(range_m):
            return math.inf
        return math.sqrt(2 * self.accel * max(range_m - self.stop_distance, 0.0))


class Planner:
    """Turns the estimate into the reference the controllers follow."""

    def __init__(
        self,
        path: Path,
        profile: SpeedProfile,
        goal_tolerance: float = 0.02,
        crossing: CrossingPlanner | None = None,
    ) -> None:
        self.path = path
        self.crossing = crossing  # the terrain map's risers: crossings instead of holds
        self.profile = profile
        self.goal_tolerance = goal_tolerance
        self.s = 0.0
        self._speed = 0.0
        self._t: float | None = None
        self._table = profile.table(path)
        self.obstacle = False  # the front ranger is holding the robot
        self.held_by = "obstacle"  # or "crossing": no crossing controller could climb

    def speed_at(self, s: float) -> float:
        remaining = self.path.length - s
        v = float(np.interp(s, self.path.s, self._table))
        if remaining > self.goal_tolerance:
            v = max(v, min(self.profile.creep, self.profile.cruise))
        return v

    def reference(
        self,
        x: float,
        y: float,
        t: float | None = None,
        front_range: float = math.inf,
        est: Estimate | None = None,
    ) -> Reference:
        """The reference at the estimated position.  With ``t`` the speed ramps up from
        standstill at the profile's acceleration (a step would spin the wheels).  With a
        crossing planner and the estimate, an echo the map explains as crossable risers is
        not held: ``Reference.crossing`` names the crossing controller near them."""
        s, lat = self.path.project(x, y, self.s)
        self.s = float(max(self.s, s) if s < self.path.length else s)
        px, py, heading, curvature = self.path.point(self.s)
        done = bool(self.s >= self.path.length - self.goal_tolerance)
        speed = 0.0 if done else self.speed_at(self.s)
        limit = self.profile.obstacle_limit(front_range)
        crosser = None
        if self.crossing is not None and est is not None and not done:
            d = self.crossing.update(est, self.s, front_range, 0.0 if t is None else t)
            limit = 0.0 if d.hold else (math.inf if d.explained else limit)
            self.held_by = "crossing" if d.hold else "obstacle"
            speed, crosser = min(speed, d.speed_cap), d.crosser
        self.obstacle = limit < self.profile.creep
        speed = 0.0 if self.obstacle else min(speed, limit)
        crosser = None if self.obstacle else crosser
        if self.obstacle and self.crossing is not None:
            self.crossing.held(0.0 if t is None else t, self.s)
        if t is not None:
            dt = 0.0 if self._t is None else max(t - self._t, 0.0)
            speed = min(speed, self._speed + self.profile.accel * dt)
            self._t, self._speed = t, speed
        return Reference(self.s, px, py, heading, curvature, speed, lat, done, crosser)
