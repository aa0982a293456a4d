"""The ground-truth record: what the writer writes, the schema allows and the reader reads."""

from __future__ import annotations

import random

import pytest

from roburoc_driver.logs.proto import decoder
from roburoc_driver.logs.truth import (
    STATE_DTYPE,
    STATE_SCHEMA,
    STATE_SCHEMA_NAME,
    Contact,
    EmulatorEvent,
    TruthLog,
    TruthState,
    _encode_fields,
    load_truth,
)


def state(t: float) -> TruthState:
    return TruthState(
        t=t,
        x=2 * t,
        y=0.1,
        z=0.23,
        roll=0.0,
        pitch=0.01,
        yaw=0.2,
        u=1.0,
        wheel_speeds=(4.0,) * 6,
        wheel_torques=(1.5,) * 6,
        pitch_joints=(0.1, -0.1),
        coupling_torque=3.0,
        roll_joints=(0.0, 0.0),
        contacts=tuple(Contact(200.0 + i, 10.0, 150.0, 8.0, 50.0 + i, 2.0) for i in range(6)),
        wheel_velocities=tuple(0.1 * k for k in range(18)),
        slip_ratios=(0.05,) * 6,
        mu_available=(0.7,) * 6,
        slip_power=(3.0,) * 6,
    )


def test_a_protobuf_reader_decodes_every_field_with_the_schema_in_the_file():
    s = state(0.5)
    data = s.encode()
    assert len(data) == STATE_DTYPE.itemsize  # every field present: the fixed layout
    # zeros too (proto3 would omit them when its own encoder writes them)
    assert decoder("protobuf", STATE_SCHEMA_NAME, STATE_SCHEMA)(data) == s.to_json()


@pytest.mark.parametrize("seed", range(3))
def test_every_value_lands_in_its_own_field(seed):
    """Distinct values everywhere (a swap inside a field would show), zeros and ints among
    them: the schema's decoder gives each back, and the bytes are the field-by-field ones."""
    rng = random.Random(seed)
    pool = [0.0, -0.0, 3, 1e-310, 1e300]

    def v() -> float:
        return pool.pop() if pool and rng.random() < 0.2 else rng.uniform(-1e3, 1e3)

    def vs(n: int) -> tuple[float, ...]:
        return tuple(v() for _ in range(n))

    s = TruthState(
        *vs(8),
        wheel_speeds=vs(6),
        wheel_torques=vs(6),
        pitch_joints=vs(2),
        coupling_torque=v(),
        roll_joints=vs(2),
        contacts=tuple(Contact(*vs(6)) for _ in range(6)),
        wheel_velocities=vs(18),
        slip_ratios=vs(6),
        mu_available=vs(6),
        slip_power=vs(6),
    )
    data = s.encode()
    back = decoder("protobuf", STATE_SCHEMA_NAME, STATE_SCHEMA)(data)
    assert back == s.to_json()  # doubles written and read back, not computed
    assert data == _encode_fields(s)


def test_written_truth_reads_back(tmp_path):
    path = tmp_path / "emulator.mcap"
    log = TruthLog(path)
    for k in range(5):
        log.state(state(k * 0.004), k * 4_000_000)
    log.event(EmulatorEvent(0.02, "stop", "5 SYNCs"), 20_000_000)
    log.close()
    truth = load_truth(path)
    assert not truth.truncated
    assert truth.t.tolist() == pytest.approx([0.0, 0.004, 0.008, 0.012, 0.016])
    assert truth.x[-1] == pytest.approx(0.032)
    assert truth.normal.shape == (5, 6) and truth.normal[0, 5] == 205.0
    assert truth.log_time_ns.tolist() == [0, 4_000_000, 8_000_000, 12_000_000, 16_000_000]
    assert truth.face_normal[0, 5] == 55.0 and truth.ground_normal[0, 5] == 150.0
    assert truth.wheel_velocities.shape == (5, 6, 3) and truth.wheel_velocities[0, 5, 2] == 0.1 * 17
    assert truth.mu_available[0, 0] == 0.7 and truth.slip_power[4, 3] == 3.0


def test_a_message_without_the_issue_10_fields_reads_with_zeros(tmp_path):
    """An older writer's message (no wheel velocities, slip, split contacts): another
    length, so the reader decodes it through the schema."""
    from roburoc_driver.logs.proto import protobuf_class
    from roburoc_driver.logs.truth import TOPIC

    cls = protobuf_class(STATE_SCHEMA_NAME, STATE_SCHEMA)
    msg = cls(t=0.5, x=1.0, wheel_speeds=[2.0] * 6, wheel_torques=[0.0] * 6)
    msg.pitch_joints.extend([0.0, 0.0])
    msg.roll_joints.extend([0.0, 0.0])
    for i in range(6):
        msg.contacts.add(normal_N=100.0 + i, tangential_N=5.0)
    path = tmp_path / "emulator.mcap"
    log = TruthLog(path)
    log.log.write_bytes(TOPIC, msg.SerializeToString(), 0)
    log.close()
    truth = load_truth(path)
    assert truth.x.tolist() == [1.0] and truth.normal[0, 5] == 105.0
    assert truth.face_normal[0].tolist() == [0.0] * 6 and truth.slip_power.shape == (1, 6)
