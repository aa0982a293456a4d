"""`roburoc analyze`: experiments over emulator runs, judged by ground truth."""

from __future__ import annotations

from pathlib import Path as FsPath

import click

from cli.common import handle_errors, params_option, parse_list, print_json
from cli.sweeps import cluster_spec, run_cli_sweep, sweep_dir, sweep_options


@click.group()
def analyze() -> None:
    """Experiments judged by ground truth or the quasi-static model: `tracking` (controllers
    x speeds), `traction` (ellipses and sigma over a step), `step` (one crossing) and
    `clearance` (largest step against mu), `tyre` (the emulator's tyre curve on a rig) and
    `configuration` (six against four wheels against the planner's choice)."""


@analyze.command("tracking")
@click.option("--scene", required=True, metavar="SPEC", help="Scene (see `roburoc sim --help`).")
@click.option("--path", "path_spec", required=True, metavar="SPEC", help="Path to follow.")
@click.option(
    "--speed", "speeds", required=True, metavar="LIST", help="Cruise speeds, m/s: 2,3,4 or 2:4:1."
)
@click.option(
    "--controllers",
    default="sliding-mode,kinematic",
    show_default=True,
    help="Comma-separated controllers (see `roburoc sim --help`).",
)
@params_option
@sweep_options
@click.option("--json", "as_json", is_flag=True, help="A JSON list of rows.")
@click.option(
    "--out",
    metavar="DIR",
    default=None,
    help="Runs, results.jsonl and tracking.png here (default runs/tracking-<timestamp>).",
)
@click.option(
    "--bus",
    metavar="SPEC",
    default=None,
    help="socketcan:CHANNEL or remote:ws://127.0.0.1:PORT, one run at a time on one embedded "
    "worker (default: a free loopback port per run, runs in parallel).",
)
@handle_errors
def tracking(
    scene: str,
    path_spec: str,
    speeds: str,
    controllers: str,
    params_file: str | None,
    jobs: int | None,
    scheduler: str | None,
    scheduler_file: str | None,
    resume: str | None,
    as_json: bool,
    out: str | None,
    bus: str | None,
) -> None:
    """Each controller at each speed in lockstep on the same scene and path; lateral and
    heading error, torque total variation (chattering) and completion from ground truth; a
    PNG overlays the true paths. Trials run on Dask (see README, "Sweeps")."""
    from roburoc_driver.control.registry import check_controller
    from roburoc_driver.errors import ConfigError, RoburocError
    from roburoc_driver.experiments.sweep import single
    from roburoc_driver.experiments.tracking import tracking_trial
    from roburoc_driver.model.params import load_params
    from roburoc_driver.model.terrain import parse_scene
    from roburoc_driver.planning.paths import parse_path

    params = load_params(params_file)
    parse_scene(scene, params.physics.ground_mu)
    path = parse_path(path_spec)
    speed_list = parse_list(speeds, "--speed")
    vmax = params.drive.max_speed * params.geometry.wheel_radius
    if any(not 0 < v <= vmax for v in speed_list):
        raise ConfigError(f"--speed values must be in (0, {vmax:.2f}] m/s")
    names = [c.strip() for c in controllers.split(",") if c.strip()]
    for c in names:
        check_controller(c)
    spec = cluster_spec(jobs, scheduler, scheduler_file)
    if bus:
        from roburoc_driver.experiments.simrun import choose_bus

        choose_bus(bus)  # validated now, not in a worker
        if spec.scheduler or spec.scheduler_file:
            raise ConfigError("--bus runs one trial at a time here: not with --scheduler")
        spec = type(spec)(1)  # one named bus: runs in parallel would hear each other's nodes
    base = sweep_dir(out, resume, "tracking-")
    chains = [
        single(tracking_trial(params_file, scene, path_spec, c, v, str(base / f"{c}-{v:g}"), bus))
        for c in names
        for v in speed_list
    ]
    outcome = run_cli_sweep(
        chains, base, spec, params_file, resume is not None, as_json, len(chains)
    )
    rows = [
        {**r["result"], "worker": r["worker"]}
        if "result" in r
        else {**r["inputs"], "error": r["error"], "worker": r.get("worker")}
        for r in outcome.results
    ]
    rows.sort(key=lambda r: (names.index(r["controller"]), r["speed"]))
    _plot([r for r in rows if "error" not in r], path, base / "tracking.png", scene)
    if as_json:
        print_json(rows)
    else:
        _table(rows, base)
    if outcome.failed:
        raise RoburocError(f"{outcome.failed} trial(s) failed (rows in {base}/results.jsonl)")


def _table(rows: list[dict], base: FsPath) -> None:
    click.echo(
        f"{'controller':<14} {'speed':>5} {'lat rms m':>9} {'lat max m':>9} "
        f"{'head rms':>8} {'torque TV':>9} completed"
    )
    for r in rows:
        if "error" in r:
            click.echo(f"{r['controller']:<14} {r['speed']:>5g} error: {r['error']}")
            continue
        click.echo(
            f"{r['controller']:<14} {r['speed']:>5g} {r['lateral_error_rms_m']:>9.3f} "
            f"{r['lateral_error_max_m']:>9.3f} {r['heading_error_rms_rad']:>8.3f} "
            f"{r['torque_total_variation']:>9.1f} {r['completed']}"
        )
    click.echo(f"runs and tracking.png in {base}")


def _plot(rows: list[dict], path: object, out: FsPath, scene: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from roburoc_driver.experiments.truth import load_truth
    from roburoc_driver.model.terrain import parse_scene

    fig, ax = plt.subplots(figsize=(12, 5))
    sc = parse_scene(scene)
    if sc.patch_mu is not None:
        ax.axvspan(
            sc.patch_x,
            sc.patch_x + sc.patch_length,
            color="0.9",
            label=f"mu = {sc.patch_mu:g} patch",
        )
    ax.plot(path.xy[:, 0], path.xy[:, 1], "k--", lw=1.5, label="path")
    for r in rows:
        tr = load_truth(FsPath(r["run_dir"]) / "emulator.mcap")
        ax.plot(tr.x, tr.y, lw=1, label=f"{r['controller']} {r['speed']:g} m/s")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m, scale exaggerated)")
    ax.set_title(f"true paths (ground truth) on {scene}", fontsize=9)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def _register() -> None:
    from cli.analyze_traction import traction

    analyze.add_command(traction)

    from cli.analyze_clearance import clearance
    from cli.analyze_step import step

    analyze.add_command(step)
    analyze.add_command(clearance)

    from cli.analyze_tyre import tyre

    analyze.add_command(tyre)

    from cli.analyze_configuration import configuration

    analyze.add_command(configuration)


_register()
