"""Dedicated solver for the optimal contact-force distribution (public API: ``forces.py``).

Why a hand-written solver: the control loop solves one small problem per tick, and a general
conic solver behind a modelling layer spends milliseconds on set-up.  Here:

* the equalities ``G f = g`` are eliminated once per call with one LAPACK SVD,
  ``f = f0 + N z`` (``N`` an orthonormal null-space basis);
* every term of Psi is a second-order-cone barrier ``-log(x_d^2 - |x_1..d-1|^2)`` of an
  affine function of ``z`` (friction cone: ``x = (f_T, mu f_N)``; torque disc:
  ``x = (f_T, f_t_max)``, up to a constant), plus the quadratic ``w^2 |f_T|^2``.  Psi is
  self-concordant, so the damped Newton step ``1/(1 + lambda)`` stays inside the cones and
  converges without a line search, in few steps from a warm start;
* a strictly feasible start is the warm start projected on ``G f = g`` when it lies inside the
  cones, otherwise the result of a phase I barrier method on ``min s`` over the same cones with
  their axis shifted by ``s``.  A near-centred point with ``s - 2 nu / kappa > 0`` (``nu`` the
  barrier parameter) certifies infeasibility; so does a gap ``nu / kappa`` below the margin.

A barrier's Hessian is ``A^T (-2 J / D) A + rho rho^T`` with ``rho = 2 A^T J x / D`` and
``J = diag(-1, .., -1, 1)``, so the reduced Newton system costs ``O(d q^2)`` per cone.  For
small reduced dimensions ``q`` (all planar problems) NumPy's per-call overhead would dominate,
so the loop over contacts is generated once per shape as straight-line Python (``_kernel``);
larger problems use the same formulas vectorised in NumPy (``_NumpyCones``).

Layout of ``f``: contact-major, ``d`` numbers per contact, the tangential component(s) first
and the normal component last (planar ``d = 2``, spatial ``d = 3``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
from scipy.linalg import lapack

_MAX_NEWTON = 80  # phase II steps (warm: 1-4, cold: 5-15); more means Psi unbounded below
_MAX_PHASE1 = 300  # phase I steps over all barrier weights
_DECREMENT_TOL = 1e-15  # lambda^2 below which a point is optimal; Psi - Psi* ~ lambda^2 / 2
_FULL_STEP_TOL = 1e-8  # lambda^2 below which one full step reaches Psi* to ~1e-16
_FEAS_MARGIN = 1e-9  # cone margin, relative to the force scale, that counts as feasible
_PY_MAX_Q = 10  # largest reduced dimension solved with the generated Python kernel


def inside(F: np.ndarray, mu: float, c2: np.ndarray | None) -> bool:
    """True when every contact of ``F`` (k x d) is strictly inside its cone (and disc)."""
    T = F[:, :-1]
    tt = np.einsum("ij,ij->i", T, T)
    if not np.all(mu * F[:, -1] > np.sqrt(tt)):
        return False
    return c2 is None or bool(np.all(tt < c2))


@functools.lru_cache(maxsize=64)
def _kernel(d: int, q: int, disc: bool) -> Callable:
    """Straight-line Python for one Newton step of ``sum barriers + y^T Q y / 2 + lin^T y``.

    ``newton(rows, y, Q, lin)`` returns ``(step, lambda^2)``; ``None`` when a barrier is not
    strictly satisfied at ``y``; ``False`` when rounding made the Newton matrix indefinite.
    A row is ``a_0..a_{d-1}, [c,] A[0, 0..q-1], .., A[d-1, 0..q-1]``: the cone point is
    ``x = a + A y`` with barrier ``-log(x_d^2 - |x_T|^2)``; with ``disc`` the row also carries
    a constant ``c`` and the barrier ``-log(c^2 - |x_T|^2)`` on the same ``x_T`` (the torque
    limit of the same contact, sharing the work).  ``Q`` is a lower triangle, row-major.
    """
    ys = [f"y{i}" for i in range(q)]
    rows = [[f"r{a}_{i}" for i in range(q)] for a in range(d)]
    tri = [(i, j) for i in range(q) for j in range(i + 1)]
    hs = [f"h{i}_{j}" for i, j in tri]
    head = [f"a{a}" for a in range(d)] + (["cc"] if disc else []) + sum(rows, [])
    L = [
        "def newton(rows, y, Q, lin):",
        f"    {', '.join(ys)}, = y",
        f"    {', '.join(hs)}, = Q",
        f"    {', '.join(f'g{i}' for i in range(q))}, = lin",
    ]
    for i in range(q):  # gradient of the quadratic: lin + Q y
        L.append(f"    g{i} += " + " + ".join(f"h{max(i, j)}_{min(i, j)}*y{j}" for j in range(q)))
    L.append(f"    for {', '.join(head)} in rows:")
    for a in range(d):
        terms = " + ".join(f"{r}*{y}" for r, y in zip(rows[a], ys, strict=True))
        L.append(f"        x{a} = a{a} + {terms}")
    u = f"x{d - 1}"
    tt = " + ".join(f"x{a}*x{a}" for a in range(d - 1))
    L += [
        f"        tt = {tt}",
        f"        D = {u}*{u} - tt",
        f"        if {u} <= 0.0 or D <= 0.0:",
        "            return None",
        "        iD = 2.0 / D",
    ]
    L += [f"        al{a} = -x{a}*iD" for a in range(d - 1)] + [f"        al{d - 1} = {u}*iD"]
    if disc:
        L += [
            "        E = cc*cc - tt",
            "        if E <= 0.0:",
            "            return None",
            "        iE = 2.0 / E",
            "        iDE = iD + iE",
        ]
        L += [f"        be{a} = -x{a}*iE" for a in range(d - 1)]
    for i in range(q):
        L.append(f"        p{i} = " + " + ".join(f"al{a}*{rows[a][i]}" for a in range(d)))
        if disc:
            L.append(f"        o{i} = " + " + ".join(f"be{a}*{rows[a][i]}" for a in range(d - 1)))
            L.append(f"        g{i} -= p{i} + o{i}")
        else:
            L.append(f"        g{i} -= p{i}")
    iT = "iDE" if disc else "iD"
    for i, j in tri:
        diag = " + ".join(f"{rows[a][i]}*{rows[a][j]}" for a in range(d - 1))
        extra = f" + o{i}*o{j}" if disc else ""
        L.append(
            f"        h{i}_{j} += p{i}*p{j}{extra} + {iT}*({diag})"
            f" - iD*{rows[d - 1][i]}*{rows[d - 1][j]}"
        )
    # Cholesky H = L L^T, then v = L^-1 g, step = -L^-T v, lambda^2 = |v|^2.
    for i in range(q):
        for j in range(i + 1):
            acc = f"h{i}_{j}" + "".join(f" - l{i}_{m}*l{j}_{m}" for m in range(j))
            if i == j:
                L += [
                    f"    t = {acc}",
                    "    if not t > 0.0:",
                    "        return False",
                    f"    l{i}_{i} = sqrt(t)",
                ]
            else:
                L.append(f"    l{i}_{j} = ({acc}) / l{j}_{j}")
    for i in range(q):
        L.append(
            f"    v{i} = (g{i}" + "".join(f" - l{i}_{m}*v{m}" for m in range(i)) + f") / l{i}_{i}"
        )
    for i in reversed(range(q)):
        L.append(
            f"    s{i} = (v{i}"
            + "".join(f" - l{m}_{i}*s{m}" for m in range(i + 1, q))
            + f") / l{i}_{i}"
        )
    L.append(
        f"    return [{', '.join(f'-s{i}' for i in range(q))}], "
        + " + ".join(f"v{i}*v{i}" for i in range(q))
    )
    namespace: dict = {"sqrt": math.sqrt}
    exec(compile("\n".join(L), f"<forces_fast kernel d={d} q={q} disc={disc}>", "exec"), namespace)
    return namespace["newton"]


class _NumpyCones:
    """The barrier sum and quadratic of ``_kernel`` (separate cones, no ``disc``), in NumPy."""

    def __init__(self, cones: np.ndarray, d: int, Q: np.ndarray, lin: np.ndarray) -> None:
        q = lin.shape[0]
        self.a = cones[:, :d]
        self.A = cones[:, d:].reshape(-1, d, q)
        self.Af = self.A.reshape(-1, q)
        self.sign = np.ones(d)
        self.sign[:-1] = -1.0
        self.Q, self.lin = Q, lin

    def newton(self, y: list[float]) -> tuple[list[float], float] | None:
        yv = np.asarray(y)
        X = self.a + self.A @ yv
        u = X[:, -1]
        D = u * u - np.einsum("ij,ij->i", X[:, :-1], X[:, :-1])
        if not (np.all(u > 0.0) and np.all(D > 0.0)):
            return None
        iD = 2.0 / D
        alpha = (X * self.sign) * iD[:, None]
        M = alpha[:, :, None] * alpha[:, None, :]  # per cone: -iD J + alpha alpha^T
        idx = np.arange(X.shape[1])
        M[:, idx, idx] -= self.sign * iD[:, None]
        H = self.Af.T @ (M @ self.A).reshape(-1, yv.size) + self.Q
        g = self.lin + self.Q @ yv - alpha.ravel() @ self.Af
        try:
            s = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            s = -np.linalg.lstsq(H, g, rcond=None)[0]
        return s.tolist(), float(max(-g @ s, 0.0))


class _Barrier:
    """Newton steps for the barrier sum plus quadratic; Python kernel or NumPy by size."""

    def __init__(
        self,
        F0: np.ndarray,
        Nk: np.ndarray,
        mu: float,
        c: np.ndarray | None,
        Q: np.ndarray,
        lin: np.ndarray,
        shift: bool,
    ) -> None:
        """Cones over ``y = z`` (``shift=False``) or ``y = (z, s)`` with every axis ``+ s``."""
        k, d, p = Nk.shape
        q = p + 1 if shift else p
        self.args = (F0, Nk, mu, c, shift)
        self.d, self.Qm, self.linv = d, Q, lin
        self.py = q <= _PY_MAX_Q
        self.impl: _NumpyCones | None = None
        if not self.py:
            self.impl = _NumpyCones(self._cones(), d, Q, lin)
            return
        if c is not None and not shift:  # friction cone and torque disc share a row
            rows = np.empty((k, d + 1 + d * q))
            rows[:, :d] = F0
            rows[:, d - 1] *= mu
            rows[:, d] = c
            A = rows[:, d + 1 :].reshape(k, d, q)
            A[:] = Nk
            A[:, -1, :] *= mu
            self.rows = rows.tolist()
            self.kernel = _kernel(d, q, True)
        else:
            self.rows = self._cones().tolist()
            self.kernel = _kernel(d, q, False)
        Ql = Q.tolist()
        self.Q = [Ql[i][j] for i in range(q) for j in range(i + 1)]
        self.lin = lin.tolist()

    @classmethod
    def from_rows(
        cls, rows: list[list[float]], d: int, p: int, disc: bool, Q: list[float], lin: list[float]
    ) -> _Barrier:
        """Phase II barrier straight from the kernel rows made by ``_setup``."""
        self = cls.__new__(cls)
        self.py, self.impl, self.d = True, None, d
        self.rows, self.Q, self.lin = rows, Q, lin
        self.kernel = _kernel(d, p, disc)
        self.args = None
        return self

    def _cones(self) -> np.ndarray:
        """Rows ``a, A`` of every friction cone, then of every torque disc (its own cone)."""
        F0, Nk, mu, c, shift = self.args
        k, d, p = Nk.shape
        q = p + 1 if shift else p
        cones = np.zeros((k if c is None else 2 * k, d + d * q))
        cones[:k, :d] = F0
        cones[:k, d - 1] *= mu
        A = cones[:k, d:].reshape(k, d, q)
        A[:, :, :p] = Nk
        A[:, -1, :p] *= mu
        if shift:
            A[:, -1, p] = 1.0
        if c is not None:  # (x_T, c [+ s])
            cones[k:, : d - 1] = F0[:, :-1]
            cones[k:, d - 1] = c
            Al = cones[k:, d:].reshape(k, d, q)
            Al[:, :-1, :p] = Nk[:, :-1, :]
            if shift:
                Al[:, -1, p] = 1.0
        return cones

    def _numpy(self) -> _NumpyCones:
        if self.args is not None:
            return _NumpyCones(self._cones(), self.d, self.Qm, self.linv)
        # From kernel rows: split a shared row into its friction cone and torque disc.
        d = self.d
        R = np.array(self.rows)
        q = len(self.lin)
        Qm = np.zeros((q, q))
        Qm[np.tril_indices(q)] = self.Q
        Qm = Qm + np.tril(Qm, -1).T
        if R.shape[1] == d + d * q:
            return _NumpyCones(R, d, Qm, np.array(self.lin))
        fr = np.hstack([R[:, :d], R[:, d + 1 :]])
        disc = fr.copy()
        disc[:, d - 1] = R[:, d]
        disc[:, d + (d - 1) * q :] = 0.0
        return _NumpyCones(np.vstack([fr, disc]), d, Qm, np.array(self.lin))

    def newton(self, y: list[float]) -> tuple[list[float], float] | None:
        """Newton step and squared decrement at ``y``; None when ``y`` is outside a cone."""
        if self.py:
            res = self.kernel(self.rows, y, self.Q, self.lin)
            if res is not False:
                return res
            # Rounding made the generated Cholesky fail: same system in NumPy (lstsq).
            if self.impl is None:
                self.impl = self._numpy()
        return self.impl.newton(y)


def _damped_newton(
    C: _Barrier,
    y: list[float],
    max_steps: int,
    stop: Callable[[list[float], float], bool] | None = None,
    first: tuple[list[float], float] | None = None,
) -> tuple[list[float], int, bool]:
    """Damped Newton from a point inside the cones until lambda^2 < tol (or ``stop``).

    Returns ``(y, steps, converged)``; ``converged`` is False only when ``max_steps`` ran out
    (Psi unbounded below).  A step that rounding keeps from staying inside the cones ends
    the descent where it is: that point is feasible and as good as double precision gets.
    Once ``lambda^2 < 1e-8`` the full step is taken and the loop ends: in the quadratic
    region the next decrement is ``<= lambda^2 / (1 - lambda)^2``, so Psi is then exact to
    ~1e-16 (forces to ~1e-8 of their size) and a further evaluation would only confirm it.
    """
    res = first if first is not None else C.newton(y)
    if res is None:
        return y, 0, False
    for it in range(1, max_steps + 1):
        step, lam2 = res
        if lam2 < _FULL_STEP_TOL and stop is None:
            if lam2 >= _DECREMENT_TOL:
                y = [yi + si for yi, si in zip(y, step, strict=True)]
            return y, it, True
        lam = math.sqrt(lam2)
        t = 1.0 if lam < 0.25 else 1.0 / (1.0 + lam)
        while True:
            ynew = [yi + t * si for yi, si in zip(y, step, strict=True)]
            res = C.newton(ynew)
            if res is not None:
                break
            t *= 0.5  # only rounding at a cone boundary gets here
            if t < 1e-12:
                return y, it, True
        y = ynew
        if stop is not None and stop(y, lam):
            return y, it, True
    return y, max_steps, False


def _nullspace(G: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Least-norm solution f0, orthonormal null-space basis N (n x p), and whether
    ``G f = g`` is solvable (checked only when G is row-rank deficient)."""
    m, n = G.shape
    u, s, vt, info = lapack.dgesdd(G, compute_uv=1, full_matrices=1)
    if info != 0:
        u, s, vt = np.linalg.svd(G, full_matrices=True)
    sl = s.tolist()
    smax = sl[0] if sl else 0.0
    rank = sum(1 for x in sl if x > smax * max(m, n) * 1e-13)
    f0 = ((g @ u[:, :rank]) / s[:rank]) @ vt[:rank]
    ok = True
    if rank < m:  # rank-deficient rows: g must lie in the range of G
        resid = float(np.linalg.norm(G @ f0 - g))
        ok = resid <= 1e-9 * (float(np.linalg.norm(g)) + smax * float(np.linalg.norm(f0)))
    return f0, vt[rank:].T, ok


