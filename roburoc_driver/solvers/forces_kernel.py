"""Compiled core of the fast contact-force solver (``forces_fast`` is its Python face).

Everything here is ``numba.njit(cache=True)`` on float64 arrays, so one call of :func:`solve`
runs without the interpreter.  The method, in the solver's scaled units (forces divided by
``S = |f0| / sqrt(k)``, ``f0`` the least-norm solution of ``G f = g``, so a typical force is
1 whatever the load; ``Psi(f) = Psi_S(f / S) - 2 k log S`` with ``w -> w S``):

* ``G f = g`` is eliminated with a Householder QR of ``G^T`` (rows equilibrated, columns
  pivoted, so any scaling of the moment rows and redundant rows are harmless):
  ``f = f0 + N z``, ``N`` an orthonormal null-space basis;
* the reduced Newton matrix ``N^T H N`` is assembled from the analytic d x d block Hessian of
  each contact's barrier ``-log(mu^2 f_N^2 - |f_T|^2)`` plus ``2 w^2`` on its tangential
  entries, and factored with a plain Cholesky;
* limits ``|L_j f| <= b_j`` are hard: a primal active-set method keeps the limits at their
  bound as equality rows of the Newton step (KKT system by its Schur complement, which also
  gives the multipliers), a step stops at the first limit it would cross (that limit joins the
  working set), and a converged face whose multiplier signs are wrong drops the most negative.
  Psi decreases monotonically along the whole path (backtracking Armijo search, points outside
  a cone have Psi = inf), and the answer satisfies the KKT conditions of the exact problem;
* a strictly feasible start: the warm start (projected on ``G f = g`` and on the limits it
  touches), the least-norm solution, or the projection of "every normal force = S"; else a
  phase I barrier method on ``min s`` with every cone axis and limit shifted by ``s``.  A
  centred point with ``s - 2 nu / tau > 0`` certifies infeasibility, as does a gap ``nu / tau``
  below ``1e-10`` with ``s >= 0`` (no margin worth the name);
* forces beyond ``1e9 S`` mean the iterates run away: the verdict ``RUNAWAY`` is passed up to
  be confirmed as "unbounded" by a linear program (``forces_fast``); ``RUNAWAY_PHASE1`` when
  it happens before a feasible point is known (also a singular phase I Hessian), so the
  program must show feasibility too (a direction strictly inside the cones).
"""

from __future__ import annotations

import math

import numba
import numpy as np

OPTIMAL, INFEASIBLE, RUNAWAY, ITERATION_LIMIT, RUNAWAY_PHASE1 = 0, 1, 2, 3, 4
NOT_USED = -1  # internal: the warm start is not inside the cones and limits

DEC_TOL = 1e-13  # squared decrement, relative to max(1, Psi), ending a face (Psi - Psi* ~ dec / 2)
QUAD_REGION = 1e-9  # squared decrement below which a full step is taken without Armijo test
ARMIJO = 0.01
RUNAWAY_SCALE = 1e9  # |f| / S beyond which the iterates are running away
MULT_TOL = 1e-9  # multipliers above -MULT_TOL * (1 + max |lambda|) count as non-negative
RANK_TOL = 1e-12  # pivot below which (rows unit length) G is taken as rank deficient
CENTRED = 1e-6  # phase I: squared decrement of a centred point
PH1_LOOSE = 0.25  # phase I: squared decrement of a loosely centred point
PH1_GAP = 1e-10  # phase I: gap nu / tau below which no margin is left
PH1_TAU_STEP = 50.0  # phase I: growth of tau between centrings
T_STEP = 10.0  # growth of the quadratic term's weight along the cold-start path
WARM_T0 = 1e-2  # quadratic weight where the path starts from a moved warm start
WARM_STEPS = 8  # infeasible-start Newton steps allowed to reach G f = g from a warm start
WARM_BUDGET = 40  # Newton steps in all for a warm start before it is given up
NU_END = 1e-4  # weight of the limits' barrier where the cold-start path hands over
PH1_RADIUS = 1e7  # phase I keeps |f| / S below this (barrier): bounded, so it cannot run
# away along a cone's boundary (internal forces growing in the null space) instead of
# lowering s; a feasible point needing forces 1e7 times the load scale is not one to use.
_NONE = np.zeros(0)


