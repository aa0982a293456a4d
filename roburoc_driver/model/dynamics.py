"""Planar dynamic model of the skid-steered RobuROC6 and a small nominal simulator.

The robot is treated as one rigid body on flat ground (joints straight), the reference
point at the centre of the middle module, which is the centre of mass by symmetry.
Body frame: x forward, y left, yaw counter-clockwise.  Wheel order FL FR ML MR RL RR.

    m (u' - v r)  = sum F_x,i                       longitudinal
    m (v' + u r)  = sum F_y,i                       lateral
    I_z r'        = sum (x_i F_y,i - y_i F_x,i)     yaw
    I_w w_i'      = tau_i - r_w F_x,i - tau_rr,i    wheel i

Contact forces come from a regularised Coulomb model (friction circle, stretched to an
ellipse when the lateral coefficient differs) driven by the slip velocity of each contact
patch.  The controller sees the lateral forces only as a bounded disturbance; the
simulator here is what lets closed-loop tests run without the physics engine.
See docs/sliding_mode.md for the derivation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from roburoc_driver.errors import ConfigError
from roburoc_driver.model.params import Params, build_section
from roburoc_driver.vocabulary import Controller, DriveMode, Estimate, Reference


@dataclass(frozen=True)
class DynamicsParams:
    """Contact-model parameters the main TOML sections do not hold ([sliding_mode.model]).

    The defaults below are the single place they are defined.
    """

    # mu_lateral / mu_longitudinal.  1.0: isotropic Coulomb friction, what pybullet's
    # default contact does; deformable tyres on soil would give < 1.  Assumption.
    lateral_friction_ratio: float = 1.0
    # m/s, slip velocity at which friction reaches tanh(1) = 76 % of mu N.  Stands in for
    # tyre compliance; small enough that rolling wheels barely slip.  Assumption.
    slip_velocity: float = 0.05


def dynamics_params(params: Params) -> DynamicsParams:
    """[sliding_mode.model] of ``params``, or the documented defaults when it is absent."""
    section = params.extra.get("sliding_mode", {})
    if not isinstance(section, dict):
        raise ConfigError(f"{params.source}: [sliding_mode] must be a table")
    if "model" not in section:
        return DynamicsParams()
    p = build_section(DynamicsParams, section["model"], f"{params.source}: [sliding_mode.model]")
    if not (p.lateral_friction_ratio > 0 and p.slip_velocity > 0):
        raise ConfigError(f"{params.source}: [sliding_mode.model] values must be > 0")
    return p


# State vector layout: pose in the world, velocities in the body frame, wheel rates.
X, Y, YAW, U, V, R = range(6)
W = slice(6, 12)
STATE_SIZE = 12


def initial_state(
    x: float = 0.0,
    y: float = 0.0,
    yaw: float = 0.0,
    u: float = 0.0,
    wheel_radius: float | None = None,
) -> np.ndarray:
    """A state at rest, or rolling straight without slip at ``u`` (needs the radius)."""
    if u != 0.0 and wheel_radius is None:
        raise ConfigError("a rolling initial state needs wheel_radius")
    s = np.zeros(STATE_SIZE)
    s[X], s[Y], s[YAW], s[U] = x, y, yaw, u
    s[W] = u / wheel_radius if wheel_radius else 0.0
    return s


@dataclass(frozen=True)
class DynamicModel:
    """Lumped parameters of the planar model; built from ``Params`` by ``from_params``."""

    mass: float  # kg, whole robot
    yaw_inertia: float  # kg m^2 about the vertical through the middle module
    wheel_inertia: float  # kg m^2 about the axle (tyre + reflected rotor)
    wheel_radius: float  # m
    half_track: float  # m, wheel centre to the robot's centre line
    lever_arms: tuple[float, float, float]  # m, module axle x positions F M R
    mu: float  # longitudinal friction coefficient
    lateral_friction_ratio: float
    slip_velocity: float  # m/s
    rolling_resistance: float  # N m per wheel, Coulomb-like bearing loss
    peak_torque: float  # N m per wheel, actuator saturation
    torque_time_constant: float  # s, drive current loop
    gravity: float = 9.81
    wheel_x: np.ndarray = field(init=False, repr=False, compare=False)
    wheel_y: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        xf, xm, xr = self.lever_arms
        c = self.half_track
        object.__setattr__(self, "wheel_x", np.array([xf, xf, xm, xm, xr, xr]))
        object.__setattr__(self, "wheel_y", np.array([c, -c, c, -c, c, -c]))

    @classmethod
    def from_params(cls, params: Params, dyn: DynamicsParams | None = None) -> DynamicModel:
        dyn = dyn if dyn is not None else dynamics_params(params)
        g = params.geometry
        # axle_spacing is the distance between neighbouring axles (brief of issue 4).
        arms = (g.axle_spacing, 0.0, -g.axle_spacing)
        return cls(
            mass=params.mass.total,
            yaw_inertia=yaw_inertia(params, arms),
            wheel_inertia=params.mass.wheel_inertia,
            wheel_radius=g.wheel_radius,
            half_track=g.track / 2,
            lever_arms=arms,
            mu=params.physics.ground_mu,
            lateral_friction_ratio=dyn.lateral_friction_ratio,
            slip_velocity=dyn.slip_velocity,
            rolling_resistance=params.drive.rolling_resistance,
            peak_torque=params.drive.peak_torque,
            torque_time_constant=params.drive.torque_time_constant,
            gravity=params.physics.gravity,
        )

    def perturbed(self, mass_scale: float = 1.0, mu_scale: float = 1.0) -> DynamicModel:
        """The same robot heavier/lighter (mass and yaw inertia) or on other ground."""
        return replace(
            self,
            mass=self.mass * mass_scale,
            yaw_inertia=self.yaw_inertia * mass_scale,
            mu=self.mu * mu_scale,
        )

    # --- quantities of the reduced (no-slip) model used by the controller -----------
    @property
    def normal_force(self) -> float:
        """N per wheel on flat ground, load shared equally by symmetry."""
        return self.mass * self.gravity / 6

    @property
    def longitudinal_mass(self) -> float:
        """M_u = m + 6 I_w / r^2: the wheels' spin inertia seen at the body."""
        return self.mass + 6 * self.wheel_inertia / self.wheel_radius**2

    @property
    def yaw_mass(self) -> float:
        """J_theta = I_z + 6 c^2 I_w / r^2 (c half-track), wheels rolling without slip."""
        return self.yaw_inertia + 6 * self.half_track**2 * self.wheel_inertia / self.wheel_radius**2

    @property
    def b_u(self) -> float:
        """Net longitudinal force per N m of tau_u: every wheel gets tau_u, so 6 / r."""
        return 6 / self.wheel_radius

    @property
    def b_theta(self) -> float:
        """Yaw moment per N m of tau_theta: +-tau_theta/2 on 3 wheel pairs, lever c: 3c / r."""
        return 3 * self.half_track / self.wheel_radius

    def lateral_moment_bound(self) -> float:
        """Largest yaw moment the lateral wheel forces can produce, N m: every wheel at its
        lateral friction limit, all pulling the same way round."""
        mu_y = self.mu * self.lateral_friction_ratio
        return mu_y * self.normal_force * float(np.abs(self.wheel_x).sum())


