"""Allocation of the sliding-mode controller's net force and yaw moment over the six wheels
with the optimal-distribution idea of the traction issue (goes beyond the study's split).

The equal split gives every wheel of a side the same torque whatever it carries.  Here the
wheel forces minimise the sum of squared traction coefficients, sum_i (f_i / N_i)^2 (the
w^2 |f_T|^2 term of Psi, each wheel weighted by its estimated normal load N_i), subject to
the net force F = sum_i f_i and yaw moment M = sum_i y_i f_i: a heavily loaded wheel takes
more, a light one less, so no wheel nears its friction limit before the others.  Closed
form (Lagrange): f = W^-1 A^T (A W^-1 A^T)^-1 [F, M], W = diag(1 / N_i^2); tau_i = r f_i.
"""

from __future__ import annotations

import numpy as np

from roburoc_driver.errors import ConfigError
from roburoc_driver.model.kinetostatics import (
    PlanarGeometry,
    Step,
    contacts_on_profile,
    default_weight,
    equilibrium,
    settle,
)
from roburoc_driver.model.params import Params
from roburoc_driver.solvers.forces import optimal_contact_forces
from roburoc_driver.vocabulary import LEFT, Estimate


def static_loads(params: Params) -> np.ndarray:
    """Normal load of each of the six wheels standing on flat ground, from the planar
    kineto-static model (pump off: the coupled pitch joints share the load), N."""
    geom = PlanarGeometry.from_params(params)
    flat = Step(0.0)
    cfg = settle(geom, flat, 0.0, geom.r)
    G, g = equilibrium(geom, cfg, contacts_on_profile(geom, flat, cfg))
    sol = optimal_contact_forces(G, g, params.physics.ground_mu, default_weight(geom))
    if not sol.ok:  # a parameter file whose robot cannot stand on flat ground
        raise ConfigError(
            f"{params.source}: no load distribution on flat ground ({sol.status}); "
            "check [geometry] and physics.ground_mu"
        )
    per_module = sol.f.reshape(3, 2)[:, 1] / 2  # front, middle, rear; two wheels each
    return np.repeat(per_module, 2)  # FL FR ML MR RL RR


class TractionAllocator:
    """``(F, M, estimate) -> six wheel torques``, the sliding-mode controller's hook."""

    def __init__(self, params: Params, loads: np.ndarray | None = None) -> None:
        self.r = params.geometry.wheel_radius
        self.peak = params.drive.peak_torque
        y = np.full(6, params.geometry.track / 2)
        y[list(LEFT)] *= -1.0  # yaw moment positive to the left: right wheels push forward
        self.A = np.vstack([np.ones(6), y])
        self.set_loads(static_loads(params) if loads is None else loads)

    def set_loads(self, loads: np.ndarray) -> None:
        n = np.clip(np.asarray(loads, dtype=float), 1.0, None)  # a lifted wheel: ~no share
        winv = n**2
        self._gain = (winv[:, None] * self.A.T) @ np.linalg.inv((self.A * winv) @ self.A.T)

    def __call__(self, force: float, moment: float, est: Estimate) -> tuple[float, ...]:
        f = self._gain @ np.array([force, moment])
        return tuple(float(v) for v in np.clip(self.r * f, -self.peak, self.peak))
