"""Obstacle-crossing controllers for straight step crossings (shared/DESIGN.md, capability 2).

``EqualRateController`` is the study's baseline: every wheel at the same rate ``v / r`` in
cyclic synchronous velocity mode, the drives' velocity loops deciding the torques.

``OptimalCrossingController`` drives in torque mode.  Each tick it rebuilds the planar
configuration from the estimate (middle axle ``est.x``, middle pitch from its inclinometer,
pitch joints from the pump node) and the terrain map, solves the optimal contact-force
distribution (``solvers.forces``, fast solver, warm-started, torque limits) for quasi-static
equilibrium plus the net forward force a speed PI asks for, and commands ``tau = r f_T``
split equally between the left and right wheel of each module.  Folding the PI force into
the equilibrium (instead of adding torques afterwards) keeps the distribution the optimal
one: the torques are exactly ``r f_T`` of the solved forces.

Both hold their own crossing speed instead of the planner's: the ultrasonic ranger sees a
mapped step as an obstacle and would hold the robot in front of it.  They brake for the
path's end from ``ref.s`` and stop when ``ref.done``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from roburoc_driver.errors import ConfigError
from roburoc_driver.model.kinetostatics import (
    PlanarConfig,
    PlanarContacts,
    PlanarGeometry,
    Profile,
    Step,
    contacts_on_profile,
    default_weight,
    equilibrium,
    joints_and_axles,
)
from roburoc_driver.model.params import Params, build_section, extra_section
from roburoc_driver.model.terrain import Scene
from roburoc_driver.planning.paths import Path
from roburoc_driver.solvers import forces_fast
from roburoc_driver.solvers.forces import ForceDistributionError, optimal_contact_forces
from roburoc_driver.vocabulary import Command, DriveMode, Estimate, PumpMode, Reference

STATUS_OPTIMAL = 0.0  # Command.info["status"]: numbers, the log takes floats only
STATUS_INFEASIBLE = 1.0
STATUS_ERROR = 2.0  # solver raised (malformed input, reference failure)

FALLBACK_NONE = 0.0  # Command.info["fallback"]
FALLBACK_RELAXED_MU = 1.0  # infeasible at mu: optimum for a larger mu (info "mu_used")
FALLBACK_HOLD = 2.0  # infeasible even relaxed: last feasible f_T held, decaying
FALLBACK_EQUAL = 3.0  # infeasible, nothing feasible yet: equal torques from the PI alone
# Where the map's mu admits no distribution (a wheel lifting onto a corner needs more grip
# than there is), pure equilibrium would hold the robot still against the face; the optimum
# for a larger mu still pushes forward and spreads the demand over the wheels that grip.
RELAX_MU = (1.5, 2.5, 4.0)


@dataclass(frozen=True)
class CrossingParams:
    """[obstacle] in the parameter file; defaults are the single place they are defined."""

    speed: float = 0.3  # m/s, quasi-static crossing speed (study: slow crossing)
    accel: float = 0.3  # m/s^2, ramp of the speed reference and braking for the end
    speed_kp: float = 300.0  # N per m/s of speed error, net forward force
    speed_ki: float = 300.0  # N per m of integrated speed error
    integral_max: float = 400.0  # N, anti-windup clamp of the integral force
    torque_margin: float = 0.9  # fraction of drive.peak_torque the optimiser may use
    lift_gap: float = 0.02  # m, a wheel this far above the map carries no load
    hold_decay: float = 0.98  # per tick, decay of held torques while infeasible

    def validate(self, where: str) -> None:
        for name in ("speed", "accel", "integral_max", "lift_gap"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{where}: {name} must be > 0")
        for name in ("speed_kp", "speed_ki"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"{where}: {name} must be >= 0")
        for name in ("torque_margin", "hold_decay"):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(f"{where}: {name} must be in (0, 1]")


def crossing_params(params: Params) -> CrossingParams:
    section, where = extra_section(params, "obstacle")
    if section is None:
        return CrossingParams()
    # Keys left out keep their defaults: the section tunes, it need not restate.
    p = build_section(CrossingParams, {**dataclasses.asdict(CrossingParams()), **section}, where)
    p.validate(where)
    return p


def scene_profile(scene: Scene | None) -> Profile:
    """The terrain map in the planar model's terms: the scene's ground (exact corners for a
    step); flat ground without a scene."""
    return Step(0.0) if scene is None else scene.ground


class _SpeedSchedule:
    """Own crossing-speed reference: ramp up, brake for the path's end, stop when done."""

    def __init__(self, path: Path, cp: CrossingParams) -> None:
        self.length, self.cp, self.v = path.length, cp, 0.0

    def next(self, ref: Reference, dt: float) -> float:
        if ref.done:
            self.v = 0.0
            return 0.0
        remaining = max(self.length - ref.s, 0.0)
        target = min(self.cp.speed, max(math.sqrt(2 * self.cp.accel * remaining), 0.05))
        dv = self.cp.accel * dt
        self.v += max(-dv, min(dv, target - self.v))
        return self.v