@numba.njit(cache=True)
def _nullspace(G, g, Q, f0):
    """Q (n x n, orthonormal: columns rank.. span null(G)) and f0, the least-norm solution of
    G f = g.  Returns the rank, or -1 when G f = g has no solution."""
    m, n = G.shape
    A = np.zeros((n, m))
    gg = np.empty(m)
    for j in range(m):
        s = 0.0
        for i in range(n):
            s += G[j, i] * G[j, i]
        s = math.sqrt(s)
        gg[j] = g[j] / s if s > 0.0 else g[j]
        if s > 0.0:
            for i in range(n):
                A[i, j] = G[j, i] / s
    Q[:, :] = 0.0
    for i in range(n):
        Q[i, i] = 1.0
    v = np.empty(n)
    r = 0
    for c in range(min(n, m)):
        best, jb = -1.0, c
        for j in range(c, m):
            s = 0.0
            for i in range(c, n):
                s += A[i, j] * A[i, j]
            if s > best:
                best, jb = s, j
        if best <= RANK_TOL * RANK_TOL * n:
            break
        if jb != c:
            for i in range(n):
                A[i, c], A[i, jb] = A[i, jb], A[i, c]
            gg[c], gg[jb] = gg[jb], gg[c]
        nrm = math.sqrt(best)
        alpha = -nrm if A[c, c] >= 0.0 else nrm
        vv = 0.0
        for i in range(c, n):
            v[i] = A[i, c]
        v[c] -= alpha
        for i in range(c, n):
            vv += v[i] * v[i]
        if vv > 0.0:
            for j in range(c, m):
                t = 0.0
                for i in range(c, n):
                    t += v[i] * A[i, j]
                t *= 2.0 / vv
                for i in range(c, n):
                    A[i, j] -= t * v[i]
            for i in range(n):
                t = 0.0
                for l in range(c, n):
                    t += Q[i, l] * v[l]
                t *= 2.0 / vv
                for l in range(c, n):
                    Q[i, l] -= t * v[l]
        r += 1
    return _particular(A, gg, Q, f0, r)


@numba.njit(cache=True)
def _particular(R, gg, Q, f0, r):
    """f0 = Q[:, :r] y with R^T y = gg (forward substitution); -1 if the rest is inconsistent."""
    n, m = R.shape
    y = np.zeros(n)
    for i in range(r):
        t = gg[i]
        for l in range(i):
            t -= R[l, i] * y[l]
        y[i] = t / R[i, i]
    ynorm, gmax = 0.0, 0.0
    for i in range(r):
        ynorm += y[i] * y[i]
    for j in range(m):
        gmax = max(gmax, abs(gg[j]))
    ynorm = math.sqrt(ynorm)
    for j in range(r, m):
        t = gg[j]
        for l in range(r):
            t -= R[l, j] * y[l]
        if not abs(t) <= 1e-9 * max(gmax, ynorm):
            return -1
    for i in range(n):
        t = 0.0
        for l in range(r):
            t += Q[i, l] * y[l]
        f0[i] = t
    return r


@numba.njit(cache=True)
def psi(f, d, mu, w2, s):
    """Sum over contacts of ``w2 |f_T|^2 - log((mu f_N + s)^2 - |f_T|^2)``; inf outside."""
    k = f.shape[0] // d
    total = 0.0
    for i in range(k):
        o = i * d
        u = mu * f[o + d - 1] + s
        tt = 0.0
        for a in range(d - 1):
            tt += f[o + a] * f[o + a]
        D = u * u - tt
        if not (u > 0.0 and D > 0.0):
            return np.inf
        total += w2 * tt - math.log(D)
    return total


@numba.njit(cache=True)
def _limit_barrier(Lf, s, b):
    """Phase I: ``-sum log(b + s - Lf) + log(b + s + Lf)``; inf outside."""
    total = 0.0
    for j in range(b.shape[0]):
        e1, e2 = b[j] + s - Lf[j], b[j] + s + Lf[j]
        if not (e1 > 0.0 and e2 > 0.0):
            return np.inf
        total -= math.log(e1) + math.log(e2)
    return total


@numba.njit(cache=True)
def _norm_barrier(f):
    """Phase I: ``-log(R^2 - |f|^2)``; inf outside the ball."""
    D = PH1_RADIUS * PH1_RADIUS - f @ f
    return -math.log(D) if D > 0.0 else np.inf


@numba.njit(cache=True)
def _assemble_norm(f, N, p, H, grad):
    """Add the ball barrier's gradient and Hessian over z (N orthonormal: N^T N = I)."""
    D = PH1_RADIUS * PH1_RADIUS - f @ f
    u = N.T @ f
    for r in range(p):
        grad[r] += 2.0 * u[r] / D
        H[r, r] += 2.0 / D
        for c in range(r, p):
            H[r, c] += 4.0 * u[r] * u[c] / (D * D)


@numba.njit(cache=True)
def _assemble(f, s, q, Bt, d, mu, w2, H, grad, wv, gv, Pt, c3):
    """Gradient and Hessian (upper triangle) over y = (z[, s]) of ``psi(f, d, mu, w2, s)``.

    ``Bt`` is N^T with the normal columns times mu: column block i is the Jacobian of contact
    i's cone point ``x = (f_T, mu f_N + s)``; with ``q = p + 1`` the last variable is the
    axis shift s.  A contact's Hessian in x is ``(2/D) diag(1, .., 1, -1) + 2 w2 (on f_T)
    + (4/D^2) a a^T`` with ``a = (f_T, -u)``, so the reduced Hessian is the weighted Gram
    ``Bt diag(wv) Bt^T`` plus ``Pt diag(c3) Pt^T`` (``Pt`` columns ``J_i^T a_i``)."""
    p, n = Bt.shape
    k = n // d
    hs, gs = 0.0, 0.0
    for i in range(k):
        o = i * d
        u = mu * f[o + d - 1] + s
        tt = 0.0
        for a in range(d - 1):
            tt += f[o + a] * f[o + a]
        iD = 1.0 / (u * u - tt)
        for a in range(d - 1):
            wv[o + a] = 2.0 * (iD + w2)
            gv[o + a] = 2.0 * f[o + a] * (iD + w2)
        wv[o + d - 1] = -2.0 * iD
        gv[o + d - 1] = -2.0 * u * iD
        c3[i] = 4.0 * iD * iD
        for r in range(p):
            t = -u * Bt[r, o + d - 1]
            for a in range(d - 1):
                t += f[o + a] * Bt[r, o + a]
            Pt[r, i] = t
        if q > p:
            Pt[p, i] = -u
            hs -= 2.0 * iD
            gs -= 2.0 * u * iD
    for r in range(p):
        t = 0.0
        for i in range(n):
            t += Bt[r, i] * gv[i]
        grad[r] = t
        for c in range(r, p):
            t = 0.0
            for i in range(n):
                t += Bt[r, i] * wv[i] * Bt[c, i]
            for i in range(k):
                t += Pt[r, i] * c3[i] * Pt[c, i]
            H[r, c] = t
    if q > p:
        grad[p] = gs
        for r in range(p):
            t = 0.0
            for i in range(k):
                t += wv[i * d + d - 1] * Bt[r, i * d + d - 1] + Pt[r, i] * c3[i] * Pt[p, i]
            H[r, p] = t
        t = hs
        for i in range(k):
            t += c3[i] * Pt[p, i] * Pt[p, i]
        H[p, p] = t


