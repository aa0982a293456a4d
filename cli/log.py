"""`roburoc log`: look at a run's logs (a run directory or one MCAP file)."""

from __future__ import annotations

import click

from cli.common import handle_errors, print_json

RUN_HELP = "RUN is a run directory (driver.mcap, emulator.mcap) or one MCAP file."


@click.group("log")
def log() -> None:
    """Look at a recorded run: info, summary, plot, export, can, replay, compare.

    Every command takes a run directory (runs/<timestamp>, with driver.mcap and
    emulator.mcap) or a single MCAP file. A file cut short (a killed writer) is read to
    its last complete chunk and the output says how much was recovered.
    """


def _fmt(v: object) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


@log.command("info")
@click.argument("run")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@handle_errors
def info(run: str, as_json: bool) -> None:
    """Duration, topics (message counts, schema names), nodes seen on the bus, events and
    safe stops, and each file's health. RUN is a run directory or one MCAP file."""
    from roburoc_driver.analysis.logsummary import file_info
    from roburoc_driver.logs.inspect import run_files

    files = [f for f in run_files(run) if f is not None]
    infos = [file_info(f) for f in files]
    if as_json:
        print_json(infos)
        return
    for i in infos:
        click.echo(f"{i['file']}  ({i['profile']})")
        click.echo(f"  duration: {i['duration_s']:.3f} s, {i['messages']} messages")
        click.echo(f"  health:   {i['health']}")
        click.echo("  topics:")
        for topic, t in i["topics"].items():
            click.echo(f"    {topic:<20} {t['messages']:>9}  {t['schema']}")
        if "nodes" in i:
            click.echo(f"  nodes on the bus ({len(i['nodes'])}): frames")
            for name, n in i["nodes"].items():
                click.echo(f"    {name:<24} {n:>9}")
        click.echo(f"  events ({len(i['events'])}):")
        for e in i["events"]:
            node = f" [{e['node']}]" if e.get("node") else ""
            click.echo(f"    {e['t']:9.3f} s  {e['kind']:<10}{node} {e['text']}")
        for e in i.get("emcys", []):
            click.echo(f"    EMCY {e['node']} {e['code']} {e['text']}")
        if "safe_stops" in i:
            click.echo(f"  safe stops: {len(i['safe_stops'])}")


SUMMARY_KEYS = (
    "distance_m",
    "final_x_m",
    "final_y_m",
    "lateral_error_rms_m",
    "lateral_error_max_m",
    "heading_error_rms_rad",
    "goal_distance_m",
    "torque_total_variation",
    "ticks",
    "rate_hz",
    "lateness_p50_ms",
    "lateness_p90_ms",
    "lateness_p99_ms",
    "lateness_max_ms",
    "overruns",
    "skipped_deadlines",
    "missing_tpdo_ticks",
    "bad_frames",
    "emcy",
    "frames",
    "bus_load_percent",
    "safe_stops",
    "completed",
    "loop_s",
    "wall_s",
    "real_time_factor",
)


@log.command("summary")
@click.argument("run")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option(
    "--path",
    "path_spec",
    metavar="SPEC",
    default=None,
    help="The path to measure the errors against (default: the planner's, from /driver/reference).",
)
@handle_errors
def summary(run: str, as_json: bool, path_spec: str | None) -> None:
    """The figures `roburoc sim` prints, recomputed from the logs alone (tracking errors
    from ground truth when emulator.mcap is there), plus per-node frame counts, decode
    errors, EMCYs, bus load over time and loop lateness percentiles."""
    from roburoc_driver.analysis.logsummary import summarize

    s = summarize(run, path_spec)
    if as_json:
        print_json(s)
        return
    click.echo(f"run: {s['run']}")
    for name, health in s["files"].items():
        click.echo(f"  {name}: {health}")
    if s.get("path"):
        click.echo(f"  path: {s['path']}")
    click.echo("summary:")
    for k in SUMMARY_KEYS:
        if k in s:
            click.echo(f"  {k:>24}: {_fmt(s[k])}")
    for reason in s.get("safe_stop_reasons", []):
        click.echo(f"  safe stop: {reason}")
    for e in s.get("emcys", []):
        click.echo(f"  EMCY: {e['node']} {e['code']} {e['text']}")
    series = s.get("bus_load_series")
    if series and series["percent"]:
        p = series["percent"]
        click.echo(
            f"  bus load per {series['bin_s']:g} s: mean {sum(p) / len(p):.1f} %, "
            f"max {max(p):.1f} %"
        )
    if s.get("frames_per_node"):
        click.echo("frames per node:")
        for node, kinds in s["frames_per_node"].items():
            parts = ", ".join(f"{k} {n}" for k, n in kinds.items())
            click.echo(f"  {node:<20} {sum(kinds.values()):>8}  ({parts})")
