"""The emulator's ground-truth records: schema, writer and reader side by side.

``/truth/state`` (:class:`TruthState`, written every ``physics.truth_decimation`` physics
steps) and ``/truth/events`` (:class:`EmulatorEvent`).  Log time: simulated time in
lockstep, wall time in realtime.  docs/topics.md documents the fields.

``roburoc.TruthState`` is protobuf written with every field present, so each message has
the same 853 bytes and a chunk's messages are read by numpy in one call
(:data:`STATE_DTYPE`); any protobuf reader decodes it with the schema in the file.  The
true pose also goes out in the Foxglove SDK's schemas (``/truth/pose``, ``/truth/tf``:
frame ``world`` -> ``truth``) so Foxglove shows it beside the driver's estimate.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from roburoc_driver.logs import foxglove_msgs as fx
from roburoc_driver.logs.inspect import Health, McapScan
from roburoc_driver.logs.mcap_log import McapLog, Sink
from roburoc_driver.logs.proto import file_descriptor_set
from roburoc_driver.logs.schemas import NUM, STR, obj

TOPIC = "/truth/state"
EVENTS_TOPIC = "/truth/events"
POSE_TOPIC = "/truth/pose"
TF_TOPIC = "/truth/tf"
LOG_TOPIC = "/truth/log"

# (field, protobuf number, how many doubles: 1 = a scalar, n = a packed repeated field)
_SCALARS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "u")
_LAYOUT = [(k, i + 1, 1) for i, k in enumerate(_SCALARS)] + [
    ("wheel_speeds", 9, 6),
    ("wheel_torques", 10, 6),
    ("pitch_joints", 11, 2),
    ("roll_joints", 12, 2),
    ("coupling_torque", 13, 1),
]
_CONTACTS_FIELD = 14
# Issue 10 (after the contacts, numbers 15-18): per wheel, FL..RR.
_LAYOUT_2 = [
    ("wheel_velocities", 15, 18),  # wheel-centre velocity, world frame: (vx, vy, vz) x 6
    ("slip_ratios", 16, 6),
    ("mu_available", 17, 6),
    ("slip_power", 18, 6),
]
_CONTACT_FIELDS = (
    "normal_N",
    "tangential_N",
    "ground_normal_N",
    "ground_tangential_N",
    "face_normal_N",
    "face_tangential_N",
)
STATE_SCHEMA_NAME = "roburoc.TruthState"
STATE_SCHEMA = file_descriptor_set(
    "roburoc",
    {
        "Contact": [(k, i + 1, "double", False) for i, k in enumerate(_CONTACT_FIELDS)],
        "TruthState": [(k, n, "double", c > 1) for k, n, c in _LAYOUT]
        + [("contacts", _CONTACTS_FIELD, "Contact", True)]
        + [(k, n, "double", c > 1) for k, n, c in _LAYOUT_2],
    },
    "TruthState",
)


def _varint(n: int) -> list[int]:
    out = []
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return out


def _heads(layout: list[tuple[str, int, int]]) -> list[list[int]]:
    """The bytes before each field's doubles: tag (and the packed length), as varints."""
    return [
        _varint((n << 3) | 1) if c == 1 else [*_varint((n << 3) | 2), *_varint(8 * c)]
        for _, n, c in layout
    ]


_HEADS, _HEADS_2 = _heads(_LAYOUT), _heads(_LAYOUT_2)
_CONTACT_SIZE = 9 * len(_CONTACT_FIELDS)
_CONTACT_HEAD = [(_CONTACTS_FIELD << 3) | 2, *_varint(_CONTACT_SIZE)]
_CONTACT_TAGS = [((i + 1) << 3) | 1 for i in range(len(_CONTACT_FIELDS))]


