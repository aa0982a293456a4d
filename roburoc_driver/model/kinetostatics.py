"""Kineto-static model of RobuROC6 in the sagittal plane (the study's model).

Why a planar model: on a straight step crossing the left and right wheels of a module carry the
same load, so one wheel per module (forces summed over the pair) captures what the study
analyses: contact forces, traction, torques, clearance.  The spatial model with roll joints and
six contacts is in ``kinetostatics_spatial``.

Conventions (right-handed, x forward, y left, z up; the plane is x-z):

* angles are rotations about +y, so a positive pitch puts the nose *down*; a module at pitch
  ``th`` points along ``e(th) = (cos th, -sin th)``; moments ``My`` are about +y;
* reference body = middle module, reference point = its axle ``(x, z)``;
* joints: the front pitch joint sits ``l_mid`` ahead of the middle axle and the front axle
  ``l_out`` ahead of it; the rear mirrors this.  ``q_front``, ``q_rear`` are the pitch joint
  angles (outer module relative to middle).  The hydraulic coupling makes them symmetric
  about the middle module, ``q_front = -q_rear = psi``: the middle module's pitch is then the
  mean of the outer ones (a differential); ``psi`` is the one coupled pitch coordinate;
* generalised coordinates ``q = (x, z, pitch, q_front, q_rear, th_F, th_M, th_R)`` with wheel
  spins ``th`` (positive = rolling forward); contacts and wheels in the order front, middle,
  rear (FL FR ML MR RL RR summed per module);
* contact frame: normal ``n`` from the contact point to the wheel centre, tangent
  ``t = (n_z, -n_x)`` (forward along the ground); forces ``f = (f_T, f_N)`` per contact are
  those of the ground on the wheel.

Kinematics: ``A`` (6 x 8) maps ``q'`` to the velocity, in contact frames, of the robot's
material point at each contact.  The grasp matrix is ``G = A[:, :3]^T`` (contact forces ->
wrench ``(Fx, Fz, My)`` on the robot about the reference point) and the joint Jacobian
``J = -A[:, 3:]``, so that rolling without slip reads ``G^T x' = J theta'`` and the joint torques
balancing ``f`` are ``tau = J^T f`` (a wheel: ``tau_i = r f_T,i``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.optimize import brentq

from roburoc_driver.errors import ConfigError, RoburocError
from roburoc_driver.model.params import Params
from roburoc_driver.model.terrain import Step  # the step scene's ground is the planar step

N_COORDS = 8  # x, z, pitch, q_front, q_rear, th_F, th_M, th_R


class PlacementError(RoburocError):
    """The wheels cannot all touch the terrain in the requested configuration (out of reach)."""


@runtime_checkable
class Profile(Protocol):
    """Terrain profile ``z = height(x)`` with its derivative ``slope(x)``.

    A profile may also offer ``closest_point(cx, cz) -> (px, pz)`` (the point of the terrain
    boundary nearest to ``(cx, cz)``); ``Step`` does, which is how vertical faces (where
    ``height`` jumps) are handled exactly.  Without it the profile is taken as smooth.
    """

    def height(self, x: float) -> float: ...

    def slope(self, x: float) -> float: ...


def closest_point(profile: Profile, cx: float, cz: float) -> tuple[float, float]:
    """Nearest terrain point to ``(cx, cz)`` (which must lie above the terrain)."""
    own = getattr(profile, "closest_point", None)
    if own is not None:
        return own(cx, cz)
    reach = abs(cz - profile.height(cx)) + 1e-9  # the nearest point is at most this far
    xs = cx + reach * np.linspace(-1.0, 1.0, 41)
    s = float(min(xs, key=lambda x: (x - cx) ** 2 + (profile.height(x) - cz) ** 2))
    for _ in range(50):  # Gauss-Newton on |(s, h(s)) - c|^2, needs only height and slope
        h, hp = profile.height(s), profile.slope(s)
        step = -((s - cx) + (h - cz) * hp) / (1.0 + hp * hp)
        s += step
        if abs(step) < 1e-13 * (1.0 + abs(s)):
            break
    return s, profile.height(s)


@dataclass(frozen=True)
class PlanarGeometry:
    """Lengths and masses of the planar model (one wheel per module = the left-right pair)."""

    r: float  # wheel radius, m
    l_mid: float  # middle axle -> pitch joint, m
    l_out: float  # pitch joint -> outer axle, m
    axle_height: float  # axle above the chassis box centre, m
    m_box: float  # chassis box of one module, kg
    m_wheels: float  # both wheels of one module, kg
    m_joint: float  # joint links at one joint, kg
    gravity: float  # m/s^2

    @classmethod
    def from_params(cls, params: Params) -> PlanarGeometry:
        """``geometry.axle_spacing`` is the distance between neighbouring axles with the chain
        straight, the joints sitting halfway (TOML comment): ``l_mid = l_out = spacing / 2``.
        Two joint links (``mass.total`` counts four) sit at each joint."""
        g, m = params.geometry, params.mass
        if not g.axle_spacing > 0:
            raise ConfigError(f"{params.source}: geometry.axle_spacing must be > 0")
        half = g.axle_spacing / 2.0
        return cls(
            g.wheel_radius,
            half,
            half,
            g.axle_height,
            m.module,
            2.0 * m.wheel,
            2.0 * m.joint_link,
            params.physics.gravity,
        )

    @property
    def total_mass(self) -> float:
        return 3.0 * (self.m_box + self.m_wheels) + 2.0 * self.m_joint

    @property
    def reach(self) -> float:
        return self.l_mid + self.l_out


@dataclass(frozen=True)
class PlanarConfig:
    """Middle axle position (m), middle module pitch and the two pitch joint angles (rad)."""

    x: float
    z: float
    pitch: float
    q_front: float
    q_rear: float

    @property
    def coordinates(self) -> np.ndarray:
        return np.array([self.x, self.z, self.pitch, self.q_front, self.q_rear, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class PlanarContacts:
    """Wheel centres, unit normals (contact -> centre) and gaps (signed: negative when the centre
    is inside the terrain), rows front, middle, rear."""

    centres: np.ndarray  # (3, 2)
    normals: np.ndarray  # (3, 2)
    gaps: np.ndarray  # (3,) distance to the terrain minus r; 0 when touching
    r: float

    @property
    def points(self) -> np.ndarray:
        return self.centres - self.r * self.normals

    @property
    def tangents(self) -> np.ndarray:
        return np.column_stack([self.normals[:, 1], -self.normals[:, 0]])


def _e(th: float) -> np.ndarray:
    return np.array([math.cos(th), -math.sin(th)])


def _rot(th: float) -> np.ndarray:
    """Rotation about +y acting on (x, z)."""
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, s], [-s, c]])


def _cross_y(d: np.ndarray) -> np.ndarray:
    """Velocity of point offset ``d`` for a unit rotation rate about +y."""
    return np.array([d[1], -d[0]])


def joints_and_axles(geom: PlanarGeometry, cfg: PlanarConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pitch joints (front, rear) and axle centres (front, middle, rear), world (x, z)."""
    cm = np.array([cfg.x, cfg.z])
    jf = cm + geom.l_mid * _e(cfg.pitch)
    jr = cm - geom.l_mid * _e(cfg.pitch)
    cf = jf + geom.l_out * _e(cfg.pitch + cfg.q_front)
    cr = jr - geom.l_out * _e(cfg.pitch + cfg.q_rear)
    return np.array([jf, jr]), np.array([cf, cm, cr])


