"""Safety supervisor: decides, from bus facts only, whether the robot must stop now.

EMCY by what they say (CiA 301 error code classes): a communication error a node only
reports (0x81xx, 0x82xx: a PDO of the wrong length, a CAN overrun, error passive) is logged
and counted and stops the run only when more than ``comm_emcy_limit`` of them arrive within
``comm_emcy_window_s`` (``roburoc6.toml`` [bus]); every other code - current, voltage,
temperature, hardware, software, an unknown or manufacturer code, and the communication
errors a node reacts to (0x8130 master heartbeat lost, 0x8250 RPDO timeout: the drive is in
FAULT) - is a device fault: a safe stop naming the node.
"""

from __future__ import annotations

from dataclasses import dataclass

from roburoc_driver.devices.proxies import Snapshot
from roburoc_driver.protocol.cia402 import State402
from roburoc_driver.protocol.nodes import BUMPER_IDS, DRIVE_IDS, node_name


@dataclass(frozen=True)
class StopReason:
    kind: str  # "silent-node", "nmt-state", "emcy", "drive-fault", "bumper"
    node: str | None
    text: str


REACTING_COMM_CODES = frozenset({0x8130, 0x8250})  # the node faulted: a device fault


def is_communication(code: int) -> bool:
    """An EMCY a node only reports (no fault reaction): tolerated up to a rate."""
    return 0x8100 <= code <= 0x82FF and code not in REACTING_COMM_CODES


def comm_window(
    times: tuple[float, ...], emcy: list[tuple[int, int]], t: float, window_s: float
) -> tuple[float, ...]:
    """The times of the communication EMCY within ``window_s`` before ``t``, this tick's
    added (bounded: the window holds what arrived in it, no history beyond)."""
    new = sum(1 for _, code in emcy if is_communication(code))
    return tuple(x for x in times if t - x < window_s) + (t,) * new


def check(
    snap: Snapshot,
    silent: list[int],
    not_operational: list[tuple[int, int]],
    emcy: list[tuple[int, int]],
    enabled: bool,
    comm_emcy: tuple[int, int, float] = (0, 0, 1.0),
) -> StopReason | None:
    """The first reason to stop, most specific first; None when all is well.

    ``comm_emcy``: communication EMCY in the window, the limit, the window (s)."""
    if silent:
        node = silent[0]
        text = f"{node_name(node)} (node {node}) is silent: its heartbeat stopped"
        if len(silent) > 1:  # all of them at once: the bus itself went away
            names = ", ".join(node_name(n) for n in silent)
            text = f"{len(silent)} nodes are silent: their heartbeats stopped ({names})"
        return StopReason("silent-node", node_name(node), text)
    for node, state in not_operational:
        return StopReason(
            "nmt-state",
            node_name(node),
            f"{node_name(node)} (node {node}) left OPERATIONAL (state {state})",
        )
    for node, code in emcy:
        if is_communication(code):
            continue
        return StopReason(
            "emcy", node_name(node), f"{node_name(node)} (node {node}) sent EMCY 0x{code:04X}"
        )
    count, limit, window = comm_emcy
    if count > limit:
        node = next((n for n, c in reversed(emcy) if is_communication(c)), None)
        name = node_name(node) if node is not None else None
        return StopReason(
            "emcy-rate",
            name,
            f"{count} communication EMCY within {window:g} s (limit {limit}), the last from "
            f"{name} (node {node})",
        )
    for node, d in zip(DRIVE_IDS, snap.drives, strict=True):
        # enabling never resets a fault: a drive in FAULT stops the run in every phase
        if d.state is State402.FAULT or (enabled and d.state is State402.FAULT_REACTION_ACTIVE):
            return StopReason(
                "drive-fault",
                node_name(node),
                f"{node_name(node)} (node {node}) in {d.state.value}: clear it with "
                f"`roburoc nodes fault-reset {node_name(node)}`",
            )
    for node, pressed in zip(BUMPER_IDS, snap.bumpers, strict=True):
        if pressed:
            return StopReason("bumper", node_name(node), f"{node_name(node)} pressed")
    return None
