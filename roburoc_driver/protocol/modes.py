"""Operating modes carried on the bus, shared by the driver and the firmware."""

from __future__ import annotations

from enum import Enum


class DriveMode(Enum):
    """CiA 402 modes of operation used by the robot (object 0x6060)."""

    CSV = 9  # cyclic synchronous velocity
    CST = 10  # cyclic synchronous torque


class PumpMode(Enum):
    """Pump node object 0x2000 (manufacturer specific)."""

    PASSIVE = 0  # valves open: pitch joints form a free mechanical differential
    LOCKED = 1  # valves closed: pitch joints held where they are
    ACTIVE = 2  # pump drives the pitch joints to the target angle
    TORQUE = 3  # pump puts a set torque on the coupled pitch joints (object 0x2002)