def wheel_points(geom: PlanarGeometry, q: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World positions of points fixed to each wheel, given in the wheel's own frame.

    Forward kinematics over all eight coordinates (wheel spins included): the reference the
    Jacobians are checked against by finite differences.
    """
    cfg = PlanarConfig(*map(float, q[:5]))
    _, axles = joints_and_axles(geom, cfg)
    angles = (cfg.pitch + cfg.q_front + q[5], cfg.pitch + q[6], cfg.pitch + cfg.q_rear + q[7])
    return np.array([c + _rot(a) @ p for c, a, p in zip(axles, angles, local, strict=True)])


def contacts_on_profile(
    geom: PlanarGeometry, profile: Profile, cfg: PlanarConfig
) -> PlanarContacts:
    """Contact point of each wheel = nearest terrain point to its centre."""
    _, axles = joints_and_axles(geom, cfg)
    normals, gaps = [], []
    for c in axles:
        p = np.array(closest_point(profile, float(c[0]), float(c[1])))
        d = c - p
        dist = float(np.hypot(*d))
        normals.append(d / dist if dist > 0 else np.array([0.0, 1.0]))
        gaps.append(_gap(profile, geom.r, float(c[0]), float(c[1])))
    return PlanarContacts(axles, np.array(normals), np.array(gaps), geom.r)


def contact_jacobian(
    geom: PlanarGeometry, cfg: PlanarConfig, contacts: PlanarContacts
) -> np.ndarray:
    """``A`` (6 x 8): coordinate rates -> contact-frame velocity of the robot contact points."""
    joints, axles = joints_and_axles(geom, cfg)
    pts, nrm, tan = contacts.points, contacts.normals, contacts.tangents
    A = np.zeros((6, N_COORDS))
    pivots = {0: (3, joints[0]), 2: (4, joints[1])}  # outer contact -> its pitch joint column
    for i in range(3):
        cols = np.zeros((2, N_COORDS))  # world velocity of the point per coordinate rate
        cols[:, 0] = (1.0, 0.0)
        cols[:, 1] = (0.0, 1.0)
        cols[:, 2] = _cross_y(pts[i] - axles[1])
        if i in pivots:
            col, joint = pivots[i]
            cols[:, col] = _cross_y(pts[i] - joint)
        cols[:, 5 + i] = _cross_y(pts[i] - axles[i])
        A[2 * i] = tan[i] @ cols
        A[2 * i + 1] = nrm[i] @ cols
    return A


def grasp_matrix(geom: PlanarGeometry, cfg: PlanarConfig, contacts: PlanarContacts) -> np.ndarray:
    """``G`` (3 x 6): contact forces ``(f_T, f_N)`` per contact -> wrench ``(Fx, Fz, My)``."""
    return contact_jacobian(geom, cfg, contacts)[:, :3].T


def joint_jacobian(geom: PlanarGeometry, cfg: PlanarConfig, contacts: PlanarContacts) -> np.ndarray:
    """``J`` (6 x 5) over (q_front, q_rear, th_F, th_M, th_R); ``tau = J^T f``."""
    return -contact_jacobian(geom, cfg, contacts)[:, 3:]


def _bodies(geom: PlanarGeometry, cfg: PlanarConfig) -> list[tuple[float, np.ndarray, int]]:
    """(mass, centre of mass, module 0/1/2) of every body; joint links ride on the middle."""
    joints, axles = joints_and_axles(geom, cfg)
    up = [
        np.array([math.sin(a), math.cos(a)])
        for a in (cfg.pitch + cfg.q_front, cfg.pitch, cfg.pitch + cfg.q_rear)
    ]
    bodies = []
    for i in range(3):
        bodies.append((geom.m_box, axles[i] - geom.axle_height * up[i], i))
        bodies.append((geom.m_wheels, axles[i], i))
    return bodies + [(geom.m_joint, joints[0], 1), (geom.m_joint, joints[1], 1)]


def potential_energy(geom: PlanarGeometry, cfg: PlanarConfig) -> float:
    """Gravitational potential energy (J), zero at z = 0."""
    return geom.gravity * sum(m * p[1] for m, p, _ in _bodies(geom, cfg))


def gravity_forces(geom: PlanarGeometry, cfg: PlanarConfig) -> np.ndarray:
    """Generalised gravity forces ``-dV/dq`` over the 8 coordinates (wheel spins: 0)."""
    joints, axles = joints_and_axles(geom, cfg)
    g0, bodies = geom.gravity, _bodies(geom, cfg)
    Q = np.zeros(N_COORDS)
    Q[1] = -g0 * sum(m for m, _, _ in bodies)
    Q[2] = g0 * sum(m * (p[0] - axles[1][0]) for m, p, _ in bodies)
    Q[3] = g0 * sum(m * (p[0] - joints[0][0]) for m, p, i in bodies if i == 0)
    Q[4] = g0 * sum(m * (p[0] - joints[1][0]) for m, p, i in bodies if i == 2)
    return Q


def equilibrium(
    geom: PlanarGeometry, cfg: PlanarConfig, contacts: PlanarContacts, pitch_passive: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Quasi-static equilibrium ``Gbar f = gbar`` of the whole robot under gravity.

    Rows: the wrench ``(Fx, Fz, My)`` (``G f = -Q_pose``), plus, when the pump is off
    (``pitch_passive``), the coupled pitch coordinate ``psi`` (``q_front = psi``,
    ``q_rear = -psi``), which is then free and must be in equilibrium on its own.  With the
    pump on the pitch joints are driven and add no row.  Wheel torques never add rows: each
    wheel's torque is whatever ``tau = r f_T`` asks.
    """
    A = contact_jacobian(geom, cfg, contacts)
    Q = gravity_forces(geom, cfg)
    rows, rhs = [A[:, :3].T], [-Q[:3]]
    if pitch_passive:
        rows.append((A[:, 3] - A[:, 4])[None, :])
        rhs.append(np.array([-(Q[3] - Q[4])]))
    return np.vstack(rows), np.concatenate(rhs)


def pitch_joint_row(
    geom: PlanarGeometry, cfg: PlanarConfig, contacts: PlanarContacts
) -> tuple[np.ndarray, float]:
    """``(a, b)`` of the coupled pitch coordinate's equilibrium ``a . f + 2 tau = b``.

    ``tau`` is the pump's torque on the front pitch joint (the rear joint gets ``-tau``, so
    the coupled coordinate ``psi`` gets ``2 tau``); positive ``tau`` turns ``q_front`` up
    (the front module nose-down relative to the middle one: both outer wheels pressed down,
    the middle lifted).  Passive (pump off) is ``tau = 0``, the row :func:`equilibrium`
    adds; with the pump on, ``|tau| <= hydraulics.pump_max_torque`` makes it the box
    ``b - 2 T <= a . f <= b + 2 T``, and ``tau = (b - a . f) / 2`` for a solved ``f``."""
    A = contact_jacobian(geom, cfg, contacts)
    Q = gravity_forces(geom, cfg)
    return A[:, 3] - A[:, 4], float(-(Q[3] - Q[4]))


def force_transmission(
    geom: PlanarGeometry, cfg: PlanarConfig, contacts: PlanarContacts, pitch_passive: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """``(B, D)`` of the reciprocal-screw form ``B th_a' = D x'`` for the three wheels.

    No slip gives ``G_T,i^T x' + a_T,i psi' = r th_i'`` (tangential rows) and
    ``G_N^T x' + a_N psi' = 0`` (normal rows), ``a`` the contact velocities per unit ``psi'``.
    Eliminating the passive ``psi'`` with the least-norm combination ``c_i`` of normal rows
    (``a_T,i + c_i . a_N = 0``) gives row ``D_i = G_T,i + sum_j c_ij G_N,j`` and ``B = r I``.
    Read statically: wheel ``i``'s torque produces a unit tangential force plus the smallest
    normal-force change that keeps the passive differential balanced, and ``D_i`` is the
    resulting wrench on the robot; ``w = D^T B^-1 tau``.  With the pitch driven (pump on)
    ``c = 0``.  Force part ``D_f = D[:, :2]`` (Fx, Fz).
    """
    A = contact_jacobian(geom, cfg, contacts)
    G = A[:, :3].T
    D = G[:, 0::2].T.copy()  # tangential columns -> rows
    if pitch_passive:
        a = A[:, 3] - A[:, 4]
        aT, aN = a[0::2], a[1::2]
        nn = float(aN @ aN)
        if nn > 0.0:
            C = -np.outer(aT, aN) / nn
            D += C @ G[:, 1::2].T
    return geom.r * np.eye(3), D


# --- placing the robot on a profile ---------------------------------------------------------


def _gap(profile: Profile, r: float, cx: float, cz: float) -> float:
    """Signed distance from a wheel centre to the terrain (negative inside it), minus r."""
    px, pz = closest_point(profile, cx, cz)
    dist = math.hypot(cx - px, cz - pz)
    return (dist if cz >= profile.height(cx) else -dist) - r


def _lower(
    profile: Profile,
    r: float,
    px: float,
    pz: float,
    lever: float,
    side: float,
    start: float,
    track: bool,
) -> float:
    """World angle of an outer arm about pivot ``(px, pz)`` with its wheel on the terrain.

    Centre ``pivot + side * lever * e(th)``: ``side = +1`` for the front arm (larger ``th`` is
    lower), ``-1`` for the rear.  ``track``: the touching angle nearest ``start`` (continuation
    from the previous configuration: a wheel climbing a face stays on it).  Otherwise the
    wheel is swung down from above ``start`` to its first touch, the resting place of a wheel
    pressed down by its module.  Both refine the touch with Brent's method.
    """
    sl = side * lever

    def gap(th: float) -> float:
        return _gap(profile, r, px + sl * math.cos(th), pz - sl * math.sin(th))

    lim = math.pi / 2 - 1e-6
    if track:
        g0 = gap(start)
        if g0 == 0.0:
            return start
        delta = 0.004
        while delta < 1.0:
            for th in (start - delta, start + delta):
                if abs(th) < lim and (gap(th) > 0.0) != (g0 > 0.0):
                    a, b = sorted((start, th))
                    return brentq(gap, a, b, xtol=1e-12, rtol=1e-13)
            delta *= 2.0
        raise PlacementError("wheel cannot be placed: no touching angle near the previous one")
    up = -side  # the direction of th that raises the wheel
    hi = start + up * 0.1
    while gap(hi) <= 0.0:
        hi += up * 0.1
        if abs(hi) > lim:
            raise PlacementError("wheel cannot be placed: the terrain is above its whole arc")
    lo = hi
    while True:
        nxt = lo - up * 0.03
        if abs(nxt) > lim:
            raise PlacementError("wheel cannot be placed: no terrain under its arc")
        if gap(nxt) <= 0.0:
            a, b = sorted((lo, nxt))
            return brentq(gap, a, b, xtol=1e-12, rtol=1e-13)
        lo = nxt


def settle(
    geom: PlanarGeometry,
    profile: Profile,
    x: float,
    z: float,
    pitch: float | None = None,
    guess: PlanarConfig | None = None,
) -> PlanarConfig:
    """Configuration with the middle axle at ``(x, z)`` and the outer wheels on the profile.

    ``pitch=None``: coupled pitch joints (hydraulic differential, ``q_front = -q_rear``): the
    middle pitch is solved for so that the outer wheels, each lowered onto the terrain about
    its joint, give symmetric joint angles.  ``pitch`` given: joints free, each outer wheel
    lowered independently.  The middle wheel touches when ``(x, z)`` is on its path
    (:func:`wheel_path`).  ``guess``: the previous configuration of a motion; the outer
    wheels then keep the contact they had (tracked by continuation) instead of being lowered
    afresh, which matters where a wheel climbs a face.
    """
    g_ph = guess.pitch if guess is not None else 0.0
    g_f = g_ph + guess.q_front if guess is not None else 0.0
    g_r = g_ph + guess.q_rear if guess is not None else 0.0
    lm, lo, r = geom.l_mid, geom.l_out, geom.r

    def outer(ph: float) -> tuple[float, float]:
        c, s = lm * math.cos(ph), lm * math.sin(ph)
        th_f = _lower(profile, r, x + c, z - s, lo, 1.0, g_f, guess is not None)
        th_r = _lower(profile, r, x - c, z + s, lo, -1.0, g_r, guess is not None)
        return th_f - ph, th_r - ph

    if pitch is not None:
        return PlanarConfig(x, z, pitch, *outer(pitch))

    def asym(ph: float) -> float:  # q_front + q_rear; decreasing in ph
        qf, qr = outer(ph)
        return qf + qr

    # Secant steps from the guess (asym is smooth between contact switches), Brent otherwise.
    a, b = g_ph, g_ph - 0.01
    fa, fb = asym(a), asym(b)
    for _ in range(6):
        if abs(fb) < 1e-12 or fa == fb:
            break
        a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
        fb = asym(b)
    ph = b
    if not abs(fb) < 1e-12:
        lo_, hi_, width = g_ph - 0.05, g_ph + 0.05, 0.05
        while asym(lo_) * asym(hi_) > 0.0:
            width *= 2.0
            if width > 1.6:
                raise PlacementError("no middle pitch makes the coupled joints symmetric")
            lo_, hi_ = g_ph - width, g_ph + width
        ph = brentq(asym, lo_, hi_, xtol=1e-13, rtol=1e-14)
    qf, qr = outer(ph)
    return PlanarConfig(x, z, ph, 0.5 * (qf - qr), -0.5 * (qf - qr))


def _project(profile: Profile, r: float, cx: float, cz: float) -> tuple[float, ...]:
    """Nearest point at distance r from the terrain, and the normal there."""
    for _ in range(3):
        px, pz = closest_point(profile, cx, cz)
        d = math.hypot(cx - px, cz - pz)
        nx, nz = (cx - px) / d, (cz - pz) / d
        cx, cz = px + r * nx, pz + r * nz
    return cx, cz, nx, nz


def wheel_path(profile: Profile, r: float, x_start: float, x_end: float, ds: float) -> np.ndarray:
    """Centres of a wheel rolling on the profile from ``x_start`` to ``x_end``, every ``ds`` of
    path (the curve at distance ``r`` from the terrain: climbs faces, rounds corners)."""
    cx, cz, nx, nz = _project(profile, r, x_start, profile.height(x_start) + r)
    pts, stalled = [(cx, cz)], 0
    while cx < x_end:
        ox, oz = cx, cz
        cx, cz, nx, nz = _project(profile, r, cx + ds * nz, cz - ds * nx)  # along the tangent
        # At a concave corner the step runs into the next segment and is projected back:
        # one short step, then the new tangent takes over.  Many in a row: a dead end.
        stalled = stalled + 1 if math.hypot(cx - ox, cz - oz) < 0.1 * ds else 0
        if stalled > 5 or len(pts) > 10**6:
            raise PlacementError(f"wheel path stuck at x = {ox:.3f}, z = {oz:.3f}")
        pts.append((cx, cz))
    return np.array(pts)


def _crossing(
    geom: PlanarGeometry, height: float, max_move: float, margin: float
) -> tuple[tuple[PlanarConfig, PlanarContacts], ...]:
    if not height >= 0.0:
        raise ConfigError(f"step height must be >= 0, got {height}")
    profile = Step(height)
    span = geom.reach + geom.r + margin
    path = wheel_path(profile, geom.r, -span, span, min(0.005, max_move / 4.0))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])

    def middle(s: float) -> tuple[float, float]:  # point of the middle wheel's path at arc s
        x = float(np.interp(s, arc, path[:, 0]))
        z = float(np.interp(s, arc, path[:, 1]))
        return _project(profile, geom.r, x, z)[:2]

    out, cfg, s, h = [], None, 0.0, max_move
    while True:
        new = settle(geom, profile, *middle(s), guess=cfg)
        if cfg is not None and h > 1e-5:
            moved = np.max(np.hypot(*(joints_and_axles(geom, new)[1] - out[-1][1].centres).T))
            if moved > max_move:  # an outer wheel moves faster than the middle: refine
                s -= 0.5 * h
                h *= 0.5
                continue
        cfg = new
        out.append((cfg, contacts_on_profile(geom, profile, cfg)))
        if s >= arc[-1]:
            return tuple(out)
        h = min(max_move, 2.0 * h)
        s = min(s + h, float(arc[-1]))


