"""``/can/frames``: the frames of one tick in one message (``roburoc.CanFrames``).

The message is protobuf with one ``bytes frames = 1`` field holding a packed array, 24
bytes per frame, little-endian (:data:`FRAME_DTYPE`, docs/topics.md):

    offset 0  float64  t      s since the Unix epoch (the driver's clock)
    offset 8  uint32   id     COB-ID (11-bit; 29-bit when extended)
    offset 12 uint8    dlc    data length, 0..8 (classical CAN)
    offset 13 uint8    dir    0 tx (sent by the driver), 1 rx (received)
    offset 14 uint8[8] data   the data bytes, zero padded
    offset 22 2 bytes padding

Decoded with numpy in one call per chunk: a 10-minute 100 Hz run holds 1.3 M frames."""

from __future__ import annotations

import struct
from collections.abc import Iterable

import numpy as np

from roburoc_driver.errors import ConfigError
from roburoc_driver.logs.proto import file_descriptor_set

SCHEMA_NAME = "roburoc.CanFrames"
SCHEMA = file_descriptor_set("roburoc", {"CanFrames": [("frames", 1, "bytes", False)]}, "CanFrames")
FRAME_DTYPE = np.dtype(
    {
        "names": ["t", "id", "dlc", "dir", "data"],
        "formats": ["<f8", "<u4", "u1", "u1", ("u1", 8)],
        "offsets": [0, 8, 12, 13, 14],
        "itemsize": 24,
    }
)
DIRS = ("tx", "rx")
_TAG = 0x0A  # field 1, wire type 2 (length-delimited)


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


_ROW = struct.Struct("<dIBB8s2x")  # FRAME_DTYPE's layout; "8s" pads the data with zeros


def encode(frames: Iterable[tuple[str, int, bytes, float]]) -> bytes:
    """(dir, COB-ID, data, t) frames -> one roburoc.CanFrames message (a row packed by
    struct: the driver encodes ~25 a tick, where numpy's row assignment took ~2 us each)."""
    pack = _ROW.pack
    rows = []
    for direction, can_id, data, t in frames:
        n = len(data)
        if n > 8:
            raise ConfigError(f"CAN frame 0x{can_id:X} has {n} data bytes (classical CAN: <= 8)")
        rows.append(pack(t, can_id, n, direction == "rx", data))
    body = b"".join(rows)
    return bytes([_TAG]) + _varint(len(body)) + body


def body(payload: bytes | memoryview) -> memoryview:
    """The packed array inside one message (an empty message: no frames)."""
    mv = memoryview(payload)
    if not len(mv):
        return mv
    if mv[0] != _TAG:
        raise ConfigError("a /can/frames message that is not roburoc.CanFrames")
    n, shift, i = 0, 0, 1
    while True:
        b = mv[i]
        n |= (b & 0x7F) << shift
        i, shift = i + 1, shift + 7
        if not b & 0x80:
            break
    return mv[i : i + n]


def header_size(payload_length: np.ndarray) -> np.ndarray:
    """Bytes before the packed array (tag + varint length) of messages of these lengths."""
    n = payload_length - 1
    return np.where(n - 1 < 128, 2, np.where(n - 2 < 16384, 3, 4))


def decode(payloads: Iterable[bytes | memoryview]) -> np.ndarray:
    """Every frame of the messages, in order, as one :data:`FRAME_DTYPE` array."""
    joined = b"".join(body(p) for p in payloads)
    return np.frombuffer(joined, FRAME_DTYPE)


def to_dicts(a: np.ndarray) -> list[dict]:
    """The frames as the readable records `log export` and tests use."""
    return [
        {
            "t": float(r["t"]),
            "dir": DIRS[int(r["dir"])],
            "id": int(r["id"]),
            "dlc": int(r["dlc"]),
            "data": bytes(r["data"][: r["dlc"]]).hex(),
        }
        for r in a
    ]
