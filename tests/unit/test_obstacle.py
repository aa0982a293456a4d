"""Obstacle-crossing controllers and crossing metrics on synthetic data (issue 3, items 4-6).

No emulator: estimates are built from the planar model's own quasi-static crossing of the
same step the controller has on its map, so the controller's reconstruction must agree.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from roburoc_driver.control.obstacle import (
    FALLBACK_EQUAL,
    FALLBACK_HOLD,
    FALLBACK_NONE,
    STATUS_INFEASIBLE,
    STATUS_OPTIMAL,
    EqualRateController,
    OptimalCrossingController,
)
from roburoc_driver.control.registry import controller_names, make_controller
from roburoc_driver.experiments.crossing import crossing_metrics, traction_ratios
from roburoc_driver.experiments.truth import Truth
from roburoc_driver.model.kinetostatics import (
    PlanarGeometry,
    contacts_on_profile,
    default_weight,
    equilibrium,
    step_crossing,
)
from roburoc_driver.model.params import load_params
from roburoc_driver.model.terrain import parse_scene
from roburoc_driver.planning.paths import parse_path
from roburoc_driver.solvers.forces import optimal_contact_forces
from roburoc_driver.vocabulary import DriveMode, Estimate, Reference

STEP_X = 2.0
PARAMS = load_params()
PATH = parse_path("line:length=5")
R = PARAMS.geometry.wheel_radius


def _scene(height: float, mu: float = 0.8):
    return parse_scene(f"step:height={height},x={STEP_X},mu={mu}")


def _estimates(height: float, u: float = 0.3) -> list[Estimate]:
    """Estimates along the model's quasi-static crossing (step at 0, shifted to STEP_X)."""
    geom = PlanarGeometry.from_params(PARAMS)
    out = []
    for cfg, _ in step_crossing(geom, height)[::8]:
        pitches = (cfg.pitch + cfg.q_front, cfg.pitch, cfg.pitch + cfg.q_rear)
        out.append(
            Estimate(
                t=1.0,
                x=cfg.x + STEP_X,
                y=0.0,
                yaw=0.0,
                u=u,
                yaw_rate=0.0,
                pitch=pitches,
                joint_pitch=(cfg.q_front, cfg.q_rear),
            )
        )
    return out


def _ref(speed: float = 0.3, done: bool = False) -> Reference:
    return Reference(1.0, 1.0, 0.0, 0.0, 0.0, speed, 0.0, done)


def _warm(ctrl, n: int = 200) -> None:
    """Run the speed ramp up so the schedule is at cruise."""
    for _ in range(n):
        ctrl.schedule.next(_ref(), ctrl.dt)


def test_registry_knows_both_controllers():
    assert {"optimal", "equal-rate"} <= set(controller_names())
    assert make_controller("optimal", PARAMS, PATH, _scene(0.1)).mode is DriveMode.CST
    assert make_controller("equal-rate", PARAMS, PATH, _scene(0.1)).mode is DriveMode.CSV


def test_optimal_torques_are_r_f_t_of_the_solved_forces():
    height = 0.5 * R
    ctrl = OptimalCrossingController(PARAMS, PATH, _scene(height))
    _warm(ctrl)
    geom = ctrl.geom
    checked = 0
    for est in _estimates(height):
        cmd = ctrl.step(est, _ref())
        assert cmd.mode is DriveMode.CST
        assert all(math.isfinite(t) for t in cmd.wheels)
        info = cmd.info
        assert info["status"] == STATUS_OPTIMAL and info["fallback"] == FALLBACK_NONE
        ft = np.array([info[f"f_T_{m}"] for m in ("front", "middle", "rear")])
        tau = np.array(cmd.wheels)
        # Left and right wheel of a module share the planar force equally: tau_L + tau_R = r f_T.
        np.testing.assert_allclose(tau[0::2], tau[1::2])
        np.testing.assert_allclose(tau[0::2] + tau[1::2], R * ft, rtol=1e-9, atol=1e-9)
        # The solved f_T are the optimum of Psi for equilibrium plus the PI's forward force.
        cfg = ctrl.configuration(est)
        contacts = contacts_on_profile(geom, ctrl.profile, cfg)
        if not np.all(contacts.gaps < ctrl.cp.lift_gap):
            continue
        G, g = equilibrium(geom, cfg, contacts)
        g[0] += info["f_pi"]
        sol = optimal_contact_forces(
            G, g, 0.8, default_weight(geom), solver="reference", f_t_max=ctrl.f_t_max
        )
        np.testing.assert_allclose(ft, sol.f[0::2], atol=0.5)  # N, of loads ~600 N
        checked += 1
    assert checked >= 3


def test_configuration_reconstructs_the_middle_axle_height():
    height = 0.8 * R
    ctrl = OptimalCrossingController(PARAMS, PATH, _scene(height))
    geom = ctrl.geom
    for (cfg, _), est in zip(step_crossing(geom, height)[::8], _estimates(height), strict=True):
        assert ctrl.configuration(est).z == pytest.approx(cfg.z, abs=1e-4)


