"""`roburoc bench`: speed and capacity, measured (never asserted by tests)."""

from __future__ import annotations

import os
import platform
import shutil
import tempfile
from pathlib import Path as FsPath

import click

from cli.common import handle_errors, params_option, print_json


@click.group()
def bench() -> None:
    """Benchmarks: `loop` (real-time loop lateness against the emulator) and `forces` (fast
    against reference contact-force solver)."""


def machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


@bench.command("loop")
@click.option(
    "--seconds", type=float, default=10.0, show_default=True, help="Loop time per configuration, s."
)
@params_option
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--out", metavar="DIR", default=None, help="Keep the runs' logs here.")
@click.option(
    "--bus",
    metavar="SPEC",
    default=None,
    help="socketcan:CHANNEL or remote:ws://127.0.0.1:PORT (default: a private port).",
)
@handle_errors
def loop(
    seconds: float, params_file: str | None, as_json: bool, out: str | None, bus: str | None
) -> None:
    """Lateness p50/p99/max and overruns of the realtime loop at 100 Hz and 500 Hz, and the
    lockstep real-time factor at 100 Hz, each against a fresh emulator process."""
    from roburoc_driver.bench.loop import run_loop_bench
    from roburoc_driver.errors import ConfigError
    from roburoc_driver.model.params import load_params

    if not 1.0 <= seconds <= 600:
        raise ConfigError("--seconds must be in [1, 600]")
    params = load_params(params_file)
    base = FsPath(out) if out else FsPath(tempfile.mkdtemp(prefix="roburoc-bench-"))
    say = (lambda m: None) if as_json else (lambda m: click.echo(m, err=True))
    try:
        rows = run_loop_bench(params, params_file, seconds, base, bus, say)
    finally:
        if not out:
            shutil.rmtree(base, ignore_errors=True)
    result = {"machine": machine(), "seconds": seconds, "runs": rows}
    if as_json:
        print_json(result)
        return
    click.echo(f"machine: {machine()}")
    click.echo(
        f"{'clock':<9} {'rate':>6} {'ticks':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} "
        f"{'overruns':>8} {'skipped':>7} {'bus %':>6} {'RTF':>6}"
    )
    for r in rows:
        click.echo(
            f"{r['clock']:<9} {r['rate_hz']:>6g} {r['ticks']:>6} {r['lateness_p50_ms']:>7.3f} "
            f"{r['lateness_p99_ms']:>7.3f} {r['lateness_max_ms']:>7.2f} {r['overruns']:>8} "
            f"{r['skipped_deadlines']:>7} "
            f"{r['bus_load_percent']:>6.1f} {r['real_time_factor']:>6.2f}"
        )


@bench.command("forces")
@click.option(
    "--problems",
    type=int,
    default=1000,
    show_default=True,
    help="Problems from quasi-static step crossings.",
)
@click.option("--seed", type=int, default=0, show_default=True)
@params_option
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@handle_errors
def forces(problems: int, seed: int, params_file: str | None, as_json: bool) -> None:
    """Median and p99 solve time of the fast and the reference (cvxpy + Clarabel) contact-force
    solvers on the same problems, the speed-up, and their largest disagreement."""
    from roburoc_driver.bench.forces import run_forces_bench
    from roburoc_driver.errors import ConfigError
    from roburoc_driver.model.params import load_params

    if not 10 <= problems <= 100_000:
        raise ConfigError("--problems must be in [10, 100000]")
    result = run_forces_bench(problems, seed, load_params(params_file)) | {"machine": machine()}
    if as_json:
        print_json(result)
        return
    for key, value in result.items():
        click.echo(f"{key:>24}: {value:.4g}" if isinstance(value, float) else f"{key:>24}: {value}")
