"""Controllers by name, for ``--controller``; each has ``mode`` and ``step(est, ref)``."""

from __future__ import annotations

from typing import Protocol

from roburoc_driver.errors import ConfigError
from roburoc_driver.model.params import Params
from roburoc_driver.model.terrain import Scene
from roburoc_driver.planning.paths import Path
from roburoc_driver.vocabulary import Command, DriveMode, Estimate, Reference


class Controller(Protocol):
    mode: DriveMode

    def step(self, est: Estimate, ref: Reference) -> Command: ...


def controller_names() -> tuple[str, ...]:
    return ("kinematic", "sliding-mode", "sliding-mode-optimal", "optimal", "equal-rate")


def make_controller(
    name: str, params: Params, path: Path, scene: Scene | None = None
) -> Controller:
    """``scene`` is the driver's terrain map (the same scene the emulator was given)."""
    if name == "kinematic":
        from roburoc_driver.control.kinematic import KinematicController

        return KinematicController(params, path)
    if name == "sliding-mode":
        from roburoc_driver.control.sliding_mode import SlidingModeController

        return SlidingModeController.from_params(params)
    if name == "optimal":
        from roburoc_driver.control.obstacle import OptimalCrossingController

        return OptimalCrossingController(params, path, scene)
    if name == "equal-rate":
        from roburoc_driver.control.obstacle import EqualRateController

        return EqualRateController(params, path)
    if name == "sliding-mode-optimal":
        # Sliding mode with the net force and yaw moment allocated by traction (issue 4).
        from roburoc_driver.control.allocation import TractionAllocator
        from roburoc_driver.control.sliding_mode import SlidingModeController

        return SlidingModeController.from_params(params, allocate=TractionAllocator(params))
    raise ConfigError(f"unknown controller {name!r}: choose one of {', '.join(controller_names())}")
