"""`roburoc nodes`: who is on the bus, in which NMT state, with which errors."""

from __future__ import annotations

import sys
import time

import click

from cli.common import bus_option, handle_errors, params_option, print_json


@click.group(invoke_without_command=True)
@bus_option
@params_option
@click.option(
    "--listen",
    type=float,
    default=1.0,
    show_default=True,
    help="Seconds to listen for heartbeats and EMCY.",
)
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="A JSON list of {id, name, state, heartbeat_age_s, errors}.",
)
@handle_errors
@click.pass_context
def nodes(
    ctx: click.Context, bus: str | None, params_file: str | None, listen: float, as_json: bool
) -> None:
    """List the 16 nodes of the node table: id, name, NMT state, heartbeat age, errors (EMCY
    seen and the error register/field read by SDO). Passive except for those SDO reads; exit
    1 if a node is missing. `roburoc nodes fault-reset NODE`: clear a drive's fault."""
    if ctx.invoked_subcommand is not None:
        return
    import canopen.sdo.exceptions

    from roburoc_driver.bus import open_bus, resolve_bus_spec
    from roburoc_driver.errors import ConfigError
    from roburoc_driver.model.params import load_params
    from roburoc_driver.network import Master
    from roburoc_driver.protocol.nmt import NMT_STATE_NAMES

    if not 0.1 <= listen <= 60:
        raise ConfigError("--listen must be in [0.1, 60] s")
    params = load_params(params_file)
    master = Master(open_bus(resolve_bus_spec(bus)), params)
    try:
        time.sleep(listen)
        # Freeze the heartbeat times first: later heartbeats must not make an age negative.
        last_seen = {i: h.last_heartbeat for i, h in master.health.items()}
        now = time.monotonic()
        rows = []
        for h in master.health.values():
            seen = last_seen[h.spec.node_id]
            age = None if seen is None else now - seen
            errors = [f"0x{c:04X}" for c in h.errors]
            if age is not None and age < listen + 0.5:
                node = master.remote[h.spec.node_id]
                try:
                    reg = node.sdo[0x1001].raw
                    last = node.sdo[0x1003][1].raw
                    if reg:
                        errors.append(f"register 0x{reg:02X}")
                    if last and f"0x{last & 0xFFFF:04X}" not in errors:
                        errors.append(f"0x{last & 0xFFFF:04X}")
                except canopen.sdo.exceptions.SdoError:
                    errors.append("no SDO answer")
            rows.append(
                {
                    "id": h.spec.node_id,
                    "name": h.spec.name,
                    "state": NMT_STATE_NAMES.get(h.nmt_state, "MISSING")
                    if age is not None
                    else "MISSING",
                    "heartbeat_age_s": None if age is None else round(age, 3),
                    "errors": errors,
                }
            )
    finally:
        master.close()
    if as_json:
        print_json(rows)
    else:
        click.echo(f"{'id':>3}  {'name':<20} {'state':<16} {'heartbeat age':>13}  errors")
        for r in rows:
            age = "-" if r["heartbeat_age_s"] is None else f"{r['heartbeat_age_s']:.3f} s"
            errors = ", ".join(r["errors"]) or "-"
            click.echo(f"{r['id']:>3}  {r['name']:<20} {r['state']:<16} {age:>13}  {errors}")
    if any(r["state"] == "MISSING" for r in rows):
        sys.exit(1)
