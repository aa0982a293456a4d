"""`roburoc drive`: the driver against whatever is on the bus (emulator or robot)."""

from __future__ import annotations

import sys

import click

from cli.common import (
    EXIT_SAFE_STOP,
    bus_option,
    handle_errors,
    live_option,
    params_option,
    print_json,
    realtime_option,
    run_options,
)
from roburoc_driver.protocol.clock import CLOCKS


@click.command()
@bus_option
@params_option
@realtime_option
@run_options()
@click.option(
    "--clock",
    type=click.Choice(CLOCKS),
    default="realtime",
    show_default=True,
    help="How the emulator on the bus runs (lockstep: wait for every TPDO).",
)
@click.option("--log", "log_path", metavar="FILE", default=None, help="Write the driver MCAP here.")
@live_option
@handle_errors
def drive(
    bus: str | None,
    params_file: str | None,
    scene: str,
    path_spec: str,
    controller: str,
    crossing: str,
    speed: float,
    duration: float,
    rate: float,
    configuration: str,
    as_json: bool,
    clock: str,
    log_path: str | None,
    live: int | None,
) -> None:
    """Boot the CANopen network, follow a path in the real-time loop, stop safely.

    Exit codes: 0 done, 1 failed (bus, boot), 2 bad option or file, 3 ended in a safe stop.
    """
    from roburoc_driver.bus import resolve_bus_spec
    from roburoc_driver.loop import RunConfig, run_driver
    from roburoc_driver.model.params import load_params
    from roburoc_driver.model.terrain import parse_scene
    from roburoc_driver.planning.paths import parse_path

    params = load_params(params_file)
    terrain = parse_scene(scene, params.physics.ground_mu)  # the driver's terrain map
    path = parse_path(path_spec)
    cfg = RunConfig(
        path, controller, speed, duration, rate, clock, terrain, crossing, configuration
    )
    spec = resolve_bus_spec(bus)
    progress = (lambda m: click.echo(m, err=True)) if as_json else click.echo
    server = None
    if live is not None:
        import os

        from roburoc_driver.logs.live import LiveServer

        server = LiveServer(live, "roburoc-driver")
        progress(f"live: {server.url} (Foxglove: open connection, Foxglove WebSocket)")
        log_path = log_path or os.devnull  # the live view alone: the same records, no file
    try:
        result = run_driver(params, spec, cfg, log_path, progress, live=server)
    finally:
        if server is not None:
            server.close()
    summary = result.summary()
    if as_json:
        print_json(summary)
    else:
        for key, value in summary.items():
            click.echo(f"{key:>20}: {value}")
    if result.safe_stops:
        sys.exit(EXIT_SAFE_STOP)
