"""The logs' writer (``logs/mcap_log.py``): its JSON records read back as written (inf and
NaN as null, numpy scalars as numbers, what orjson refuses still written), and its Writer
writes the very bytes of the ``mcap`` package's own."""

from __future__ import annotations

import io
import math
import random

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from roburoc_driver.logs.mcap_log import CHUNK_SIZE, McapLog, _Writer, read_messages


def _round_trip(tmp_path, message: dict) -> dict:
    path = tmp_path / "x.mcap"
    with McapLog(path) as log:
        log.channel("/x", "x", {"type": "object"})
        log.write("/x", message, 1)
    ((topic, t, back),) = list(read_messages(path))
    assert (topic, t) == ("/x", 1)
    return back


def test_values_read_back_exactly(tmp_path):
    values = [0.1, 1 / 3, 2e-05, -0.0, 1e300, 5e-324, 123456789.125, -7, 2**62, True, None, "é"]
    back = _round_trip(tmp_path, {"v": values, "nested": {"t": (1.5, 2.5)}})
    assert back["v"] == values
    assert math.copysign(1.0, back["v"][3]) == -1.0  # the sign of a negative zero kept
    assert back["nested"] == {"t": [1.5, 2.5]}


def test_non_finite_floats_are_null(tmp_path):
    back = _round_trip(tmp_path, {"a": math.nan, "b": [math.inf, 1.0], "c": {"d": -math.inf}})
    assert back == {"a": None, "b": [None, 1.0], "c": {"d": None}}


def test_numpy_scalars_are_numbers(tmp_path):
    back = _round_trip(tmp_path, {"f": np.float64(0.25), "i": np.int64(3), "n": np.float64("nan")})
    assert back == {"f": 0.25, "i": 3, "n": None}


@pytest.mark.parametrize(
    ("message", "expected"),
    [
        ({"k": {1: 2.0}}, {"k": {"1": 2.0}}),  # a non-string key, as the standard library
        ({"big": 2**70, "x": math.nan}, {"big": 2**70, "x": None}),  # beyond 64 bits
    ],
)
def test_what_orjson_refuses_is_still_written(tmp_path, message, expected):
    assert _round_trip(tmp_path, message) == expected


def _file(cls: type[Writer], seed: int) -> bytes:
    rng = random.Random(seed)
    f = io.BytesIO()
    w = cls(f, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
    w.start(profile="p", library="roburoc")
    channels = []
    for k in range(3):
        sid = w.register_schema(name=f"s{k}", encoding="jsonschema", data=b"{}")
        channels.append(w.register_channel(topic=f"/t{k}", message_encoding="json", schema_id=sid))
    for i in range(6000):  # several chunks: ~2.7 MB at up to 900 bytes a message
        size = rng.randrange(0, 900)
        t = rng.randrange(0, 2**62)  # out of order too: the chunk's start and end times
        w.add_message(
            channel_id=rng.choice(channels),
            log_time=t,
            data=rng.randbytes(size),
            publish_time=t + 1,
            sequence=i % 5,
        )
        if i % 2500 == 0:
            w.flush()  # a chunk cut short, as McapLog's periodic flush does
    w.finish()
    return f.getvalue()


@pytest.mark.parametrize("seed", [1, 2])
def test_the_writer_writes_the_mcap_packages_bytes(seed):
    ours = _file(_Writer, seed)
    assert len(ours) > CHUNK_SIZE * 4
    assert ours == _file(Writer, seed)
