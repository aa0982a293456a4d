"""Six against four wheels against the planner's choice (``analyze configuration``): each
course in lockstep once per configuration, judged by ground truth.

Energy per metre = sum over the six wheels of the integral of |tau omega| dt (the applied
motor torque and the wheel speed of ``/truth/state``), divided by the distance the middle
module travelled (truth too)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path as FsPath

import numpy as np

from roburoc_driver.experiments.simrun import SimSetup, choose_bus, simulate
from roburoc_driver.experiments.sweep import Trial
from roburoc_driver.experiments.truth import Truth, load_truth
from roburoc_driver.loop import RunConfig
from roburoc_driver.model.params import load_params
from roburoc_driver.model.terrain import parse_scene
from roburoc_driver.planning.paths import parse_path

CONFIGURATION_FN = "roburoc_driver.experiments.configuration:configuration_run"


@dataclass(frozen=True)
class Course:
    name: str
    scene: str
    path: str
    speed: float


# The courses (issue 13 item 3).
SINE = "sine-ground:amplitude=0.05,wavelength=2,x=1"
COURSES: tuple[Course, ...] = (
    Course("circle1-0.5", "flat:mu=0.8", "circle:radius=1", 0.5),
    Course("circle1-1.0", "flat:mu=0.8", "circle:radius=1", 1.0),
    Course("figure8-1.5", "flat:mu=0.8", "figure8:radius=1.5", 1.0),
    Course("sine-patch", SINE + ",patch_mu=0.4,patch_x=8,patch_length=4", "line:length=20", 1.5),
    Course("mixed", SINE + ",length=10", "mixed:length=13,radius=1.5", 1.0),
)
COURSE_NAMES = tuple(c.name for c in COURSES)


def energy_metrics(truth: Truth) -> dict[str, float]:
    """Wheel energy per metre, peak applied wheel torque, and the share of the run the
    middle wheels were off the ground (normal force below 5 N)."""
    if len(truth.t) < 2:
        return {"energy_per_m_j": float("nan"), "peak_wheel_torque_nm": float("nan")}
    power = np.abs(truth.wheel_torques * truth.wheel_speeds).sum(axis=1)
    dt = np.diff(truth.t)
    energy = float(np.sum(0.5 * (power[1:] + power[:-1]) * dt))
    dist = float(np.hypot(np.diff(truth.x), np.diff(truth.y)).sum())
    lifted = (truth.normal[:, 2] < 5.0) & (truth.normal[:, 3] < 5.0)
    return {
        "energy_j": energy,
        "energy_per_m_j": energy / dist if dist > 0 else float("nan"),
        "peak_wheel_torque_nm": float(np.abs(truth.wheel_torques).max()),
        "middle_lifted_share": float(lifted.mean()),
    }


def configuration_trial(
    params_file: str | None,
    course: str,
    configuration: str,
    controller: str,
    run_dir: str,
) -> Trial:
    inputs = {
        "params_file": params_file,
        "course": course,
        "configuration": configuration,
        "controller": controller,
    }
    return Trial(CONFIGURATION_FN, inputs, run_dir)


def configuration_run(
    params_file: str | None,
    course: str,
    configuration: str,
    controller: str,
    run_dir: str,
) -> dict:
    """One lockstep run of ``course`` on a sweep worker (its own emulator child)."""
    c = next(x for x in COURSES if x.name == course)
    params = load_params(params_file)
    path = parse_path(c.path)
    duration = 3.0 * path.length / c.speed + 15.0
    terrain = parse_scene(c.scene, params.physics.ground_mu)
    cfg = RunConfig(
        path, controller, c.speed, duration, params.loop.rate_hz, "lockstep", terrain, configuration
    )
    d = FsPath(run_dir)
    d.mkdir(parents=True, exist_ok=True)
    setup = SimSetup(params, params_file, c.scene, cfg, choose_bus(None), d)
    result, s = simulate(setup, progress=lambda m: None)
    completed = bool(result.completed and not result.safe_stops and s["goal_distance_m"] < 0.5)
    switches = [e["text"] for e in result.events if e["kind"] == "configuration"]
    return {
        "course": course,
        "configuration": configuration,
        "controller": controller,
        **energy_metrics(load_truth(d / "emulator.mcap")),
        "lateral_error_rms_m": s["lateral_error_rms_m"],
        "lateral_error_max_m": s["lateral_error_max_m"],
        "distance_m": s["distance_m"],
        "loop_s": s["loop_s"],
        "completed": completed,
        "switches": switches,
        "safe_stops": s["safe_stop_reasons"],
        "run_dir": str(d),
    }
