"""Optimal contact-force distribution (DESIGN.md, capability 2).

An over-actuated robot standing on the ground can balance the same load with many contact-force
distributions.  The study picks the one minimising

    Psi(f) = w^2 sum_i |f_T,i|^2  -  sum_i log det P_i(f)          subject to  G f = g,

where ``P_i = [[mu f_N, f_T], [f_T, mu f_N]]`` (planar) or
``[[mu f_N + f_T1, f_T2], [f_T2, mu f_N - f_T1]]`` (spatial).  ``P_i > 0`` is exactly
"contact i strictly inside its friction cone" (``|f_T| < mu f_N``), so the log det term is a
barrier that keeps every wheel away from slipping while the quadratic term keeps traction
forces (hence torques ``tau = J^T f``) small.

Convention: ``f`` stacks each contact's forces in its own contact frame, contact after contact,
tangential first: planar ``(f_T, f_N)``, spatial ``(f_T1, f_T2, f_N)``; ``G f = g``.

Wheel torque limits (``f_t_max``, the per-contact bound on ``|f_T|`` = torque limit / r) enter
*both* solvers as the same extra barrier term, so the problem solved is

    Psi_lim(f) = Psi(f) - sum_i log(1 - |f_T,i|^2 / f_t_max,i^2),

which is 0 with zero gradient at ``f_T = 0`` and infinite at the limit: the limit is respected
strictly, and a limit far from the optimum changes it only slightly (curvature ``2/f_t_max^2``
added to the ``2 w^2`` of the quadratic term).  With ``f_t_max=None`` the term is absent.

Infeasible means: no ``f`` with ``G f = g`` strictly inside every cone (and disc).  The fast
solver decides it with a phase I barrier method and calls margins below ``1e-9`` of the force
scale infeasible; the reference with Clarabel (and a margin SOCP when Clarabel stalls).

Two solvers: ``"fast"`` (``forces_fast``: null-space Newton, for the loop) and
``"reference"`` (``forces_reference``: cvxpy + Clarabel, to check it).  Both report the
objective as ``Psi_lim`` evaluated by :func:`contact_objective` at their own answer.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from roburoc_driver.errors import RoburocError
from roburoc_driver.solvers import forces_fast, forces_reference

Status = Literal["optimal", "infeasible"]


class ForceDistributionError(RoburocError):
    """The problem has no optimum although it is feasible: Psi is unbounded below (some force
    can grow without limit inside the cones, i.e. ``G`` carries no load), or the reference
    solver failed.  A modelling error, not a state of the robot."""


@dataclass(frozen=True)
class ForceSolution:
    """Answer of :func:`optimal_contact_forces`.

    ``f`` is finite in every case: the optimum, or zeros when ``status == "infeasible"``
    (then ``objective`` is ``inf``).  ``iterations`` counts Newton steps (fast) or interior
    point iterations (reference); ``solve_time_s`` is wall time inside the call.
    """

    f: np.ndarray
    status: Status
    objective: float
    iterations: int
    solve_time_s: float

    @property
    def ok(self) -> bool:
        return self.status == "optimal"


def contact_objective(
    f: np.ndarray,
    mu: float,
    w: float,
    *,
    spatial: bool = False,
    f_t_max: float | np.ndarray | None = None,
) -> float:
    """Psi (with the torque-limit term when ``f_t_max`` is given); ``inf`` outside the cones."""
    d = 3 if spatial else 2
    fl = np.asarray(f, dtype=float).reshape(-1).tolist()
    return _psi(fl, d, float(mu), float(w), _limits(f_t_max, len(fl) // d))


def _psi(fl: list[float], d: int, mu: float, w: float, c: list[float] | None) -> float:
    w2, mu2, log = w * w, mu * mu, math.log
    total = 0.0
    for i in range(len(fl) // d):
        b = i * d
        n = fl[b + d - 1]
        tt = fl[b] * fl[b] if d == 2 else fl[b] * fl[b] + fl[b + 1] * fl[b + 1]
        if not (n > 0.0 and mu2 * n * n > tt):
            return math.inf
        total += w2 * tt - log(mu2 * n * n - tt)
        if c is not None:
            ci = c[i]
            if not tt < ci * ci:
                return math.inf
            total -= math.log1p(-tt / (ci * ci))
    return total


def optimal_contact_forces(
    G: np.ndarray,
    g: np.ndarray,
    mu: float,
    w: float,
    *,
    spatial: bool = False,
    solver: str = "fast",
    warm_start: np.ndarray | None = None,
    f_t_max: float | np.ndarray | None = None,
) -> ForceSolution:
    """Contact forces minimising Psi subject to ``G f = g`` (see the module docstring).

    ``mu`` is the friction coefficient (``mu <= 0`` leaves no open cone: infeasible), ``w``
    the weight of the tangential forces (1/N).  ``warm_start`` (fast solver only) is a force
    vector near the answer, typically the previous tick's; it need not satisfy ``G f = g``
    nor lie inside the cones (a malformed or non-finite one is ignored).  ``f_t_max`` is a
    scalar or one bound per contact.  Raises ``ValueError`` on malformed input (shapes,
    non-finite numbers); an infeasible problem is a status, not an error.
    """
    t0 = time.perf_counter()
    d = 3 if spatial else 2
    G = np.asarray(G, dtype=float)
    g = np.asarray(g, dtype=float).reshape(-1)
    if G.ndim != 2 or G.shape[0] != g.shape[0] or G.shape[1] % d or G.shape[1] == 0:
        raise ValueError(f"G must be m x {d}k with g of length m, got {G.shape} and {g.shape}")
    mu, w = float(mu), float(w)
    if not (math.isfinite(mu) and math.isfinite(w)):
        raise ValueError("mu and w must be finite")
    n = G.shape[1]
    c = _limits(f_t_max, n // d)
    if solver == "fast":
        ws = None
        if warm_start is not None:
            ws = np.asarray(warm_start, dtype=float).reshape(-1)
            ws = ws if ws.shape == (n,) else None
        f, iters, converged = forces_fast.solve(G, g, mu, w, d, ws, c)  # checks G, g finite
        if not converged:
            raise ForceDistributionError(
                f"Newton did not converge in {iters} steps: "
                "Psi unbounded below? (G must carry the load)"
            )
        value = math.nan
    elif solver == "reference":
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(g))):
            raise ValueError("G and g must be finite")
        try:
            f, iters, value = forces_reference.solve(
                G, g, mu, w, d, None if c is None else np.array(c)
            )
        except forces_reference.ReferenceSolverError as exc:
            raise ForceDistributionError(str(exc)) from None
    else:
        raise ValueError(f"solver must be 'fast' or 'reference', got {solver!r}")
    if f is None:
        return ForceSolution(np.zeros(n), "infeasible", math.inf, iters, time.perf_counter() - t0)
    psi = _psi(f.tolist(), d, mu, w, c)
    if not math.isfinite(psi):  # reference answer a rounding error outside a cone
        psi = value
    return ForceSolution(f, "optimal", psi, iters, time.perf_counter() - t0)


def _limits(f_t_max: float | np.ndarray | None, k: int) -> list[float] | None:
    """Per-contact bounds on |f_T| as a list, or None."""
    if f_t_max is None:
        return None
    if isinstance(f_t_max, int | float):
        c = [float(f_t_max)] * k
    else:
        c = np.asarray(f_t_max, dtype=float).reshape(-1).tolist()
        c = c * k if len(c) == 1 else c
    if len(c) != k or not (math.isfinite(sum(c)) and min(c) > 0.0):
        raise ValueError(f"f_t_max must be positive and finite, one or {k} values: {f_t_max!r}")
    return c
