"""Spatial kineto-static model of RobuROC6: six wheel contacts, roll and pitch joints.

Same conventions as the planar model (``kinetostatics``), extended to 3-D:

* middle module pose: axle midpoint ``(x, y, z)`` and ``R_m = Rz(yaw) Ry(pitch) Rx(roll)``;
* each inter-module joint is a pitch joint (axis: the middle module's y, at the joint point
  ``l_mid`` ahead/behind the middle axle) followed by a roll joint (axis: the outer module's
  x, through the same point): ``R_front = R_m Ry(q_front) Rx(roll_front)``.  The pitch joints
  are coupled (``q_front = -q_rear = psi``); the roll joints are passive;
* wheels FL FR ML MR RL RR, left at ``+track/2`` along the module's y axis;
* generalised coordinates (16): twist of the middle module at its axle midpoint, world axes,
  ``(v, omega)``; joints ``(q_front, q_rear, roll_front, roll_rear)``; six wheel spins;
* contact frame: ``n`` the terrain normal, ``t1 = unit(a x n)`` (``a`` the wheel axle: the
  rolling direction), ``t2 = n x t1`` (lateral, to the left); forces ``(f_T1, f_T2, f_N)``.

``A`` (18 x 16) maps coordinate rates to contact-frame velocities of the robot's contact
points; ``G = A[:, :6]^T`` (forces -> wrench ``(F, M)`` about the middle axle midpoint) and
``J = -A[:, 6:]`` (``tau = J^T f``; wheel ``tau_i = r f_T1,i``), as in the planar model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from roburoc_driver.model.kinetostatics import PlanarConfig, PlanarContacts, Profile
from roburoc_driver.model.params import Params

N_COORDS = 16  # v (3), omega (3), q_front, q_rear, roll_front, roll_rear, 6 wheel spins
_MODULE_OF_WHEEL = (0, 0, 1, 1, 2, 2)  # front, middle, rear


class Terrain(Protocol):
    """Terrain ``z = height(x, y)`` with ``gradient(x, y) = (dh/dx, dh/dy)``."""

    def height(self, x: float, y: float) -> float: ...

    def gradient(self, x: float, y: float) -> tuple[float, float]: ...


@dataclass(frozen=True)
class Extruded:
    """A planar profile extended along y (a smooth one: normals come from its slope)."""

    profile: Profile

    def height(self, x: float, y: float) -> float:
        return self.profile.height(x)

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        return self.profile.slope(x), 0.0


@dataclass(frozen=True)
class SpatialGeometry:
    r: float
    l_mid: float
    l_out: float
    half_track: float
    axle_height: float
    m_box: float  # one chassis box, kg
    m_wheel: float  # one wheel, kg
    m_joint: float  # the links of one joint, kg
    gravity: float

    @classmethod
    def from_params(cls, params: Params) -> SpatialGeometry:
        """Same reading of ``axle_spacing`` and joint links as ``PlanarGeometry``."""
        g, m = params.geometry, params.mass
        half = g.axle_spacing / 2.0
        return cls(
            g.wheel_radius,
            half,
            half,
            g.track / 2.0,
            g.axle_height,
            m.module,
            m.wheel,
            2.0 * m.joint_link,
            params.physics.gravity,
        )


@dataclass(frozen=True)
class SpatialConfig:
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    q_front: float
    q_rear: float
    roll_front: float = 0.0
    roll_rear: float = 0.0

    @classmethod
    def from_planar(cls, cfg: PlanarConfig) -> SpatialConfig:
        return cls(cfg.x, 0.0, cfg.z, 0.0, cfg.pitch, 0.0, cfg.q_front, cfg.q_rear)


@dataclass(frozen=True)
class SpatialContacts:
    """Per wheel (FL..RR): centre, contact point, frame ``(t1, t2, n)``, gap to the terrain."""

    centres: np.ndarray  # (6, 3)
    points: np.ndarray  # (6, 3)
    t1: np.ndarray
    t2: np.ndarray
    normals: np.ndarray
    gaps: np.ndarray


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class _Frames:
    R: tuple[np.ndarray, np.ndarray, np.ndarray]  # module rotations front, middle, rear
    axles: np.ndarray  # (3, 3) module axle midpoints
    joints: np.ndarray  # (2, 3) front, rear joint points
    pitch_axes: np.ndarray  # (2, 3)
    roll_axes: np.ndarray  # (2, 3)
    wheels: np.ndarray  # (6, 3) wheel centres


def frames(
    geom: SpatialGeometry, cfg: SpatialConfig, rotation: np.ndarray | None = None
) -> _Frames:
    """Module rotations, axle midpoints, joints and their axes, wheel centres (world).

    ``rotation`` (optional) turns the middle module further, ``R_m = rotation Rz Ry Rx``."""
    Rm = _rz(cfg.yaw) @ _ry(cfg.pitch) @ _rx(cfg.roll)
    if rotation is not None:
        Rm = rotation @ Rm
    cm = np.array([cfg.x, cfg.y, cfg.z])
    ex = Rm[:, 0]
    jf, jr = cm + geom.l_mid * ex, cm - geom.l_mid * ex
    Rf = Rm @ _ry(cfg.q_front) @ _rx(cfg.roll_front)
    Rr = Rm @ _ry(cfg.q_rear) @ _rx(cfg.roll_rear)
    cf, cr = jf + geom.l_out * Rf[:, 0], jr - geom.l_out * Rr[:, 0]
    Rs, axles = (Rf, Rm, Rr), np.array([cf, cm, cr])
    wheels = np.array(
        [axles[k] + side * geom.half_track * Rs[k][:, 1] for k in range(3) for side in (1.0, -1.0)]
    )
    return _Frames(
        Rs,
        axles,
        np.array([jf, jr]),
        np.array([Rm[:, 1], Rm[:, 1]]),
        np.array([Rf[:, 0], Rr[:, 0]]),
        wheels,
    )


def _rotvec(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues)."""
    th = float(np.linalg.norm(w))
    if th == 0.0:
        return np.eye(3)
    k = w / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * K @ K


