"""Protocol: PDO bytes against the EDS, scaling both ways, the CiA 402 state machine, budget."""

import struct

import pytest

from roburoc_driver.errors import EncodeError, ProtocolError
from roburoc_driver.model.params import load_params
from roburoc_driver.protocol.budget import frame_bits_worst, load_percent, traffic
from roburoc_driver.protocol.cia402 import (
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    State402,
    enable_controlword,
    next_state,
    state_from_statusword,
    statusword,
)
from roburoc_driver.protocol.nodes import NODES
from roburoc_driver.protocol.od import object_dictionary
from roburoc_driver.protocol.pdo import pdo_layouts


def test_drive_rpdo_golden_bytes():
    rpdo = pdo_layouts("drive", 3)["rpdo1"]
    assert rpdo.cob_id == 0x203
    # controlword 0x000F, 12 N m = 300 per mille of 40 N m, -2.5 rad/s = -2500 mrad/s
    data = rpdo.encode({"controlword": 0x0F, "target_torque": 12.0, "target_velocity": -2.5})
    assert data == bytes.fromhex("0f002c013cf6ffff")


def test_drive_tpdo_golden_bytes_decode():
    tpdo = pdo_layouts("drive", 6)["tpdo1"]
    assert tpdo.cob_id == 0x186
    values = tpdo.decode(bytes.fromhex("370238ffa00f0000"))
    assert values["statusword"] == 0x0237
    assert values["torque_actual_value"] == pytest.approx(-200 * 0.04)
    assert values["velocity_actual_value"] == pytest.approx(4.0)


def test_every_pdo_layout_matches_its_mapping_objects():
    for node in NODES:
        od = object_dictionary(node.device_type, node.node_id)
        for name, layout in pdo_layouts(node.device_type, node.node_id).items():
            mapping = (0x1600 if name.startswith("rpdo") else 0x1A00) + int(name[4:]) - 1
            words = [od[mapping][i].default for i in range(1, od[mapping][0].default + 1)]
            assert [(e.index, e.subindex, e.bits) for e in layout.entries] == [
                (w >> 16, (w >> 8) & 0xFF, w & 0xFF) for w in words
            ]
            assert 1 <= layout.dlc <= 8
            base = 0x200 if name.startswith("rpdo") else 0x180
            assert layout.cob_id == base + node.node_id


@pytest.mark.parametrize(
    ("device", "pdo", "key", "value"),
    [
        ("drive", "rpdo1", "target_torque", -37.4),
        ("drive", "rpdo1", "target_velocity", 17.321),
        ("pump", "rpdo1", "pitch_target", -0.4321),
        ("inclinometer", "tpdo1", "slope_long16", 0.3),
        ("ultrasonic", "tpdo1", "range", 2.345),
    ],
)
def test_scaling_round_trips_to_one_count(device, pdo, key, value):
    layout = pdo_layouts(device, 8 if device == "inclinometer" else 1)[pdo]
    values = {k: 0 for k in layout.keys}
    values[key] = value
    back = layout.decode(layout.encode(values))[key]
    factor = next(e.factor for e in layout.entries if e.key == key)
    assert abs(back - value) <= factor / 2 + 1e-12


def test_strict_encoding_raises_and_clip_saturates():
    rpdo = pdo_layouts("drive", 1)["rpdo1"]
    too_big = {"controlword": 0, "target_torque": 2000.0, "target_velocity": 0.0}
    with pytest.raises(EncodeError, match="target_torque"):
        rpdo.encode(too_big)
    clipped = rpdo.decode(rpdo.encode(too_big, clip=True))
    assert clipped["target_torque"] == pytest.approx(32767 * 0.04)
    with pytest.raises(EncodeError):
        rpdo.encode(
            {"controlword": 0, "target_torque": float("nan"), "target_velocity": 0.0}, clip=True
        )


def test_malformed_frame_is_a_protocol_error():
    tpdo = pdo_layouts("drive", 1)["tpdo1"]
    with pytest.raises(ProtocolError, match="expected 8 bytes"):
        tpdo.decode(b"\x00\x01\x02")


def test_402_enable_sequence_reaches_operation_enabled():
    state, prev = State402.SWITCH_ON_DISABLED, 0
    seen = []
    for _ in range(5):
        cw = enable_controlword(state)
        seen.append(cw)
        state, prev = next_state(state, cw, prev), cw
    assert state is State402.OPERATION_ENABLED
    assert seen[:3] == [CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION]


def test_402_quick_stop_and_fault_reset_edge():
    s = next_state(State402.OPERATION_ENABLED, CW_QUICK_STOP, CW_ENABLE_OPERATION)
    assert s is State402.QUICK_STOP_ACTIVE
    # Fault reset acts on the rising edge of bit 7 only.
    assert next_state(State402.FAULT, CW_FAULT_RESET, 0) is State402.SWITCH_ON_DISABLED
    assert next_state(State402.FAULT, CW_FAULT_RESET, CW_FAULT_RESET) is State402.FAULT
    # Enable operation straight from SWITCH ON DISABLED is refused (needs shutdown first).
    assert (
        next_state(State402.SWITCH_ON_DISABLED, CW_ENABLE_OPERATION, 0)
        is State402.SWITCH_ON_DISABLED
    )


@pytest.mark.parametrize("state", list(State402))
def test_statusword_round_trips(state):
    assert state_from_statusword(statusword(state)) is state


def test_worst_case_frame_bits():
    assert frame_bits_worst(8) == 135  # shared/DESIGN.md: ~7,400 such frames per second at 1 Mbit/s
    assert frame_bits_worst(0) == 55
    with pytest.raises(ProtocolError):
        frame_bits_worst(9)


def _load(rate_hz):
    p = load_params()
    return load_percent(rate_hz, p.sensors.own_rates(), p.bus.heartbeat_ms, p.bus.bitrate)


def test_bus_budget_at_100_hz_is_within_35_percent():
    p = load_params()
    lines = traffic(100.0, p.sensors.own_rates(), p.bus.heartbeat_ms)
    names = {line.what for line in lines}
    # Every node's PDOs are counted, from the EDS layouts.
    assert {f"{n.name}.tpdo1" for n in NODES} <= names
    total = sum(line.bits_per_s for line in lines) / 1e6 * 100
    assert total == pytest.approx(_load(100.0))
    assert _load(100.0) <= 35.0
    # Budget grows with the rate: 500 Hz does not fit a 1 Mbit/s bus (reported, not hidden).
    assert _load(500.0) > 100.0


def test_identity_objects_distinguish_device_types():
    codes = {
        object_dictionary(t, 1)[0x1018][2].default
        for t in ("drive", "pump", "inclinometer", "ultrasonic", "bumper")
    }
    assert len(codes) == 5
    assert struct.calcsize("<Hhi") == 8


def test_measured_load_from_frame_counts():
    from roburoc_driver.protocol.budget import measured_load_percent

    counts = [0] * 9
    counts[8] = 1000  # 1000 eight-byte frames in 1 s: 135 kbit of 1 Mbit/s
    counts[0] = 100
    assert measured_load_percent(counts, 1.0) == pytest.approx(100 * (135_000 + 5_500) / 1e6)
    assert measured_load_percent(counts, 0.0) == 0.0
