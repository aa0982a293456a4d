"""`roburoc analyze clearance`: largest step crossed (÷ r) against mu, physics deciding."""

from __future__ import annotations

import math
from pathlib import Path as FsPath

import click

from cli.common import handle_errors, params_option, parse_list, print_json
from cli.sweeps import cluster_spec, run_cli_sweep, sweep_dir, sweep_options
from roburoc_driver.control.registry import controller_names


def _col(controller: str) -> str:
    return controller.replace("-", "_") + "_h_over_r"


@click.command("clearance")
@click.option("--mu", "mus", required=True, metavar="LIST", help="Frictions: 0.4,0.6 or 0.4:1:0.2.")
@click.option(
    "--steps", type=int, default=5, show_default=True, help="Bisection steps in [0, 1.4 r]."
)
@click.option(
    "--resolution",
    type=float,
    default=None,
    metavar="H/R",
    help="Bisect until the interval is at most this, in wheel radii (0.02: 7 steps); "
    "overrides --steps.",
)
@click.option(
    "--controllers",
    default=",".join(controller_names(crossing=True)),
    show_default=True,
    help="Comma-separated crossing controllers.",
)
@params_option
@sweep_options
@click.option("--json", "as_json", is_flag=True, help="A JSON list of rows.")
@click.option(
    "--out",
    metavar="DIR",
    default=None,
    help="Runs, results.jsonl, clearance.json and clearance.png here (default "
    "runs/clearance-<ts>).",
)
@handle_errors
def clearance(
    mus: str,
    steps: int,
    resolution: float | None,
    controllers: str,
    params_file: str | None,
    jobs: int | None,
    scheduler: str | None,
    scheduler_file: str | None,
    resume: str | None,
    as_json: bool,
    out: str | None,
) -> None:
    """For each mu the largest step height / wheel radius crossed in lockstep emulator runs
    with each crossing controller (a bisection over runs: each height one Dask trial, the
    bisections in parallel), and the quasi-static bound of the planar model (force-feasible
    crossing inside the friction cones and torque limits)."""
    import json

    from roburoc_driver.errors import ConfigError, RoburocError
    from roburoc_driver.experiments.crossing import bisection_steps
    from roburoc_driver.experiments.quasistatic import quasi_static_max_step
    from roburoc_driver.experiments.step_runs import H_MAX_OVER_R, clearance_chain
    from roburoc_driver.model.params import load_params

    params = load_params(params_file)
    mu_list = parse_list(mus, "--mu")
    if any(not 0 < m <= 3 for m in mu_list):
        raise ConfigError("--mu values must be in (0, 3]")
    if resolution is not None:
        if not (math.isfinite(resolution) and 0.001 <= resolution <= H_MAX_OVER_R):
            raise ConfigError(f"--resolution must be in [0.001, {H_MAX_OVER_R}] (wheel radii)")
        steps = bisection_steps(resolution, 0.0, H_MAX_OVER_R)
    if not 1 <= steps <= 12:
        raise ConfigError("--steps must be in [1, 12]")
    names = [c.strip() for c in controllers.split(",") if c.strip()]
    known = controller_names(crossing=True)
    if not names or any(c not in known for c in names):
        raise ConfigError(f"--controllers: choose from {', '.join(known)}")
    spec = cluster_spec(jobs, scheduler, scheduler_file)
    base = sweep_dir(out, resume, "clearance-")
    chains = [clearance_chain(params_file, m, c, steps, str(base)) for m in mu_list for c in names]
    outcome = run_cli_sweep(
        chains, base, spec, params_file, resume is not None, as_json, len(chains) * (steps + 1)
    )
    results = {(r["mu"], r["controller"]): r for r in outcome.results}
    rows = [
        {
            "mu": m,
            **{_col(c): results[(m, c)]["h_over_r"] for c in names},
            "quasi_static_h_over_r": quasi_static_max_step(params, m),
        }
        for m in mu_list
    ]
    detail = {
        "rows": rows,
        "steps": steps,
        "resolution_h_over_r": H_MAX_OVER_R / 2**steps,
        "bisections": outcome.results,
    }
    (base / "clearance.json").write_text(json.dumps(detail, indent=2, default=float))
    _plot(rows, names, base / "clearance.png")
    failed = [r for r in outcome.results if r["h_over_r"] is None]
    if as_json:
        print_json(rows)
    else:
        click.echo(
            f"{'mu':>5} " + " ".join(f"{c:>14}" for c in names) + f" {'quasi-static':>12}   (h / r,"
            f" resolution {H_MAX_OVER_R / 2**steps:.4f})"
        )
        for r in rows:
            cells = " ".join(
                f"{'failed':>14}" if r[_col(c)] is None else f"{r[_col(c)]:>14.3f}" for c in names
            )
            click.echo(f"{r['mu']:>5g} {cells} {r['quasi_static_h_over_r']:>12.3f}")
        click.echo(f"runs, results.jsonl, clearance.json and clearance.png in {base}")
    if failed:
        raise RoburocError(f"{len(failed)} bisection(s) ended on a failed trial (see stderr)")


def _plot(rows: list[dict], names: list[str], out: FsPath) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mu = [r["mu"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c, marker in zip(names, "os^dv<>", strict=False):
        h = [math.nan if r[_col(c)] is None else r[_col(c)] for r in rows]
        ax.plot(mu, h, marker + "-", label=f"{c} (emulator)")
    ax.plot(mu, [r["quasi_static_h_over_r"] for r in rows], "k--", label="quasi-static bound")
    ax.set_xlabel("mu")
    ax.set_ylabel("largest step crossed / wheel radius")
    ax.set_title("step clearance against friction")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