def _moved(cfg: SpatialConfig, delta: np.ndarray) -> SpatialConfig:
    """``cfg`` translated by ``delta[:3]`` with joint increments ``delta[6:10]``."""
    return SpatialConfig(
        cfg.x + delta[0],
        cfg.y + delta[1],
        cfg.z + delta[2],
        cfg.roll,
        cfg.pitch,
        cfg.yaw,
        cfg.q_front + delta[6],
        cfg.q_rear + delta[7],
        cfg.roll_front + delta[8],
        cfg.roll_rear + delta[9],
    )


def wheel_points(
    geom: SpatialGeometry, cfg: SpatialConfig, delta: np.ndarray, local: np.ndarray
) -> np.ndarray:
    """World positions of points fixed to each wheel (given in the wheel frames of ``cfg``)
    after the coordinate increment ``delta`` (16): translation, rotation vector of the
    middle module about its axle midpoint, joint angles, wheel spins.  The forward kinematics
    the Jacobians are checked against."""
    F = frames(geom, _moved(cfg, delta), _rotvec(np.asarray(delta[3:6], dtype=float)))
    return np.array(
        [F.wheels[i] + F.R[_MODULE_OF_WHEEL[i]] @ _ry(delta[10 + i]) @ local[i] for i in range(6)]
    )


