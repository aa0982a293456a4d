"""`roburoc analyze step`: one lockstep step crossing, judged by ground truth (Fig. 4a)."""

from __future__ import annotations

import math
from pathlib import Path as FsPath

import click

from cli.common import handle_errors, params_option, print_json
from roburoc_driver.control.registry import controller_names


def plot_traction(run_dir: FsPath, mu: float, title: str, out: FsPath) -> None:
    """|f_T/f_N| of every wheel over time from the truth (loaded samples), mu as a line; below
    it the demanded traction ratio |tau|/(r N), which the friction limit does not cap."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from roburoc_driver.experiments.crossing import traction_ratios
    from roburoc_driver.experiments.truth import load_truth
    from roburoc_driver.model.params import load_params
    from roburoc_driver.vocabulary import WHEELS

    truth = load_truth(run_dir / "emulator.mcap")
    ratios = traction_ratios(truth)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    r = load_params().geometry.wheel_radius
    loaded = truth.normal > 20.0
    demanded = np.where(
        loaded, np.abs(truth.wheel_torques) / (r * np.maximum(truth.normal, 1e-9)), np.nan
    )
    for i, name in enumerate(WHEELS):
        ax.plot(truth.t, ratios[:, i], lw=0.8, label=name)
        ax2.plot(truth.t, demanded[:, i], lw=0.8, label=name)
    for a in (ax, ax2):
        a.axhline(mu, color="k", ls="--", lw=1.2, label=f"mu = {mu:g}")
        a.set_ylim(0, max(1.5 * mu, 0.1))
        a.legend(ncol=7, fontsize=8, loc="upper left")
    if truth.mu_available is not None:
        ax.plot(truth.t, truth.mu_available.min(axis=1), "k:", lw=1, label="lowest mu in force")
    ax.set_ylabel("physics |f_T / f_N| (f_N > 20 N)")
    ax2.set_ylabel("demanded |tau| / (r N)")
    ax2.set_xlabel("t (s)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


@click.command("step")
@click.option("--height", type=float, required=True, help="Step height, m.")
@click.option("--mu", type=float, default=0.8, show_default=True, help="Ground friction.")
@click.option(
    "--controller",
    type=click.Choice(controller_names(crossing=True)),
    default="optimal",
    show_default=True,
)
@params_option
@click.option("--json", "as_json", is_flag=True, help="One JSON object.")
@click.option(
    "--out", metavar="DIR", default=None, help="Run and step.png here (default runs/step-<ts>)."
)
@handle_errors
def step(
    height: float,
    mu: float,
    controller: str,
    params_file: str | None,
    as_json: bool,
    out: str | None,
) -> None:
    """One lockstep crossing of step:height=H,x=2,mu=M on line:length=5: crossed (the rear
    wheel got past the edge by ground truth, no safe stop), limiting_event, the largest
    |f_T/f_N| of each wheel while loaded and the tyre metrics (demanded traction ratio, slip,
    slip energy; docs/tyre.md), plus a PNG of the traction ratios over time."""
    from roburoc_driver.errors import ConfigError

    if not (math.isfinite(height) and 0.0 <= height <= 1.0):
        raise ConfigError("--height must be in [0, 1] m")
    if not (math.isfinite(mu) and 0.0 < mu <= 3.0):
        raise ConfigError("--mu must be in (0, 3]")
    from roburoc_driver.experiments.simrun import make_run_dir
    from roburoc_driver.experiments.step_runs import run_crossing

    d = make_run_dir(out, "step-")
    row = run_crossing(params_file, height, mu, controller, str(d / "run"))
    png = d / "step.png"
    title = f"{controller}: {height:g} m step (h/r = {row['h_over_r']:.2f}), mu = {mu:g}"
    plot_traction(FsPath(row["run_dir"]), mu, title, png)
    row["png"] = str(png)
    if as_json:
        print_json(row)
        return
    peaks = " ".join("  -  " if v is None else f"{v:5.2f}" for v in row["max_traction_coefficient"])
    click.echo(f"{title}: crossed {row['crossed']} (max x {row['max_x_m']:.2f} m)")
    click.echo(f"max |f_T/f_N| FL FR ML MR RL RR: {peaks}")
    if "demanded_traction_ratio" in row:
        dem = " ".join(
            "  -  " if v["p99"] is None else f"{v['p99']:5.2f}"
            for v in row["demanded_traction_ratio"].values()
        )
        click.echo(f"p99 |tau|/(r N)  FL FR ML MR RL RR: {dem}")
    if row.get("limiting_event"):
        click.echo(f"limiting event: {row['limiting_event']}")
    if row["safe_stop_reasons"]:
        click.echo("safe stops: " + "; ".join(row["safe_stop_reasons"]))
    click.echo(f"run and step.png in {d}")
