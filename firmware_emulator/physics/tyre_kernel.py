"""The slip tyres' per-step arithmetic as one compiled kernel (``numba.njit(cache=True)``).

Each physics step the tyres read the robot's contact points and the wheels' link states
(pybullet's tuples) and compute, per wheel, the contact split by ground and face, the main
contact's normal, the slip power and the slip (``tyre.py``).  Here the fields they use are
flattened into two float arrays and one kernel does the rest, with the float operations of
``tyre.wheel_contacts`` and ``tyre.slip`` in their order (the axle from the quaternion as
Bullet's ``btMatrix3x3::setRotation`` computes it, which ``getMatrixFromQuaternion`` returns):
the same floats, bit for bit, as the Python it replaces (``tests/unit/test_tyre_kernel.py``).

Loading this module (numba's import and the kernel's on-disk cache: ~0.2-0.6 s, a first
compile ~10 s) would delay every emulator's start, so ``tyre.load_kernel_in_background``
imports it on a daemon thread and ``World`` runs the Python of ``tyre.py`` until the kernel
is ready: the results are the same either way, so when it switches changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import chain
from typing import Any

import numba
import numpy as np

POINT_FIELDS = 17  # link A, body B, position on A (3), normal (3), normal force, f1, d1, f2, d2
STATE_FIELDS = 13  # centre (3), orientation (4), linear (3) and angular (3) velocity
OUT_FIELDS = 11  # gn, gt, fn, ft, normal (3), slip power, kappa, lateral, centre x


def flat_points(points: Sequence[Any]) -> np.ndarray:
    return np.fromiter(
        chain.from_iterable(
            (cp[3], cp[2], *cp[5], *cp[7], cp[9], cp[10], *cp[11], cp[12], *cp[13]) for cp in points
        ),
        np.float64,
    )


def flat_states(states: Sequence[Any]) -> np.ndarray:
    return np.fromiter(
        chain.from_iterable((*st[0], *st[5], *st[6], *st[7]) for st in states), np.float64
    )


@numba.njit(cache=True)
def _axle(qx: float, qy: float, qz: float, qw: float) -> tuple[float, float, float]:
    """The rotation matrix's y column, as btMatrix3x3::setRotation builds the matrix."""
    d = qx * qx + qy * qy + qz * qz + qw * qw
    s = 2.0 / d
    xs, ys, zs = qx * s, qy * s, qz * s
    wx, wz = qw * xs, qw * zs
    xx, xy = qx * xs, qx * ys
    yz, zz = qy * zs, qz * zs
    return xy - wz, 1.0 - (xx + zz), yz + wx


@numba.njit(cache=True)
def tyre_step(
    pts: np.ndarray,
    sts: np.ndarray,
    links: np.ndarray,
    grounds: np.ndarray,
    face_nz: float,
    radius: float,
    v_eps: float,
) -> np.ndarray:
    """One row per wheel: ``OUT_FIELDS`` (see ``tyre.wheel_contacts`` and ``tyre.slip``)."""
    nw = links.shape[0]
    out = np.zeros((nw, OUT_FIELDS))
    sum_t = np.zeros((nw, 6))  # ground and face tangential force sums
    nmax = np.full(nw, -1.0)
    for i in range(nw):
        out[i, 6] = 1.0
    for k in range(pts.shape[0] // POINT_FIELDS):
        p = pts[k * POINT_FIELDS : (k + 1) * POINT_FIELDS]
        i = -1
        for j in range(nw):
            if links[j] == p[0]:
                i = j
                break
        if i < 0:
            continue
        ground = False
        for g in grounds:
            if g == p[1]:
                ground = True
        if not ground:
            continue
        f1, f2 = p[9], p[13]
        ft0 = f1 * p[10] + f2 * p[14]
        ft1 = f1 * p[11] + f2 * p[15]
        ft2 = f1 * p[12] + f2 * p[16]
        s = sts[i * STATE_FIELDS : (i + 1) * STATE_FIELDS]
        ax, ay, az = p[2] - s[0], p[3] - s[1], p[4] - s[2]
        wx, wy, wz = s[10], s[11], s[12]
        vx = s[7] + (wy * az - wz * ay)
        vy = s[8] + (wz * ax - wx * az)
        vz = s[9] + (wx * ay - wy * ax)
        k2 = 0 if p[7] >= face_nz else 1
        out[i, 2 * k2] += p[8]
        sum_t[i, 3 * k2] += ft0
        sum_t[i, 3 * k2 + 1] += ft1
        sum_t[i, 3 * k2 + 2] += ft2
        out[i, 7] += abs(ft0 * vx + ft1 * vy + ft2 * vz)
        if p[8] > nmax[i]:
            nmax[i] = p[8]
            out[i, 4], out[i, 5], out[i, 6] = p[5], p[6], p[7]
    for i in range(nw):
        for k2 in range(2):
            a, b, c = sum_t[i, 3 * k2], sum_t[i, 3 * k2 + 1], sum_t[i, 3 * k2 + 2]
            out[i, 2 * k2 + 1] = math.sqrt(a * a + b * b + c * c)
        s = sts[i * STATE_FIELDS : (i + 1) * STATE_FIELDS]
        ax, ay, az = _axle(s[3], s[4], s[5], s[6])
        nx, ny, nz = out[i, 4], out[i, 5], out[i, 6]
        tx, ty, tz = ay * nz - az * ny, az * nx - ax * nz, ax * ny - ay * nx
        nt = math.sqrt(tx * tx + ty * ty + tz * tz)
        out[i, 10] = s[0]
        if nt < 1e-9:
            continue
        vx, vy, vz = s[7], s[8], s[9]
        v_t = (vx * tx + vy * ty + vz * tz) / nt
        wr = (s[10] * ax + s[11] * ay + s[12] * az) * radius
        den = max(abs(v_t), abs(wr), v_eps)
        out[i, 8] = (wr - v_t) / den
        out[i, 9] = (vx * ax + vy * ay + vz * az) / den
    return out


def warm() -> None:
    """Compile the kernel or load it from numba's cache (one call on dummy arrays)."""
    sts = np.zeros(STATE_FIELDS)
    sts[6] = 1.0  # a unit quaternion
    tyre_step(np.zeros(POINT_FIELDS), sts, np.zeros(1), np.zeros(1), 0.5, 0.2, 0.05)
