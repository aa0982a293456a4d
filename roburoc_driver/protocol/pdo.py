"""PDO layouts compiled from the EDS mapping objects, with strict scaled encoding.

A :class:`PdoLayout` is built once from the object dictionary (0x1400/0x1600 for RPDOs,
0x1800/0x1A00 for TPDOs) and turns physical values into frame bytes and back with one
precompiled ``struct``: the scale factor lives only in the EDS ``Factor`` key.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from canopen.objectdictionary import ObjectDictionary, ODVariable

from roburoc_driver.errors import EncodeError, ProtocolError
from roburoc_driver.protocol.od import key_of, object_dictionary, variable

# CANopen data type -> (struct code, bits, signed)
_TYPES = {
    0x1: ("B", 8, False),  # BOOLEAN
    0x2: ("b", 8, True),
    0x3: ("h", 16, True),
    0x4: ("i", 32, True),
    0x5: ("B", 8, False),
    0x6: ("H", 16, False),
    0x7: ("I", 32, False),
}


@dataclass(frozen=True)
class PdoEntry:
    key: str
    index: int
    subindex: int
    bits: int
    factor: float
    lo: int
    hi: int


@dataclass(frozen=True)
class PdoLayout:
    """One PDO: its COB-ID, transmission type and mapped entries in frame order."""

    name: str  # e.g. "tpdo1"
    cob_id: int
    transmission_type: int
    event_timer_ms: int
    entries: tuple[PdoEntry, ...]
    fmt: str

    # Derived once per layout (a PDO is encoded or decoded every tick on both sides; the
    # properties' generator over the entries cost ~1.5 us a call).
    @functools.cached_property
    def dlc(self) -> int:
        return sum(e.bits for e in self.entries) // 8

    @functools.cached_property
    def keys(self) -> tuple[str, ...]:
        return tuple(e.key for e in self.entries)

    @functools.cached_property
    def _struct(self) -> struct.Struct:
        return struct.Struct(self.fmt)

    @functools.cached_property
    def _scales(self) -> tuple[tuple[str, float, int, int], ...]:
        return tuple((e.key, e.factor, e.lo, e.hi) for e in self.entries)

    @functools.cached_property
    def _factors(self) -> tuple[float, ...]:
        return tuple(e.factor for e in self.entries)

    def encode(self, values: dict[str, float], *, clip: bool = False) -> bytes:
        """Physical values (SI, per the EDS Factor) to frame bytes.

        Strict by default: a value that does not fit raises :class:`EncodeError`. ``clip``
        saturates instead, for commands where saturation is the safe behaviour.
        """
        return self.encode_seq([values[k] for k in self.keys], clip=clip)

    def encode_seq(self, values: Sequence[float], *, clip: bool = False) -> bytes:
        """:meth:`encode` of the values in frame order (as many as there are entries)."""
        if len(values) != len(self._scales):
            raise EncodeError(f"{self.name}: {len(values)} values for {len(self._scales)} entries")
        out = []
        isfinite = math.isfinite
        for (key, factor, lo, hi), v in zip(self._scales, values):  # noqa: B905 (lengths checked above)
            if not isfinite(v):  # never saturate a NaN or inf into a command
                raise EncodeError(f"{self.name}.{key}: {v} is not a number that fits")
            q = v / factor
            if not isfinite(q):  # a finite value beyond any raw (1e308 / 1e-4)
                q = math.copysign(float(hi - lo + 1), q)
            raw = round(q)
            if not lo <= raw <= hi:
                if not clip:
                    raise EncodeError(
                        f"{self.name}.{key}: {v} does not fit ({lo * factor:g} .. {hi * factor:g})"
                    )
                raw = min(max(raw, lo), hi)
            out.append(raw)
        return self._struct.pack(*out)

    def decode_raw(self, data: bytes) -> dict[str, int]:
        if len(data) != self.dlc:
            raise ProtocolError(f"{self.name}: expected {self.dlc} bytes, got {len(data)}")
        return dict(zip(self.keys, self._struct.unpack(data), strict=True))

    def decode(self, data: bytes) -> dict[str, float]:
        return dict(zip(self.keys, self.decode_seq(data), strict=True))

    def decode_seq(self, data: bytes) -> list[float]:
        """:meth:`decode`'s values in frame order."""
        if len(data) != self.dlc:
            raise ProtocolError(f"{self.name}: expected {self.dlc} bytes, got {len(data)}")
        return [r * f for r, f in zip(self._struct.unpack(data), self._factors, strict=True)]


def _default(od: ObjectDictionary, index: int, subindex: int) -> int:
    value = variable(od, index, subindex).default
    if not isinstance(value, int):
        raise ProtocolError(f"0x{index:04X}:{subindex} needs an integer DefaultValue")
    return value


def _layout(od: ObjectDictionary, name: str, comm: int, mapping: int) -> PdoLayout:
    cob_id = _default(od, comm, 1) & 0x7FF
    ttype = _default(od, comm, 2)
    comm_obj = od[comm]
    has_timer = not isinstance(comm_obj, ODVariable) and 5 in comm_obj
    event = _default(od, comm, 5) if has_timer else 0
    count = _default(od, mapping, 0)
    entries, fmt = [], "<"
    for i in range(1, count + 1):
        word = _default(od, mapping, i)
        index, sub, bits = word >> 16, (word >> 8) & 0xFF, word & 0xFF
        var = variable(od, index, sub)
        if var.data_type not in _TYPES:
            raise ProtocolError(f"{name}: 0x{index:04X}:{sub} has unmappable type")
        code, tbits, signed = _TYPES[var.data_type]
        if bits != tbits:
            raise ProtocolError(f"{name}: 0x{index:04X}:{sub} mapped as {bits} bits, is {tbits}")
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
        factor = float(getattr(var, "factor", 1) or 1)
        entries.append(PdoEntry(key_of(var), index, sub, bits, factor, lo, hi))
        fmt += code
    return PdoLayout(name, cob_id, ttype, event, tuple(entries), fmt)


@functools.cache
def pdo_layouts(device_type: str, node_id: int) -> dict[str, PdoLayout]:
    """Every PDO of the device as mapped in its EDS, keyed 'rpdo1'.. / 'tpdo1'.."""
    od = object_dictionary(device_type, node_id)
    out = {}
    for n in range(4):
        if 0x1400 + n in od and 0x1600 + n in od:
            out[f"rpdo{n + 1}"] = _layout(od, f"rpdo{n + 1}", 0x1400 + n, 0x1600 + n)
        if 0x1800 + n in od and 0x1A00 + n in od:
            out[f"tpdo{n + 1}"] = _layout(od, f"tpdo{n + 1}", 0x1800 + n, 0x1A00 + n)
    return out
