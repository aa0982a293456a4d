"""Step-crossing experiments over lockstep emulator runs: one crossing judged by ground
truth (``analyze step``) and the clearance bisection per mu (``analyze clearance``)."""

from __future__ import annotations

import shutil
from pathlib import Path as FsPath

from roburoc_driver.experiments.crossing import bisection, crossing_metrics
from roburoc_driver.experiments.simrun import SimSetup, choose_bus, simulate
from roburoc_driver.experiments.sweep import Chain, Trial
from roburoc_driver.experiments.truth import load_truth
from roburoc_driver.loop import RunConfig
from roburoc_driver.model.params import load_params
from roburoc_driver.model.terrain import parse_scene
from roburoc_driver.planning.paths import parse_path

STEP_X = 2.0  # m, the step edge; the robot's middle axle starts at x = 0
PATH_SPEC = "line:length=5"
CROSSING_SPEED = 0.3  # m/s, what the planner is given (the controllers hold their own speed)
# Sim seconds: 0.3 m/s reaches the target (x ~ 2.65 m) in ~10 s; a stuck robot is given up.
CROSSING_DURATION = 20.0


MAX_RETRIES = 2


def _host_stop(stops: list[dict]) -> bool:
    """A safe stop from heartbeat supervision only (a node silent, or a drive's EMCY 0x8130
    heartbeat/life-guard error): on a host shared by several lockstep runs a tick can take
    longer than 3 heartbeat periods of wall time.  That is the host, not the crossing, so the
    run is repeated; a bumper, a fault or any other EMCY is the crossing's outcome."""
    return bool(stops) and all(
        s["kind"] in ("silent-node", "nmt-state") or "0x8130" in s["text"] for s in stops
    )


def step_scene(height: float, mu: float) -> str:
    return f"step:height={height:.6g},x={STEP_X:g},mu={mu:g}"


def run_crossing(
    params_file: str | None,
    height: float,
    mu: float,
    controller: str,
    run_dir: str,
    duration: float = CROSSING_DURATION,
) -> dict:
    """One lockstep crossing with its own emulator child (safe in a worker process)."""
    params = load_params(params_file)
    scene = step_scene(height, mu)
    terrain = parse_scene(scene, params.physics.ground_mu)
    cfg = RunConfig(
        parse_path(PATH_SPEC),
        controller,
        CROSSING_SPEED,
        duration,
        params.loop.rate_hz,
        "lockstep",
        terrain,
    )
    d = FsPath(run_dir)
    retries = 0
    while True:
        d.mkdir(parents=True, exist_ok=True)
        setup = SimSetup(params, params_file, scene, cfg, choose_bus(None), d)
        result, _ = simulate(setup, lambda m: None)
        if not _host_stop(result.safe_stops) or retries >= MAX_RETRIES:
            break
        retries += 1
        shutil.rmtree(d, ignore_errors=True)
    truth = load_truth(d / "emulator.mcap")
    m = crossing_metrics(
        truth,
        STEP_X,
        params.geometry.axle_spacing,
        safe_stops=len(result.safe_stops),
        mu=mu,
        stops=result.safe_stops,
        wheel_radius=params.geometry.wheel_radius,
    )
    return {
        "height_m": height,
        "h_over_r": height / params.geometry.wheel_radius,
        "mu": mu,
        "controller": controller,
        **m.as_dict(),
        "safe_stop_reasons": [s["text"] for s in result.safe_stops],
        "retries": retries,
        "host_stop": _host_stop(result.safe_stops),
        "run_dir": str(d),
    }


H_MAX_OVER_R = 1.4  # upper end of the bisection, in wheel radii


CROSSING_FN = "roburoc_driver.experiments.step_runs:run_crossing"


def crossing_trial(
    params_file: str | None, height: float, mu: float, controller: str, run_dir: str
) -> Trial:
    """One crossing as a sweep trial (``analyze step``, one bisection step)."""
    inputs = {"params_file": params_file, "height": height, "mu": mu, "controller": controller}
    return Trial(CROSSING_FN, inputs, run_dir)


def clearance_chain(
    params_file: str | None, mu: float, controller: str, steps: int, base: str
) -> Chain:
    """One controller's bisection at one mu as a sweep chain: each height is one trial (its
    own emulator), the next height chosen from the last outcome.  Returns the bisection's
    summary; a trial failed twice ends it with ``h_over_r`` None and the error."""
    r = load_params(params_file).geometry.wheel_radius
    runs: list[dict] = []
    gen = bisection(0.0, H_MAX_OVER_R, steps)
    h = next(gen)
    summary = {"mu": mu, "controller": controller}
    while True:
        d = FsPath(base) / f"{controller}-mu{mu:g}-h{h:.4f}"
        row = yield crossing_trial(params_file, h * r, mu, controller, str(d))
        if "error" in row:
            return {**summary, "h_over_r": None, "error": row["error"], "runs": runs}
        runs.append(row["result"])
        try:
            h = gen.send(bool(row["result"]["crossed"]))
        except StopIteration as stop:
            best, trials = stop.value
            return {**summary, "h_over_r": best, "trials": trials, "runs": runs}
