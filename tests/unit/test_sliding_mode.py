"""Sliding-mode path tracking on the nominal dynamic model (issue 4, items 1, 2 and 7).

Closed loops run in roburoc_driver.model.dynamics.simulate with a one-tick bus delay, the
controller's model nominal and the plant possibly perturbed.  Bounds are derived from the
parameters in the test, next to where they are used.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from roburoc_driver.control.sliding_mode import (
    SlidingModeController,
    SlidingModeParams,
    equal_split,
    error_dynamics,
    lyapunov_matrix,
    sliding_mode_params,
    smooth_sign,
)
from roburoc_driver.errors import ConfigError
from roburoc_driver.model.dynamics import (
    DynamicModel,
    DynamicsParams,
    U,
    contact_forces,
    dynamics_params,
    initial_state,
    simulate,
    step,
    total_variation,
)
from roburoc_driver.model.params import load_params
from roburoc_driver.vocabulary import LEFT, RIGHT, DriveMode, Estimate, Reference

SPEED = 1.0  # m/s cruise on the test paths
ACCEL = 0.8  # m/s^2 speed profile ramp
RADIUS = 4.0  # m test circle


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def model(params):
    return DynamicModel.from_params(params)


def profile(t: float) -> float:
    return min(ACCEL * t, SPEED)


def line_reference(t: float, x: float, y: float, yaw: float) -> Reference:
    """The x axis, heading +x; left of it is +y."""
    return Reference(s=x, x=x, y=0.0, heading=0.0, curvature=0.0, speed=profile(t), lateral_error=y)


def circle_reference(t: float, x: float, y: float, yaw: float) -> Reference:
    """Counter-clockwise circle through the origin, centre (0, RADIUS): inside is left."""
    phi = math.atan2(y - RADIUS, x)
    dist = math.hypot(x, y - RADIUS)
    return Reference(
        s=RADIUS * (phi + math.pi / 2),
        x=RADIUS * math.cos(phi),
        y=RADIUS + RADIUS * math.sin(phi),
        heading=phi + math.pi / 2,
        curvature=1 / RADIUS,
        speed=profile(t),
        lateral_error=RADIUS - dist,
    )


def run(plant, controller, reference, state0, duration):
    controller.reset()
    return simulate(plant, controller, reference, state0, duration, delay_ticks=1)


def steady_yaw_error_bound(ctl: SlidingModeController, disturbance: float) -> float:
    """Largest steady |e| on a circle when the lateral forces need ``disturbance`` N m of
    tau_theta: in steady state e' = 0, theta~_d'' = 0, so the law gives
    (J/b) k_p e + K_theta sat(p12 e) = disturbance; solve for e."""
    m, g, p12 = ctl.model, ctl.gains, ctl.P[0, 1]

    def residual(e: float) -> float:
        law = (m.yaw_mass / m.b_theta) * g.yaw_kp * e
        return law + g.switching_gain_theta * smooth_sign(p12 * e, g.beta_theta) - disturbance

    return brentq(residual, 0.0, math.pi / 2)


# --- Lyapunov equation -----------------------------------------------------------------


def assert_lyapunov(kp: float, kd: float, q: tuple[float, float]) -> None:
    a, b = error_dynamics(kp, kd)
    p = lyapunov_matrix(kp, kd, q)
    qm = np.diag(q)
    residual = a.T @ p + p @ a + qm
    assert np.abs(residual).max() <= 1e-9 * max(1.0, np.abs(p).max() * max(kp, kd, 1.0))
    assert np.abs(p - p.T).max() <= 1e-12 * np.abs(p).max()
    assert np.linalg.eigvalsh(p).min() > 0
    # The sliding variable is B^T P e: its two weights are the last row of P.
    assert np.allclose((b.T @ p).ravel(), p[1])


def test_lyapunov_default_gains(model):
    g = SlidingModeParams()
    ctl = SlidingModeController(model, g)
    assert_lyapunov(g.yaw_kp, g.yaw_kd, (g.q_angle, g.q_rate))
    assert np.allclose(ctl.P, lyapunov_matrix(g.yaw_kp, g.yaw_kd, (g.q_angle, g.q_rate)))


@settings(max_examples=60, deadline=None)
@given(
    kp=st.floats(0.05, 200),
    kd=st.floats(0.05, 200),
    q1=st.floats(0.01, 100),
    q2=st.floats(0.01, 100),
)
def test_lyapunov_any_stable_gains(kp, kd, q1, q2):
    assert_lyapunov(kp, kd, (q1, q2))


@settings(max_examples=40, deadline=None)
@given(e=st.tuples(st.floats(-2, 2), st.floats(-5, 5)))
def test_lyapunov_derivative_is_minus_q(e):
    """V = e^T P e decreases at -e^T Q e along the nominal error dynamics."""
    g = SlidingModeParams()
    a, _ = error_dynamics(g.yaw_kp, g.yaw_kd)
    p = lyapunov_matrix(g.yaw_kp, g.yaw_kd, (g.q_angle, g.q_rate))
    ev = np.array(e)
    vdot = 2 * ev @ p @ (a @ ev)
    assert vdot == pytest.approx(-(g.q_angle * ev[0] ** 2 + g.q_rate * ev[1] ** 2), abs=1e-9)


# --- parameters ------------------------------------------------------------------------


def test_defaults_when_section_absent(params):
    bare = dataclasses.replace(params, extra={})
    assert sliding_mode_params(bare) == SlidingModeParams()
    assert dynamics_params(bare) == DynamicsParams()


def test_section_values_are_used(params):
    table = {
        f.name: getattr(SlidingModeParams(), f.name) for f in dataclasses.fields(SlidingModeParams)
    }
    table["approach_distance"] = 2.5
    table["model"] = {"lateral_friction_ratio": 0.6, "slip_velocity": 0.1}
    p = dataclasses.replace(params, extra={"sliding_mode": table})
    assert sliding_mode_params(p).approach_distance == 2.5
    assert dynamics_params(p) == DynamicsParams(0.6, 0.1)
    assert DynamicModel.from_params(p).lateral_friction_ratio == 0.6


@pytest.mark.parametrize("where", ["top", "model"])
def test_unknown_key_is_an_error(params, where):
    table = {
        f.name: getattr(SlidingModeParams(), f.name) for f in dataclasses.fields(SlidingModeParams)
    }
    table["model"] = {"lateral_friction_ratio": 1.0, "slip_velocity": 0.05}
    (table if where == "top" else table["model"])["typo_gain"] = 1.0
    p = dataclasses.replace(params, extra={"sliding_mode": table})
    parse = sliding_mode_params if where == "top" else dynamics_params
    with pytest.raises(ConfigError, match="typo_gain"):
        parse(p)


def test_switching_gain_must_dominate_lateral_forces(model):
    bound = model.lateral_moment_bound() / model.b_theta
    with pytest.raises(ConfigError, match="switching_gain_theta"):
        SlidingModeController(model, SlidingModeParams(switching_gain_theta=0.9 * bound))
    # The default covers the nominal robot with the margin the +-30 % tests need.
    assert SlidingModeParams().switching_gain_theta > 1.3 * bound


# --- dynamic model ---------------------------------------------------------------------


def test_straight_acceleration_matches_reduced_model(model):
    """Equal torques from rest: u' = b_u (tau - tau_rr) / M_u, no yaw, no side slip."""
    tau, dt, n = 20.0, 0.002, 250
    s = initial_state()
    for _ in range(n):
        s = step(model, s, np.full(6, tau), dt)
    expected = model.b_u * (tau - model.rolling_resistance) / model.longitudinal_mass
    # 5 %: the wheels slip a little ahead of the body, which the reduced model neglects.
    assert s[U] / (n * dt) == pytest.approx(expected, rel=0.05)
    # Equal torques on a symmetric robot: yaw, side slip and yaw rate stay at rounding level
    # (relative to the forward speed reached), not exactly zero: summation order differs
    # between numpy builds.
    scale = abs(s[U])
    assert abs(s[2]) < 1e-12 and abs(s[4]) < 1e-12 * scale and abs(s[5]) < 1e-12 * scale


