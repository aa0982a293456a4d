"""What the optimal crossing controller knows of the robot on its map (issue 10 item 3).

Pure geometry on the planar model (``model.kinetostatics``), no solver:

* :func:`terrain_contacts`: every terrain segment a wheel touches.  At the foot of a face a
  wheel touches the ground *and* the face until it lifts off; the planar model's
  ``contacts_on_profile`` gives one contact per wheel (the face on a tie), so the second one
  is found here from the map's polyline (a scene's boxes: steps and stairs);
* :func:`body_jacobians`: wheel-centre and body velocities per rate of the coupled
  coordinates ``(x, z, pitch, psi)`` (``q_front = +psi``, ``q_rear = -psi``), hence the mass
  matrix ``M`` of the quasi-static push and the wheel speeds of a motion;
* :func:`fit_configuration`: the configuration that best explains *every* measurement (the
  filter's x, the three inclinometers, the two pump joint angles) with the wheels on the map,
  a weighted least-squares fit.  On a step the angles say where the robot is (the front
  module's pitch while its wheel climbs the face fixes x), which the filter's x alone cannot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from roburoc_driver.model.kinetostatics import (
    PlanarConfig,
    PlanarContacts,
    PlanarGeometry,
    Profile,
    closest_point,
    joints_and_axles,
)

FAR = 1.0e4  # m, the polyline's ends
SAME_POINT = 1e-3  # m: two segments' nearest points closer than this are one contact (a corner)


def profile_polyline(profile: Profile) -> np.ndarray | None:
    """Vertices (n, 2) of a piecewise-flat profile (flat ground plus its ``boxes()``), or
    None for a smooth one (no boxes, or a heightfield)."""
    boxes = getattr(profile, "boxes", None)
    if boxes is None or getattr(profile, "heightfield", False):
        return None
    bx = sorted(boxes())
    if not bx:
        return None
    pts, z, x_end = [(-FAR, 0.0)], 0.0, -FAR
    for a, b, h in bx:
        if a > x_end + 1e-12 and z != 0.0:  # a gap after the last box: down to the ground
            pts.append((x_end, 0.0))
            z = 0.0
        pts += [(a, z), (a, h), (b, h)]
        z, x_end = h, b
    pts += [(x_end, 0.0), (x_end + FAR, 0.0)]
    out = [pts[0]]
    for p in pts[1:]:
        if math.hypot(p[0] - out[-1][0], p[1] - out[-1][1]) > 1e-12:
            out.append(p)
    return np.array(out)


def _nearest_on_segments(poly: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest point of each segment to ``c`` (k, 2) and the distances (k,)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = np.clip(((c - a) * ab).sum(axis=1) / (ab * ab).sum(axis=1), 0.0, 1.0)
    p = a + t[:, None] * ab
    return p, np.hypot(*(c - p).T)


@dataclass(frozen=True)
class WheelContacts:
    """The primary contacts (one per wheel, as the planar model has them) and the extra ones:
    ``extra`` lists (wheel index, point, normal, gap) of a wheel's second contact."""

    primary: PlanarContacts
    extra: tuple[tuple[int, np.ndarray, np.ndarray, float], ...]

    def with_contact(self, wheel: int, normal: np.ndarray, gap: float) -> PlanarContacts:
        """The primary contacts with ``wheel``'s replaced (its second contact)."""
        normals = self.primary.normals.copy()
        gaps = self.primary.gaps.copy()
        normals[wheel], gaps[wheel] = normal, gap
        return PlanarContacts(self.primary.centres, normals, gaps, self.primary.r)


