"""The planner's choice of six or four wheels along the path (pure, no I/O).

Each path point is judged once, from the map (the scene) and the path: four wheels may
only be chosen where the path is nearly straight (``four_max_curvature``), the friction is
high (``min_mu``), the ground is even (height range and slope under the lookahead) and no
step or stair is near.  Where four wheels *pay* is a measurement, not a rule of thumb
(docs/configuration.md): ``four_pays`` carries it.  ``auto`` chooses four where it pays
over the whole lookahead window and the stretch of four-wheel ground ahead is at least
``four_min_stretch`` long; hysteresis: after a switch the choice holds for
``hold_distance`` of travel, unless the ground ahead forbids four wheels (safety first).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roburoc_driver.errors import ConfigError
from roburoc_driver.model.configuration import ConfigurationParams
from roburoc_driver.model.terrain import Scene
from roburoc_driver.planning.paths import Path

CONFIGURATIONS = ("auto", "six", "four")


@dataclass(frozen=True)
class Choice:
    four: bool
    reason: str


def check_configuration(name: str) -> str:
    if name not in CONFIGURATIONS:
        raise ConfigError(
            f"unknown configuration {name!r}: choose one of {', '.join(CONFIGURATIONS)}"
        )
    return name


def ground_reasons(path: Path, scene: Scene | None, c: ConfigurationParams) -> list[str]:
    """For each path point, why four wheels are ruled out there ("" where they are not)."""
    n = len(path.s)
    out = [""] * n
    step = float(path.s[1] - path.s[0]) if n > 1 else 1.0
    half = max(int(c.lookahead / 2 / step), 1)
    xs = path.xy[:, 0]
    if scene is not None:
        h = np.array([scene.height(float(x), float(y)) for x, y in path.xy])
        slope = np.array([abs(scene.slope(float(x), float(y))) for x, y in path.xy])
        mu = np.array([scene.mu_at(float(x), float(y)) for x, y in path.xy])
        boxes = scene.boxes()
    else:
        h = slope = np.zeros(n)
        mu = np.full(n, np.inf)
        boxes = []
    kappa = np.abs(path.curvature)
    for i in range(n):
        lo, hi = max(i - half, 0), min(i + half + 1, n)
        rng = float(h[lo:hi].max() - h[lo:hi].min())
        if any(x0 - c.lookahead <= xs[i] <= x1 + c.lookahead for x0, x1, _ in boxes):
            out[i] = "a step on the map"
        elif slope[i] > c.max_slope:
            out[i] = f"slope {slope[i]:.2f} rad"
        elif rng > c.max_roughness:
            out[i] = f"uneven ground ({rng:.3f} m)"
        elif mu[i] < c.min_mu:
            out[i] = f"low friction (mu {mu[i]:g})"
        elif kappa[i] > c.four_max_curvature:
            out[i] = f"curvature {kappa[i]:.2f} 1/m"
    return out


class ConfigurationPlanner:
    """``choose(s)`` -> :class:`Choice` at arc length ``s``, with hysteresis."""

    def __init__(
        self, path: Path, scene: Scene | None, c: ConfigurationParams, mode: str = "auto"
    ) -> None:
        self.path, self.c, self.mode = path, c, check_configuration(mode)
        self.reasons = ground_reasons(path, scene, c)
        self.ok = np.array([not r for r in self.reasons])
        self.current = Choice(mode == "four", f"--configuration {mode}: start on six wheels")
        self._switched_at: float | None = None

    def _index(self, s: float) -> int:
        return int(np.clip(np.searchsorted(self.path.s, s), 0, len(self.path.s) - 1))

    def _stretch(self, i: int) -> float:
        """Length of four-wheel ground from point ``i`` on (infinite when it lasts to the
        path's end: no switch back is needed there)."""
        bad = np.flatnonzero(~self.ok[i:])
        if not len(bad):
            return float("inf")
        return float(self.path.s[i + int(bad[0])] - self.path.s[i])

    def wanted(self, s: float) -> Choice:
        """The choice for the ground from ``s`` over the lookahead, without hysteresis."""
        if self.mode != "auto":
            return Choice(self.mode == "four", f"--configuration {self.mode}")
        i, j = self._index(s), self._index(s + self.c.lookahead)
        bad = [r for r in self.reasons[i : j + 1] if r]
        if bad:
            return Choice(False, f"{bad[0]} within {self.c.lookahead:g} m")
        if self.c.four_pays == "never":
            return Choice(False, "four wheels do not pay on this robot (docs/configuration.md)")
        stretch = self._stretch(i)
        if stretch < self.c.four_min_stretch:
            return Choice(False, f"only {stretch:.1f} m of straight, even, firm ground ahead")
        what = "the rest of the path" if stretch == float("inf") else f"{stretch:.1f} m"
        return Choice(True, f"{what}: straight, even, firm ground ahead")

    def choose(self, s: float) -> Choice:
        want = self.wanted(s)
        if want.four == self.current.four:
            return self.current
        held = self._switched_at is not None and s - self._switched_at < self.c.hold_distance
        if held and want.four:  # hysteresis; never holds four wheels onto forbidden ground
            return self.current
        self.current, self._switched_at = want, s
        return want
