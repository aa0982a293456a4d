"""Ground truth in two halves: :meth:`World.truth_sample` reads a physics state (pybullet's
own tuples, cheap), :func:`truth_state` turns that into the :class:`TruthState` record.

The second half is plain Python on the sample alone, so lockstep runs it in the truth writer
process (``truth_writer.py``) instead of on the tick's thread: the contact totals, each
wheel's ground/face split and slip power (``tyre.wheel_contacts``, from the wheels' link
states the sample carries) and the record's tuples leave the critical path (~60 us a
sample).  Either way the record is the
same, float for float (``World.truth`` is ``truth_state(truth_sample())``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from firmware_emulator.physics.tyre import wheel_contacts
from roburoc_driver.logs.truth import Contact, TruthState


class TruthSample(NamedTuple):
    """One physics state as read (picklable: tuples, floats, ints)."""

    t: float
    position: tuple[float, float, float]
    euler: tuple[float, float, float]  # roll, pitch, yaw of the middle module
    velocity: tuple[float, float, float]  # world frame
    wheel_speeds: Sequence[float]
    wheel_torques: Sequence[float]  # applied this step
    brakes: Sequence[bool]
    joints: Sequence[float]  # front pitch, rear pitch, front roll, rear roll
    coupling_torque: float
    points: Sequence[Any]  # getContactPoints(bodyA=robot)
    wheel_links: tuple[int, ...]
    ground_ids: tuple[int, ...]
    wheel_states: Sequence[Any]  # getLinkStates(wheels, computeLinkVelocity=1)
    slip_ratios: Sequence[float]
    mu: Sequence[float | None]


def contact_totals(
    points: Sequence[Any], wheel_links: Sequence[int], ground_ids: Sequence[int]
) -> list[Contact]:
    """Each wheel's totals over its contact points with the terrain."""
    # One query for the whole robot, binned by (wheel link, ground body) in pybullet's
    # order; summed in the same order and float operations as one query per pair was.
    binned: dict[tuple[int, int], list[Any]] = {}
    for cp in points:
        if cp[4] == -1:
            binned.setdefault((cp[3], cp[2]), []).append(cp)
    out = []
    for j in wheel_links:
        n = 0.0
        fx = fy = fz = 0.0
        for g in ground_ids:
            for cp in binned.get((j, g), ()):
                n += cp[9]
                f1, d1, f2, d2 = cp[10], cp[11], cp[12], cp[13]
                fx += f1 * d1[0] + f2 * d2[0]
                fy += f1 * d1[1] + f2 * d2[1]
                fz += f1 * d1[2] + f2 * d2[2]
        # numpy's dot, as np.linalg.norm computes it (bit for bit: the truth of before,
        # tests/hil/test_tyre.py), without norm's Python-level checks
        f = np.array([fx, fy, fz])
        out.append(Contact(n, math.sqrt(float(f.dot(f)))))
    return out


def truth_state(s: TruthSample) -> TruthState:
    """The record of a sample: totals and splits of the contacts, wheel-centre velocities,
    slip, the friction limit in force and the slip power (``tyre.py``)."""
    x, y, z = s.position
    roll, pitch, yaw = s.euler
    vx, vy, _ = s.velocity
    u = vx * math.cos(yaw) + vy * math.sin(yaw)
    totals = contact_totals(s.points, s.wheel_links, s.ground_ids)
    split = wheel_contacts(None, -1, s.wheel_links, s.ground_ids, s.wheel_states, s.points)
    contacts = (
        Contact(
            total.normal_N,
            total.tangential_N,
            w.ground_normal,
            w.ground_tangential,
            w.face_normal,
            w.face_tangential,
        )
        for total, w in zip(totals, split, strict=True)
    )
    q = s.joints
    return TruthState(
        t=s.t,
        x=x,
        y=y,
        z=z,
        roll=roll,
        pitch=pitch,
        yaw=yaw,
        u=u,
        wheel_speeds=tuple(s.wheel_speeds),
        wheel_torques=tuple(
            0.0 if b else t for t, b in zip(s.wheel_torques, s.brakes, strict=True)
        ),
        pitch_joints=(q[0], q[1]),
        coupling_torque=s.coupling_torque,
        roll_joints=(q[2], q[3]),
        contacts=tuple(contacts),
        wheel_velocities=tuple(float(v) for st in s.wheel_states for v in st[6]),
        slip_ratios=tuple(s.slip_ratios),
        mu_available=tuple(float(m) if m is not None else 0.0 for m in s.mu),
        slip_power=tuple(w.slip_power for w in split),
    )
