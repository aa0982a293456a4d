"""`roburoc nodes fault-reset NODE...`: the operator's CiA 402 fault reset of drives."""

from __future__ import annotations

import sys
import time

import click

from cli.common import bus_option, handle_errors, params_option


@click.command("fault-reset")
@click.argument("names", nargs=-1, required=True, metavar="NODE...")
@bus_option
@params_option
@handle_errors
def fault_reset(names: tuple[str, ...], bus: str | None, params_file: str | None) -> None:
    """CiA 402 fault reset of each drive NODE (id or name; `drives`: all six) by SDO: the
    controlword's bit 7 rising edge, then the statusword read back. Prints the fault it
    cleared (0x603F). Exit 1 if a drive is still in FAULT (the cause persists) or does not
    answer. The driver never resets a fault by itself."""
    import canopen.sdo.exceptions

    from roburoc_driver.bus import open_bus, resolve_bus_spec
    from roburoc_driver.errors import ConfigError
    from roburoc_driver.model.params import load_params
    from roburoc_driver.network import Master, describe
    from roburoc_driver.protocol.cia402 import CW_DISABLE_VOLTAGE, CW_FAULT_RESET, State402
    from roburoc_driver.protocol.cia402 import state_from_statusword as state_of
    from roburoc_driver.protocol.nodes import DRIVE_IDS, resolve_node

    ids: list[int] = []
    for name in names:
        if name == "drives":
            ids += DRIVE_IDS
            continue
        spec = resolve_node(name)
        if spec.device_type != "drive":
            raise ConfigError(f"{name}: only drives have a CiA 402 fault to reset")
        ids.append(spec.node_id)
    master = Master(open_bus(resolve_bus_spec(bus)), load_params(params_file))
    failed = False
    try:
        for node_id in dict.fromkeys(ids):
            sdo = master.remote[node_id].sdo
            try:
                before = state_of(sdo[0x6041].raw)
                if before is not State402.FAULT:
                    click.echo(f"{describe(node_id)}: {before.value}, no fault to reset")
                    continue
                code = sdo[0x603F].raw
                sdo[0x6040].raw = CW_DISABLE_VOLTAGE
                sdo[0x6040].raw = CW_FAULT_RESET  # the rising edge of bit 7
                time.sleep(0.05)
                after = state_of(sdo[0x6041].raw)
            except canopen.sdo.exceptions.SdoError as exc:
                click.echo(f"{describe(node_id)}: no SDO answer ({exc})", err=True)
                failed = True
                continue
            failed |= after is State402.FAULT
            click.echo(f"{describe(node_id)}: FAULT 0x{code:04X} reset -> {after.value}")
    finally:
        master.close()
    if failed:
        sys.exit(1)
