"""Sliding-mode path tracking in wheel torque (capability 3, docs/sliding_mode.md).

Two virtual inputs servo the forward speed u and a modified yaw
theta~_d = theta_path - arctan(d / d0) (d: lateral error, left of the path positive):

    tau_u     = M_u/b_u (u_d' - lambda_u e_u) + tau_rr - K_u  eps_u / (|eps_u| + beta_u)
    tau_theta = J/b_th  (theta~_d'' - k_p e - k_d e')  - K_th eps_th / (|eps_th| + beta_th)

with eps_u = e_u = u - u_d and eps_th = B^T P [e, e']^T, P solving A^T P + P A = -Q for the
error dynamics A = [[0, 1], [-k_p, -k_d]], B = [0, 1]^T.  Left wheels get
tau_u - tau_theta/2, right wheels tau_u + tau_theta/2, unless an ``allocate`` hook maps the
(net force, yaw moment) pair to six torques.  Lateral wheel forces are the disturbance the
switching gain K_th must dominate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from roburoc_driver.errors import ConfigError
from roburoc_driver.model.dynamics import DynamicModel
from roburoc_driver.model.params import Params, build_section, extra_section
from roburoc_driver.vocabulary import LEFT, RIGHT, Command, DriveMode, Estimate, Reference

# (net longitudinal force N, yaw moment N m, estimate) -> six wheel torques N m, FL..RR
Allocator = Callable[[float, float, Estimate], tuple[float, ...]]


@dataclass(frozen=True)
class SlidingModeParams:
    """Gains of the sliding-mode controller ([sliding_mode] in the parameter file).

    The defaults below are the single place they are defined; see docs/sliding_mode.md.
    """

    approach_distance: float = 1.0  # m, d0: lateral error at which the yaw offset is 45 deg
    speed_gain: float = 2.0  # 1/s, lambda_u: nominal speed error decay rate
    yaw_kp: float = 9.0  # 1/s^2, k_p of the nominal yaw error dynamics
    yaw_kd: float = 6.0  # 1/s, k_d (k_p = w^2, k_d = 2 zeta w: w = 3 rad/s, zeta = 1)
    q_angle: float = 9.0  # Q = diag(q_angle, q_rate), weight of e
    q_rate: float = 1.0  # weight of e'
    switching_gain_u: float = 15.0  # N m of tau_u, K_u
    switching_gain_theta: float = 190.0  # N m of tau_theta, K_theta (> lateral disturbance)
    beta_u: float = 0.05  # m/s, boundary layer of eps_u
    beta_theta: float = 0.1  # units of eps_theta, boundary layer
    integral_gain_theta: float = 0.0  # N m of tau_theta per (eps_theta s); 0: the study's law

    def validate(self, where: str) -> None:
        for name in ("approach_distance", "yaw_kp", "yaw_kd", "q_angle", "q_rate"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{where}: {name} must be > 0")
        for name in (
            "speed_gain",
            "switching_gain_u",
            "switching_gain_theta",
            "beta_u",
            "beta_theta",
            "integral_gain_theta",
        ):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"{where}: {name} must be >= 0")


def sliding_mode_params(params: Params) -> SlidingModeParams:
    """[sliding_mode] of ``params`` (without its [sliding_mode.model] sub-table), or the
    documented defaults when the section is absent."""
    section, where = extra_section(params, "sliding_mode")
    if section is None:
        return SlidingModeParams()
    table = {k: v for k, v in section.items() if k != "model"}
    p = build_section(SlidingModeParams, table, where)
    p.validate(where)
    return p


def error_dynamics(kp: float, kd: float) -> tuple[np.ndarray, np.ndarray]:
    """A and B of the nominal closed-loop yaw error dynamics e'' = -k_p e - k_d e' + w."""
    return np.array([[0.0, 1.0], [-kp, -kd]]), np.array([[0.0], [1.0]])


def lyapunov_matrix(kp: float, kd: float, q: tuple[float, float]) -> np.ndarray:
    """P = P^T > 0 with A^T P + P A = -Q, Q = diag(q)."""
    a, _ = error_dynamics(kp, kd)
    # scipy solves a X + X a^H = q: pass a = A^T, q = -Q.
    p = solve_continuous_lyapunov(a.T, -np.diag(q))
    return (p + p.T) / 2  # remove round-off asymmetry


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def smooth_sign(eps: float, beta: float) -> float:
    """eps / (|eps| + beta); beta = 0 gives sign(eps) (and 0 at 0)."""
    den = abs(eps) + beta
    return eps / den if den > 0 else 0.0


def equal_split(force: float, moment: float, model: DynamicModel, peak: float) -> tuple[float, ...]:
    """Every left wheel tau_u - tau_theta/2, every right wheel tau_u + tau_theta/2.

    Saturation keeps the steering share: tau_theta/2 is clipped first and tau_u gets what
    is left of the peak torque, so a saturated command still turns the way it should.
    """
    tau_u, tau_th = force / model.b_u, moment / model.b_theta
    half = float(np.clip(tau_th / 2, -peak, peak))
    room = peak - abs(half)
    tau_u = float(np.clip(tau_u, -room, room))
    wheels = [0.0] * 6
    for i in LEFT:
        wheels[i] = tau_u - half
    for i in RIGHT:
        wheels[i] = tau_u + half
    return tuple(wheels)


@dataclass
class _Memory:
    """Explicit controller state between ticks (for the feed-forward derivatives)."""

    t: float | None = None
    speed: float = 0.0
    integral: float = 0.0  # N m of tau_theta learnt from the constant part of the skid moment