def terrain_contacts(
    geom: PlanarGeometry,
    profile: Profile,
    cfg: PlanarConfig,
    second_gap: float,
    poly: np.ndarray | None = None,
) -> WheelContacts:
    """Each wheel's nearest terrain point (on a near tie the later segment, the face: the
    configuration that must climb) and, where another segment is within ``second_gap`` of the
    tyre, that one too (the ground at the foot of a face, until the wheel lifts off it)."""
    _, axles = joints_and_axles(geom, cfg)
    r = geom.r
    normals, gaps, extra = [], [], []
    for i, c in enumerate(axles):
        if poly is None:
            p = np.array(closest_point(profile, float(c[0]), float(c[1])))
            d = float(np.hypot(*(c - p)))
            normals.append((c - p) / d if d > 0 else np.array([0.0, 1.0]))
            gaps.append(d - r if c[1] >= profile.height(float(c[0])) else -d - r)
            continue
        pts, dist = _nearest_on_segments(poly, c)
        dmin = float(dist.min())
        best = int(np.flatnonzero(dist <= dmin + 1e-9 * (1.0 + dmin))[-1])  # tie: later
        d0 = float(dist[best])
        inside = c[1] < profile.height(float(c[0])) and d0 > 0
        normals.append((c - pts[best]) / d0 if d0 > 0 else np.array([0.0, 1.0]))
        gaps.append(-d0 - r if inside else d0 - r)
        for j in np.flatnonzero(dist - r < second_gap):
            if j == best or float(np.hypot(*(pts[j] - pts[best]))) < SAME_POINT:
                continue
            if dist[j] <= 0 or any(float(np.hypot(*(pts[j] - e[1]))) < SAME_POINT for e in extra):
                continue
            # A neighbour whose nearest point is the vertex it shares with the first segment
            # is a convex corner behind (or below) the tyre, not a second contact: a wheel on
            # top of a step just past its edge.  At the foot of a face neither nearest point
            # is the shared vertex (ground and face, or ground and the face's top corner).
            if abs(j - best) == 1 and np.hypot(*(pts[j] - poly[max(j, best)])) < SAME_POINT:
                continue
            extra.append((i, pts[j].copy(), (c - pts[j]) / dist[j], float(dist[j] - r)))
    primary = PlanarContacts(axles, np.array(normals), np.array(gaps), r)
    return WheelContacts(primary, tuple(extra))


def wheel_gaps(
    geom: PlanarGeometry, profile: Profile, cfg: PlanarConfig, poly: np.ndarray | None
) -> np.ndarray:
    """Signed tyre gaps (3,) of :func:`terrain_contacts`, vectorised over the polyline."""
    if poly is None:
        return terrain_contacts(geom, profile, cfg, 0.0, None).primary.gaps
    _, axles = joints_and_axles(geom, cfg)
    a, ab = poly[:-1], np.diff(poly, axis=0)  # (s, 2)
    rel = axles[:, None, :] - a[None, :, :]  # (3, s, 2)
    t = np.clip((rel * ab).sum(axis=2) / (ab * ab).sum(axis=1), 0.0, 1.0)
    d = np.hypot(*(rel - t[:, :, None] * ab).transpose(2, 0, 1)).min(axis=1)
    inside = np.array([c[1] < profile.height(float(c[0])) for c in axles])
    return np.where(inside, -d, d) - geom.r


# --- velocities and masses over the coupled coordinates (x, z, pitch, psi) -----------------


def _coupled(cfg: PlanarConfig, dq: np.ndarray) -> PlanarConfig:
    return PlanarConfig(
        cfg.x + dq[0], cfg.z + dq[1], cfg.pitch + dq[2], cfg.q_front + dq[3], cfg.q_rear - dq[3]
    )


def _points(geom: PlanarGeometry, cfg: PlanarConfig) -> np.ndarray:
    """Wheel centres (front, middle, rear), then the two joints: (5, 2)."""
    joints, axles = joints_and_axles(geom, cfg)
    return np.vstack([axles, joints])


@dataclass(frozen=True)
class BodyJacobians:
    """``centres`` (3, 2, 4): wheel-centre velocity per coordinate rate; ``M`` (4, 4): mass
    matrix of the coupled coordinates (point masses at the axles and joints, module
    rotary inertia about y)."""

    centres: np.ndarray
    M: np.ndarray

    def wheel_speeds(self, dq: np.ndarray) -> np.ndarray:
        """Speed of each wheel centre (3,) for coordinate rates ``dq`` (4,)."""
        return np.hypot(*(self.centres @ dq).T)


def body_jacobians(geom: PlanarGeometry, cfg: PlanarConfig, inertia_y: float) -> BodyJacobians:
    """Central differences of the forward kinematics (the model is cheap and exact)."""
    h = 1e-6
    J = np.zeros((5, 2, 4))
    for k in range(4):
        e = np.zeros(4)
        e[k] = h
        J[:, :, k] = (_points(geom, _coupled(cfg, e)) - _points(geom, _coupled(cfg, -e))) / (2 * h)
    # axle_height 0 puts each box's centre of mass on its axle (PlanarGeometry._bodies).
    m_axle = geom.m_box + geom.m_wheels
    M = np.zeros((4, 4))
    for i in range(3):
        M += m_axle * J[i].T @ J[i]
    for i in (3, 4):
        M += geom.m_joint * J[i].T @ J[i]
    # Module rotations: front pitch + psi, middle pitch, rear pitch - psi.
    for row in ((0, 0, 1, 1), (0, 0, 1, 0), (0, 0, 1, -1)):
        v = np.array(row, dtype=float)
        M += inertia_y * np.outer(v, v)
    return BodyJacobians(J[:3], M)


