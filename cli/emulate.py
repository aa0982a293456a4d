"""`roburoc emulate`: the emulated robot on the bus, until Ctrl-C."""

from __future__ import annotations

import signal

import click

from cli.common import bus_option, handle_errors, params_option
from firmware_emulator.clock import CLOCKS
from firmware_emulator.launch import READY


@click.command()
@click.option(
    "--scene",
    default="flat",
    show_default=True,
    metavar="SPEC",
    help="NAME[:key=value,...] or a scene TOML file (see `roburoc sim --help`).",
)
@params_option
@click.option(
    "--clock",
    type=click.Choice(CLOCKS),
    default="realtime",
    show_default=True,
    help="realtime: physics paced by the wall clock. lockstep: one SYNC period per SYNC.",
)
@bus_option
@click.option(
    "--log",
    "log_path",
    metavar="FILE",
    default=None,
    help="Write ground truth (/truth/state) to this MCAP file.",
)
@click.option(
    "--fault",
    "faults",
    multiple=True,
    metavar="SPEC",
    help="Inject a fault: silence:node=ID|NAME,at=SECONDS (after the node is operational).",
)
@handle_errors
def emulate(
    scene: str,
    params_file: str | None,
    clock: str,
    bus: str | None,
    log_path: str | None,
    faults: tuple[str, ...],
) -> None:
    """Run the 16 firmware nodes of RobuROC6 around a pybullet world.

    With the default transport the bus is served with python-can-remote on 127.0.0.1 only;
    attach a driver (`roburoc drive`) or any python-can tool, e.g.
    `python -m can.logger -i remote -c ws://127.0.0.1:54701`.
    """
    from firmware_emulator.emulator import Emulator, parse_fault
    from roburoc_driver.bus import resolve_bus_spec
    from roburoc_driver.model.params import load_params
    from roburoc_driver.model.terrain import parse_scene

    params = load_params(params_file)
    sc = parse_scene(scene, params.physics.ground_mu)
    spec = resolve_bus_spec(bus)
    fault_list = tuple(parse_fault(f) for f in faults)
    em = Emulator(params, sc, spec, clock, log_path, fault_list)
    stop = {"now": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["now"] = True
        em._stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        em.start()
        click.echo(
            f"{READY}: {len(em.nodes)} nodes on {spec} ({spec.source}); scene {sc.spec()}; "
            f"clock {clock}"
        )
        while not em.wait(0.2):
            pass
    finally:
        em.stop()
    if em.error is not None:
        raise click.ClickException(f"emulator failed: {em.error}")