@numba.njit(cache=True)
def _assemble_limits(Lf, s, LN, b, nu, q, H, grad):
    """Add ``nu`` times the limit barriers' gradient and Hessian (upper triangle) over
    y = (z[, s]); with ``q = p + 1`` (phase I) the limits are widened by s."""
    p = LN.shape[1]
    for j in range(b.shape[0]):
        for sg in (-1.0, 1.0):
            e = b[j] + s + sg * Lf[j]  # e = b + s + sg L f; de/dz = sg LN_j, de/ds = 1
            ie, ie2 = nu / e, nu / (e * e)
            for r in range(p):
                grad[r] -= sg * LN[j, r] * ie
                for c in range(r, p):
                    H[r, c] += LN[j, r] * LN[j, c] * ie2
                if q > p:
                    H[r, p] += sg * LN[j, r] * ie2
            if q > p:
                grad[p] -= ie
                H[p, p] += ie2


@numba.njit(cache=True)
def _cholesky(A, q):
    """In place lower Cholesky factor of the upper triangle of A[:q, :q]; False if not PD."""
    for j in range(q):
        t = A[j, j]
        for l in range(j):
            t -= A[j, l] * A[j, l]
        if not t > 0.0:
            return False
        djj = math.sqrt(t)
        A[j, j] = djj
        for i in range(j + 1, q):
            t = A[j, i]
            for l in range(j):
                t -= A[i, l] * A[j, l]
            A[i, j] = t / djj
    return True


@numba.njit(cache=True)
def _chol_solve(C, q, rhs, out):
    """out = (C C^T)^-1 rhs with C the lower factor in C[:q, :q]."""
    for i in range(q):
        t = rhs[i]
        for l in range(i):
            t -= C[i, l] * out[l]
        out[i] = t / C[i, i]
    for i in range(q - 1, -1, -1):
        t = out[i]
        for l in range(i + 1, q):
            t -= C[l, i] * out[l]
        out[i] = t / C[i, i]


@numba.njit(cache=True)
def _direction(H, grad, q, A, na, C, dz, lam, Y, h, Sm, rhs, cA):
    """Newton step on the face ``A dz = cA`` (first ``na`` rows of A; ``cA`` empty: 0) with its
    multipliers: ``H dz + A^T lam = -grad``, by the Schur complement ``A H^-1 A^T``.  Returns
    the squared decrement ``-grad . dz``, or -1.0 when a factorisation fails."""
    for r in range(q):
        for c in range(r, q):
            C[r, c] = H[r, c]
    if not _cholesky(C, q):
        return -1.0
    _chol_solve(C, q, grad, h)
    for r in range(q):
        dz[r] = -h[r]
    if na > 0:
        for j in range(na):
            _chol_solve(C, q, A[j], Y[j])
        for i in range(na):
            for j in range(i, na):
                t = 0.0
                for r in range(q):
                    t += A[i, r] * Y[j, r]
                Sm[i, j] = t
            t = 0.0
            for r in range(q):
                t -= A[i, r] * h[r]
            rhs[i] = t - cA[i] if cA.shape[0] > 0 else t
        if not _cholesky(Sm, na):
            return -1.0
        _chol_solve(Sm, na, rhs, lam)
        for j in range(na):
            for r in range(q):
                dz[r] -= Y[j, r] * lam[j]
    dec = 0.0
    for r in range(q):
        dec -= grad[r] * dz[r]
    return max(dec, 0.0)


@numba.njit(cache=True)
def _blocking(f, df, Ln, bn, inW, amax):
    """Largest step <= amax along df keeping ``|Ln f| <= bn`` for the limits outside the
    working set: ``(step, limit, sign)``, limit -1 when none blocks."""
    jb, sb = -1, 0.0
    n = f.shape[0]
    for j in range(bn.shape[0]):
        if inW[j]:
            continue
        v, r = 0.0, 0.0
        for i in range(n):
            v += Ln[j, i] * f[i]
            r += Ln[j, i] * df[i]
        if r > 0.0 and v + amax * r > bn[j]:
            amax, jb, sb = max((bn[j] - v) / r, 0.0), j, 1.0
        elif r < 0.0 and v + amax * r < -bn[j]:
            amax, jb, sb = max((-bn[j] - v) / r, 0.0), j, -1.0
    return amax, jb, sb