def _frame(normal: np.ndarray, axle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t1 = np.cross(axle, normal)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(normal, t1)


def contacts_on_terrain(
    geom: SpatialGeometry, terrain: Terrain, cfg: SpatialConfig
) -> SpatialContacts:
    """Contact of each thin-disc wheel on a smooth terrain: the rim point whose tangent plane
    is the terrain's, ``p = c - r unit(n - (n.a) a)``, found by fixed-point iteration."""
    F = frames(geom, cfg)
    pts, t1s, t2s, ns, gaps = [], [], [], [], []
    for i, c in enumerate(F.wheels):
        a = F.R[_MODULE_OF_WHEEL[i]][:, 1]
        p = c - np.array([0.0, 0.0, geom.r])
        for _ in range(50):
            hx, hy = terrain.gradient(float(p[0]), float(p[1]))
            n = np.array([-hx, -hy, 1.0]) / math.sqrt(1.0 + hx * hx + hy * hy)
            u = n - (n @ a) * a
            p_new = c - geom.r * u / np.linalg.norm(u)
            if np.linalg.norm(p_new - p) < 1e-13:
                break
            p = p_new
        t1, t2 = _frame(n, a)
        pts.append(p)
        t1s.append(t1)
        t2s.append(t2)
        ns.append(n)
        gaps.append(float((p[2] - terrain.height(float(p[0]), float(p[1]))) * n[2]))
    return SpatialContacts(
        F.wheels, np.array(pts), np.array(t1s), np.array(t2s), np.array(ns), np.array(gaps)
    )


def contacts_from_planar(
    geom: SpatialGeometry, cfg: SpatialConfig, planar: PlanarContacts
) -> SpatialContacts:
    """Both wheels of a module touch where the planar wheel does (terrain constant in y)."""
    F = frames(geom, cfg)
    pts, t1s, t2s, ns = [], [], [], []
    for i, c in enumerate(F.wheels):
        k = _MODULE_OF_WHEEL[i]
        n = np.array([planar.normals[k][0], 0.0, planar.normals[k][1]])
        t1, t2 = _frame(n, F.R[k][:, 1])
        pts.append(c - geom.r * n)
        t1s.append(t1)
        t2s.append(t2)
        ns.append(n)
    return SpatialContacts(
        F.wheels,
        np.array(pts),
        np.array(t1s),
        np.array(t2s),
        np.array(ns),
        np.repeat(planar.gaps, 2),
    )


def contact_jacobian(
    geom: SpatialGeometry, cfg: SpatialConfig, contacts: SpatialContacts
) -> np.ndarray:
    """``A`` (18 x 16): coordinate rates -> contact-frame velocities (t1, t2, n per wheel)."""
    F = frames(geom, cfg)
    A = np.zeros((18, N_COORDS))
    for i in range(6):
        k, p = _MODULE_OF_WHEEL[i], contacts.points[i]
        V = np.zeros((3, N_COORDS))  # world velocity of the contact point per coordinate rate
        V[:, 0:3] = np.eye(3)
        V[:, 3:6] = -np.cross(p - F.axles[1], np.eye(3)).T  # omega x d, column per omega_j
        if k != 1:
            j = 0 if k == 0 else 1
            V[:, 6 + j] = np.cross(F.pitch_axes[j], p - F.joints[j])
            V[:, 8 + j] = np.cross(F.roll_axes[j], p - F.joints[j])
        V[:, 10 + i] = np.cross(F.R[k][:, 1], p - contacts.centres[i])
        A[3 * i] = contacts.t1[i] @ V
        A[3 * i + 1] = contacts.t2[i] @ V
        A[3 * i + 2] = contacts.normals[i] @ V
    return A


def grasp_matrix(
    geom: SpatialGeometry, cfg: SpatialConfig, contacts: SpatialContacts
) -> np.ndarray:
    """``G`` (6 x 18): forces ``(f_T1, f_T2, f_N)`` per wheel -> wrench ``(F, M)``."""
    return contact_jacobian(geom, cfg, contacts)[:, :6].T


def joint_jacobian(
    geom: SpatialGeometry, cfg: SpatialConfig, contacts: SpatialContacts
) -> np.ndarray:
    """``J`` (18 x 10) over (q_front, q_rear, roll_front, roll_rear, 6 spins); ``tau = J^T f``."""
    return -contact_jacobian(geom, cfg, contacts)[:, 6:]


def _bodies(geom: SpatialGeometry, F: _Frames) -> list[tuple[float, np.ndarray, int]]:
    """(mass, centre of mass, module 0/1/2) of every body; joint links ride on the middle."""
    bodies = [(geom.m_box, F.axles[k] - geom.axle_height * F.R[k][:, 2], k) for k in range(3)]
    bodies += [(geom.m_wheel, F.wheels[i], _MODULE_OF_WHEEL[i]) for i in range(6)]
    return bodies + [(geom.m_joint, F.joints[0], 1), (geom.m_joint, F.joints[1], 1)]


def potential_energy(
    geom: SpatialGeometry, cfg: SpatialConfig, delta: np.ndarray | None = None
) -> float:
    """Gravitational potential energy (J) after the increment ``delta`` (see wheel_points)."""
    if delta is None:
        F = frames(geom, cfg)
    else:
        F = frames(geom, _moved(cfg, delta), _rotvec(np.asarray(delta[3:6], dtype=float)))
    return geom.gravity * sum(m * p[2] for m, p, _ in _bodies(geom, F))


def gravity_forces(geom: SpatialGeometry, cfg: SpatialConfig) -> np.ndarray:
    """Generalised gravity forces ``-dV/dq`` over the 16 coordinates."""
    F = frames(geom, cfg)
    gvec = np.array([0.0, 0.0, -geom.gravity])
    bodies = _bodies(geom, F)
    Q = np.zeros(N_COORDS)
    Q[0:3] = sum(m for m, _, _ in bodies) * gvec
    Q[3:6] = sum(np.cross(p - F.axles[1], m * gvec) for m, p, _ in bodies)
    for j, k in ((0, 0), (1, 2)):
        torque = sum(np.cross(p - F.joints[j], m * gvec) for m, p, kk in bodies if kk == k)
        Q[6 + j] = F.pitch_axes[j] @ torque
        Q[8 + j] = F.roll_axes[j] @ torque
    return Q


def _passive(A: np.ndarray, Q: np.ndarray, pitch_passive: bool) -> tuple[np.ndarray, np.ndarray]:
    """Columns of the passive coordinates (psi if the pump is off, both rolls) and their Q."""
    cols, q = [], []
    if pitch_passive:
        cols.append(A[:, 6] - A[:, 7])
        q.append(Q[6] - Q[7])
    cols += [A[:, 8], A[:, 9]]
    q += [Q[8], Q[9]]
    return np.column_stack(cols), np.array(q)


def equilibrium(
    geom: SpatialGeometry, cfg: SpatialConfig, contacts: SpatialContacts, pitch_passive: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """``Gbar f = gbar``: the wrench rows ``G f = -Q_pose``, then one row per passive
    coordinate (``psi`` when the pump is off, the two roll joints always)."""
    A = contact_jacobian(geom, cfg, contacts)
    Q = gravity_forces(geom, cfg)
    Ap, Qp = _passive(A, Q, pitch_passive)
    return np.vstack([A[:, :6].T, Ap.T]), np.concatenate([-Q[:6], -Qp])


def force_transmission(
    geom: SpatialGeometry, cfg: SpatialConfig, contacts: SpatialContacts, pitch_passive: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """``(B, D)`` with ``B th_a' = D x'`` for the six wheels, as the planar
    ``force_transmission``: row ``D_i = G_T1,i + sum_j c_ij G_N,j`` with the least-norm normal
    redistribution ``c_i`` that keeps the passive coordinates balanced; ``B = r I``.
    Force part ``D[:, :3]``; wheel torques give no lateral force on flat ground, so its
    ``Fy`` column (and ``sigma`` over all three) vanishes there."""
    A = contact_jacobian(geom, cfg, contacts)
    G = A[:, :6].T
    D = G[:, 0::3].T.copy()
    Ap, _ = _passive(A, np.zeros(N_COORDS), pitch_passive)
    aT, aN = Ap[0::3], Ap[2::3]  # (6 wheels, n_passive)
    C = -aT @ np.linalg.pinv(aN)  # rows c_i: least-norm solutions of aN^T c_i = -aT_i
    return geom.r * np.eye(6), D + C @ G[:, 2::3].T