def _state_struct() -> tuple[struct.Struct, np.dtype]:
    """The one wire layout: a struct to write it, a numpy dtype (offsets) to read it.  A
    scalar is tag + 8 bytes; a packed field tag + length varint + 8 n; a contact tag +
    length + (tag + 8) x 6."""
    fmt, names, formats, offsets, off = "<", [], [], [], 0

    def fields(layout: list[tuple[str, int, int]], heads: list[list[int]]) -> None:
        nonlocal fmt, off
        for (k, _, c), head in zip(layout, heads, strict=True):
            fmt += "B" * len(head) + ("d" if c == 1 else f"{c}d")
            names.append(k)
            formats.append("<f8" if c == 1 else ("<f8", c))
            offsets.append(off + len(head))
            off += len(head) + 8 * c

    fields(_LAYOUT, _HEADS)
    for j in range(6):
        fmt += "B" * len(_CONTACT_HEAD) + "Bd" * len(_CONTACT_FIELDS)
        off += len(_CONTACT_HEAD)
        for i, k in enumerate(_CONTACT_FIELDS):
            names.append(f"{k}{j}")
            formats.append("<f8")
            offsets.append(off + 9 * i + 1)
        off += _CONTACT_SIZE
    fields(_LAYOUT_2, _HEADS_2)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off})
    return struct.Struct(fmt), dtype


_STATE, STATE_DTYPE = _state_struct()


def _encode_fields(state: TruthState) -> bytes:
    """The message field by field (tag, length, doubles): the template of
    :meth:`TruthState.encode`, and what it is tested against."""
    vals: list[float | int] = []

    def fields(layout: list[tuple[str, int, int]], heads: list[list[int]]) -> None:
        for head, (k, _, c) in zip(heads, layout, strict=True):
            v = getattr(state, k)
            vals.extend(head)
            vals.extend([float(v)] if c == 1 else map(float, v))

    fields(_LAYOUT, _HEADS)
    for ct in state.contacts:
        vals.extend(_CONTACT_HEAD)
        for tag, k in zip(_CONTACT_TAGS, _CONTACT_FIELDS, strict=True):
            vals += [tag, float(getattr(ct, k))]
    fields(_LAYOUT_2, _HEADS_2)
    return _STATE.pack(*vals)


_FLAT = [(k, c) for k, _, c in _LAYOUT]
_FLAT_2 = [(k, c) for k, _, c in _LAYOUT_2]
_N_DOUBLES = sum(c for _, c in _FLAT + _FLAT_2) + 6 * len(_CONTACT_FIELDS)
_DOUBLES = struct.Struct(f"<{_N_DOUBLES}d")
# byte positions of the doubles in the message, in the order encode lists them (the dtype's)
_DOUBLE_BYTES = np.concatenate(
    [
        STATE_DTYPE.fields[name][1] + np.arange(8 * max(1, int(np.prod(STATE_DTYPE[name].shape))))
        for name in STATE_DTYPE.names
    ]
)
EMULATOR_EVENT_SCHEMA = obj({"t": NUM, "kind": STR, "text": STR})


@dataclass(frozen=True)
class Contact:
    """One wheel's contact forces: totals over every contact point (ground and a step's
    face together), then ground (normal within 45 deg of vertical) and face apart."""

    normal_N: float
    tangential_N: float  # |sum of the friction vectors|
    ground_normal_N: float = 0.0
    ground_tangential_N: float = 0.0
    face_normal_N: float = 0.0
    face_tangential_N: float = 0.0