def test_optimal_torque_limit_binds_and_holds_without_a_clamp():
    """A large speed error asks more than the drives give: the optimiser's limit (margin x
    peak) binds and is never passed; the controller has no clamp of its own to hide a
    violation (the HIL test checks the same on the bus, from the driver's log)."""
    weak = dataclasses.replace(PARAMS, drive=dataclasses.replace(PARAMS.drive, peak_torque=30.0))
    height = 0.9 * R
    ctrl = OptimalCrossingController(weak, PATH, _scene(height))
    limit = ctrl.cp.torque_margin * 30.0
    _warm(ctrl)
    peaks = []
    for est in _estimates(height, u=-2.0):  # large speed error: the PI asks a lot
        cmd = ctrl.step(est, _ref())
        peaks.append(max(abs(t) for t in cmd.wheels))  # solved, relaxed or held alike
    assert len(peaks) >= 3
    assert max(peaks) <= limit * (1 + 1e-6)
    assert max(peaks) >= 0.95 * limit  # the limit did bind


def test_infeasible_verdicts_agree_with_the_reference_and_bad_estimates_hold():
    """At mu 0.05 no distribution exists: the controller says so on the ticks where the
    independent reference solver finds the same problem infeasible, and falls back."""
    height = 0.9 * R
    ctrl = OptimalCrossingController(PARAMS, PATH, _scene(height, mu=0.05))
    _warm(ctrl)
    ests = _estimates(height)
    checked = 0
    for est in ests:
        cmd = ctrl.step(est, _ref())
        cfg = ctrl.configuration(est)
        contacts = contacts_on_profile(ctrl.geom, ctrl.profile, cfg)
        loaded = contacts.gaps < ctrl.cp.lift_gap
        if loaded.sum() < 2:
            continue
        G, g = equilibrium(ctrl.geom, cfg, contacts, pitch_passive=True)
        g[0] += cmd.info["f_pi"]
        ref = optimal_contact_forces(
            G[:, np.repeat(loaded, 2)], g, 0.05, ctrl.w, solver="reference", f_t_max=ctrl.f_t_max
        )
        if ref.status == "infeasible":
            assert cmd.info["status"] == STATUS_INFEASIBLE
            assert cmd.info["fallback"] != FALLBACK_NONE
            checked += 1
    assert checked >= 3
    # A dead sensor (NaN pitch and speed): no solve on garbage, the last forces held.
    bad = dataclasses.replace(ests[3], pitch=(math.nan,) * 3, u=math.nan)
    cmd = ctrl.step(bad, _ref())
    assert cmd.info["fallback"] in (FALLBACK_HOLD, FALLBACK_EQUAL)
    assert cmd.info["status"] != STATUS_OPTIMAL


def test_equal_rate_gives_equal_wheel_speeds():
    ctrl = EqualRateController(PARAMS, PATH)
    est = Estimate(t=1.0, x=0.5, y=0.0, yaw=0.0, u=0.3, yaw_rate=0.0)
    cmd = None
    for _ in range(300):
        cmd = ctrl.step(est, _ref())
    assert cmd is not None and cmd.mode is DriveMode.CSV
    assert len(set(cmd.wheels)) == 1
    assert cmd.wheels[0] == pytest.approx(0.3 / R)
    assert ctrl.step(est, _ref(done=True)).wheels == (0.0,) * 6


def _truth(x: np.ndarray, normal: np.ndarray, tangential: np.ndarray) -> Truth:
    n = len(x)
    z = np.zeros(n)
    return Truth(
        t=np.arange(n) * 0.01,
        x=x,
        y=z,
        yaw=z,
        u=z,
        wheel_speeds=np.zeros((n, 6)),
        wheel_torques=np.zeros((n, 6)),
        log_time_ns=np.arange(n, dtype=np.int64),
        normal=normal,
        tangential=tangential,
        truncated=False,
    )


def test_crossing_metrics_on_a_synthetic_truth():
    n = 5
    normal = np.full((n, 6), 300.0)
    tangential = np.full((n, 6), 30.0)
    tangential[2, 0] = -150.0  # FL at 0.5
    normal[3, 1], tangential[3, 1] = 10.0, 9.0  # FR nearly unloaded: ratio 0.9 ignored
    normal[:, 5] = 0.0  # RR never loaded
    x = np.array([0.0, 1.0, 2.0, 2.7, 3.0])
    m = crossing_metrics(_truth(x, normal, tangential), STEP_X, 0.6, mu=0.5)
    assert m.crossed and m.max_x_m == 3.0 and m.target_x_m == pytest.approx(2.65)
    peaks = m.max_traction_coefficient
    assert peaks[0] == pytest.approx(0.5) and peaks[1] == pytest.approx(0.1)
    assert math.isnan(peaks[5]) and m.as_dict()["max_traction_coefficient"][5] is None
    assert m.slip_fraction == pytest.approx(1 / 24)  # one of 24 loaded samples at mu
    assert np.isnan(traction_ratios(_truth(x, normal, tangential))[3, 1])
    short = crossing_metrics(_truth(x * 0.8, normal, tangential), STEP_X, 0.6)
    assert not short.crossed  # rear wheel never past the edge
    stopped = crossing_metrics(_truth(x, normal, tangential), STEP_X, 0.6, safe_stops=1)
    assert not stopped.crossed