# --- the configuration fit ----------------------------------------------------------------


@dataclass(frozen=True)
class FitWeights:
    """1-sigma of each measurement's residual in the fit (sensor noise plus model error)."""

    x: float  # m, the filter's x (GNSS 2 cm, odometry slip between fixes)
    inclinometer: float  # rad, per module (tyre compression, acceleration)
    joint: float  # rad, pump joint angle
    penetration: float  # m, a wheel inside the terrain
    lift: float  # m, a wheel above it (a wheel may lift: a soft residual)


def fit_residuals(
    v: np.ndarray,
    geom: PlanarGeometry,
    profile: Profile,
    meas: np.ndarray,
    w: FitWeights,
    poly: np.ndarray | None,
) -> np.ndarray:
    """Residuals of configuration ``v = (x, z, pitch, q_front, q_rear)`` against
    ``meas = (x, pitch_F, pitch_M, pitch_R, q_front, q_rear)``."""
    x, z, ph, qf, qr = (float(a) for a in v)
    gaps = wheel_gaps(geom, profile, PlanarConfig(x, z, ph, qf, qr), poly)
    gap_res = np.where(gaps < 0.0, gaps / w.penetration, gaps / w.lift)
    return np.concatenate(
        [
            [(x - meas[0]) / w.x],
            (np.array([ph + qf, ph, ph + qr]) - meas[1:4]) / w.inclinometer,
            (np.array([qf, qr]) - meas[4:6]) / w.joint,
            gap_res,
        ]
    )


FIT_STEPS = (1e-6, 1e-6, 1e-6, 1e-6, 1e-6)  # forward-difference steps (m, m, rad, rad, rad)


def _gauss_newton(v0: np.ndarray, args: tuple, iters: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt with forward differences on the 5 unknowns (the residuals are
    piecewise smooth: kinks where a wheel meets a corner).  A step is taken only when it
    lowers the sum of squares; from the last tick's fit one or two steps usually do."""
    v = np.array(v0, dtype=float)
    r = fit_residuals(v, *args)
    cost, lam = float(r @ r), 1e-3
    for _ in range(iters):
        J = np.empty((r.size, v.size))
        for k, h in enumerate(FIT_STEPS):
            e = v.copy()
            e[k] += h
            J[:, k] = (fit_residuals(e, *args) - r) / h
        A, grad = J.T @ J, J.T @ r
        while True:
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -grad)
            v_new = v + step
            r_new = fit_residuals(v_new, *args)
            c_new = float(r_new @ r_new)
            if c_new < cost or lam > 1e8:
                break
            lam *= 10.0
        if c_new >= cost:
            break
        v, r, converged = v_new, r_new, cost - c_new < 1e-12 * (1.0 + cost)
        cost, lam = c_new, max(lam / 10.0, 1e-9)
        if converged or float(np.abs(step).max()) < 1e-9:
            break
    return v, r


def fit_configuration(
    geom: PlanarGeometry,
    profile: Profile,
    meas: np.ndarray,
    w: FitWeights,
    guess: PlanarConfig | None = None,
    poly: np.ndarray | None = None,
) -> tuple[PlanarConfig, float]:
    """Least-squares configuration for ``meas`` (see :func:`fit_residuals`) from ``guess``
    (the last tick's fit; without one, the measured angles at the measured x with the middle
    wheel on the map).  Returns the configuration and the rms residual (in sigmas)."""
    if guess is None:
        x0 = float(meas[0])
        v0 = np.array([x0, profile.height(x0) + geom.r, meas[2], meas[4], meas[5]])
    else:
        v0 = np.array([guess.x, guess.z, guess.pitch, guess.q_front, guess.q_rear])
        v0[0] += np.clip(meas[0] - v0[0], -0.05, 0.05)  # follow the filter's move
    v, res = _gauss_newton(v0, (geom, profile, meas, w, poly))
    x, z, ph, qf, qr = (float(a) for a in v)
    rms = float(np.sqrt(np.mean(res**2)))
    return PlanarConfig(x, z, ph, qf, qr), rms
