"""Reference solver for the optimal contact-force distribution: cvxpy + Clarabel.

It exists to check the fast solver, so it states the problem as literally as DCP allows and
relies on a general interior-point solver.  One cvxpy problem is built per problem shape
(rows, contacts, planar/spatial, with/without torque limits) with ``cp.Parameter`` data and
cached, so cvxpy canonicalises it once (DPP) and later calls only refill the parameters.

Exact conic form of the same Psi as ``forces_fast`` (no smoothing, no constant dropped):
with ``u_i = mu f_N,i`` (the normal columns of G are divided by mu, so mu never multiplies a
variable) and ``T_i`` the tangential part,

* ``log det P_i = log(u_i^2 - |T_i|^2)``, written ``log(u_i - T_i) + log(u_i + T_i)`` for a
  planar contact and ``log(u_i - s_i) + log(u_i)`` with ``s_i >= |T_i|^2 / u_i`` for a spatial
  one;
* the torque-limit term ``-log(1 - rho_i r_i)`` with ``r_i >= |T_i|^2``, ``rho_i = 1 / c_i^2``.

The epigraph variables are tight at the optimum (each log falls as its variable grows), so the
optimum and its value are those of Psi itself.

Numerics (see ``solve``): the equalities are restated on an orthonormal basis of G's row space
and the forces scaled to O(1); when Clarabel stalls, which it does on (nearly) infeasible
problems with this barrier objective, feasibility is settled by a plain SOCP on the cone
margin.  ``warm_start=False``: reusing cvxpy's cached Clarabel solver across very different
data occasionally made it fail.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

# Tight tolerances: this is the yardstick for a solver that must agree to 1e-6 in Psi.  The
# "reduced" ones bound what Clarabel may still call almost solved (cvxpy: optimal_inaccurate).
_CLARABEL_OPTIONS = {
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_infeas_abs": 1e-10,
    "tol_infeas_rel": 1e-10,
    "tol_ktratio": 1e-8,
    "reduced_tol_gap_abs": 1e-8,
    "reduced_tol_gap_rel": 1e-8,
    "reduced_tol_feas": 1e-8,
    "reduced_tol_ktratio": 1e-6,
    "max_iter": 200,
}


class ReferenceSolverError(Exception):
    """The reference solver did not solve the problem (unbounded, numerical failure)."""


@dataclass(frozen=True)
class _Built:
    problem: cp.Problem
    x: cp.Variable
    G: cp.Parameter
    g: cp.Parameter
    w2: cp.Parameter
    rho: cp.Parameter | None


@functools.lru_cache(maxsize=64)
def _build(m: int, k: int, d: int, limits: bool) -> _Built:
    x = cp.Variable(k * d)
    G = cp.Parameter((m, k * d))
    g = cp.Parameter(m)
    w2 = cp.Parameter(nonneg=True)
    rho = cp.Parameter(k, nonneg=True) if limits else None
    u = x[d - 1 :: d]
    tangential = [x[j::d] for j in range(d - 1)]
    terms = [w2 * sum(cp.sum_squares(t) for t in tangential)]
    constraints = [G @ x == g]
    if d == 2:
        t = tangential[0]
        terms += [-cp.sum(cp.log(u - t)), -cp.sum(cp.log(u + t))]
    else:
        # Epigraph s_i >= |T_i|^2 / u_i, tight at the optimum because -log(u - s) falls with s.
        # (cvxpy 1.9 fails to canonicalise log of quad_over_lin directly.)
        s = cp.Variable(k)
        constraints += [cp.quad_over_lin(x[i * d : i * d + d - 1], u[i]) <= s[i] for i in range(k)]
        terms += [-cp.sum(cp.log(u - s)), -cp.sum(cp.log(u))]
    if limits:
        r = cp.Variable(k)  # epigraph r_i >= |T_i|^2, tight for the same reason
        constraints += [sum(cp.square(t) for t in tangential) <= r]
        terms.append(-cp.sum(cp.log(1 - cp.multiply(rho, r))))
    problem = cp.Problem(cp.Minimize(sum(terms)), constraints)
    assert problem.is_dcp(dpp=True)
    return _Built(problem, x, G, g, w2, rho)


@dataclass(frozen=True)
class _Margin:
    problem: cp.Problem
    t: cp.Variable
    G: cp.Parameter
    g: cp.Parameter
    c: cp.Parameter | None


@functools.lru_cache(maxsize=64)
def _build_margin(m: int, k: int, d: int, limits: bool) -> _Margin:
    """max t s.t. G x = g, |T_i| + t <= u_i (and <= c_i): t* > 0 iff the open cones meet."""
    x, t = cp.Variable(k * d), cp.Variable()
    G, g = cp.Parameter((m, k * d)), cp.Parameter(m)
    c = cp.Parameter(k, nonneg=True) if limits else None
    constraints = [G @ x == g, t <= 1.0]
    for i in range(k):
        tn = cp.norm(x[i * d : i * d + d - 1])
        constraints.append(tn + t <= x[i * d + d - 1])
        if c is not None:
            constraints.append(tn + t <= c[i])
    return _Margin(cp.Problem(cp.Maximize(t), constraints), t, G, g, c)


def _solved(problem: cp.Problem) -> bool:
    """Solve with tight tolerances, then once more at Clarabel's own; False if both fail."""
    for options in (_CLARABEL_OPTIONS, {}):
        try:
            with warnings.catch_warnings():  # "may be inaccurate": reduced tolerances, above
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=cp.CLARABEL, warm_start=False, **options)
        except cp.SolverError:
            continue
        if problem.status in (
            cp.OPTIMAL,
            cp.OPTIMAL_INACCURATE,
            cp.INFEASIBLE,
            cp.INFEASIBLE_INACCURATE,
            cp.UNBOUNDED,
            cp.UNBOUNDED_INACCURATE,
        ):
            return True
    return False


