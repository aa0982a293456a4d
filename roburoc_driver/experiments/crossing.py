"""Step-crossing metrics from ground truth, and the clearance bisection (capability 2).

Pure computation: the emulator runs are made by the CLI (``cli/analyze_step.py``,
``cli/analyze_clearance.py``), which hands this module a ``Truth`` or a "does it cross at
height h?" callable.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass

import numpy as np

from roburoc_driver.experiments.truth import Truth
from roburoc_driver.vocabulary import WHEELS

LOAD_THRESHOLD_N = 20.0  # a wheel below this normal force is unloaded: its ratio means nothing
PAST_MARGIN_M = 0.05  # rear wheel centre this far past the edge: on top of the step


@dataclass(frozen=True)
class CrossingMetrics:
    crossed: bool
    max_x_m: float  # furthest true middle-axle x reached
    target_x_m: float  # the middle axle x that puts the rear wheel past the edge
    max_traction_coefficient: tuple[float, ...]  # FL..RR, NaN when never loaded
    safe_stops: int
    # Maxima are hit by any momentary slip; these say how often (mu given) and how typical.
    traction_p99: tuple[float, ...] = ()  # 99th percentile of |f_T/f_N| per wheel, loaded
    slip_fraction: float = math.nan  # loaded wheel samples with |f_T/f_N| >= 0.98 mu

    def as_dict(self) -> dict:
        return {
            "crossed": self.crossed,
            "max_x_m": self.max_x_m,
            "target_x_m": self.target_x_m,
            "max_traction_coefficient": [
                None if math.isnan(v) else v for v in self.max_traction_coefficient
            ],
            "traction_p99": [None if math.isnan(v) else v for v in self.traction_p99],
            "slip_fraction": None if math.isnan(self.slip_fraction) else self.slip_fraction,
            "wheels": list(WHEELS),
            "safe_stops": self.safe_stops,
        }


def traction_ratios(truth: Truth, load_threshold: float = LOAD_THRESHOLD_N) -> np.ndarray:
    """|f_T / f_N| per sample and wheel (n, 6), NaN where the wheel carries less than
    ``load_threshold`` (in the air, or brushing the face)."""
    fn = np.asarray(truth.normal, dtype=float)
    ft = np.asarray(truth.tangential, dtype=float)
    out = np.full(fn.shape, np.nan)
    loaded = fn > load_threshold
    out[loaded] = np.abs(ft[loaded]) / fn[loaded]
    return out


def crossing_metrics(
    truth: Truth,
    step_x: float,
    axle_spacing: float,
    *,
    safe_stops: int = 0,
    mu: float | None = None,
    margin: float = PAST_MARGIN_M,
    load_threshold: float = LOAD_THRESHOLD_N,
) -> CrossingMetrics:
    """Crossed: the true middle axle passed ``step_x + axle_spacing + margin`` (the rear
    wheel centre past the edge) and no safe stop.  Traction maxima over loaded samples."""
    target = step_x + axle_spacing + margin
    max_x = float(np.max(truth.x)) if len(truth.x) else -math.inf
    ratios = traction_ratios(truth, load_threshold)
    peaks, p99 = np.full(6, np.nan), np.full(6, np.nan)
    for i in range(ratios.shape[1] if ratios.ndim == 2 else 0):
        col = ratios[:, i][np.isfinite(ratios[:, i])]
        if col.size:
            peaks[i], p99[i] = col.max(), np.percentile(col, 99)
    finite = ratios[np.isfinite(ratios)]
    slip = float(np.mean(finite >= 0.98 * mu)) if mu is not None and finite.size else math.nan
    return CrossingMetrics(
        crossed=bool(max_x > target and safe_stops == 0),
        max_x_m=max_x,
        target_x_m=target,
        max_traction_coefficient=tuple(float(v) for v in peaks),
        safe_stops=safe_stops,
        traction_p99=tuple(float(v) for v in p99),
        slip_fraction=slip,
    )


def bisection(lo: float, hi: float, steps: int) -> Generator[float, bool, tuple[float, list]]:
    """The clearance bisection as a generator: yields the next height to try, is sent whether
    it was crossed, returns (largest height found crossable, the (height, crossed) trials).

    ``lo`` is taken as crossable (0: flat ground) and tried only when ``hi`` is not; ``hi``
    is tried first, so a controller crossing everything returns ``hi``.  Crossability need
    not be monotone in the height (physics decides), so this is the top of the interval the
    bisection finds.  A sweep drives it one trial at a time (``step_runs.clearance_chain``).
    """
    trials: list[tuple[float, bool]] = []
    ok = bool((yield hi))
    trials.append((hi, ok))
    if ok:
        return hi, trials
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        ok = bool((yield mid))
        trials.append((mid, ok))
        if ok:
            lo = mid
        else:
            hi = mid
    return lo, trials


def bisection_steps(resolution: float, lo: float, hi: float) -> int:
    """Fewest bisection steps whose final interval (hi - lo) / 2**steps is <= resolution."""
    return max(1, math.ceil(math.log2((hi - lo) / resolution) - 1e-12))


def bisect_clearance(
    crosses: Callable[[float], bool], lo: float, hi: float, steps: int
) -> tuple[float, list[tuple[float, bool]]]:
    """:func:`bisection` driven by a "does it cross at height h?" callable."""
    gen = bisection(lo, hi, steps)
    h = next(gen)
    while True:
        try:
            h = gen.send(bool(crosses(h)))
        except StopIteration as stop:
            return stop.value