@dataclass(frozen=True)
class TruthState:
    """The true state after one physics step."""

    t: float
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    u: float  # forward speed, m/s
    wheel_speeds: tuple[float, ...]  # rad/s, FL..RR
    wheel_torques: tuple[float, ...]  # N m applied (0 while braking)
    pitch_joints: tuple[float, float]
    coupling_torque: float
    roll_joints: tuple[float, float]
    contacts: tuple[Contact, ...]  # per wheel, FL..RR
    wheel_velocities: tuple[float, ...] = (0.0,) * 18  # (vx, vy, vz) m/s world, per wheel
    slip_ratios: tuple[float, ...] = (0.0,) * 6  # longitudinal slip ratio (tyre.py)
    mu_available: tuple[float, ...] = (0.0,) * 6  # the friction limit in force
    slip_power: tuple[float, ...] = (0.0,) * 6  # W, |F_T . v_slip| over the contact points

    def encode(self) -> bytes:
        """One roburoc.TruthState message, every field present (the fixed layout): its
        doubles packed in one call into the message's template (tags and lengths in place),
        the bytes :func:`_encode_fields` writes field by field, at a third of its cost."""
        vals: list[float] = []
        for k, c in _FLAT:
            v = getattr(self, k)
            if c == 1:
                vals.append(v)
            else:
                vals.extend(v)
        for ct in self.contacts:
            vals += [getattr(ct, k) for k in _CONTACT_FIELDS]
        for k, _ in _FLAT_2:
            vals.extend(getattr(self, k))
        out = _TEMPLATE.copy()
        out[_DOUBLE_BYTES] = np.frombuffer(_DOUBLES.pack(*vals), np.uint8)
        return out.tobytes()

    def to_json(self) -> dict[str, Any]:
        """The readable record (what a protobuf reader gives back)."""
        return {
            **{k: getattr(self, k) for k in _SCALARS},
            "wheel_speeds": list(self.wheel_speeds),
            "wheel_torques": list(self.wheel_torques),
            "pitch_joints": list(self.pitch_joints),
            "roll_joints": list(self.roll_joints),
            "coupling_torque": self.coupling_torque,
            "contacts": [{k: getattr(c, k) for k in _CONTACT_FIELDS} for c in self.contacts],
            **{k: list(getattr(self, k)) for k, _, _ in _LAYOUT_2},
        }


def _template() -> np.ndarray:
    zero = TruthState(
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        (0.0,) * 6,
        (0.0,) * 6,
        (0.0, 0.0),
        0.0,
        (0.0, 0.0),
        (Contact(0.0, 0.0),) * 6,
    )
    return np.frombuffer(_encode_fields(zero), np.uint8).copy()


_TEMPLATE = _template()
assert len(_DOUBLE_BYTES) == 8 * _N_DOUBLES and _TEMPLATE.size == STATE_DTYPE.itemsize


@dataclass(frozen=True)
class EmulatorEvent:
    t: float
    kind: str  # boot, fault, stop
    text: str

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "kind": self.kind, "text": self.text}


class TruthLog:
    """Writer of the emulator's MCAP (and of its live view, when one is given)."""

    def __init__(self, path: str | FsPath, live: Sink | None = None) -> None:
        self.log = McapLog(path, profile="roburoc-emulator", live=live)
        self.log.proto_channel(TOPIC, STATE_SCHEMA_NAME, STATE_SCHEMA)
        self.log.channel(EVENTS_TOPIC, "roburoc.EmulatorEvent", EMULATOR_EVENT_SCHEMA)
        self.log.proto_channel(POSE_TOPIC, *fx.POSE)
        self.log.proto_channel(TF_TOPIC, *fx.TRANSFORMS)
        self.log.proto_channel(LOG_TOPIC, *fx.LOG)

    def state(self, state: TruthState, log_time_ns: int) -> None:
        w = self.log.write_bytes
        w(TOPIC, state.encode(), log_time_ns)
        p, rpy = (state.x, state.y, state.z), (state.roll, state.pitch, state.yaw)
        w(POSE_TOPIC, fx.pose_in_frame(log_time_ns, "world", p, rpy), log_time_ns)
        w(TF_TOPIC, fx.frame_transforms(log_time_ns, [("world", "truth", p, rpy)]), log_time_ns)

    def event(self, event: EmulatorEvent, log_time_ns: int) -> None:
        self.log.write(EVENTS_TOPIC, event.to_json(), log_time_ns)
        level = "error" if event.kind == "fault" else "info"
        line = fx.log_line(log_time_ns, level, "emulator", f"{event.kind}: {event.text}")
        self.log.write_bytes(LOG_TOPIC, line, log_time_ns)

    def close(self) -> None:
        self.log.close()


# --- reader ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Truth:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    u: np.ndarray
    wheel_speeds: np.ndarray  # (n, 6)
    wheel_torques: np.ndarray  # (n, 6) applied motor torque, N m
    log_time_ns: np.ndarray
    normal: np.ndarray  # (n, 6) ground and face together
    tangential: np.ndarray  # (n, 6)
    truncated: bool
    # Issue 10 (None in a Truth built without them): (n, 6) unless said
    ground_normal: np.ndarray | None = None
    ground_tangential: np.ndarray | None = None
    face_normal: np.ndarray | None = None
    face_tangential: np.ndarray | None = None
    wheel_velocities: np.ndarray | None = None  # (n, 6, 3)
    slip_ratios: np.ndarray | None = None
    mu_available: np.ndarray | None = None
    slip_power: np.ndarray | None = None
    # Issue 10 item 4 (active pitch): middle module height, pitch joints (n, 2) front, rear
    z: np.ndarray | None = None
    pitch_joints: np.ndarray | None = None
    coupling_torque: np.ndarray | None = None


