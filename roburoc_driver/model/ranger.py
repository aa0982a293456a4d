"""Where the front ultrasonic ranger sits and what it should see on the terrain map.

The emulator casts the same ray in pybullet (``firmware_emulator/physics/world.py``): from
the outer module's pitch joint, ``ranger_offset`` ahead along the module's axis (just in
front of the bumper plate) and ``sensors.ultrasonic_height`` up, tilted up by
``sensors.ultrasonic_tilt_deg``.  The driver casts it on its map, from its estimate, to
tell an echo the map explains (a mapped riser) from one it does not (an obstacle).

Planar (x along the path, z up); angles as in ``model.kinetostatics``: a positive pitch
puts the nose down.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from roburoc_driver.model.params import Geometry, Sensors


def ranger_offset(g: Geometry) -> float:
    """Ultrasonic ranger ahead of its module's pitch joint, m: just in front of the bumper
    plate (its lead beyond the rim plus its 0.02 m thickness, ``robot_urdf``)."""
    return g.axle_spacing / 2 + g.wheel_radius + g.bumper_lead + 0.02


def _axis(pitch: float) -> tuple[float, float]:
    return math.cos(pitch), -math.sin(pitch)


def front_ranger_ray(
    g: Geometry,
    s: Sensors,
    x_mid: float,
    z_mid: float,
    pitch_mid: float,
    pitch_front: float,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """(origin, unit direction) of the front ranger's beam, from the middle axle (x, z),
    the middle module's pitch and the front module's (absolute) pitch."""
    ex, ez = _axis(pitch_mid)
    jx, jz = x_mid + 0.5 * g.axle_spacing * ex, z_mid + 0.5 * g.axle_spacing * ez
    fx, fz = _axis(pitch_front)
    ux, uz = -fz, fx  # the front module's up
    d = ranger_offset(g)
    ox = jx + d * fx + s.ultrasonic_height * ux
    oz = jz + d * fz + s.ultrasonic_height * uz
    tilt = math.radians(s.ultrasonic_tilt_deg)
    c, sn = math.cos(tilt), math.sin(tilt)
    return (ox, oz), (fx * c + ux * sn, fz * c + uz * sn)


def map_range(
    height: Callable[[float], float],
    origin: tuple[float, float],
    direction: tuple[float, float],
    max_range: float,
    step: float = 0.01,
) -> float:
    """Distance along the ray to the first point under the map's ground (``inf`` when it
    stays above it for ``max_range``): marched at ``step``, then bisected to 1 mm."""
    (ox, oz), (dx, dz) = origin, direction

    def below(r: float) -> bool:
        return oz + r * dz < height(ox + r * dx)

    if below(0.0):
        return 0.0
    prev, r = 0.0, step
    while r <= max_range + 1e-12:
        if below(r):
            lo, hi = prev, r
            while hi - lo > 1e-3:
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if below(mid) else (mid, hi)
            return hi
        prev, r = r, r + step
    return math.inf


def surface_distance(
    height: Callable[[float], float], x: float, z: float, reach: float, step: float = 0.01
) -> float:
    """Distance from (x, z) to the map's ground within ``reach`` along x: its treads and
    the vertical faces of its risers (a height jump between samples ``step`` apart);
    ``inf`` when nothing of the ground is that close."""
    n = max(int(math.ceil(reach / step)), 1)
    best, prev = math.inf, None
    for i in range(-n, n + 1):
        xi = x + i * step
        hi = height(xi)
        best = min(best, math.hypot(xi - x, hi - z))
        if prev is not None and hi != prev:  # a face at xi from prev to hi
            zc = min(max(z, min(hi, prev)), max(hi, prev))
            best = min(best, math.hypot(xi - x, zc - z))
        prev = hi
    return best if best <= reach else math.inf