def _phase1(
    F0: np.ndarray, Nk: np.ndarray, z: np.ndarray, mu: float, c: np.ndarray | None
) -> tuple[list[float] | None, int]:
    """A strictly feasible z (cone margin > ``_FEAS_MARGIN * scale``) or None if infeasible."""
    k, d, p = Nk.shape
    scale = float(np.linalg.norm(F0)) / math.sqrt(k) or 1.0
    margin = _FEAS_MARGIN * scale
    F = F0 + Nk @ z
    tn = np.sqrt(np.einsum("ij,ij->i", F[:, :-1], F[:, :-1]))
    s = float(np.max(tn - mu * F[:, -1]))
    if c is not None:
        s = max(s, float(np.max(tn - c)))
    if s < -margin:
        return z.tolist(), 0
    s += abs(s) + 0.5 * scale
    nu = 2.0 * k * (1 if c is None else 2)
    kappa = nu / (abs(s) + scale)
    y = [*z.tolist(), s]
    Q = np.zeros((p + 1, p + 1))
    iters = 0
    while iters < _MAX_PHASE1:
        lin = np.zeros(p + 1)
        lin[p] = kappa
        C = _Barrier(F0, Nk, mu, c, Q, lin, shift=True)
        y, it, _ = _damped_newton(
            C, y, _MAX_PHASE1 - iters, stop=lambda y, lam: y[-1] < -margin or lam < 0.1
        )
        iters += it
        if y[-1] < -margin:
            return y[:p], iters
        if y[-1] - 2.0 * nu / kappa > 0.0 or nu / kappa < margin:
            return None, iters
        kappa *= 10.0
    return None, iters


