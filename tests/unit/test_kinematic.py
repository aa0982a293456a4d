"""The kinematic opponent (issue 13 item 4): the skid factor scheduled with speed and the
IMU yaw-rate loop, pure (no emulator)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from roburoc_driver.control.kinematic import KinematicController, wheel_rates, yaw_rate_loop
from roburoc_driver.errors import ConfigError
from roburoc_driver.model.params import load_params
from roburoc_driver.planning.paths import parse_path
from roburoc_driver.vocabulary import Estimate, Reference


@pytest.fixture(scope="module")
def params():
    return load_params()


def with_kinematic(params, **changes):
    return dataclasses.replace(params, kinematic=dataclasses.replace(params.kinematic, **changes))


def test_skid_factor_follows_the_table_between_and_holds_beyond(params):
    k = dataclasses.replace(params.kinematic, skid_speeds=(1.0, 3.0), skid_factors=(4.0, 6.0))
    assert k.skid_at(2.0) == pytest.approx(5.0)
    assert k.skid_at(-2.0) == pytest.approx(5.0)  # reversing: the same ground, |v|
    assert k.skid_at(0.2) == pytest.approx(4.0)
    assert k.skid_at(9.0) == pytest.approx(6.0)
    # the shipped table grows with speed, as the rig measured
    shipped = params.kinematic
    values = [shipped.skid_at(v) for v in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)]
    assert all(b > a for a, b in zip(values, values[1:], strict=False))


def test_a_table_that_does_not_pair_up_is_refused(tmp_path):
    from roburoc_driver.model.params import default_params_path

    text = default_params_path().read_text()
    bad = text.replace("skid_factors = [4.57, 4.96, 5.40, 5.78]", "skid_factors = [4.57, 4.96]")
    assert bad != text
    f = tmp_path / "p.toml"
    f.write_text(bad)
    with pytest.raises(ConfigError, match="skid_speeds and skid_factors"):
        load_params(f)
    f.write_text(text.replace("skid_speeds = [0.5, 1.0, 2.0, 3.0]", "skid_speeds = [0.5, 2, 1, 3]"))
    with pytest.raises(ConfigError, match="increasing"):
        load_params(f)


def test_wheel_difference_uses_the_scheduled_factor(params):
    g = params.geometry
    for v in (1.0, 3.0):
        skid = params.kinematic.skid_at(v)
        left, right = wheel_rates(v, 0.3, g.track, skid, g.wheel_radius, 1e9)
        assert (right - left) * g.wheel_radius == pytest.approx(0.3 * g.track * skid)
        assert (right + left) / 2 * g.wheel_radius == pytest.approx(v)


def closed_loop(kp: float, ki: float, skid_model: float, skid_true: float, seconds: float = 3.0):
    """A skid-steer whose yaw rate follows, with a 0.05 s lag, the wheel difference over its
    true effective track; the controller converts with its own (wrong) skid factor."""
    dt, lag, omega_ref, integral, rate = 0.01, 0.05, 0.5, 0.0, 0.0
    rates = []
    for _ in range(int(seconds / dt)):
        cmd, integral = yaw_rate_loop(omega_ref, rate, integral, kp, ki, dt, 3.0)
        difference = cmd * skid_model  # wheel difference / track
        rate += (difference / skid_true - rate) * dt / lag
        rates.append(rate)
    return rates


def test_yaw_rate_loop_removes_a_wrong_skid_factor():
    # The controller believes 2.8 where the ground gives 5.0 (the stale value).
    open_loop = closed_loop(0.0, 0.0, 2.8, 5.0)
    k = load_params().kinematic
    closed = closed_loop(k.yaw_rate_kp, k.yaw_rate_ki, 2.8, 5.0)
    assert open_loop[-1] == pytest.approx(0.5 * 2.8 / 5.0, rel=0.02)  # 44 % short
    # the error decays with tau = (1 + kp g) / (ki g), g = 2.8/5: 0.57 s with the shipped
    # gains, so after 3 s (5 tau) under 1 % of the 0.22 rad/s is left
    g = 2.8 / 5.0
    tau = (1 + k.yaw_rate_kp * g) / (k.yaw_rate_ki * g)
    assert abs(closed[-1] - 0.5) < 0.22 * math.exp(-3.0 / tau) * 2
    assert max(closed) < 0.5 * 1.1  # no large overshoot getting there


def test_yaw_rate_integral_does_not_wind_up_when_saturated():
    integral = 0.0
    for _ in range(1000):  # the robot cannot turn: the measured rate stays 0
        cmd, integral = yaw_rate_loop(1.0, 0.0, integral, 0.5, 4.0, 0.01, 2.0)
    assert cmd == pytest.approx(2.0)
    assert integral <= 2.0 / 4.0 + 1e-9  # at most what the limit can use
    # once the robot turns, the command leaves the limit within a few ticks
    for _ in range(30):
        cmd, integral = yaw_rate_loop(1.0, 1.0, integral, 0.5, 4.0, 0.01, 2.0)
    assert cmd < 2.0


def test_controller_steers_back_to_a_line_and_corrects_a_slow_yaw(params):
    path = parse_path("line:length=20")
    est = Estimate(t=0.0, x=2.0, y=0.5, yaw=0.0, u=2.0, yaw_rate=0.0)  # left of the path
    ref = Reference(s=2.0, x=2.0, y=0.0, heading=0.0, curvature=0.0, speed=2.0, lateral_error=0.5)
    ctl = KinematicController(params, path)
    ctl.v_cmd = 2.0
    c1 = ctl.step(est, ref)
    left, right = c1.wheels[0], c1.wheels[1]
    assert right < left  # turns right, toward the path
    # the robot is not turning as asked (yaw rate 0): the loop asks for more than pursuit
    assert abs(c1.info["omega"]) > abs(c1.info["omega_ref"])
    done = ctl.step(est, dataclasses.replace(ref, done=True))
    assert done.wheels == (0.0,) * 6 and ctl.integral == 0.0
    assert not math.isnan(c1.info["skid_factor"])
