"""Benchmark of the contact-force solvers on quasi-static step crossings.

Problems are what the control loop would meet: a sequence of crossings of steps of random
height on grounds of random friction, each crossing a run of neighbouring configurations
(``kinetostatics.step_crossing``, pump off) with the torque limits of the parameter file.
The fast solver is warm-started from its previous answer, as in the loop (also across the
jump to the next crossing); the reference solver always starts cold.  Both are timed around
the public call, so set-up and wrapper overhead count.  The reference is solved once before
timing starts, to keep cvxpy's one-off compilation out of the figures.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from roburoc_driver.model.kinetostatics import (
    PlanarGeometry,
    default_weight,
    equilibrium,
    planar_force_limit,
    step_crossing,
)
from roburoc_driver.model.params import Params, load_params
from roburoc_driver.solvers.forces import optimal_contact_forces

H_OVER_R = (0.05, 1.6)  # step heights drawn uniformly in this range of h / r
MU = (0.3, 1.0)  # friction coefficients drawn uniformly in this range


def bench_problems(n: int, seed: int, params: Params) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """``n`` problems ``(Gbar, gbar, mu)``: consecutive configurations of random crossings."""
    rng = np.random.default_rng(seed)
    geom = PlanarGeometry.from_params(params)
    problems: list[tuple[np.ndarray, np.ndarray, float]] = []
    while len(problems) < n:
        height = float(rng.uniform(*H_OVER_R)) * geom.r
        mu = float(rng.uniform(*MU))
        for cfg, contacts in step_crossing(geom, height):
            Gb, gb = equilibrium(geom, cfg, contacts)
            problems.append((Gb, gb, mu))
            if len(problems) == n:
                break
    return problems


def run_forces_bench(n: int = 1000, seed: int = 0, params: Params | None = None) -> dict[str, Any]:
    """Solve ``n`` step-crossing problems with both solvers; speed and agreement figures.

    ``max_rel_objective_diff`` is ``|Psi_fast - Psi_ref| / max(1, |Psi_ref|)`` and
    ``max_abs_force_diff_N`` the largest force difference, both over problems both solvers
    call optimal; ``infeasible_agree`` is True when the two agree on feasibility everywhere
    (``infeasible_problems`` counts the problems the reference calls infeasible).
    """
    params = load_params() if params is None else params
    geom = PlanarGeometry.from_params(params)
    w, limit = default_weight(geom), planar_force_limit(params)
    problems = bench_problems(n, seed, params)
    G0, g0, mu0 = problems[0]
    optimal_contact_forces(G0, g0, mu0, w, solver="reference", f_t_max=limit)  # compile once
    fast_t, ref_t = [], []
    rel, dforce = 0.0, 0.0
    agree, infeasible, prev = True, 0, None
    for G, g, mu in problems:
        t0 = time.perf_counter()
        fast = optimal_contact_forces(G, g, mu, w, warm_start=prev, f_t_max=limit)
        t1 = time.perf_counter()
        ref = optimal_contact_forces(G, g, mu, w, solver="reference", f_t_max=limit)
        t2 = time.perf_counter()
        fast_t.append(t1 - t0)
        ref_t.append(t2 - t1)
        if fast.status == "optimal":
            prev = fast.f
        agree &= fast.status == ref.status
        infeasible += ref.status == "infeasible"
        if fast.status == ref.status == "optimal":
            rel = max(rel, abs(fast.objective - ref.objective) / max(1.0, abs(ref.objective)))
            dforce = max(dforce, float(np.max(np.abs(fast.f - ref.f))))
    fast_us, ref_us = np.array(fast_t) * 1e6, np.array(ref_t) * 1e6
    fast_med, ref_med = float(np.median(fast_us)), float(np.median(ref_us))
    return {
        "problems": len(problems),
        "fast_median_us": fast_med,
        "fast_p99_us": float(np.percentile(fast_us, 99)),
        "reference_median_us": ref_med,
        "reference_p99_us": float(np.percentile(ref_us, 99)),
        "speedup_median": ref_med / fast_med if fast_med > 0 else math.inf,
        "max_rel_objective_diff": rel,
        "max_abs_force_diff_N": dforce,
        "infeasible_agree": bool(agree),
        "infeasible_problems": int(infeasible),
    }