@functools.lru_cache(maxsize=64)
def _setup(m: int, n: int, d: int, rank: int, limits: bool, warm: bool) -> Callable:
    """Straight-line Python turning the SVD of G into the data of the Newton kernel.

    ``setup(u, s, vt, g, mu, wq, c, ws)`` (lists; ``wq = 2 w^2``) returns ``f0`` (least-norm
    solution), the kernel rows, ``Q``, ``lin`` (quadratic ``w^2 |f_T|^2`` over ``z``: Hessian
    ``2 w^2 N_T^T N_T``, linear part ``2 w^2 N_T^T f0_T``) and ``z`` (warm start projected,
    ``N = vt[rank:]^T``).  ``finish(f0, vt, y)`` returns ``f0 + N y``.  All names in the
    generated code are distinct per role (``u``, ``v``, ``s``, ``g``, ``k``, ``f``, ``ws``).
    """
    p, k = n - rank, n // d
    U = [[f"u{i}_{j}" for j in range(m)] for i in range(m)]
    V = [[f"v{i}_{j}" for j in range(n)] for i in range(n)]
    Nn = [[V[rank + j][i] for j in range(p)] for i in range(n)]  # N[i][j]
    tan = [i for i in range(n) if i % d != d - 1]
    L = [
        "def setup(u, s, vt, g, mu, wq, c, ws):",
        "    " + ", ".join(f"({', '.join(r)},)" for r in U) + ", = u",
        "    " + ", ".join(f"({', '.join(r)},)" for r in V) + ", = vt",
        f"    {', '.join(f's{r}' for r in range(rank))}, = s[:{rank}]",
        f"    {', '.join(f'g{j}' for j in range(m))}, = g",
    ]
    for r in range(rank):
        L.append(f"    k{r} = (" + " + ".join(f"g{j}*{U[j][r]}" for j in range(m)) + f") / s{r}")
    for i in range(n):
        L.append(f"    f{i} = " + " + ".join(f"k{r}*{V[r][i]}" for r in range(rank)))
    if limits:
        L.append(f"    {', '.join(f'c{i}' for i in range(k))}, = c")
    rows = []
    for i in range(k):
        b = i * d
        a = (
            [f"f{b + a}" for a in range(d - 1)]
            + [f"mu*f{b + d - 1}"]
            + ([f"c{i}"] if limits else [])
        )
        A = [Nn[b + a][j] for a in range(d - 1) for j in range(p)]
        A += [f"mu*{Nn[b + d - 1][j]}" for j in range(p)]
        rows.append("[" + ", ".join(a + A) + "]")
    L.append(f"    rows = [{', '.join(rows)}]")
    Q = [
        f"wq*({' + '.join(f'{Nn[t][i]}*{Nn[t][j]}' for t in tan)})"
        for i in range(p)
        for j in range(i + 1)
    ]
    lin = [f"wq*({' + '.join(f'{Nn[t][i]}*f{t}' for t in tan)})" for i in range(p)]
    if warm:
        L.append(f"    {', '.join(f'ws{i}' for i in range(n))}, = ws")
        z = [" + ".join(f"{Nn[i][j]}*(ws{i} - f{i})" for i in range(n)) for j in range(p)]
    else:
        z = ["0.0"] * p
    L.append(
        f"    return [{', '.join(f'f{i}' for i in range(n))}], rows, "
        f"[{', '.join(Q)}], [{', '.join(lin)}], [{', '.join(z)}]"
    )
    L += [
        "",
        "def finish(base, vt, y):",
        "    " + ", ".join(f"({', '.join(r)},)" for r in V[rank:]) + ", = vt[" + str(rank) + ":]",
        f"    {', '.join(f'y{j}' for j in range(p))}, = y",
        f"    {', '.join(f'f{i}' for i in range(n))}, = base",
        "    return ["
        + ", ".join(f"f{i} + " + " + ".join(f"{Nn[i][j]}*y{j}" for j in range(p)) for i in range(n))
        + "]",
    ]
    namespace: dict = {}
    exec(compile("\n".join(L), f"<forces_fast setup {m}x{n} rank {rank}>", "exec"), namespace)
    return namespace["setup"], namespace["finish"]


