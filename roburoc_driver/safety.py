"""Safety supervisor: decides, from bus facts only, whether the robot must stop now."""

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


def check(
    snap: Snapshot,
    silent: list[int],
    not_operational: list[tuple[int, int]],
    emcy: list[tuple[int, int]],
    enabled: bool,
) -> StopReason | None:
    """The first reason to stop, most specific first; None when all is well."""
    for node in silent:
        return StopReason(
            "silent-node",
            node_name(node),
            f"{node_name(node)} (node {node}) is silent: its heartbeat stopped",
        )
    for node, state in not_operational:
        return StopReason(
            "nmt-state",
            node_name(node),
            f"{node_name(node)} (node {node}) left OPERATIONAL (state {state})",
        )
    for node, code in emcy:
        return StopReason(
            "emcy", node_name(node), f"{node_name(node)} (node {node}) sent EMCY 0x{code:04X}"
        )
    if enabled:
        for node, d in zip(DRIVE_IDS, snap.drives, strict=True):
            if d.state in (State402.FAULT, State402.FAULT_REACTION_ACTIVE):
                return StopReason(
                    "drive-fault",
                    node_name(node),
                    f"{node_name(node)} (node {node}) in {d.state.value}",
                )
    for node, pressed in zip(BUMPER_IDS, snap.bumpers, strict=True):
        if pressed:
            return StopReason("bumper", node_name(node), f"{node_name(node)} pressed")
    return None
