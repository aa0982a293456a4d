"""The compiled tyre kernel against the Python it replaces, on the physics states of a drive
over a step (contacts on the ground and on the face, wheels slipping)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from firmware_emulator.physics import tyre, tyre_kernel
from firmware_emulator.physics.ports import WheelActuation
from firmware_emulator.physics.world import World
from roburoc_driver.model.params import load_params
from roburoc_driver.model.terrain import parse_scene


def _rows(contacts, tyres) -> np.ndarray:
    return np.array(
        [
            (w.ground_normal, w.ground_tangential, w.face_normal, w.face_tangential)
            + tuple(w.normal_dir)
            + (w.slip_power, tyres.kappa[i], tyres.lateral[i], tyres.x[i])
            for i, w in enumerate(contacts)
        ]
    )


@pytest.fixture(scope="module")
def world():
    w = World(load_params(), parse_scene("step:height=0.1,x=0.8"))
    w.settle()
    yield w
    w.close()


def test_kernel_matches_the_python_over_a_step(world: World) -> None:
    tyre_kernel.warm()
    c, t = world.client, world.tyres
    faces = slipping = 0
    for k in range(900):
        for i in range(6):  # a stiff speed loop: the wheels spin up and slip on the face
            torque = max(-80.0, min(80.0, 80.0 * (9.0 - world.qd[i])))
            world.actuate_wheel(i, WheelActuation(torque, False))
        world.step()
        if k % 3:
            continue
        points = c.getContactPoints(bodyA=world.robot)
        states = c.getLinkStates(world.robot, world.wheel_joints, computeLinkVelocity=1)
        expected = _rows(
            t.measure(
                tyre.wheel_contacts(c, world.robot, t.links, t.ground_ids, states, points), states
            ),
            t,
        )
        got = _rows(t.measure_compiled(tyre_kernel, points, states), t)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
        faces += int((expected[:, 2] > 0).any())
        slipping += int((np.abs(expected[:, 8]) > 0.1).any())
    assert faces > 0 and slipping > 0  # the comparison covered face contacts and slip


def test_the_kernel_loads_on_a_background_thread(world: World) -> None:
    tyre.load_kernel_in_background()
    deadline = time.monotonic() + 60.0  # a first compile without numba's cache: ~10 s
    while tyre.kernel() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert tyre.kernel() is tyre_kernel