def solve(
    G: np.ndarray,
    g: np.ndarray,
    mu: float,
    w: float,
    d: int,
    warm_start: np.ndarray | None,
    c: list[float] | None,
) -> tuple[np.ndarray | None, int, bool]:
    """Minimise Psi subject to G f = g; returns (f or None if infeasible, iterations, converged).

    ``c`` is None or the per-contact bounds on ``|f_T|``.  Raises ``ValueError`` when ``G`` or
    ``g`` is not finite (checked on the singular values and on ``g``, no extra pass); a
    non-finite ``warm_start`` is ignored.
    """
    m, n = G.shape
    k = n // d
    gl = g.tolist()
    u, s, vt, info = lapack.dgesdd(G, compute_uv=1, full_matrices=1)
    sl = s.tolist()
    suspicious = not (math.isfinite(sum(gl)) and math.isfinite(sum(sl))) or info < 0
    if suspicious and not (np.all(np.isfinite(G)) and np.all(np.isfinite(g))):
        raise ValueError("G and g must be finite")
    wsl = None if warm_start is None else warm_start.tolist()
    if wsl is not None and not math.isfinite(sum(wsl)):
        warm_start, wsl = None, None
    rank = sum(1 for x in sl if x > sl[0] * max(m, n) * 1e-13) if sl else 0
    p = n - rank
    ca = None if c is None else np.array(c)  # the NumPy paths want arrays
    if info != 0 or rank < m or not 0 < p <= _PY_MAX_Q or not mu > 0.0:
        return _solve_numpy(G, g, mu, w, d, warm_start, ca)
    setup, finish = _setup(m, n, d, rank, c is not None, wsl is not None)
    vtl = vt.tolist()
    f0, rows, Q, lin, y = setup(u.tolist(), sl, vtl, gl, mu, 2.0 * w * w, c, wsl)
    C = _Barrier.from_rows(rows, d, p, c is not None, Q, lin)
    iters = 0
    res = C.newton(y)
    if res is None:
        F0 = np.array(f0).reshape(k, d)
        Nk = vt[rank:].T.reshape(k, d, p)
        y1, iters = _phase1(F0, Nk, np.array(y), mu, ca)
        if y1 is None:
            return None, iters, True
        y, res = y1, C.newton(y1)
    y, it2, converged = _damped_newton(C, y, _MAX_NEWTON, first=res)
    return np.array(finish(f0, vtl, y)), iters + it2, converged


