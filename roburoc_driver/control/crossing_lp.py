"""Linear programs on the crossing's contact problem (issue 10 item 3), HiGHS via scipy.

A planar friction cone ``|f_T| <= mu f_N`` is two half-planes, so on the same ``G`` as the
optimal distribution two questions are exact linear programs:

* :func:`tractive_effort`: the largest (or smallest) net push ``F`` along the motion the
  contacts allow, ``G f = g + b F`` with every contact inside its cone and every wheel within
  its torque; ``b`` is the wrench one newton of tractive effort along that motion needs
  (``M d / d^T M d``).  It sizes the speed loop's demand: never more than the cones give;
* :func:`least_violation`: where no distribution lies inside the cones, the one that leaves
  them least (the sum of ``max(0, |f_T| - mu f_N)`` over the contacts), with the push up to a
  demand as a tie-break: torques that need the least friction that does not exist, instead of
  the optimum for a larger mu.

Layout: ``f`` stacks ``(f_T, f_N)`` per contact; ``wheel_of[j]`` is contact j's wheel, whose
torque ``r sum f_T`` over its contacts is bounded by ``r t_max[wheel]``.  ``actuated=(E, u_max)``
(optional) adds bounded actuator efforts ``u`` to the balance, ``G f + E u = g + b F`` with
``|u| <= u_max`` (``optimal-active``: the pump's torque on the pitch row); None: none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog


@dataclass(frozen=True)
class ContactLimits:
    """Cones and torque limits of a contact problem with ``k`` contacts."""

    mu: np.ndarray  # (k,) friction coefficient per contact
    wheel_of: np.ndarray  # (k,) wheel index of each contact
    t_max: np.ndarray  # (wheels,) bound on sum f_T of each wheel's contacts (torque / r)
    fn_max: float  # bound on every f_N: keeps the programs bounded (internal forces)

    @property
    def k(self) -> int:
        return len(self.mu)

    def torque_rows(self) -> np.ndarray:
        """(wheels, 2k): sum of each wheel's tangential forces."""
        L = np.zeros((len(self.t_max), 2 * self.k))
        for j, w in enumerate(self.wheel_of):
            L[int(w), 2 * j] = 1.0
        return L


def _cone_rows(lim: ContactLimits) -> np.ndarray:
    """(2k, 2k): f_T - mu f_N <= 0 and -f_T - mu f_N <= 0 per contact."""
    k = lim.k
    A = np.zeros((2 * k, 2 * k))
    for j in range(k):
        A[2 * j, 2 * j], A[2 * j, 2 * j + 1] = 1.0, -lim.mu[j]
        A[2 * j + 1, 2 * j], A[2 * j + 1, 2 * j + 1] = -1.0, -lim.mu[j]
    return A


def _bounds(lim: ContactLimits) -> list[tuple[float | None, float | None]]:
    return [(None, None) if i % 2 == 0 else (0.0, lim.fn_max) for i in range(2 * lim.k)]


Actuated = tuple[np.ndarray, np.ndarray]  # (E (rows of G, p), u_max (p,)): G f + E u, |u| <= u_max


def _actuated(G: np.ndarray, actuated: Actuated | None) -> tuple[np.ndarray, list]:
    """(E, bounds of u): no columns when ``actuated`` is None."""
    if actuated is None:
        return np.zeros((G.shape[0], 0)), []
    E, u_max = actuated
    E = np.asarray(E, dtype=float).reshape(G.shape[0], -1)
    return E, [(-float(c), float(c)) for c in np.asarray(u_max, dtype=float).reshape(-1)]


@dataclass(frozen=True)
class Effort:
    """``F`` (N) and a distribution ``f`` achieving it; None when not even ``F`` at the
    bound is feasible."""

    F: float
    f: np.ndarray


def tractive_effort(
    G: np.ndarray,
    g: np.ndarray,
    b: np.ndarray,
    lim: ContactLimits,
    sense: float = 1.0,
    cap: float = 1e5,
    actuated: Actuated | None = None,
) -> Effort | None:
    """Largest (``sense`` +1) or smallest (-1) ``F`` in ``[-cap, cap]`` with ``G f = g + b F``
    (``+ E u`` on the left with ``actuated``), ``f`` inside the closed cones and the torque
    limits.  None: no ``F`` at all (the robot cannot even stand on these cones)."""
    k2 = 2 * lim.k
    E, u_bounds = _actuated(G, actuated)
    p = E.shape[1]
    c = np.zeros(k2 + p + 1)
    c[-1] = -sense
    T = lim.torque_rows()
    A_ub = np.vstack([_cone_rows(lim), T, -T])
    A_ub = np.hstack([A_ub, np.zeros((A_ub.shape[0], p + 1))])
    b_ub = np.concatenate([np.zeros(k2), lim.t_max, lim.t_max])
    A_eq = np.hstack([G, E, -b.reshape(-1, 1)])
    bounds = _bounds(lim) + u_bounds + [(-cap, cap)]
    res = linprog(c, A_ub, b_ub, A_eq, g, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    return Effort(float(res.x[-1]), res.x[:k2])


@dataclass(frozen=True)
class Violation:
    """Least total cone violation (N), its distribution and the push it carries."""

    violation: float
    f: np.ndarray
    F: float


TIE_BREAK = 1e-3  # weight of the push against the violation (N per N): least violation first


def least_violation(
    G: np.ndarray,
    g: np.ndarray,
    b: np.ndarray,
    lim: ContactLimits,
    push_max: float = 0.0,
    actuated: Actuated | None = None,
) -> Violation | None:
    """Minimise ``sum_j s_j - TIE_BREAK F`` over ``f``, ``s >= 0``, ``0 <= F <= push_max``
    (and ``u`` with ``actuated``): ``G f (+ E u) = g + b F``, ``|f_T,j| <= mu_j f_N,j + s_j``,
    ``f_N >= 0``, torque limits.  None when no distribution with non-negative normal forces
    balances ``g`` within the torques."""
    k, k2 = lim.k, 2 * lim.k
    E, u_bounds = _actuated(G, actuated)
    p = E.shape[1]
    n = k2 + k + p + 1  # f, s, u, F
    c = np.zeros(n)
    c[k2 : k2 + k] = 1.0
    c[-1] = -TIE_BREAK
    cones = np.hstack([_cone_rows(lim), np.zeros((k2, k + p + 1))])
    for j in range(k):
        cones[2 * j, k2 + j] = cones[2 * j + 1, k2 + j] = -1.0
    T = np.hstack([lim.torque_rows(), np.zeros((len(lim.t_max), k + p + 1))])
    A_ub = np.vstack([cones, T, -T])
    b_ub = np.concatenate([np.zeros(k2), lim.t_max, lim.t_max])
    A_eq = np.hstack([G, np.zeros((G.shape[0], k)), E, -b.reshape(-1, 1)])
    bounds = _bounds(lim) + [(0.0, None)] * k + u_bounds + [(0.0, max(push_max, 0.0))]
    res = linprog(c, A_ub, b_ub, A_eq, g, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    return Violation(float(res.x[k2 : k2 + k].sum()), res.x[:k2], float(res.x[-1]))