@numba.njit(cache=True)
def _limits_value(f, Ln, bn):
    """``-sum log(b - Ln f) + log(b + Ln f)`` (the limits' barrier); inf outside."""
    total = 0.0
    for j in range(bn.shape[0]):
        v = 0.0
        for i in range(f.shape[0]):
            v += Ln[j, i] * f[i]
        e1, e2 = bn[j] - v, bn[j] + v
        if not (e1 > 0.0 and e2 > 0.0):
            return np.inf
        total -= math.log(e1) + math.log(e2)
    return total


@numba.njit(cache=True)
def _value(f, d, mu, w2, Ln, bn, nu):
    """Phase II objective: psi, plus ``nu`` times the limits' barrier when ``nu > 0``."""
    v = psi(f, d, mu, w2, 0.0)
    if nu > 0.0 and v < np.inf:
        v += nu * _limits_value(f, Ln, bn)
    return v


@numba.njit(cache=True)
def _line_search(f, df, alpha, val, dec, d, mu, w2, ft, Ln, bn, nu):
    """Backtracking from ``alpha`` until ``_value(f + a df)`` is finite and, outside the
    quadratic region, Armijo's decrease holds.  Returns ``(a, value)``; a = 0 when nothing
    is accepted."""
    quad = dec < QUAD_REGION
    for _ in range(60):
        for i in range(f.shape[0]):
            ft[i] = f[i] + alpha * df[i]
        v = _value(ft, d, mu, w2, Ln, bn, nu)
        if v < np.inf and (quad or v <= val - ARMIJO * alpha * dec):
            return alpha, v
        alpha *= 0.5
    return 0.0, val


@numba.njit(cache=True)
def _worst_multiplier(lam, na):
    """Index of the most negative multiplier beyond tolerance, or -1 (KKT signs hold)."""
    big = 0.0
    for j in range(na):
        big = max(big, abs(lam[j]))
    jmin, low = -1, -MULT_TOL * (1.0 + big)
    for j in range(na):
        if lam[j] < low:
            jmin, low = j, lam[j]
    return jmin


@numba.njit(cache=True)
def _drop(W, Wsg, inW, na, j):
    inW[W[j]] = False
    for i in range(j, na - 1):
        W[i], Wsg[i] = W[i + 1], Wsg[i + 1]
    return na - 1


@numba.njit(cache=True)
def _phase2(z, f, N, Bt, Ln, LN, bn, face, d, mu, w2, t, max_iter, iters, wk):
    """Active-set Newton from a feasible (z, f) with working set ``face = (W, Wsg, inW, na)``.

    When ``t < 1`` (a cold start) it first follows a path, each stage centred loosely: the
    weight of the quadratic term grows from ``t w2`` to ``w2`` (factor ``T_STEP``; a heavy
    ``w S`` makes damped Newton crawl along a cone's boundary otherwise), with the limits as
    a log barrier of weight 1, whose weight then falls to ``NU_END``.  The active set starts
    from there, close to the optimum, so that no limit it adds needs dropping far from it.
    Returns ``(status, iterations, na)``; on OPTIMAL ``wk[4]`` holds the multipliers."""
    W, Wsg, inW, na = face
    nu = 1.0 if (t < 1.0 and bn.shape[0] > 0) else 0.0
    while t < 1.0 or nu > NU_END:
        face = (W, Wsg, inW, na)
        status, iters, na = _center(
            z, f, N, Bt, Ln, LN, bn, face, d, mu, w2 * t, nu, True, max_iter, iters, wk
        )
        if status != OPTIMAL:
            return status, iters, na
        if t < 1.0:
            t = min(1.0, t * T_STEP)
        else:
            nu *= 0.1
    face = (W, Wsg, inW, na)
    return _center(z, f, N, Bt, Ln, LN, bn, face, d, mu, w2, 0.0, False, max_iter, iters, wk)