def _solve_numpy(
    G: np.ndarray,
    g: np.ndarray,
    mu: float,
    w: float,
    d: int,
    warm_start: np.ndarray | None,
    c: np.ndarray | None,
) -> tuple[np.ndarray | None, int, bool]:
    """``solve`` for the cases the generated set-up does not cover (large or rank-deficient)."""
    f0, N, consistent = _nullspace(G, g)
    if not consistent or not mu > 0.0:
        return None, 0, True
    n, p = N.shape
    k = n // d
    F0 = f0.reshape(k, d)
    if p == 0:  # G f = g has one solution: feasible iff it is inside the cones
        return (f0 if inside(F0, mu, None if c is None else c * c) else None), 0, True
    Nk = N.reshape(k, d, p)
    Nt = Nk[:, :-1, :].reshape(-1, p)
    w2 = 2.0 * w * w
    C = _Barrier(F0, Nk, mu, c, w2 * (Nt.T @ Nt), w2 * (F0[:, :-1].ravel() @ Nt), shift=False)
    z = (warm_start - f0) @ N if warm_start is not None else np.zeros(p)
    y = z.tolist()
    iters = 0
    res = C.newton(y)
    if res is None:
        y1, iters = _phase1(F0, Nk, z, mu, c)
        if y1 is None:
            return None, iters, True
        y, res = y1, C.newton(y1)
    y, it2, converged = _damped_newton(C, y, _MAX_NEWTON, first=res)
    return f0 + N @ np.array(y), iters + it2, converged