_crossing_cached = functools.lru_cache(maxsize=64)(_crossing)


def step_crossing(
    geom: PlanarGeometry, height: float, max_move: float = 0.03, margin: float = 0.05
) -> tuple[tuple[PlanarConfig, PlanarContacts], ...]:
    """Quasi-static crossing of a ``Step(height)`` at x = 0, coupled pitch (pump off).

    The middle wheel follows its path from the front wheel ``margin`` short of the face to
    the rear wheel ``margin`` past it; configurations are spaced so that no wheel centre
    moves more than ``max_move`` between neighbours (the outer wheels climb while the middle
    one barely advances, so spacing by the middle wheel alone would skip the critical
    phases).  Cached: bisections over mu revisit the same heights.
    """
    return _crossing_cached(geom, float(height), float(max_move), float(margin))


# --- the step crossing: weights and limits of the force distribution ----------------------
# (the distribution itself, traction rows and clearance bounds: experiments.quasistatic)


def default_weight(geom: PlanarGeometry) -> float:
    """``w`` = 1 / mean wheel load: ``w^2 |f_T|^2`` then sums squared traction ratios."""
    return 3.0 / (geom.total_mass * geom.gravity)


def planar_force_limit(params: Params) -> float:
    """Bound on |f_T| of a planar contact: two wheels at ``drive.peak_torque`` each."""
    return 2.0 * params.drive.peak_torque / params.geometry.wheel_radius