def solve(
    G: np.ndarray, g: np.ndarray, mu: float, w: float, d: int, c: np.ndarray | None
) -> tuple[np.ndarray | None, int, float]:
    """Minimise Psi subject to G f = g; returns (f or None if infeasible, iterations, Psi).

    Raises ``ReferenceSolverError`` when Clarabel reports anything but optimal/infeasible
    (``optimal_inaccurate`` counts as optimal: the reduced tolerances above are still 1e-8).
    """
    m, n = G.shape
    k = n // d
    if not mu > 0.0:
        return None, 0, math.inf
    # Conditioning: (1) the equalities are replaced by an orthonormal basis of G's row space,
    # V_r f = S_r^-1 U_r^T g (redundant rows make Clarabel fail; an inconsistent g is
    # infeasible outright); (2) forces of hundreds of newtons with w ~ 1e-3 / N are badly
    # scaled (Clarabel then calls feasible problems infeasible), so it solves for f / s, with
    # s the size of the least-norm solution: Psi(f) = Psi_s(f / s; w s) - 2 k log s.
    G = np.asarray(G, dtype=float)
    g = np.asarray(g, dtype=float)
    U, sv, Vt = np.linalg.svd(G, full_matrices=False)
    r = int(np.count_nonzero(sv > sv[0] * max(m, n) * 1e-13)) if sv.size else 0
    rhs = (U[:, :r].T @ g) / sv[:r]
    f0 = Vt[:r].T @ rhs
    if np.linalg.norm(G @ f0 - g) > 1e-9 * (np.linalg.norm(g) + sv[0] * np.linalg.norm(f0)):
        return None, 0, math.inf
    s = float(np.linalg.norm(f0)) / math.sqrt(k) or 1.0
    b = _build(r, k, d, c is not None)
    scaled = Vt[:r].copy()
    scaled[:, d - 1 :: d] /= mu
    b.G.value = scaled
    b.g.value = rhs / s
    b.w2.value = (float(w) * s) ** 2
    if b.rho is not None:
        b.rho.value = (s / np.asarray(c, dtype=float)) ** 2
    if not _solved(b.problem):
        # The barrier objective makes Clarabel stall on (nearly) infeasible problems; a plain
        # SOCP on the cone margin settles feasibility reliably.
        mg = _build_margin(r, k, d, c is not None)
        mg.G.value, mg.g.value = b.G.value, b.g.value
        if mg.c is not None:
            mg.c.value = np.asarray(c, dtype=float) / s
        if not _solved(mg.problem):
            raise ReferenceSolverError("Clarabel failed on the problem and on its margin")
        if mg.problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE) or (
            float(mg.t.value) <= 1e-9
        ):
            return None, 0, math.inf
        raise ReferenceSolverError("Clarabel failed on a feasible problem")
    stats = b.problem.solver_stats
    iters = int(stats.num_iters) if stats is not None and stats.num_iters is not None else 0
    status = b.problem.status
    if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return None, iters, math.inf
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or b.x.value is None:
        raise ReferenceSolverError(f"reference solver status {status!r}")
    if float(np.max(np.abs(b.x.value))) > 1e8:  # scaled forces are O(1): Clarabel ran away
        raise ReferenceSolverError("Psi unbounded below (forces grow without limit)")
    f = np.array(b.x.value, dtype=float) * s
    f[d - 1 :: d] /= mu
    value = float(b.problem.value) - 2.0 * k * math.log(s)
    if not (np.all(np.isfinite(f)) and math.isfinite(value)):
        raise ReferenceSolverError("reference solver returned non-finite values")
    return f, iters, value
