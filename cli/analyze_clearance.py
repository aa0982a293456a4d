"""`roburoc analyze clearance`: largest step crossed (÷ r) against mu, physics deciding."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path as FsPath

import click

from cli.common import handle_errors, params_option, parse_list, print_json
from roburoc_driver.control.registry import controller_names


@click.command("clearance")
@click.option("--mu", "mus", required=True, metavar="LIST", help="Frictions: 0.4,0.6 or 0.4:1:0.2.")
@click.option(
    "--steps", type=int, default=5, show_default=True, help="Bisection steps in [0, 1.4 r]."
)
@params_option
@click.option("--jobs", type=int, default=None, help="Parallel workers (default: CPU cores).")
@click.option("--json", "as_json", is_flag=True, help="A JSON list of rows.")
@click.option(
    "--out",
    metavar="DIR",
    default=None,
    help="Runs, clearance.json and clearance.png here (default runs/clearance-<ts>).",
)
@handle_errors
def clearance(
    mus: str,
    steps: int,
    params_file: str | None,
    jobs: int | None,
    as_json: bool,
    out: str | None,
) -> None:
    """For each mu the largest step height / wheel radius crossed in lockstep emulator runs
    with `optimal` and with `equal-rate` (bisection over runs), and the quasi-static bound of
    the planar model (force-feasible crossing inside the friction cones and torque limits)."""
    import json

    from roburoc_driver.errors import ConfigError
    from roburoc_driver.experiments.quasistatic import quasi_static_max_step
    from roburoc_driver.model.params import load_params

    params = load_params(params_file)
    mu_list = parse_list(mus, "--mu")
    if any(not 0 < m <= 3 for m in mu_list):
        raise ConfigError("--mu values must be in (0, 3]")
    if not 1 <= steps <= 12:
        raise ConfigError("--steps must be in [1, 12]")
    n_jobs = jobs or os.cpu_count() or 1
    if n_jobs < 1:
        raise ConfigError("--jobs must be >= 1")
    from roburoc_driver.experiments.simrun import make_run_dir
    from roburoc_driver.experiments.step_runs import bisect_worker

    base = make_run_dir(out, "clearance-")
    results: dict[tuple[float, str], dict] = {}
    with ProcessPoolExecutor(max_workers=n_jobs) as pool:
        futures = [
            pool.submit(bisect_worker, params_file, m, c, steps, str(base))
            for m in mu_list
            for c in controller_names(crossing=True)
        ]
        with click.progressbar(
            length=len(futures), label="bisections", file=click.get_text_stream("stderr")
        ) as bar:
            for fut in as_completed(futures):
                res = fut.result()
                results[(res["mu"], res["controller"])] = res
                bar.update(1)
    rows = [
        {
            "mu": m,
            "optimal_h_over_r": results[(m, "optimal")]["h_over_r"],
            "equal_rate_h_over_r": results[(m, "equal-rate")]["h_over_r"],
            "quasi_static_h_over_r": quasi_static_max_step(params, m),
        }
        for m in mu_list
    ]
    detail = {"rows": rows, "bisections": list(results.values())}
    (base / "clearance.json").write_text(json.dumps(detail, indent=2, default=float))
    _plot(rows, base / "clearance.png")
    if as_json:
        print_json(rows)
        return
    click.echo(f"{'mu':>5} {'optimal':>8} {'equal-rate':>10} {'quasi-static':>12}   (h / r)")
    for r in rows:
        click.echo(
            f"{r['mu']:>5g} {r['optimal_h_over_r']:>8.3f} {r['equal_rate_h_over_r']:>10.3f} "
            f"{r['quasi_static_h_over_r']:>12.3f}"
        )
    click.echo(f"runs, clearance.json and clearance.png in {base}")


def _plot(rows: list[dict], out: FsPath) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mu = [r["mu"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(mu, [r["optimal_h_over_r"] for r in rows], "o-", label="optimal (emulator)")
    ax.plot(mu, [r["equal_rate_h_over_r"] for r in rows], "s-", label="equal-rate (emulator)")
    ax.plot(mu, [r["quasi_static_h_over_r"] for r in rows], "k--", label="quasi-static bound")
    ax.set_xlabel("mu")
    ax.set_ylabel("largest step crossed / wheel radius")
    ax.set_title("step clearance against friction")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
