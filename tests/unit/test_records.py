"""Typed device records: checked against the EDS when built, round-trip through the layout."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from roburoc_driver.errors import ProtocolError
from roburoc_driver.protocol import records
from roburoc_driver.protocol.nodes import NODES
from roburoc_driver.protocol.pdo import pdo_layouts
from roburoc_driver.protocol.records import (
    RECORDS,
    DriveCommand,
    DriveStatus,
    PumpStatus,
    Record,
    record_type,
)


def test_every_pdo_of_every_device_has_its_record():
    for spec in NODES:
        for name, layout in pdo_layouts(spec.device_type, spec.node_id).items():
            rec = record_type(spec.device_type, name)
            assert rec._fields == layout.keys


def test_a_misspelt_field_fails_when_the_record_is_built():
    @dataclass(frozen=True)
    class Typo(Record):
        DEVICE = "drive"
        PDO = "tpdo1"
        statusword: int
        torque_actual: float  # EDS: torque_actual_value
        velocity_actual_value: float

    with pytest.raises(ProtocolError, match="torque_actual_value"):
        records._bind(Typo)


def test_fields_out_of_frame_order_fail_too():
    @dataclass(frozen=True)
    class Swapped(Record):
        DEVICE = "pump"
        PDO = "rpdo1"
        pitch_target: float
        pump_mode: int

    with pytest.raises(ProtocolError):
        records._bind(Swapped)


def test_records_round_trip_through_the_eds_layout():
    rpdo = pdo_layouts("drive", 2)["rpdo1"]
    cmd = DriveCommand(controlword=0x0F, target_torque=-8.0, target_velocity=4.0)
    back = DriveCommand.decode(rpdo, cmd.encode(rpdo))
    assert back.controlword == 0x0F and isinstance(back.controlword, int)
    assert back.target_torque == pytest.approx(-8.0)
    assert back.target_velocity == pytest.approx(4.0)
    tpdo = pdo_layouts("drive", 6)["tpdo1"]
    status = DriveStatus.decode(tpdo, bytes.fromhex("370238ffa00f0000"))
    assert status.statusword == 0x0237
    assert status.torque_actual_value == pytest.approx(-200 * 0.04)


def test_a_frame_of_the_wrong_length_is_a_protocol_error():
    with pytest.raises(ProtocolError):
        PumpStatus.decode(pdo_layouts("pump", 7)["tpdo1"], b"\x00")


def test_record_list_is_complete_and_unique():
    assert len({(r.DEVICE, r.PDO) for r in RECORDS}) == len(RECORDS)