def yaw_inertia(params: Params, arms: tuple[float, float, float]) -> float:
    """I_z about the vertical through the middle module, from masses and positions.

    Module boxes: their own I_zz plus m x_k^2.  Wheels: point masses at (x_k, +-c) plus a
    thin disc about its diameter (m r^2 / 4).  Joint links: point masses midway between
    axles (two per joint: roll and pitch yoke).
    """
    m, g = params.mass, params.geometry
    c = g.track / 2
    modules = sum(m.module_inertia[2] + m.module * x * x for x in arms)
    wheels = sum(2 * m.wheel * (x * x + c * c + g.wheel_radius**2 / 4) for x in arms)
    links = sum(2 * m.joint_link * ((a + b) / 2) ** 2 for a, b in zip(arms, arms[1:], strict=False))
    return modules + wheels + links


def contact_forces(
    model: DynamicModel, state: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Longitudinal and lateral ground forces on each wheel (body frame), and the
    longitudinal force's stiffness with respect to the wheel's rim speed (for the
    semi-implicit wheel update)."""
    u, v, r = state[U], state[V], state[R]
    w = state[W]
    # Slip velocity of the contact patch over the ground: body velocity at the contact
    # point minus the rim speed.
    sx = u - r * model.wheel_y - model.wheel_radius * w
    sy = v + r * model.wheel_x
    speed = np.hypot(sx, sy)
    vs = model.slip_velocity
    # tanh(s / vs) / s, smooth through s = 0 (limit 1 / vs).
    small = speed < 1e-9
    phi = np.where(small, 1.0 / vs, np.tanh(speed / vs) / np.where(small, 1.0, speed))
    mun = model.mu * model.normal_force
    fx = -mun * phi * sx
    fy = -mun * model.lateral_friction_ratio * phi * sy
    return fx, fy, mun * phi


def step(model: DynamicModel, state: np.ndarray, torques: np.ndarray, dt: float) -> np.ndarray:
    """Advance ``state`` by ``dt`` under wheel ``torques`` (N m, FL..RR).

    Semi-implicit Euler: body velocities first (explicit), then wheel rates with the
    contact force linearised in the slip at the new body velocity, which keeps the stiff
    wheel-slip mode stable at the physics engine's 2 ms step without biasing the slip of
    a steadily accelerating wheel; the pose is updated with the new velocities.
    """
    fx, fy, kx = contact_forces(model, state)
    u, v, r, w = state[U], state[V], state[R], state[W]
    m = model.mass
    du = fx.sum() / m + v * r
    dv = fy.sum() / m - u * r
    dr = float(model.wheel_x @ fy - model.wheel_y @ fx) / model.yaw_inertia
    rw, iw = model.wheel_radius, model.wheel_inertia
    rolling = model.rolling_resistance * np.tanh(w * rw / model.slip_velocity)
    # fx ~ -kx * slip_x with slip_x = u - r y_i - r_w w: advance the body, then solve the
    # wheel equation with fx taken at the new body speed and the new wheel rate.
    d_body = dt * (du - dr * model.wheel_y)
    w_new = w + dt * (torques - rw * fx - rolling + rw * kx * d_body) / iw / (
        1.0 + dt * kx * rw * rw / iw
    )
    new = state.copy()
    new[U], new[V], new[R] = u + dt * du, v + dt * dv, r + dt * dr
    new[W] = w_new
    yaw = state[YAW]
    c, s = math.cos(yaw), math.sin(yaw)
    new[X] += dt * (new[U] * c - new[V] * s)
    new[Y] += dt * (new[U] * s + new[V] * c)
    new[YAW] = yaw + dt * new[R]
    return new


ReferenceFn = Callable[[float, float, float, float], Reference]  # (t, x, y, yaw) -> Reference


@dataclass(frozen=True)
class SimResult:
    """Per control tick: time, true state, reference, commanded torques, controller info."""

    t: np.ndarray
    states: np.ndarray  # (n, STATE_SIZE)
    lateral_error: np.ndarray
    speed_ref: np.ndarray
    torques: np.ndarray  # (n, 6) wheel torques as commanded, before the drives saturate
    info: dict[str, np.ndarray]
    diverged: bool = False  # the plant state went non-finite; the run stopped there

    @property
    def finite(self) -> bool:
        return not self.diverged and bool(
            np.isfinite(self.states).all() and np.isfinite(self.torques).all()
        )


def simulate(
    model: DynamicModel,
    controller: Controller,
    reference_fn: ReferenceFn,
    state0: np.ndarray,
    duration: float,
    dt_control: float = 0.01,
    dt_physics: float = 0.002,
    delay_ticks: int = 0,
) -> SimResult:
    """Closed loop on the nominal model: the controller sees the true state (a perfect
    estimator), its torques pass through the drives' first-order current loop and
    saturation, and the plant integrates between control ticks (zero-order hold).

    ``delay_ticks = 1`` models the bus: a torque computed from tick k's TPDOs reaches the
    drives as an RPDO applied at SYNC k+1.
    """
    substeps = max(1, round(dt_control / dt_physics))
    h = dt_control / substeps
    alpha = (
        1.0 - math.exp(-h / model.torque_time_constant) if model.torque_time_constant > 0 else 1.0
    )
    n = int(round(duration / dt_control))
    state = np.asarray(state0, dtype=float).copy()
    applied = np.zeros(6)
    pending = [np.zeros(6)] * delay_ticks
    ts, states, lat, spd, cmds = [], [], [], [], []
    infos: dict[str, list[float]] = {}
    diverged = False
    for k in range(n):
        t = k * dt_control
        ref = reference_fn(t, state[X], state[Y], state[YAW])
        est = Estimate(
            t=t,
            x=state[X],
            y=state[Y],
            yaw=state[YAW],
            u=state[U],
            yaw_rate=state[R],
            wheel_speeds=tuple(state[W]),
            wheel_torques=tuple(applied),
        )
        cmd = controller.step(est, ref)
        if cmd.mode is not DriveMode.CST:
            raise ConfigError(f"nominal simulator drives torques, got a {cmd.mode.name} command")
        wheels = np.asarray(cmd.wheels, dtype=float)
        target = np.clip(wheels, -model.peak_torque, model.peak_torque)  # drive saturation
        ts.append(t)
        states.append(state)
        lat.append(ref.lateral_error)
        spd.append(ref.speed)
        cmds.append(wheels)
        for key, value in cmd.info.items():
            infos.setdefault(key, []).append(value)
        pending.append(target)
        active = pending.pop(0)
        for _ in range(substeps):
            applied = applied + alpha * (active - applied)
            state = step(model, state, applied, h)
        if not np.isfinite(state).all():
            diverged = True
            break
    info = {k: np.asarray(v) for k, v in infos.items()}
    return SimResult(
        np.asarray(ts),
        np.asarray(states),
        np.asarray(lat),
        np.asarray(spd),
        np.asarray(cmds),
        info,
        diverged,
    )


def total_variation(signal: Any) -> float:
    """Sum of |x[k+1] - x[k]| over time (summed over columns): a chattering measure."""
    a = np.asarray(signal, dtype=float)
    return float(np.abs(np.diff(a, axis=0)).sum())
