"""The figure-eight path (issue 13): ``figure8:radius=R`` is two loops of radius R, not the
lemniscate (whose tightest bends have a radius of about 0.21 R), which stays available as
``lemniscate:radius=R``.  Checked from the resampled polyline, not from the construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roburoc_driver.errors import ConfigError
from roburoc_driver.planning.paths import parse_path

STEP_TOL = 0.02  # m: the resampling step


def _away_from(p, s_marks: tuple[float, ...], margin: float) -> np.ndarray:
    """Mask of the path's points farther than ``margin`` (arc length) from every mark."""
    keep = np.ones_like(p.s, dtype=bool)
    for m in s_marks:
        keep &= np.abs(p.s - m) > margin
    return keep


@pytest.mark.parametrize("r", [1.0, 1.5, 3.0])
def test_figure8_is_two_loops_of_the_radius_one_each_way(r):
    p = parse_path(f"figure8:radius={r}")
    assert p.length == pytest.approx(4 * math.pi * r, rel=2e-3)
    half = p.length / 2
    away = _away_from(p, (0.0, half, p.length), 0.1)
    first, second = away & (p.s < half), away & (p.s > half)
    # Curvature +1/R on the first loop (counter-clockwise), -1/R on the second.
    assert p.curvature[first] == pytest.approx(1.0 / r, rel=0.02)
    assert p.curvature[second] == pytest.approx(-1.0 / r, rel=0.02)
    # Nowhere, the crossing included, tighter than the loops.
    assert np.abs(p.curvature).max() < 1.1 / r
    # The first loop lies left of the start (y > 0), the second right; each is a circle
    # through the origin of diameter 2R.
    assert p.xy[first, 1].min() > 0.0 and p.xy[second, 1].max() < 0.0
    assert p.xy[:, 1].max() == pytest.approx(2 * r, rel=1e-3)
    assert p.xy[:, 1].min() == pytest.approx(-2 * r, rel=1e-3)
    assert np.hypot(p.xy[first, 0], p.xy[first, 1] - r) == pytest.approx(r, rel=1e-3)
    assert np.hypot(p.xy[second, 0], p.xy[second, 1] + r) == pytest.approx(r, rel=1e-3)


def test_figure8_crosses_at_its_start_and_closes_there_heading_x():
    p = parse_path("figure8:radius=1.5")
    assert tuple(p.xy[0]) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert p.heading[0] == pytest.approx(0.0, abs=0.02)
    mid = int(np.argmin(np.abs(p.s - p.length / 2)))
    assert tuple(p.xy[mid]) == pytest.approx((0.0, 0.0), abs=STEP_TOL)
    assert math.cos(p.heading[mid]) == pytest.approx(1.0, abs=1e-3)  # through it along +x
    assert tuple(p.xy[-1]) == pytest.approx((0.0, 0.0), abs=1e-9)
    # One lap: the heading turns a full turn left, then a full turn back.
    assert p.heading[mid] - p.heading[0] == pytest.approx(2 * math.pi, abs=0.05)
    assert p.heading[-1] - p.heading[0] == pytest.approx(0.0, abs=0.05)


def test_mixed_course_is_the_line_then_the_two_loops():
    p = parse_path("mixed:length=13,radius=1.5")
    assert p.length == pytest.approx(13.0 + 4 * math.pi * 1.5, rel=2e-3)
    line = p.s < 12.9
    assert np.abs(p.xy[line, 1]).max() < 1e-9
    loops = _away_from(p, (13.0, 13.0 + 2 * math.pi * 1.5, p.length), 0.1) & (p.s > 13.0)
    assert np.abs(p.curvature[loops]) == pytest.approx(1 / 1.5, rel=0.02)
    assert p.xy[p.s > 13.0, 0].min() == pytest.approx(13.0 - 1.5, abs=STEP_TOL)


def test_lemniscate_keeps_the_old_harsher_shape():
    p = parse_path("lemniscate:radius=1.5")
    assert tuple(p.xy[0]) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert p.heading[0] == pytest.approx(0.0, abs=0.02)
    tightest = 1.0 / np.abs(p.curvature).max()
    assert tightest == pytest.approx(0.21 * 1.5, rel=0.03)


@pytest.mark.parametrize("spec", ["figure8:radius=0.5", "lemniscate:radius=0", "figure8:r=2"])
def test_bad_figure8_specs_are_refused(spec):
    with pytest.raises(ConfigError):
        parse_path(spec)


@pytest.mark.parametrize("overshoot", [0.5, 2.5, 40.0])
def test_projection_past_the_end_goes_on_along_the_last_tangent(overshoot):
    """A robot that overshot the end (by more than the search window too, where the
    window held no point and numpy's argmin raised) is measured along the final tangent."""
    p = parse_path("line:length=5")
    s, lat = p.project(5.0 + overshoot, 0.3, s_hint=5.0 + overshoot)
    assert s == pytest.approx(5.0 + overshoot, abs=1e-9)
    assert lat == pytest.approx(0.3, abs=1e-9)


def test_projection_and_point_agree_along_a_curved_path():
    """Points taken along a circle project back onto their own arc length (from a hint
    off by up to a metre) to within the resampling step (the closest vertex's segment) and
    with no lateral error; points pushed sideways by d show d."""
    p = parse_path("circle:radius=3")
    for s in np.linspace(0.1, p.length - 0.1, 37):
        x, y, h, _ = p.point(float(s))
        s_back, lat = p.project(x, y, float(s) + 0.8)
        assert s_back == pytest.approx(s, abs=STEP_TOL)
        assert abs(lat) < 1e-4  # chords 0.02 m long on a 3 m radius: sagitta 2e-5 m
        dx, dy = -0.25 * np.sin(h), 0.25 * np.cos(h)
        assert p.project(x + dx, y + dy, float(s))[1] == pytest.approx(0.25, abs=1e-3)