@settings(max_examples=80, deadline=None)
@given(
    u=st.floats(-3, 3),
    v=st.floats(-1, 1),
    r=st.floats(-2, 2),
    w=st.lists(st.floats(-20, 20), min_size=6, max_size=6),
)
def test_lateral_moment_within_bound(model, u, v, r, w):
    s = initial_state()
    s[3], s[4], s[5], s[6:] = u, v, r, w
    _, fy, _ = contact_forces(model, s)
    assert abs(model.wheel_x @ fy) <= model.lateral_moment_bound() * (1 + 1e-12)


# --- control law -----------------------------------------------------------------------


@settings(max_examples=80, deadline=None)
@given(tau_u=st.floats(-300, 300), tau_th=st.floats(-500, 500))
def test_equal_split(model, tau_u, tau_th):
    peak = model.peak_torque
    w = np.array(equal_split(model.b_u * tau_u, model.b_theta * tau_th, model, peak))
    assert np.abs(w).max() <= peak + 1e-9
    left, right = w[list(LEFT)], w[list(RIGHT)]
    if abs(tau_u) + abs(tau_th) / 2 <= peak:  # unsaturated: exactly the study's split
        assert np.allclose(left, tau_u - tau_th / 2) and np.allclose(right, tau_u + tau_th / 2)
        net_force = w.sum() / model.wheel_radius
        moment = model.half_track * (right.sum() - left.sum()) / model.wheel_radius
        assert net_force == pytest.approx(model.b_u * tau_u, abs=1e-6)
        assert moment == pytest.approx(model.b_theta * tau_th, abs=1e-6)
    # Saturated or not, the robot still turns the commanded way.
    if abs(tau_th) > 1e-6:
        assert np.sign(right.sum() - left.sum()) == np.sign(tau_th)