class SlidingModeController:
    """Torque-mode path tracker: ``step(estimate, reference) -> Command``; no I/O."""

    mode = DriveMode.CST

    def __init__(
        self,
        model: DynamicModel,
        gains: SlidingModeParams | None = None,
        allocate: Allocator | None = None,
        dt_nominal: float = 0.01,
    ) -> None:
        self.model = model
        self.gains = gains if gains is not None else SlidingModeParams()
        self.gains.validate("SlidingModeController")
        self.allocate = allocate
        self.dt_nominal = dt_nominal
        g = self.gains
        bound = model.lateral_moment_bound() / model.b_theta
        if g.switching_gain_theta <= bound:
            # The robustness argument (docs/sliding_mode.md) needs K_theta above the largest
            # lateral-force yaw moment, expressed in tau_theta units.
            raise ConfigError(
                f"sliding_mode.switching_gain_theta = {g.switching_gain_theta:g} "
                f"N m must exceed the lateral-force bound {bound:.1f} N m"
            )
        self.P = lyapunov_matrix(g.yaw_kp, g.yaw_kd, (g.q_angle, g.q_rate))
        self._bp = (np.array([[0.0, 1.0]]) @ self.P).ravel()  # B^T P
        self._mem = _Memory()

    @classmethod
    def from_params(
        cls, params: Params, allocate: Allocator | None = None
    ) -> SlidingModeController:
        return cls(
            DynamicModel.from_params(params),
            sliding_mode_params(params),
            allocate,
            dt_nominal=1.0 / params.loop.rate_hz,
        )

    def reset(self) -> None:
        self._mem = _Memory()

    def modified_yaw(self, estimate: Estimate, reference: Reference) -> tuple[float, float]:
        """theta~_d and its rate.  d > 0 (left of the path) must turn a forward-driving
        robot right, so the offset is subtracted: theta~_d = theta_path - arctan(d / d0);
        reversing (speed < 0) the turn that reduces d is the other one."""
        if reference.done:  # hold the current heading, only damp the yaw rate
            return estimate.yaw, 0.0
        d0, d, kappa = self.gains.approach_distance, reference.lateral_error, reference.curvature
        direction = -1.0 if reference.speed < 0 else 1.0
        psi = wrap(estimate.yaw - reference.heading)
        u = estimate.u
        d_rate = u * math.sin(psi)  # d' for the tangent of the closest path point
        # s' = u cos(psi) / (1 - kappa d); guard the centre of a tight curve.
        s_rate = u * math.cos(psi) / max(1.0 - kappa * d, 0.1)
        theta = reference.heading - direction * math.atan2(d, d0)
        theta_rate = kappa * s_rate - direction * d0 * d_rate / (d0 * d0 + d * d)
        return theta, theta_rate

    def step(self, estimate: Estimate, reference: Reference) -> Command:
        m, g, mem = self.model, self.gains, self._mem
        dt = estimate.t - mem.t if mem.t is not None else self.dt_nominal
        u_d = 0.0 if reference.done else reference.speed
        # The speed profile is planner data, not a measurement: differencing it is clean.
        accel_d = (u_d - mem.speed) / dt if mem.t is not None and dt > 0 else 0.0
        # A jump in the profile is not an acceleration the ground can give: cap at mu g.
        a_max = m.mu * m.gravity
        accel_d = min(max(accel_d, -a_max), a_max)
        mem.t, mem.speed = estimate.t, u_d

        # Longitudinal: first-order, the sliding variable is the speed error itself.
        eps_u = estimate.u - u_d
        rolling = m.rolling_resistance * math.tanh(u_d / m.slip_velocity)
        tau_u = (
            (m.longitudinal_mass / m.b_u) * (accel_d - g.speed_gain * eps_u)
            + rolling
            - g.switching_gain_u * smooth_sign(eps_u, g.beta_u)
        )

        # Yaw: second-order error state, sliding variable B^T P e.
        theta_d, theta_rate_d = self.modified_yaw(estimate, reference)
        e = wrap(estimate.yaw - theta_d)
        e_rate = estimate.yaw_rate - theta_rate_d
        eps_th = float(self._bp[0] * e + self._bp[1] * e_rate)
        # theta~_d'' ~ kappa u_d': the arctan term's second derivative is left to the
        # switching term, as it needs d'' (a measured acceleration).
        yaw_accel_d = 0.0 if reference.done else reference.curvature * accel_d
        tau_th = (
            (m.yaw_mass / m.b_theta) * (yaw_accel_d - g.yaw_kp * e - g.yaw_kd * e_rate)
            - g.switching_gain_theta * smooth_sign(eps_th, g.beta_theta)
            - mem.integral
        )
        if g.integral_gain_theta > 0 and not reference.done:
            # Clamped to the switching gain: it only learns what the switching term covers.
            k = g.switching_gain_theta
            increment = g.integral_gain_theta * eps_th * max(dt, 0.0)
            mem.integral = float(np.clip(mem.integral + increment, -k, k))

        force, moment = m.b_u * tau_u, m.b_theta * tau_th
        peak = m.peak_torque
        if self.allocate is None:
            wheels = equal_split(force, moment, m, peak)
        else:
            out = tuple(float(x) for x in self.allocate(force, moment, estimate))
            if len(out) != 6:
                raise ConfigError(f"allocate returned {len(out)} torques, expected 6")
            wheels = tuple(float(np.clip(x, -peak, peak)) for x in out)
        info = {
            "epsilon_u": eps_u,
            "epsilon_theta": eps_th,
            "tau_u": tau_u,
            "tau_theta": tau_th,
            "theta_tilde_d": theta_d,
            "yaw_error": e,
            "speed_ref": u_d,
        }
        return Command(self.mode, wheels, info=info)
