"""Typed device records: one frozen dataclass per PDO payload, its fields named after the
mapped EDS objects (``key_of``) and encoded and decoded through the EDS layout.

The firmware's ``sample()`` returns one and its ``on_rpdo`` receives one; the driver's
proxies decode TPDOs into them and build RPDOs from them.  A field name that does not match
the EDS mapping fails when this module is imported (:func:`_bind`, run below for every
record) and, in code that builds a record, when the type checker runs.
"""

from __future__ import annotations

import dataclasses
import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Self

from roburoc_driver.errors import ProtocolError
from roburoc_driver.protocol.nodes import NODES
from roburoc_driver.protocol.pdo import PdoLayout, pdo_layouts


class Record:
    """Base of the PDO payload dataclasses; ``DEVICE``/``PDO`` name the EDS layout."""

    DEVICE: ClassVar[str]
    PDO: ClassVar[str]
    _fields: ClassVar[tuple[str, ...]] = ()
    _ints: ClassVar[frozenset[str]] = frozenset()

    def values(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in self._fields}

    _int_at: ClassVar[tuple[int, ...]] = ()  # positions of the integer fields
    _get: ClassVar[Callable[[Record], tuple]]  # the fields' values in frame order

    def encode(self, layout: PdoLayout, *, clip: bool = False) -> bytes:
        """Frame bytes through the node's layout (strict unless ``clip``)."""
        # the fields are the layout's entries in frame order (_bind)
        return layout.encode_seq(type(self)._get(self), clip=clip)

    @classmethod
    def decode(cls, layout: PdoLayout, data: bytes) -> Self:
        """The record of a frame; :class:`ProtocolError` when its length is wrong."""
        values = layout.decode_seq(data)
        for i in cls._int_at:
            values[i] = int(values[i])
        return cls(*values)  # type: ignore[call-arg]  # a subclass: its fields, in order


@dataclass(frozen=True)
class DriveCommand(Record):
    DEVICE = "drive"
    PDO = "rpdo1"
    controlword: int
    target_torque: float  # N m at the wheel
    target_velocity: float  # rad/s


@dataclass(frozen=True)
class DriveStatus(Record):
    DEVICE = "drive"
    PDO = "tpdo1"
    statusword: int
    torque_actual_value: float  # N m
    velocity_actual_value: float  # rad/s


@dataclass(frozen=True)
class PumpCommand(Record):
    DEVICE = "pump"
    PDO = "rpdo1"
    pump_mode: int  # protocol.modes.PumpMode value
    pitch_target: float  # rad, front pitch joint; the rear mirrors it
    joint_torque_target: float  # N m on the front pitch joint (TORQUE); rear: opposite


@dataclass(frozen=True)
class PumpStatus(Record):
    DEVICE = "pump"
    PDO = "tpdo1"
    front_pitch_angle: float  # rad
    rear_pitch_angle: float  # rad
    pressure: float  # bar
    pump_mode_actual: int


@dataclass(frozen=True)
class InclinometerSample(Record):
    DEVICE = "inclinometer"
    PDO = "tpdo1"
    slope_long16: float  # rad, pitch of the module
    slope_lateral16: float  # rad, roll of the module


@dataclass(frozen=True)
class UltrasonicSample(Record):
    DEVICE = "ultrasonic"
    PDO = "tpdo1"
    range: float  # m
    range_status: int  # bit 0: an echo came back


@dataclass(frozen=True)
class BumperSample(Record):
    DEVICE = "bumper"
    PDO = "tpdo1"
    read_input_1h_to_8h: int  # bit 0: pressed


@dataclass(frozen=True)
class ImuSample(Record):
    DEVICE = "imu"
    PDO = "tpdo1"
    yaw_rate: float  # rad/s, bias included
    acceleration_x: float  # m/s^2, specific force in the body frame
    acceleration_y: float
    acceleration_z: float


@dataclass(frozen=True)
class GnssFix(Record):
    DEVICE = "gnss"
    PDO = "tpdo1"
    position_east: float  # m
    position_north: float  # m


RECORDS: tuple[type[Record], ...] = (
    DriveCommand,
    DriveStatus,
    PumpCommand,
    PumpStatus,
    InclinometerSample,
    UltrasonicSample,
    BumperSample,
    ImuSample,
    GnssFix,
)


def record_type(device_type: str, pdo: str) -> type[Record]:
    for rec in RECORDS:
        if device_type == rec.DEVICE and pdo == rec.PDO:
            return rec
    raise ProtocolError(f"no record for {device_type}.{pdo}")


def _bind(rec: type[Record]) -> None:
    """Check the record's fields against the EDS mapping, in frame order; remember which
    fields are integers (decoded values are floats)."""
    node = next(n for n in NODES if n.device_type == rec.DEVICE)
    layout = pdo_layouts(rec.DEVICE, node.node_id).get(rec.PDO)
    if layout is None:
        raise ProtocolError(f"{rec.__name__}: {rec.DEVICE}.eds maps no {rec.PDO}")
    fields = dataclasses.fields(rec)  # type: ignore[arg-type]
    names = tuple(f.name for f in fields)
    if names != layout.keys:
        raise ProtocolError(
            f"{rec.__name__} fields {names} do not match {rec.DEVICE}.eds {rec.PDO} {layout.keys}"
        )
    rec._fields = names
    rec._ints = frozenset(f.name for f in fields if f.type in ("int", int))
    rec._int_at = tuple(i for i, f in enumerate(fields) if f.name in rec._ints)
    get = operator.attrgetter(*names)
    rec._get = get if len(names) > 1 else lambda r: (get(r),)


for _rec in RECORDS:
    _bind(_rec)
