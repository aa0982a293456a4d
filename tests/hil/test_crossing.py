"""A step crossing over the bus with the optimal force-distribution controller (issue 3),
judged by the emulator's ground truth."""

from __future__ import annotations

from roburoc_driver.experiments.crossing import crossing_metrics
from roburoc_driver.experiments.truth import load_truth
from roburoc_driver.loop import RunConfig, run_driver
from roburoc_driver.model.params import load_params
from roburoc_driver.model.terrain import parse_scene
from roburoc_driver.planning.paths import parse_path


def test_optimal_controller_crosses_a_modest_step_by_ground_truth(
    bus_spec, start_emulator, tmp_path
):
    params = load_params()
    height = 0.3 * params.geometry.wheel_radius
    spec = f"step:height={height:.4f},x=2,mu=0.8"
    emu = start_emulator(bus_spec, "--clock", "lockstep", "--scene", spec)
    # 3 m ends just past the crossing (rear wheel over the edge at x ~ 2.65 m): a short run.
    cfg = RunConfig(
        parse_path("line:length=3"),
        "optimal",
        speed=0.3,
        duration=15.0,
        clock="lockstep",
        scene=parse_scene(spec),
    )
    result = run_driver(params, bus_spec, cfg, str(tmp_path / "driver.mcap"), lambda m: None)
    emu.stop()  # closes the emulator's log cleanly
    assert not result.safe_stops, result.safe_stops
    truth = load_truth(tmp_path / "emulator.mcap")
    m = crossing_metrics(
        truth, 2.0, params.geometry.axle_spacing, safe_stops=len(result.safe_stops), mu=0.8
    )
    assert m.crossed, m
    # Every wheel was loaded at some point and never beyond the friction cone.
    assert all(0.0 <= v <= 0.8 + 1e-6 for v in m.max_traction_coefficient), m