def _chunk_states(data: bytes, offsets: np.ndarray) -> np.ndarray:
    """The /truth/state messages at ``offsets`` of one chunk as STATE_DTYPE rows (numpy
    gathers their bytes); a message of another length (another writer) is decoded through
    the protobuf schema and re-laid out."""
    raw = np.frombuffer(data, np.uint8)
    size = STATE_DTYPE.itemsize
    lengths = raw[offsets[:, None] + np.arange(1, 9)].copy().view("<u8")[:, 0]
    if len(offsets) and np.all(lengths == size + 22):
        return raw[offsets[:, None] + (31 + np.arange(size))].copy().view(STATE_DTYPE)[:, 0]
    from roburoc_driver.logs.proto import decoder

    dec = decoder("protobuf", STATE_SCHEMA_NAME, STATE_SCHEMA)
    rows = []
    for off, n in zip(offsets.tolist(), lengths.tolist(), strict=True):
        m = dec(data[off + 31 : off + 9 + n])
        m["contacts"] = tuple(Contact(**c) for c in m["contacts"])
        for k, _, c in _LAYOUT_2:  # an older writer's message: without them (zeros)
            if len(m.get(k) or ()) != c:
                m.pop(k, None)
        rows.append(TruthState(**m).encode())
    return np.frombuffer(b"".join(rows), STATE_DTYPE)


def read_truth(path: str | FsPath) -> tuple[Truth, Health]:
    """``/truth/state`` of an emulator log, chunk by chunk, and the file's health (a log cut
    short by a kill gives what its complete chunks hold)."""
    scan = McapScan(path)
    parts: list[np.ndarray] = []
    times: list[np.ndarray] = []
    for view in scan.chunks():
        cid = next((c.id for c in scan.channels.values() if c.topic == TOPIC), None)
        e = view.index.get(cid) if cid is not None else None
        if e is None or not len(e):
            continue
        order = np.argsort(e["offset"], kind="stable")
        parts.append(_chunk_states(view.data, e["offset"][order].astype(np.int64)))
        times.append(e["log_time"][order].astype(np.int64))
    a = np.concatenate(parts) if parts else np.zeros(0, STATE_DTYPE)

    def six(name: str) -> np.ndarray:
        return np.column_stack([a[f"{name}{j}"] for j in range(6)]).reshape(-1, 6)

    truth = Truth(
        t=a["t"].copy(),
        x=a["x"].copy(),
        y=a["y"].copy(),
        yaw=a["yaw"].copy(),
        u=a["u"].copy(),
        wheel_speeds=a["wheel_speeds"].reshape(-1, 6).copy(),
        wheel_torques=a["wheel_torques"].reshape(-1, 6).copy(),
        log_time_ns=np.concatenate(times) if times else np.zeros(0, np.int64),
        normal=six("normal_N"),
        tangential=six("tangential_N"),
        truncated=scan.health.truncated,
        ground_normal=six("ground_normal_N"),
        ground_tangential=six("ground_tangential_N"),
        face_normal=six("face_normal_N"),
        face_tangential=six("face_tangential_N"),
        wheel_velocities=a["wheel_velocities"].reshape(-1, 6, 3).copy(),
        slip_ratios=a["slip_ratios"].reshape(-1, 6).copy(),
        mu_available=a["mu_available"].reshape(-1, 6).copy(),
        slip_power=a["slip_power"].reshape(-1, 6).copy(),
        z=a["z"].copy(),
        pitch_joints=a["pitch_joints"].reshape(-1, 2).copy(),
        coupling_torque=a["coupling_torque"].copy(),
    )
    return truth, scan.health


def load_truth(path: str | FsPath) -> Truth:
    return read_truth(path)[0]
