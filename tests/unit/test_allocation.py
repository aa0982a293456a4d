"""The traction allocation hook of the sliding-mode controller."""

import numpy as np
import pytest

from roburoc_driver.control.allocation import TractionAllocator, static_loads
from roburoc_driver.control.sliding_mode import equal_split
from roburoc_driver.model.dynamics import DynamicModel
from roburoc_driver.model.params import load_params


def _net(alloc, torques):
    f = np.array(torques) / alloc.r
    return alloc.A @ f


def test_static_loads_carry_the_weight():
    p = load_params()
    loads = static_loads(p)
    assert loads.sum() == pytest.approx(p.mass.total * p.physics.gravity, rel=1e-6)
    assert np.all(loads > 0)


def test_equal_loads_give_the_equal_split_and_reproduce_force_and_moment():
    p = load_params()
    alloc = TractionAllocator(p, loads=np.full(6, 290.0))
    model = DynamicModel.from_params(p)
    force, moment = 300.0, 80.0
    got = alloc(force, moment, None)
    want = equal_split(force, moment, model, p.drive.peak_torque)
    assert got == pytest.approx(want, abs=1e-9)
    assert _net(alloc, got) == pytest.approx([force, moment])


def test_loaded_wheels_take_more_and_traction_ratios_even_out():
    p = load_params()
    loads = np.array([400.0, 400.0, 100.0, 100.0, 290.0, 290.0])
    alloc = TractionAllocator(p, loads=loads)
    got = np.array(alloc(300.0, 0.0, None))
    assert _net(alloc, got) == pytest.approx([300.0, 0.0])
    assert got[0] > got[4] > got[2]
    # Minimises the sum of squared traction ratios: better than the equal split.
    ratio = got / p.geometry.wheel_radius / loads
    equal = np.full(6, 300.0 / 6) / loads
    assert np.sum(ratio**2) < np.sum(equal**2)
