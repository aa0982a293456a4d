"""Streaming MCAP reading for `roburoc log`: one pass, chunk by chunk, decoding only the
topics asked for, with the file's health (footer, summary, a cut-short tail).

Top-level records are parsed with the ``mcap`` package's own record classes; each channel's
messages are decoded with its own schema (``logs/proto.py``: JSON, or protobuf through the
FileDescriptorSet the writer stored, the Foxglove SDK's for its well-known schemas). Inside a
chunk, messages are found through the chunk's MessageIndex records (read with numpy), so a
topic nobody asked for is counted but never decoded; a chunk without an index (another
writer, or the last chunk of a killed writer) is walked record by record.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Schema, Statistics

from roburoc_driver.errors import ConfigError
from roburoc_driver.logs.proto import Decoder, decoder

MAGIC = b"\x89MCAP0\r\n"
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish time
_REC_HEAD = struct.Struct("<BQ")
_INDEX_DTYPE = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


@dataclass
class ChannelInfo:
    id: int
    topic: str
    schema_name: str
    schema: dict[str, Any] | None  # the JSON Schema of a JSON channel
    encoding: str = "json"
    decode: Decoder = json.loads
    count: int = 0


@dataclass
class Health:
    """What the pass found: a complete file has a footer; a cut-short one does not."""

    path: str
    size: int = 0
    footer: bool = False
    summary: bool = False
    chunks: int = 0
    messages: int = 0  # messages read (all topics)
    expected: int | None = None  # the Statistics record's count, when the file has one
    bytes_used: int = 0  # bytes up to the end of the last complete record
    crc_errors: int = 0
    problem: str = ""

    @property
    def truncated(self) -> bool:
        return not self.footer

    def describe(self) -> str:
        if self.footer and not self.crc_errors:
            exp = f" of {self.expected}" if self.expected is not None else ""
            return f"complete: {self.messages}{exp} messages in {self.chunks} chunks"
        if self.crc_errors:
            return f"{self.crc_errors} chunk(s) failed their CRC; {self.messages} messages read"
        lost = self.size - self.bytes_used
        return (
            f"TRUNCATED (no footer): recovered {self.messages} messages from {self.chunks} "
            f"complete chunks; {lost} bytes after the last complete record unread"
            + (f" ({self.problem})" if self.problem else "")
        )


@dataclass
class ChunkView:
    """One decompressed chunk and, per channel, the offsets of its messages."""

    data: bytes
    index: dict[int, np.ndarray] = field(default_factory=dict)  # channel -> _INDEX_DTYPE

    def payloads(self, channel_id: int) -> Iterator[tuple[int, bytes]]:
        """(log_time, message bytes) of one channel's messages, in log-time order."""
        entries = self.index.get(channel_id)
        if entries is None:
            return
        data, unpack = self.data, _MSG_HEAD.unpack_from
        for log_time, off in entries.tolist():
            length = unpack(data, off)[1]
            yield log_time, data[off + 31 : off + 9 + length]

    def spans(self, channel_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(start, length) of each payload of one channel, in file order, with numpy."""
        entries = self.index.get(channel_id)
        if entries is None or not len(entries):
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        off = np.sort(entries["offset"].astype(np.int64))
        raw = np.frombuffer(self.data, np.uint8)
        rec_len = raw[off[:, None] + np.arange(1, 9)].copy().view("<u8")[:, 0].astype(np.int64)
        return off + 31, rec_len - 22

    def joined(self, channel_id: int, sep: bytes = b"", skip: np.ndarray | None = None) -> bytes:
        """One channel's payloads back to back (``sep`` between them; the first ``skip[i]``
        bytes of payload i left out), gathered by numpy in one pass."""
        start, length = self.spans(channel_id)
        if skip is not None:
            start, length = start + skip, length - skip
        if not len(start):
            return b""
        k = len(sep)
        dst0 = np.concatenate([[0], np.cumsum(length + k)[:-1]])
        total = int(length.sum()) + k * (len(length) - 1)
        out = np.empty(total + k, np.uint8)
        if k:
            out[(dst0 + length)[:, None] + np.arange(k)] = np.frombuffer(sep, np.uint8)
        n = int(length.sum())
        rel = np.arange(n) - np.repeat(np.cumsum(length) - length, length)
        raw = np.frombuffer(self.data, np.uint8)
        out[np.repeat(dst0, length) + rel] = raw[np.repeat(start, length) + rel]
        return out[:total].tobytes()


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    if chunk.compression == "":
        return chunk.data
    raise ConfigError(f"unsupported MCAP chunk compression {chunk.compression!r}")


class McapScan:
    """One forward pass over an MCAP file. ``chunks()`` yields :class:`ChunkView`s; the
    channels and ``health`` fill in as the pass goes (complete once it has ended)."""

    def __init__(self, path: str | Path, *, check_crc: bool = False) -> None:
        self.path = Path(path)
        self.check_crc = check_crc
        try:
            self._size = self.path.stat().st_size
            self._f: BinaryIO = open(self.path, "rb")  # noqa: SIM115 - closed by chunks()
        except OSError as exc:
            raise ConfigError(f"cannot read log {self.path}: {exc.strerror}") from None
        if self._f.read(len(MAGIC)) != MAGIC:
            self._f.close()
            raise ConfigError(f"{self.path} is not an MCAP file (no MCAP magic)")
        self.health = Health(str(self.path), size=self._size, bytes_used=len(MAGIC))
        self.channels: dict[int, ChannelInfo] = {}
        self.start_ns: int | None = None  # earliest and latest message log time seen
        self.end_ns: int | None = None
        self._schemas: dict[int, Schema] = {}
        self.profile = ""

    def topic_ids(self, topics: set[str] | None) -> set[int]:
        return {c.id for c in self.channels.values() if topics is None or c.topic in topics}

    def _add_schema(self, s: Schema) -> None:
        self._schemas[s.id] = s

    def _add_channel(self, c: Channel) -> None:
        if c.id in self.channels:
            return
        s = self._schemas.get(c.schema_id)
        schema = None
        if s is not None and s.encoding == "jsonschema":
            try:
                schema = json.loads(s.data)
            except ValueError:
                schema = None
        dec = decoder(c.message_encoding, s.name if s else "", s.data if s else b"")
        self.channels[c.id] = ChannelInfo(
            c.id, c.topic, s.name if s else "", schema, c.message_encoding, dec
        )

    def _read_record(self) -> tuple[int, bytes] | None:
        head = self._f.read(9)
        if len(head) < 9:
            if head:
                self.health.problem = "a record header cut short"
            return None
        opcode, length = _REC_HEAD.unpack(head)
        body = self._f.read(length)
        if len(body) < length:
            self.health.problem = f"a {Opcode(opcode).name.lower()} record cut short"
            return None
        self.health.bytes_used += 9 + length
        return opcode, body

    def chunks(self) -> Iterator[ChunkView]:
        try:
            yield from self._chunks()
        finally:
            self._f.close()

    def _chunks(self) -> Iterator[ChunkView]:
        pending: ChunkView | None = None
        while True:
            rec = self._read_record()
            if rec is None:
                break
            opcode, body = rec
            if opcode == Opcode.MESSAGE_INDEX and pending is not None:
                cid, n = struct.unpack_from("<HI", body)
                pending.index[cid] = np.frombuffer(body, _INDEX_DTYPE, n // 16, 6)
                continue
            if pending is not None:
                yield self._finish(pending)
                pending = None
            stream = ReadDataStream(io.BytesIO(body))
            if opcode == Opcode.CHUNK:
                pending = self._open_chunk(Chunk.read(stream))
            elif opcode == Opcode.SCHEMA:
                self._add_schema(Schema.read(stream))
            elif opcode == Opcode.CHANNEL:
                self._add_channel(Channel.read(stream))
            elif opcode == Opcode.HEADER:
                self.profile = Header.read(stream).profile
            elif opcode == Opcode.MESSAGE:  # an unchunked file
                pending = ChunkView(_REC_HEAD.pack(opcode, len(body)) + body)
            elif opcode == Opcode.DATA_END:
                self.health.summary = True
            elif opcode == Opcode.STATISTICS:
                self.health.expected = Statistics.read(stream).message_count
            elif opcode == Opcode.FOOTER:
                Footer.read(stream)
                self.health.footer = self._f.read(len(MAGIC)) == MAGIC
                if self.health.footer:
                    self.health.bytes_used += len(MAGIC)
                break
        if pending is not None:
            if not self.health.footer:  # the index records after it may be cut short
                pending.index = {}
            yield self._finish(pending)

    def _open_chunk(self, chunk: Chunk) -> ChunkView | None:
        data = _decompress(chunk)
        if self.check_crc and chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            self.health.crc_errors += 1
        self.health.chunks += 1
        return ChunkView(data)

    def _finish(self, view: ChunkView) -> ChunkView:
        """Channels and schemas inside the chunk; a full walk when the index is missing or
        names a channel not yet seen."""
        if not view.index or any(cid not in self.channels for cid in view.index):
            view.index = self._walk(view.data)
        for cid, entries in view.index.items():
            if cid in self.channels:
                self.channels[cid].count += len(entries)
            self.health.messages += len(entries)
            if len(entries):
                lo, hi = int(entries["log_time"].min()), int(entries["log_time"].max())
                self.start_ns = lo if self.start_ns is None else min(self.start_ns, lo)
                self.end_ns = hi if self.end_ns is None else max(self.end_ns, hi)
        return view

    def _walk(self, data: bytes) -> dict[int, np.ndarray]:
        found: dict[int, list[tuple[int, int]]] = {}
        buf, off, end = memoryview(data), 0, len(data)
        while off + 9 <= end:
            opcode, length = _REC_HEAD.unpack_from(buf, off)
            if off + 9 + length > end:
                break
            body = bytes(buf[off + 9 : off + 9 + length])
            if opcode == Opcode.MESSAGE:
                cid, _, log_time = struct.unpack_from("<HIQ", body)
                found.setdefault(cid, []).append((log_time, off))
            elif opcode == Opcode.SCHEMA:
                self._add_schema(Schema.read(ReadDataStream(io.BytesIO(body))))
            elif opcode == Opcode.CHANNEL:
                self._add_channel(Channel.read(ReadDataStream(io.BytesIO(body))))
            off += 9 + length
        return {cid: np.array(v, dtype=_INDEX_DTYPE) for cid, v in found.items()}


def iter_messages(
    scan: McapScan, topics: set[str] | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, message) of the wanted topics, chunk by chunk (each chunk's
    messages in log-time order, as the writer adds them)."""
    for view in scan.chunks():
        wanted = scan.topic_ids(topics)
        rows: list[tuple[int, int, int]] = []
        for cid in wanted & view.index.keys():
            e = view.index[cid]
            rows.extend(
                zip(e["offset"].tolist(), [cid] * len(e), e["log_time"].tolist(), strict=True)
            )
        if not rows:
            continue
        rows.sort()
        data, unpack = view.data, _MSG_HEAD.unpack_from
        for off, cid, log_time in rows:
            length = unpack(data, off)[1]
            ch = scan.channels[cid]
            yield ch.topic, log_time, ch.decode(data[off + 31 : off + 9 + length])


def run_files(target: str | Path) -> tuple[Path | None, Path | None]:
    """(driver.mcap, emulator.mcap) of a run directory, or one MCAP file placed by its
    profile; a missing input is one ConfigError."""
    p = Path(target)
    if p.is_dir():
        drv, emu = p / "driver.mcap", p / "emulator.mcap"
        if not drv.exists() and not emu.exists():
            raise ConfigError(f"{p}: no driver.mcap or emulator.mcap in this directory")
        return (drv if drv.exists() else None), (emu if emu.exists() else None)
    if not p.exists():
        raise ConfigError(f"{p}: no such file or directory")
    return (None, p) if read_profile(p) == "roburoc-emulator" else (p, None)


def read_profile(path: str | Path) -> str:
    """The Header record's profile (roburoc-driver, roburoc-emulator)."""
    scan = McapScan(path)
    try:
        rec = scan._read_record()
    finally:
        scan._f.close()
    if rec is None or rec[0] != Opcode.HEADER:
        raise ConfigError(f"{path} is not an MCAP file (no header record)")
    return Header.read(ReadDataStream(io.BytesIO(rec[1]))).profile