class EqualRateController:
    """Every wheel at ``v / r`` (CSV): equal wheel rate velocity control, steering ignored."""

    mode = DriveMode.CSV

    def __init__(self, params: Params, path: Path) -> None:
        self.p = params
        self.dt = 1.0 / params.loop.rate_hz
        self.schedule = _SpeedSchedule(path, crossing_params(params))

    def step(self, est: Estimate, ref: Reference) -> Command:
        v = self.schedule.next(ref, self.dt)
        rate = max(
            -self.p.drive.max_speed, min(self.p.drive.max_speed, v / self.p.geometry.wheel_radius)
        )
        return Command(DriveMode.CSV, (rate,) * 6, info={"v": v})


class OptimalCrossingController:
    """Optimal contact-force distribution in torque mode (see the module docstring)."""

    mode = DriveMode.CST

    def __init__(self, params: Params, path: Path, scene: Scene | None) -> None:
        self.p = params
        self.cp = crossing_params(params)
        self.dt = 1.0 / params.loop.rate_hz
        self.geom = PlanarGeometry.from_params(params)
        self.scene = scene
        self.profile = scene_profile(scene)
        self.w = default_weight(self.geom)
        self.peak = params.drive.peak_torque
        # Two wheels per planar contact, each below the margin of its peak torque.
        self.f_t_max = 2.0 * self.cp.torque_margin * self.peak / self.geom.r
        self.schedule = _SpeedSchedule(path, self.cp)
        forces_fast.warm_up()  # compile (or load) the kernel now, not in the first tick
        self.integral = 0.0  # N, integral part of the PI force (explicit state)
        self.warm: np.ndarray | None = None  # last optimal f (6,), warm start
        self.last_ft: np.ndarray | None = None  # last feasible f_T per module (3,)

    # --- model from the estimate ---------------------------------------------------------
    def configuration(self, est: Estimate) -> PlanarConfig:
        """Measured angles at ``est.x``; the height puts two wheels on the map.

        Two, not all: against a face a few centimetres of error in ``est.x`` (or tyre
        compression) make the model's wheel overlap the corner, and lifting the whole robot
        clear of it would leave the other wheels floating.  The overlapping wheel keeps the
        corner's normal, which is where its load goes."""
        pitch = float(est.pitch[1])
        qf, qr = (float(q) for q in est.joint_pitch)
        geom, prof = self.geom, self.profile

        def clearance(z: float) -> float:  # middle of the three gaps; increasing in z
            gaps = contacts_on_profile(geom, prof, PlanarConfig(est.x, z, pitch, qf, qr)).gaps
            return float(np.sort(gaps)[1])

        z0 = prof.height(est.x) + geom.r
        lo, hi = z0 - 1.0, z0 + 1.0
        try:
            z = brentq(clearance, lo, hi, xtol=1e-6)
        except ValueError:  # no sign change: far off the map; keep the flat guess
            z = z0
        return PlanarConfig(float(est.x), float(z), pitch, qf, qr)

    def mu(self, cfg: PlanarConfig) -> float:
        if self.scene is None:
            return self.p.physics.ground_mu
        _, axles = joints_and_axles(self.geom, cfg)
        return min(self.scene.mu_at(float(c[0])) for c in axles)

    def _solve(
        self, G: np.ndarray, g: np.ndarray, mu: float, loaded: np.ndarray
    ) -> tuple[np.ndarray | None, float, int, float]:
        """Optimal f (6,) over the loaded contacts (others zero): (f or None, status, iters,
        solve time)."""
        cols = np.repeat(loaded, 2)
        ws = None if self.warm is None else self.warm[cols]
        try:
            sol = optimal_contact_forces(
                G[:, cols], g, mu, self.w, warm_start=ws, f_t_max=self.f_t_max
            )
        except (ForceDistributionError, ValueError):
            return None, STATUS_ERROR, 0, 0.0
        if not sol.ok:  # infeasible, unbounded or out of iterations: no distribution to use
            return None, STATUS_INFEASIBLE, sol.iterations, sol.solve_time_s
        f = np.zeros(6)
        f[cols] = sol.f
        return f, STATUS_OPTIMAL, sol.iterations, sol.solve_time_s

    # --- hooks (the contract with subclasses: optimal-active) ---------------------------
    def problem(self, cfg: PlanarConfig, contacts: PlanarContacts) -> tuple[np.ndarray, np.ndarray]:
        """The equilibrium rows ``G f = g`` the distribution solves (before the PI force is
        added to ``g[0]``): pump off, the coupled pitch joints a free differential."""
        return equilibrium(self.geom, cfg, contacts, pitch_passive=True)

    def pump(
        self, est: Estimate, cfg: PlanarConfig, f: np.ndarray | None
    ) -> tuple[PumpMode, float] | tuple[PumpMode, float, float]:
        """The pump command of this tick from the solved forces ``f`` (None when none was
        found): ``(mode, pitch target)``, or ``(mode, pitch target, joint torque)`` for a
        TORQUE command.  During a crossing this controller owns the pump: passive here."""
        return PumpMode.PASSIVE, 0.0

    # --- the tick ------------------------------------------------------------------------
    def step(self, est: Estimate, ref: Reference) -> Command:
        v = self.schedule.next(ref, self.dt)  # 0 once done: the PI then brakes to a stop
        err = v - est.u if math.isfinite(est.u) else 0.0
        f_pi = self.cp.speed_kp * err + self.integral
        cfg = self.configuration(est)
        contacts = contacts_on_profile(self.geom, self.profile, cfg)
        loaded = contacts.gaps < self.cp.lift_gap
        if loaded.sum() < 2:  # airborne or off the map: no distribution to speak of
            loaded = np.ones(3, dtype=bool)
        G, g = self.problem(cfg, contacts)
        mu = self.mu(cfg)
        g_move = g.copy()
        g_move[0] += f_pi  # net forward force on top of quasi-static equilibrium
        f, status, iters, t_solve = self._solve(G, g_move, mu, loaded)
        fallback, mu_used = FALLBACK_NONE, mu
        for k in RELAX_MU if f is None else ():
            mu_used = k * mu
            f, _, it2, t2 = self._solve(G, g_move, mu_used, loaded)
            iters, t_solve = iters + it2, t_solve + t2
            if f is not None:
                fallback = FALLBACK_RELAXED_MU
                break
        if f is not None:  # anti-windup: integrate only while the asked force is deliverable
            self.integral += self.cp.speed_ki * err * self.dt
            self.integral = max(-self.cp.integral_max, min(self.cp.integral_max, self.integral))
        if f is not None:
            self.warm = f
            ft = f[0::2].copy()
            self.last_ft = ft
        elif self.last_ft is not None:
            fallback = FALLBACK_HOLD
            self.last_ft = self.last_ft * self.cp.hold_decay
            ft = self.last_ft.copy()
        else:  # no distribution yet: an equal share of the PI force, within the limit
            fallback = FALLBACK_EQUAL
            ft = np.full(3, max(-self.f_t_max, min(self.f_t_max, f_pi / 3.0)))
        pump_mode, pump_target, *pump_torque = self.pump(est, cfg, f)
        r = self.geom.r
        # No clamp here: the solver's torque limit keeps every distribution within
        # torque_margin x peak, so what the log shows is what the optimiser chose.
        per_wheel = 0.5 * r * ft
        per_wheel = np.where(np.isfinite(per_wheel), per_wheel, 0.0)
        wheels = tuple(float(t) for t in np.repeat(per_wheel, 2))  # FL FR ML MR RL RR
        fn = f[1::2] if f is not None else np.zeros(3)
        info = {
            "v": v,
            "f_pi": f_pi,
            "status": status,
            "fallback": fallback,
            "solve_ms": 1e3 * t_solve,
            "iterations": float(iters),
            "mu": mu,
            "mu_used": mu_used,
            "z": cfg.z,
        }
        for name, a, b in zip(("front", "middle", "rear"), ft, fn, strict=True):
            info[f"f_T_{name}"] = float(a)
            info[f"f_N_{name}"] = float(b)
        info = {k: (float(x) if math.isfinite(x) else 0.0) for k, x in info.items()}
        return Command(
            DriveMode.CST,
            wheels,
            pump_mode=pump_mode,
            pump_target=pump_target,
            pump_torque=float(pump_torque[0]) if pump_torque else 0.0,
            info=info,
        )
