"""``optimal-active``: the optimal crossing with the pump's coupled pitch joints as a decision
variable of the contact-force distribution (issue 10 item 4, beyond the study).

With the pump off the coupled pitch coordinate must balance on its own: one equality row of
the distribution (``equilibrium(..., pitch_passive=True)``).  With the pump in TORQUE mode
(object 0x2002) that row holds the pump's torque ``tau`` on the front joint (``-tau`` on the
rear): ``a . f + 2 tau = b`` (``model.kinetostatics.pitch_joint_row``), and
``|tau| <= hydraulics.pump_max_torque`` makes it a box on ``a . f``.  Each tick this
controller solves the distribution with that box (``solvers.forces_box``: the row dropped,
re-solved on the saturated bound when the free optimum asks the pump for more than it has;
exact), commands the wheels ``r f_T`` as :class:`OptimalCrossingController` does and the
pump the ``tau`` of the same solution.  What the pump buys: at the foot of a face the
distribution can take load off the front wheel and put it on the wheels that grip (the
front module lifted onto the obstacle by the joint instead of by friction at the face), so
the crossing needs less friction; the quasi-static bounds (``experiments.quasistatic``
``quasi_static_bounds``) say how much.  Joint limits: the pump firmware fades the torque out
before a stop; the distribution does not plan against them (the configuration is measured).

During a crossing this controller owns the pump (TORQUE mode throughout; its torque is the
distribution's).  When no distribution is found the last torque is held, decaying like the
wheels' (``obstacle.hold_decay``).
"""

from __future__ import annotations

import math

import numpy as np

from roburoc_driver.control.obstacle import (
    STATUS_ERROR,
    STATUS_INFEASIBLE,
    STATUS_OPTIMAL,
    OptimalCrossingController,
)
from roburoc_driver.model.kinetostatics import (
    PlanarConfig,
    PlanarContacts,
    equilibrium,
    pitch_joint_row,
)
from roburoc_driver.model.params import Params
from roburoc_driver.model.terrain import Scene
from roburoc_driver.planning.paths import Path
from roburoc_driver.solvers.forces import ForceDistributionError
from roburoc_driver.solvers.forces_box import optimal_contact_forces_boxed
from roburoc_driver.vocabulary import Estimate, PumpMode


class OptimalActiveController(OptimalCrossingController):
    """The optimal crossing with the pump's joint torque in the distribution (module doc)."""

    def __init__(self, params: Params, path: Path, scene: Scene | None) -> None:
        super().__init__(params, path, scene)
        self.t_max = params.hydraulics.pump_max_torque
        self._row: tuple[np.ndarray, float] = (np.zeros(6), 0.0)  # this tick's (a, b)
        self._tau = 0.0  # N m, front joint: the last solved pump torque
        self._tau_solved: float | None = None  # this tick's, None until a solve succeeds

    def problem(self, cfg: PlanarConfig, contacts: PlanarContacts) -> tuple[np.ndarray, np.ndarray]:
        """The wrench rows only: the joint's row becomes the pump's box in :meth:`_solve`."""
        self._row = pitch_joint_row(self.geom, cfg, contacts)
        self._tau_solved = None
        return equilibrium(self.geom, cfg, contacts, pitch_passive=False)

    def _solve(
        self, G: np.ndarray, g: np.ndarray, mu: float, loaded: np.ndarray
    ) -> tuple[np.ndarray | None, float, int, float]:
        """As the passive one, with ``|tau| <= pump_max_torque`` on the joint's row."""
        cols = np.repeat(loaded, 2)
        ws = None if self.warm is None else self.warm[cols]
        a, b = self._row
        lo, hi = b - 2.0 * self.t_max, b + 2.0 * self.t_max
        try:
            box = optimal_contact_forces_boxed(
                G[:, cols], g, a[cols], lo, hi, mu, self.w, warm_start=ws, f_t_max=self.f_t_max
            )
        except (ForceDistributionError, ValueError):
            return None, STATUS_ERROR, 0, 0.0
        sol = box.solution
        if not sol.ok:
            return None, STATUS_INFEASIBLE, sol.iterations, sol.solve_time_s
        f = np.zeros(6)
        f[cols] = sol.f
        self._tau_solved = (b - box.value) / 2.0
        return f, STATUS_OPTIMAL, sol.iterations, sol.solve_time_s

    def pump(
        self, est: Estimate, cfg: PlanarConfig, f: np.ndarray | None
    ) -> tuple[PumpMode, float, float]:
        """TORQUE with the distribution's joint torque; the last one, decaying, without."""
        if f is not None and self._tau_solved is not None:
            self._tau = self._tau_solved
        else:
            self._tau *= self.cp.hold_decay
        tau = max(-self.t_max, min(self.t_max, self._tau))
        return PumpMode.TORQUE, 0.0, tau if math.isfinite(tau) else 0.0