@numba.njit(cache=True)
def _center(z, f, N, Bt, Ln, LN, bn, face, d, mu, w2, nu, loose, max_iter, iters, wk):
    """Newton on ``psi(., w2)``, plus with ``nu > 0`` the limits as a barrier of weight nu
    (else the active set): to KKT, or with ``loose`` (a stage of the path) to a loosely
    centred point (squared decrement below 0.25)."""
    H, grad, C, dz, lam, Y, h, Sm, rhs, A, wv, gv, Pt, c3, df, ft = wk
    W, Wsg, inW, na = face
    n, p = N.shape
    val = _value(f, d, mu, w2, Ln, bn, nu)
    Lf = np.zeros(bn.shape[0])
    while iters < max_iter:
        _assemble(f, 0.0, p, Bt, d, mu, w2, H, grad, wv, gv, Pt, c3)
        if nu > 0.0:
            for j in range(bn.shape[0]):
                Lf[j] = Ln[j] @ f
            _assemble_limits(Lf, 0.0, LN, bn, nu, p, H, grad)
        for j in range(na):
            for r in range(p):
                A[j, r] = Wsg[j] * LN[W[j], r]
        dec = _direction(H, grad, p, A, na, C, dz, lam, Y, h, Sm, rhs, _NONE)
        if dec < 0.0:
            return ITERATION_LIMIT, iters, na  # rounding broke a factorisation
        if loose and dec < 0.25:
            return OPTIMAL, iters, na
        for i in range(n):
            t = 0.0
            for r in range(p):
                t += N[i, r] * dz[r]
            df[i] = t
        amax, jb, sb = (1.0, -1, 0.0) if nu > 0.0 else _blocking(f, df, Ln, bn, inW, 1.0)
        alpha, v = (
            (0.0, val)
            if amax == 0.0
            else _line_search(f, df, amax, val, dec, d, mu, w2, ft, Ln, bn, nu)
        )
        iters += 1
        if alpha > 0.0:
            for i in range(n):
                f[i] = ft[i]
            for r in range(p):
                z[r] += alpha * dz[r]
            val = v
        if jb >= 0 and alpha == amax:  # stopped at a limit: it joins the working set
            W[na], Wsg[na], inW[jb] = jb, sb, True
            na += 1
            continue
        # Relative to Psi: near a large optimum (heavy w S) rounding in the gradient keeps
        # the decrement above any absolute floor while the steps no longer move f.
        scale = max(1.0, abs(val))
        if dec <= DEC_TOL * scale or (alpha == 0.0 and dec < QUAD_REGION * scale):
            jmin = _worst_multiplier(lam, na)
            if jmin < 0:
                return OPTIMAL, iters, na
            na = _drop(W, Wsg, inW, na, jmin)
            continue
        if alpha == 0.0:
            return ITERATION_LIMIT, iters, na  # line search stalled away from the optimum
        for i in range(n):
            if abs(f[i]) > RUNAWAY_SCALE:
                return RUNAWAY, iters, na
    return ITERATION_LIMIT, iters, na


@numba.njit(cache=True)
def _ph1_value(f, s, Lf, tau, bn, d, mu):
    return tau * s + psi(f, d, mu, 0.0, s) + _limit_barrier(Lf, s, bn) + _norm_barrier(f)


@numba.njit(cache=True)
def _ph1_margin(f, Lf, bn, d, mu):
    """Smallest s with every cone (axis shifted by s) and limit (widened by s) satisfied."""
    k = f.shape[0] // d
    s = -np.inf
    for i in range(k):
        o = i * d
        tt = 0.0
        for a in range(d - 1):
            tt += f[o + a] * f[o + a]
        s = max(s, math.sqrt(tt) - mu * f[o + d - 1])
    for j in range(bn.shape[0]):
        s = max(s, abs(Lf[j]) - bn[j])
    return s


@numba.njit(cache=True)
def _ph1_fallback(f, Lf, bn, d, mu):
    """Verdict when phase I cannot go on: feasible if f is (its own margin), else a possible
    runaway (a singular phase I Hessian: equal normal forces in the null space of G)."""
    return OPTIMAL if _ph1_margin(f, Lf, bn, d, mu) < 0.0 else RUNAWAY_PHASE1


