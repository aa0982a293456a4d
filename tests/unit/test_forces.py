"""Optimal contact-force distribution: the fast solver against the cvxpy reference, optimality
conditions checked with an independent Psi, infeasibility, torque limits, clearance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roburoc_driver.model.kinetostatics import quasi_static_max_step
from roburoc_driver.model.params import load_params
from roburoc_driver.solvers.forces import ForceDistributionError, optimal_contact_forces


def psi_independent(f, mu, w, d, c=None):
    """Psi written from its definition: log det of the 2x2 matrices P_i (numpy.linalg)."""
    total = 0.0
    for i, x in enumerate(np.asarray(f).reshape(-1, d)):
        t, n = x[:-1], x[-1]
        if d == 2:
            P = np.array([[mu * n, t[0]], [t[0], mu * n]])
        else:
            P = np.array([[mu * n + t[0], t[1]], [t[1], mu * n - t[0]]])
        if np.min(np.linalg.eigvalsh(P)) <= 0:
            return math.inf
        total += w * w * (t @ t) - math.log(np.linalg.det(P))
        if c is not None:
            total -= math.log(1.0 - (t @ t) / c[i] ** 2)
    return total


def fd_gradient(fun, f, h):
    g = np.zeros_like(f)
    for j in range(f.size):
        e = np.zeros_like(f)
        e[j] = h
        g[j] = (fun(f + e) - fun(f - e)) / (2 * h)
    return g


@st.composite
def feasible_problems(draw):
    """Contacts at random places with normals within 35 deg of vertical (so every normal
    force carries weight and Psi is bounded), G = their wrench rows plus random extra rows
    (like passive joints), g = G f* for a strictly feasible f*."""
    spatial = draw(st.booleans())
    k = draw(st.integers(2, 6 if spatial else 4))
    seed = draw(st.integers(0, 2**32 - 1))
    mu = draw(st.floats(0.3, 1.0))
    limits = draw(st.booleans())
    extra = draw(st.integers(0, 2))
    rng = np.random.default_rng(seed)
    cols, tmax = [], []
    for _ in range(k):
        tilt, az = rng.uniform(0, math.radians(35)), rng.uniform(0, 2 * math.pi)
        p = np.array([rng.uniform(-1, 1), rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.0)])
        if spatial:
            n = np.array(
                [math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)]
            )
            t1 = np.cross([0.0, 1.0, 0.0], n)
            t1 /= np.linalg.norm(t1)
            frame = (t1, np.cross(n, t1), n)
            cols += [np.r_[e, np.cross(p, e)] for e in frame]
        else:
            a = rng.uniform(-1, 1) * math.radians(35)
            n, t = np.array([math.sin(a), math.cos(a)]), np.array([math.cos(a), -math.sin(a)])
            cols += [np.array([e[0], e[1], p[2] * e[0] - p[0] * e[1]]) for e in (t, n)]
    G = np.array(cols).T
    if extra:
        G = np.vstack([G, rng.normal(size=(extra, G.shape[1]))])
    f_true = []
    for _ in range(k):
        fn = rng.uniform(50, 500)
        ang = rng.uniform(0, 2 * math.pi)
        mag = rng.uniform(0, 0.9) * mu * fn
        tang = [mag * math.cos(ang), mag * math.sin(ang)] if spatial else [mag * math.cos(ang)]
        tmax.append(mag)
        f_true += [*tang, fn]
    f_true = np.array(f_true)
    c = np.array(tmax) * rng.uniform(1.2, 3.0, k) + 1.0 if limits else None
    w = rng.uniform(0.5, 3.0) / 300.0
    return G, G @ f_true, mu, w, spatial, c


def check_feasible(sol, G, g, mu, d, c):
    assert np.all(np.isfinite(sol.f))
    np.testing.assert_allclose(G @ sol.f, g, atol=1e-8 * (1 + np.abs(g).max()))
    F = sol.f.reshape(-1, d)
    tn = np.linalg.norm(F[:, :-1], axis=1)
    assert np.all(tn < mu * F[:, -1])
    if c is not None:
        assert np.all(tn < c)


@settings(
    max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(feasible_problems())
def test_fast_agrees_with_reference_on_random_feasible_problems(problem):
    G, g, mu, w, spatial, c = problem
    d = 3 if spatial else 2
    fast = optimal_contact_forces(G, g, mu, w, spatial=spatial, f_t_max=c)
    ref = optimal_contact_forces(G, g, mu, w, spatial=spatial, f_t_max=c, solver="reference")
    assert fast.status == ref.status == "optimal"
    check_feasible(fast, G, g, mu, d, c)
    assert fast.objective == pytest.approx(psi_independent(fast.f, mu, w, d, c), abs=1e-9)
    assert abs(fast.objective - ref.objective) <= 1e-6 * max(1.0, abs(ref.objective))
    # Psi is strictly convex: close objectives mean close forces.
    scale = np.abs(ref.f).max()
    np.testing.assert_allclose(fast.f, ref.f, atol=1e-4 * scale)


@pytest.mark.parametrize("seed", range(6))
def test_kkt_conditions_hold_at_the_fast_answer(seed):
    """Stationarity with an independent gradient (finite differences of psi_independent),
    primal feasibility, and no feasible direction of descent."""
    rng = np.random.default_rng(seed)
    G, g, mu, w, spatial, c = _seeded_problem(rng)
    d = 3 if spatial else 2
    sol = optimal_contact_forces(G, g, mu, w, spatial=spatial, f_t_max=c)
    assert sol.status == "optimal"
    check_feasible(sol, G, g, mu, d, c)
    scale = np.abs(sol.f).max()
    grad = fd_gradient(lambda f: psi_independent(f, mu, w, d, c), sol.f, 1e-5 * scale)
    lam, *_ = np.linalg.lstsq(G.T, -grad, rcond=None)
    assert np.linalg.norm(grad + G.T @ lam) <= 1e-6 * np.linalg.norm(grad)
    # Moving along the constraint set never lowers Psi.
    _, s, vt = np.linalg.svd(G)
    null = vt[np.count_nonzero(s > 1e-12 * s[0]) :]
    for v in null:
        for step in (1e-3 * scale, -1e-3 * scale):
            assert psi_independent(sol.f + step * v, mu, w, d, c) >= sol.objective - 1e-12


def _seeded_problem(rng):
    """The same family as ``feasible_problems`` drawn from a NumPy generator."""
    spatial = bool(rng.integers(2))
    d = 3 if spatial else 2
    k = int(rng.integers(3, 6 if spatial else 4))
    mu = float(rng.uniform(0.4, 1.0))
    G_rows, f_true = [], []
    for _ in range(k):
        a = rng.uniform(-0.5, 0.5, 2)
        n = np.array([math.sin(a[0]), math.sin(a[1]) if spatial else 0.0, 1.0])
        n /= np.linalg.norm(n)
        t1 = np.cross([0.0, 1.0, 0.0], n)
        t1 /= np.linalg.norm(t1)
        p = rng.uniform(-0.8, 0.8, 3)
        frame = (t1, np.cross(n, t1), n) if spatial else (t1, n)
        G_rows += [np.r_[e, np.cross(p, e)] for e in frame]
        fn = rng.uniform(80, 400)
        tang = rng.uniform(-0.5, 0.5, d - 1) * mu * fn
        f_true += [*tang, fn]
    G = np.array(G_rows).T
    G = G if spatial else G[[0, 2, 4]]  # planar: Fx, Fz, My
    G = np.vstack([G, rng.normal(size=(1, G.shape[1]))])
    c = np.full(k, 1.5 * np.abs(f_true).max()) if rng.integers(2) else None
    return G, G @ np.array(f_true), mu, float(rng.uniform(1, 3)) / 300.0, spatial, c


def flat_three_wheels():
    """Three wheels on flat ground at x = -0.6, 0, 0.6: rows (Fx, Fz, My)."""
    xs = (-0.6, 0.0, 0.6)
    G = np.zeros((3, 6))
    for i, x in enumerate(xs):
        G[:, 2 * i] = (1.0, 0.0, -0.234)  # f_T at the contact, 0.234 m below the reference
        G[:, 2 * i + 1] = (0.0, 1.0, -x)
    return G


@pytest.mark.parametrize("solver", ["fast", "reference"])
def test_horizontal_demand_beyond_friction_is_infeasible(solver):
    G, mu, weight = flat_three_wheels(), 0.6, 1700.0
    for ratio, expect in ((0.95, "optimal"), (1.05, "infeasible"), (3.0, "infeasible")):
        g = np.array([ratio * mu * weight, weight, 0.0])
        sol = optimal_contact_forces(G, g, mu, 0.002, solver=solver)
        assert sol.status == expect, ratio
        assert np.all(np.isfinite(sol.f))
        if expect == "infeasible":
            assert sol.objective == math.inf and not np.any(sol.f)
            assert sol.iterations < 100


def test_degenerate_inputs_give_a_status_or_an_error_never_nan():
    G = flat_three_wheels()
    g = np.array([0.0, 1700.0, 0.0])
    for mu in (0.0, -0.5):  # no open cone
        sol = optimal_contact_forces(G, g, mu, 0.002)
        assert sol.status == "infeasible" and np.all(np.isfinite(sol.f))
    sol = optimal_contact_forces(G, np.zeros(3), 0.8, 0.002)  # no load: f = 0 is on the cone
    assert sol.status == "infeasible" and np.all(np.isfinite(sol.f))
    rank_deficient = np.vstack([G, G[0]])  # a duplicated row, inconsistent right-hand side
    sol = optimal_contact_forces(rank_deficient, np.array([0.0, 1700.0, 0.0, 5.0]), 0.8, 0.002)
    assert sol.status == "infeasible"
    sol = optimal_contact_forces(rank_deficient, np.array([0.0, 1700.0, 0.0, 0.0]), 0.8, 0.002)
    assert sol.status == "optimal" and np.all(np.isfinite(sol.f))
    nan_ws = optimal_contact_forces(G, g, 0.8, 0.002, warm_start=np.full(6, np.nan))
    assert nan_ws.status == "optimal" and np.all(np.isfinite(nan_ws.f))
    with pytest.raises(ValueError):
        optimal_contact_forces(np.where(G == 1.0, np.nan, G), g, 0.8, 0.002)
    with pytest.raises(ValueError):
        optimal_contact_forces(G, g, 0.8, 0.002, f_t_max=-1.0)


@pytest.mark.parametrize("solver", ["fast", "reference"])
def test_unbounded_problem_raises(solver):
    """Only a tangential balance, no load: normal forces can grow forever, Psi -> -inf."""
    G = np.array([[1.0, 0.0, -1.0, 0.0]])
    with pytest.raises(ForceDistributionError):
        optimal_contact_forces(G, np.array([10.0]), 0.8, 0.01, solver=solver)


@pytest.mark.parametrize("seed", range(4))
def test_numpy_kernel_agrees_with_generated_kernel(monkeypatch, seed):
    """Large problems take the NumPy path; force it on small ones and compare."""
    from roburoc_driver.solvers import forces_fast

    G, g, mu, w, spatial, c = _seeded_problem(np.random.default_rng(seed))
    generated = optimal_contact_forces(G, g, mu, w, spatial=spatial, f_t_max=c)
    monkeypatch.setattr(forces_fast, "_PY_MAX_Q", 0)
    vectorised = optimal_contact_forces(G, g, mu, w, spatial=spatial, f_t_max=c)
    assert generated.status == vectorised.status == "optimal"
    assert vectorised.objective == pytest.approx(generated.objective, abs=1e-9)
    np.testing.assert_allclose(vectorised.f, generated.f, atol=1e-6 * np.abs(generated.f).max())
    B = forces_fast._Barrier  # the rounding fallback rebuilds the kernel rows in NumPy
    k, d = G.shape[1] // (3 if spatial else 2), 3 if spatial else 2
    f0, N, _ = forces_fast._nullspace(G, g)
    p = N.shape[1]
    Nk, F0 = N.reshape(k, d, p), f0.reshape(k, d)
    Q, lin = np.eye(p) * 1e-6, np.zeros(p)
    ca = None if c is None else np.asarray(c, dtype=float)
    monkeypatch.setattr(forces_fast, "_PY_MAX_Q", 10)
    barrier = B(F0, Nk, mu, ca, Q, lin, shift=False)
    y = ((vectorised.f - f0) @ N).tolist()
    step_py, lam_py = barrier.newton(y)
    rebuilt = B.from_rows(barrier.rows, d, p, c is not None, barrier.Q, barrier.lin)
    for other in (barrier._numpy(), rebuilt._numpy()):
        step_np, lam_np = other.newton(y)
        np.testing.assert_allclose(step_py, step_np, rtol=1e-8, atol=1e-9)
        assert lam_py == pytest.approx(lam_np, rel=1e-8)


def test_warm_start_does_not_change_the_answer():
    rng = np.random.default_rng(5)
    G, g, mu, w, spatial, c = _seeded_problem(rng)
    cold = optimal_contact_forces(G, g, mu, w, spatial=spatial, f_t_max=c)
    other = _seeded_problem(np.random.default_rng(6))
    for ws in (
        cold.f * 1.02,
        np.zeros_like(cold.f),
        rng.normal(size=cold.f.size) * 1e3,
        np.resize(other[0][0], cold.f.size),
    ):
        warm = optimal_contact_forces(G, g, mu, w, spatial=spatial, f_t_max=c, warm_start=ws)
        assert warm.status == "optimal"
        assert warm.objective == pytest.approx(cold.objective, abs=1e-9)
    near = optimal_contact_forces(G, g, mu, w, spatial=spatial, f_t_max=c, warm_start=cold.f)
    assert near.iterations <= 2


@pytest.mark.parametrize("solver", ["fast", "reference"])
def test_torque_limit_is_respected(solver):
    G, mu, weight = flat_three_wheels(), 0.8, 1700.0
    g = np.array([0.5 * mu * weight, weight, 0.0])
    free = optimal_contact_forces(G, g, mu, 0.002, solver=solver)
    limit = np.array([0.5 * abs(free.f[0]), 1e4, 1e4])  # halve the front wheel's traction
    capped = optimal_contact_forces(G, g, mu, 0.002, solver=solver, f_t_max=limit)
    assert free.status == capped.status == "optimal"
    assert abs(free.f[0]) > limit[0]  # the limit binds
    assert abs(capped.f[0]) < limit[0]
    np.testing.assert_allclose(G @ capped.f, g, atol=1e-6)
    other = optimal_contact_forces(
        G, g, mu, 0.002, f_t_max=limit, solver="reference" if solver == "fast" else "fast"
    )
    assert capped.objective == pytest.approx(other.objective, abs=1e-6)
    too_low = optimal_contact_forces(G, g, mu, 0.002, solver=solver, f_t_max=100.0)
    assert too_low.status == "infeasible"  # 3 x 100 N < the 680 N demanded


def test_quasi_static_max_step_is_non_decreasing_in_mu():
    params = load_params()
    mus = (0.3, 0.5, 0.8)
    h = [quasi_static_max_step(params, mu, tol=0.02, max_move=0.04) for mu in mus]
    assert all(a <= b for a, b in zip(h, h[1:], strict=False)), h
    assert h[0] < h[-1]  # friction matters
    assert h[0] > 0.0