def est(**kw) -> Estimate:
    base = dict(t=0.0, x=0.0, y=0.0, yaw=0.0, u=SPEED, yaw_rate=0.0)
    base.update(kw)
    return Estimate(**base)


def ref(**kw) -> Reference:
    base = dict(s=0.0, x=0.0, y=0.0, heading=0.0, curvature=0.0, speed=SPEED, lateral_error=0.0)
    base.update(kw)
    return Reference(**base)


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_lateral_error_turns_back_to_path(model, side, direction):
    """Driving forward left of the path (d > 0) must steer right: theta~_d below the path
    heading and more torque on the left wheels; mirrored on the right and when reversing
    (the turn that brings a reversing robot back is the other one)."""
    ctl = SlidingModeController(model)
    cmd = ctl.step(
        est(y=0.5 * side, u=SPEED * direction),
        ref(lateral_error=0.5 * side, speed=SPEED * direction),
    )
    assert cmd.mode is DriveMode.CST
    turn = -side * direction
    assert np.sign(cmd.info["theta_tilde_d"]) == turn
    assert np.sign(cmd.info["tau_theta"]) == turn
    w = np.array(cmd.wheels)
    assert np.sign(w[list(RIGHT)].sum() - w[list(LEFT)].sum()) == turn
    for key in ("epsilon_u", "epsilon_theta", "tau_u", "tau_theta", "theta_tilde_d"):
        assert math.isfinite(cmd.info[key])


def test_allocation_hook_replaces_split(model):
    calls = []

    def allocate(force, moment, estimate):
        calls.append((force, moment))
        return (500.0, -500.0, 1.0, 2.0, 3.0, 4.0)

    ctl = SlidingModeController(model, allocate=allocate)
    cmd = ctl.step(est(y=0.3), ref(lateral_error=0.3))
    ((force, moment),) = calls
    assert force == pytest.approx(model.b_u * cmd.info["tau_u"])
    assert moment == pytest.approx(model.b_theta * cmd.info["tau_theta"])
    p = model.peak_torque
    assert cmd.wheels == pytest.approx((p, -p, 1.0, 2.0, 3.0, 4.0), abs=1e-12)


def test_done_holds_heading(model):
    ctl = SlidingModeController(model)
    cmd = ctl.step(est(yaw=0.4, u=0.0), ref(lateral_error=0.8, done=True))
    assert cmd.info["theta_tilde_d"] == pytest.approx(0.4, abs=1e-12)
    assert cmd.info["tau_theta"] == pytest.approx(0.0, abs=1e-9)


# --- closed loop on the nominal model ----------------------------------------------------


def test_converges_onto_straight_line(model):
    d_init = 0.5
    res = run(model, SlidingModeController(model), line_reference, initial_state(y=d_init), 15.0)
    assert res.finite
    d = np.abs(res.lateral_error)
    # Never further out than where it started, and settled within the usual 2 % band
    # over the last 3 s: on a straight line the lateral forces vanish once the robot
    # stops turning, so the boundary layer leaves no steady error.
    assert d.max() <= d_init + 1e-9
    assert d[res.t >= 12.0].max() < 0.02 * d_init