@numba.njit(cache=True)
def _phase1(z, f, N, Bt, Ln, LN, bn, d, mu, near, max_iter, iters, wk):
    """Barrier method on ``min s``: a strictly feasible (z, f), or the verdict; the first
    s < 0 is accepted (phase II's path centres it).  ``near`` (a warm start just outside): a
    small initial s and a heavy tau, so the point found stays near the warm start.  Returns
    ``(status, iterations)`` with OPTIMAL meaning "feasible point found"."""
    H, grad, C, dz, lam, Y, h, Sm, rhs, A, wv, gv, Pt, c3, df, ft = wk
    n, p = N.shape
    q, nl = p + 1, bn.shape[0]
    Lf, dLf, Lft = Ln @ f, np.zeros(nl), np.zeros(nl)
    s = _ph1_margin(f, Lf, bn, d, mu)
    nu = 2.0 * (n // d + nl) + 1.0  # + 1: the ball
    if near:
        s += max(abs(s), 1e-3)
        tau = nu / max(abs(s), 1e-3)
    else:
        s += abs(s) + 0.5
        tau = nu / (abs(s) + 1.0)
    val = _ph1_value(f, s, Lf, tau, bn, d, mu)
    while iters < max_iter:
        _assemble(f, s, q, Bt, d, mu, 0.0, H, grad, wv, gv, Pt, c3)
        _assemble_limits(Lf, s, LN, bn, 1.0, q, H, grad)
        _assemble_norm(f, N, p, H, grad)
        grad[p] += tau
        dec = _direction(H, grad, q, A, 0, C, dz, lam, Y, h, Sm, rhs, _NONE)
        if dec < 0.0:  # rounding broke the factorisation: a feasible point will do
            return _ph1_fallback(f, Lf, bn, d, mu), iters
        # Centred: certify, or tighten; tightened already when loosely centred if no
        # certificate is in sight (only a centred point certifies).
        certify = s - 2.0 * nu / tau > 0.0 or nu / tau < PH1_GAP
        if dec < CENTRED or (dec < PH1_LOOSE and s >= 0.0 and not certify):
            if s < 0.0:
                return OPTIMAL, iters
            if certify:
                return INFEASIBLE, iters
            tau *= PH1_TAU_STEP
            val = _ph1_value(f, s, Lf, tau, bn, d, mu)
            continue
        for i in range(n):
            t = 0.0
            for r in range(p):
                t += N[i, r] * dz[r]
            df[i] = t
        for j in range(nl):
            t = 0.0
            for r in range(p):
                t += LN[j, r] * dz[r]
            dLf[j] = t
        alpha, v = 1.0, np.inf
        for _ in range(60):
            for i in range(n):
                ft[i] = f[i] + alpha * df[i]
            for j in range(nl):
                Lft[j] = Lf[j] + alpha * dLf[j]
            v = _ph1_value(ft, s + alpha * dz[p], Lft, tau, bn, d, mu)
            if v <= val - ARMIJO * alpha * dec:
                break
            alpha *= 0.5
        iters += 1
        if not v < val:  # the line search failed: a feasible point will do
            return _ph1_fallback(f, Lf, bn, d, mu), iters
        f[:], Lf[:], val = ft, Lft, v
        s += alpha * dz[p]
        for r in range(p):
            z[r] += alpha * dz[r]
        if s < 0.0:
            return OPTIMAL, iters
        if abs(s) > RUNAWAY_SCALE or np.max(np.abs(f)) > RUNAWAY_SCALE:
            return RUNAWAY_PHASE1, iters
    return ITERATION_LIMIT, iters


@numba.njit(cache=True)
def _admissible(f, Ln, bn, d, mu):
    """Strictly inside every cone and within every limit (to rounding)."""
    if not psi(f, d, mu, 0.0, 0.0) < np.inf:
        return False
    n = f.shape[0]
    for j in range(bn.shape[0]):
        v = 0.0
        for i in range(n):
            v += Ln[j, i] * f[i]
        if abs(v) > bn[j] * (1.0 + 1e-12):
            return False
    return True


@numba.njit(cache=True)
def _set_point(z, f, f0, N, target):
    """z = N^T (target - f0), f = f0 + N z: the projection of target on G f = g."""
    n, p = N.shape
    for r in range(p):
        t = 0.0
        for i in range(n):
            t += N[i, r] * (target[i] - f0[i])
        z[r] = t
    for i in range(n):
        t = f0[i]
        for r in range(p):
            t += N[i, r] * z[r]
        f[i] = t


@numba.njit(cache=True)
def _guess_face(z, f, N, Ln, LN, bn, W, Wsg, inW, wk):
    """Limits the warm start touches join the working set (independent rows only); (z, f)
    moves the least distance onto them.  Returns the working set's size."""
    dz, lam, Sm, rhs, A = wk[3], wk[4], wk[7], wk[8], wk[9]
    n, p = N.shape
    na = 0
    for j in range(bn.shape[0]):
        v = 0.0
        for i in range(n):
            v += Ln[j, i] * f[i]
        if abs(v) < bn[j] * (1.0 - 1e-6) or na == p:
            continue
        sg = 1.0 if v > 0.0 else -1.0
        for r in range(p):
            A[na, r] = sg * LN[j, r]
        for i in range(na + 1):  # Gram matrix A A^T, upper triangle
            for l in range(i, na + 1):
                t = 0.0
                for r in range(p):
                    t += A[i, r] * A[l, r]
                Sm[i, l] = t
        if not _cholesky(Sm, na + 1) or Sm[na, na] < 1e-6 * math.sqrt(abs(A[na] @ A[na])):
            continue  # dependent on the rows already in
        W[na], Wsg[na], inW[j] = j, sg, True
        rhs[na] = sg * bn[j] - v
        na += 1
    if na == 0:
        return 0
    for i in range(na):
        for l in range(i, na):
            t = 0.0
            for r in range(p):
                t += A[i, r] * A[l, r]
            Sm[i, l] = t
    _cholesky(Sm, na)
    _chol_solve(Sm, na, rhs, lam)
    for r in range(p):
        t = 0.0
        for j in range(na):
            t += A[j, r] * lam[j]
        z[r] += t
        dz[r] = t
    for i in range(n):
        t = 0.0
        for r in range(p):
            t += N[i, r] * dz[r]
        f[i] += t
    return na


@numba.njit(cache=True)
def _start(z, f, f0, N, Ln, LN, bn, ws, d, mu, face, wk):
    """A feasible start: the warm start (on the limits it touches, then plain), else the
    least-norm solution or "every normal force 1" (projected), or the warm start moved a
    little towards one of them.  Returns (found, na, near): ``near`` when the start is the
    (projected) warm start itself; when nothing is found (z, f) is the last try, the projected
    warm start if there is one (then ``near``: phase I should stay close to it).  A warm start
    that had to be moved is not trusted to be near the optimum in Psi (a heavy ``w S`` makes
    small moves costly): the caller follows the cold-start path from it."""
    W, Wsg, inW = face
    n, p = N.shape
    warm = ws.shape[0] == n and np.all(np.isfinite(ws))
    zw, fw = np.zeros(p), np.zeros(n)
    if warm:
        _set_point(z, f, f0, N, ws)
        na = _guess_face(z, f, N, Ln, LN, bn, W, Wsg, inW, wk)
        if _admissible(f, Ln, bn, d, mu):
            return True, na, True
        inW[:] = False
        _set_point(zw, fw, f0, N, ws)
        if _admissible(fw, Ln, bn, d, mu):
            z[:], f[:] = zw, fw
            return True, 0, True
    z[:] = 0.0
    f[:] = f0
    found = _admissible(f, Ln, bn, d, mu)
    if not found:
        target = np.zeros(n)
        for i in range(d - 1, n, d):
            target[i] = 1.0
        _set_point(z, f, f0, N, target)
        found = _admissible(f, Ln, bn, d, mu)
    if found and warm:  # interior point found: the warm start pulled towards it (convexity)
        for theta in (1e-3, 1e-2, 0.1):
            ft = (1.0 - theta) * fw + theta * f
            if _admissible(ft, Ln, bn, d, mu):
                z[:] = (1.0 - theta) * zw + theta * z
                f[:] = ft
                return True, 0, False
    if not found and warm:  # phase I from the warm start, kept close to it
        z[:], f[:] = zw, fw
        return False, 0, True
    return found, 0, False


@numba.njit(cache=True)
def _add_hess_times(f, v, Bt, d, mu, wv, Pt, c3, out):
    """out += N^T H v, H the Hessian of psi in f at the point ``_assemble`` last saw (its
    ``wv``, ``Pt``, ``c3``): ``Bt diag(wv) x + Pt diag(c3) (a_i . x_i)``, x = v, normals * mu."""
    p, n = Bt.shape
    for i in range(n // d):
        o = i * d
        u = mu * f[o + d - 1]
        t = -u * mu * v[o + d - 1]
        for a in range(d - 1):
            t += f[o + a] * v[o + a]
        t *= c3[i]
        for r in range(p):
            out[r] += Pt[r, i] * t
    for j in range(n):
        x = wv[j] * (mu * v[j] if j % d == d - 1 else v[j])
        for r in range(p):
            out[r] += Bt[r, j] * x


@numba.njit(cache=True)
def _infeasible_newton(z, f, delta, N, Bt, Ln, LN, bn, face, d, mu, w2, iters, wk):
    """Infeasible-start Newton (Boyd & Vandenberghe 10.3) from f inside the cones and limits
    but off ``G f = g`` by ``-delta`` (a row-space vector): step ``df = delta + N dz``, dz the
    reduced Newton step with the gradient shifted by ``N^T H delta`` and the working set's
    limits reached exactly; backtracking keeps f inside the cones, a limit that blocks joins
    the working set, and the residual shrinks by (1 - alpha).  Returns ``(feasible, iters,
    na)``: feasible once a full step is taken."""
    H, grad, C, dz, lam, Y, h, Sm, rhs, A, wv, gv, Pt, c3, df, ft = wk
    W, Wsg, inW, na = face
    n, p = N.shape
    cA = np.zeros(max(bn.shape[0], 1))
    for _ in range(WARM_STEPS):
        _assemble(f, 0.0, p, Bt, d, mu, w2, H, grad, wv, gv, Pt, c3)
        _add_hess_times(f, delta, Bt, d, mu, wv, Pt, c3, grad)
        for j in range(na):
            for r in range(p):
                A[j, r] = Wsg[j] * LN[W[j], r]
            cA[j] = bn[W[j]] - Wsg[j] * (Ln[W[j]] @ f + Ln[W[j]] @ delta)
        if _direction(H, grad, p, A, na, C, dz, lam, Y, h, Sm, rhs, cA[:na]) < 0.0:
            return False, iters, na
        df[:] = N @ dz[:p] + delta
        amax, jb, sb = _blocking(f, df, Ln, bn, inW, 1.0)
        alpha = amax
        for _ in range(40):
            ft[:] = f + alpha * df
            if psi(ft, d, mu, 0.0, 0.0) < np.inf:
                break
            alpha *= 0.5
        iters += 1
        if not psi(ft, d, mu, 0.0, 0.0) < np.inf or (alpha == 0.0 and jb < 0):
            return False, iters, na
        f[:] = ft
        z[:p] += alpha * dz[:p]
        delta *= 1.0 - alpha
        if jb >= 0 and alpha == amax:
            W[na], Wsg[na], inW[jb] = jb, sb, True
            na += 1
        if alpha == 1.0:
            return True, iters, na
    return False, iters, na


@numba.njit(cache=True)
def _warm(z, f, f0, N, Bt, Ln, LN, bn, face, ws, d, mu, w2, max_iter, wk):
    """From a warm start inside the cones and limits: infeasible-start Newton onto G f = g,
    then Newton with the active set at the final weight (at most ``WARM_BUDGET`` steps in
    all).  Returns ``(status, iters, na)``: NOT_USED when the warm start is outside, and
    ITERATION_LIMIT below ``max_iter`` when it failed (the caller starts again without it)."""
    W, Wsg, inW = face
    n, p = N.shape
    if not _admissible(ws, Ln, bn, d, mu):
        return NOT_USED, 0, 0
    delta = np.empty(n)
    _set_point(z, delta, f0, N, ws)
    zt, ft = z.copy(), ws.copy()
    na = _guess_face(zt, ft, N, Ln, LN, bn, W, Wsg, inW, wk)  # which limits, not the move
    delta -= ws
    f[:] = ws
    ok, iters, na = _infeasible_newton(
        z, f, delta, N, Bt, Ln, LN, bn, (W, Wsg, inW, na), d, mu, w2, 0, wk
    )
    f[:] = f0 + N @ z  # on G f = g: the rounding the steps left is removed
    if not (ok and _admissible(f, Ln, bn, d, mu)):
        return ITERATION_LIMIT, iters, 0
    budget = min(max_iter, WARM_BUDGET)
    face = (W, Wsg, inW, na)
    return _center(z, f, N, Bt, Ln, LN, bn, face, d, mu, w2, 0.0, False, budget, iters, wk)


@numba.njit(cache=True)
def _work(n, p, nl, d):
    q = p + 1
    return (
        np.zeros((q, q)),  # H
        np.zeros(q),  # grad
        np.zeros((q, q)),  # C
        np.zeros(q),  # dz
        np.zeros(max(nl, 1)),  # lam
        np.zeros((max(nl, 1), q)),  # Y
        np.zeros(q),  # h
        np.zeros((max(nl, 1), max(nl, 1))),  # Sm
        np.zeros(max(nl, 1)),  # rhs
        np.zeros((max(nl, 1), q)),  # A
        np.zeros(n),  # wv
        np.zeros(n),  # gv
        np.zeros((q, n // d)),  # Pt
        np.zeros(n // d),  # c3
        np.zeros(n),  # df
        np.zeros(n),  # ft
    )


@numba.njit(cache=True)
def solve(G, g, mu, w, d, ws, L, b, max_iter, f_out, lam_out, info):
    """Minimise Psi s.t. ``G f = g``, ``|L f| <= b`` (see the module docstring).

    ``ws`` is the warm start (length n) or empty; ``L`` is nl x n (nl may be 0), ``b > 0``.
    Writes ``f_out`` (n), ``lam_out`` (nl: signed multipliers, ``grad Psi + L^T lam`` in the
    row space of G), ``info = (iterations, Psi)``; returns the status code."""
    m, n = G.shape
    nl = L.shape[0]
    f_out[:] = 0.0
    lam_out[:] = 0.0
    info[0], info[1] = 0.0, np.inf
    Q, f0 = np.empty((n, n)), np.empty(n)
    r = _nullspace(G, g, Q, f0)
    if r < 0 or not mu > 0.0:
        return INFEASIBLE
    p = n - r
    S = math.sqrt(f0 @ f0 / (n // d))
    S = S if S > 0.0 else 1.0
    f0 /= S
    Ln, bn, lnorm = np.zeros((nl, n)), np.zeros(nl), np.ones(nl)
    for j in range(nl):
        lnorm[j] = math.sqrt(L[j] @ L[j])
        if lnorm[j] > 0.0:
            Ln[j] = L[j] / lnorm[j]
            bn[j] = b[j] / (lnorm[j] * S)
        else:
            lnorm[j], bn[j] = 1.0, np.inf
    N = np.ascontiguousarray(Q[:, r:])
    Bt = np.ascontiguousarray(N.T)
    Bt[:, d - 1 :: d] *= mu
    LN = Ln @ N
    wk = _work(n, p, nl, d)
    z, f = np.zeros(p), np.empty(n)
    W, Wsg, inW = np.zeros(nl, np.int64), np.zeros(nl), np.zeros(nl, np.bool_)
    w2 = (w * S) ** 2
    iters = 0
    if ws.shape[0] == n and np.all(np.isfinite(ws)):
        status, iters, na = _warm(
            z, f, f0, N, Bt, Ln, LN, bn, (W, Wsg, inW), ws / S, d, mu, w2, max_iter, wk
        )
        if status != NOT_USED and (status != ITERATION_LIMIT or iters >= max_iter):
            return _finish(
                status, f, S, W, Wsg, wk[4], lnorm, na, iters, d, mu, w, f_out, lam_out, info
            )
        inW[:] = False
        if status != NOT_USED:  # inside the cones and limits, yet it failed: a cold start
            ws = np.empty(0)
    ok, na, near = _start(z, f, f0, N, Ln, LN, bn, ws / S, d, mu, (W, Wsg, inW), wk)
    moved = ws.shape[0] == n and not (near and ok)
    if not ok:
        status, iters = _phase1(z, f, N, Bt, Ln, LN, bn, d, mu, near, max_iter, iters, wk)
        if status != OPTIMAL:
            info[0] = iters
            return status
    t = min(1.0, 1.0 / max(w2, 1e-300))  # the cold-start path ...
    if moved:  # ... shortened from a warm start that had to be moved
        t = max(t, WARM_T0)
    t = 1.0 if near and ok else t
    status, iters, na = _phase2(
        z, f, N, Bt, Ln, LN, bn, (W, Wsg, inW, na), d, mu, w2, t, max_iter, iters, wk
    )
    return _finish(status, f, S, W, Wsg, wk[4], lnorm, na, iters, d, mu, w, f_out, lam_out, info)


@numba.njit(cache=True)
def _finish(status, f, S, W, Wsg, lam, lnorm, na, iters, d, mu, w, f_out, lam_out, info):
    """Write the answer in the caller's units; returns the status."""
    info[0] = iters
    if status == OPTIMAL:
        for i in range(f.shape[0]):
            f_out[i] = S * f[i]
        for j in range(na):
            lam_out[W[j]] = Wsg[j] * lam[j] / (S * lnorm[W[j]])
        info[1] = psi(f_out, d, mu, w * w, 0.0)
    return status
