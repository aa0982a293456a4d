"""CiA 301 network management: NMT commands and states, COB-ID function codes."""

from __future__ import annotations

from enum import IntEnum


class NmtCommand(IntEnum):
    """Byte 0 of an NMT frame (COB-ID 0x000); byte 1 is the node id, 0 for all."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(IntEnum):
    """The state byte of a heartbeat (0 is the boot-up message)."""

    INITIALISING = 0
    STOPPED = 4
    OPERATIONAL = 5
    PRE_OPERATIONAL = 127


NMT_STATE_NAMES = {
    NmtState.INITIALISING: "INITIALISING",
    NmtState.STOPPED: "STOPPED",
    NmtState.OPERATIONAL: "OPERATIONAL",
    NmtState.PRE_OPERATIONAL: "PRE-OPERATIONAL",
}

ALL_NODES = 0

# COB-ID function codes (pre-defined connection set); a node's COB-ID is base + node id.
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080
COB_TPDO1 = 0x180
COB_RPDO1 = 0x200
COB_SDO_TX = 0x580
COB_SDO_RX = 0x600
COB_HEARTBEAT = 0x700
NODE_ID_MASK = 0x7F


def nmt_frame(command: NmtCommand, node_id: int = ALL_NODES) -> bytes:
    """The two data bytes of an NMT command frame."""
    return bytes([int(command), node_id])