def test_converges_onto_circle(model):
    ctl = SlidingModeController(model)
    d_init = 1.0  # outside the circle: right of the path
    res = run(model, ctl, circle_reference, initial_state(y=-d_init), 15.0)
    assert res.finite
    steady = res.t >= 10.0
    e_max = steady_yaw_error_bound(ctl, model.lateral_moment_bound() / model.b_theta)
    assert np.abs(res.info["yaw_error"][steady]).max() <= e_max
    # d0 tan(e + sideslip): the sideslip stays below atan(v_s / u) because at |v| = v_s the
    # middle wheels alone would push 2 tanh(1) mu N sideways, far above m u^2 / R.
    vs = model.slip_velocity
    assert 2 * math.tanh(1) * model.mu * model.normal_force > 4 * model.mass * SPEED**2 / RADIUS
    d_bound = ctl.gains.approach_distance * math.tan(e_max + math.atan(vs / SPEED))
    assert d_bound < d_init
    assert np.abs(res.lateral_error[steady]).max() < d_bound


@pytest.mark.parametrize("mass_scale, mu_scale", [(1.3, 1.0), (0.7, 1.0), (1.0, 1.3), (1.0, 0.7)])
def test_robust_to_mass_and_friction_error(model, mass_scale, mu_scale):
    plant = model.perturbed(mass_scale, mu_scale)
    ctl = SlidingModeController(model)  # nominal model inside the controller
    d_init = 1.0
    res = run(plant, ctl, circle_reference, initial_state(y=-d_init), 15.0)
    assert res.finite
    assert np.abs(res.torques).max() <= model.peak_torque
    assert np.abs(res.lateral_error).max() <= d_init + 1e-9
    steady = res.t >= 10.0
    disturbance = plant.lateral_moment_bound() / model.b_theta
    assert disturbance < ctl.gains.switching_gain_theta  # the design premise holds
    e_max = steady_yaw_error_bound(ctl, disturbance)
    assert np.abs(res.info["yaw_error"][steady]).max() <= e_max
    d_bound = ctl.gains.approach_distance * math.tan(e_max + math.atan(plant.slip_velocity / SPEED))
    assert np.abs(res.lateral_error[steady]).max() < d_bound
    # At cruise the mass error no longer matters and the remaining longitudinal load
    # (rolling resistance, drag of the skidding wheels) stays below K_u / 2 per wheel, so
    # eps_u = beta_u D / (K_u - D) < beta_u.
    assert np.abs(res.info["epsilon_u"][steady]).max() < ctl.gains.beta_u


def test_smoothing_removes_chattering(model):
    """Total variation of the wheel torques in steady turning: the smoothed switching term
    (beta > 0) must vary an order of magnitude less than the sign function (beta -> 0)."""
    tv = {}
    for label, beta in (("smooth", SlidingModeParams().beta_theta), ("sign", 1e-9)):
        gains = dataclasses.replace(SlidingModeParams(), beta_theta=beta, beta_u=beta)
        res = run(
            model, SlidingModeController(model, gains), circle_reference, initial_state(), 8.0
        )
        assert res.finite
        tv[label] = total_variation(res.torques[res.t >= 3.0])
    assert tv["smooth"] * 10 < tv["sign"]


def test_integral_option_removes_boundary_layer_error(model):
    """Off by default (the study's law).  On a circle the skid moment is nearly constant,
    so integrating eps_theta must take over what the boundary layer leaves as steady
    yaw error: at least halve it."""
    steady_error = {}
    for ki in (0.0, 300.0):
        gains = dataclasses.replace(SlidingModeParams(), integral_gain_theta=ki)
        res = run(
            model, SlidingModeController(model, gains), circle_reference, initial_state(), 15.0
        )
        assert res.finite
        steady_error[ki] = np.abs(res.info["yaw_error"][res.t >= 12.0]).max()
    assert steady_error[300.0] < 0.5 * steady_error[0.0]


def test_documented_section_matches_defaults(params):
    """The [sliding_mode] text in docs/sliding_mode.md (what roburoc6.toml gets) parses
    through build_section and says what the dataclass defaults say."""
    doc = (Path(__file__).parents[2] / "docs" / "sliding_mode.md").read_text()
    block = doc.split("```toml\n")[-1].split("```")[0]
    p = dataclasses.replace(params, extra=tomllib.loads(block))
    assert sliding_mode_params(p) == SlidingModeParams()
    assert dynamics_params(p) == DynamicsParams()
