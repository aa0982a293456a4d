"""The recorded CAN frames (``/can/frames`` in driver.mcap) in python-can's file formats,
and played back onto a bus with their recorded timing."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from roburoc_driver.errors import ConfigError
from roburoc_driver.logs import canframes
from roburoc_driver.logs.inspect import McapScan, iter_messages

WRITERS: dict[str, type] = {
    "asc": can.ASCWriter,
    "blf": can.BLFWriter,
    "log": can.CanutilsLogWriter,
    "csv": can.CSVWriter,
}
SIDES = {"driver": {"tx"}, "emulator": {"rx"}, "both": {"tx", "rx"}}


@dataclass(frozen=True)
class Frame:
    t: float  # s, epoch (the driver's clock)
    dir: str  # tx: sent by the driver; rx: sent by the emulator's (or the robot's) nodes
    id: int
    data: bytes

    def message(self, channel: str = "roburoc") -> can.Message:
        return can.Message(
            timestamp=self.t,
            arbitration_id=self.id,
            is_extended_id=self.id > 0x7FF,
            data=self.data,
            is_rx=self.dir == "rx",
            channel=channel,
        )


def iter_frames(scan: McapScan, sides: set[str] | None = None) -> Iterator[Frame]:
    """The frames in recorded order (one side or both), streamed chunk by chunk (each
    ``roburoc.CanFrames`` message holds one tick's frames, ``logs/canframes.py``)."""
    for view in scan.chunks():
        cid = next((c.id for c in scan.channels.values() if c.topic == "/can/frames"), None)
        if cid is None or cid not in view.index:
            continue
        offsets = view.index[cid]["offset"]
        order = np.argsort(offsets, kind="stable")
        payloads = list(view.payloads(cid))
        a = canframes.decode(payloads[i][1] for i in order.tolist())
        for t, d, can_id, dlc, data in zip(
            a["t"].tolist(),
            a["dir"].tolist(),
            a["id"].tolist(),
            a["dlc"].tolist(),
            a["data"],
            strict=True,
        ):
            direction = canframes.DIRS[d]
            if sides is None or direction in sides:
                yield Frame(t, direction, can_id, bytes(data[:dlc]))


def format_of(out: str | Path, fmt: str | None) -> str:
    suffix = Path(out).suffix.lstrip(".").lower()
    fmt = fmt or suffix
    if fmt not in WRITERS:
        raise ConfigError(f"--format must be one of {', '.join(WRITERS)} (got {fmt!r})")
    if suffix != fmt:
        raise ConfigError(f"-o {out}: a {fmt} file must end in .{fmt} (python-can picks by it)")
    return fmt


def export_frames(frames: Iterable[Frame], out: str | Path, fmt: str) -> int:
    """Write the frames with python-can's writer for ``fmt``; returns how many."""
    try:
        writer = WRITERS[fmt](str(out))
    except OSError as exc:
        raise ConfigError(f"cannot write {out}: {exc.strerror}") from None
    n = 0
    try:
        for f in frames:
            writer.on_message_received(f.message())
            n += 1
    finally:
        writer.stop()
    return n


def tick_schedule(frames: Iterable[Frame], period_s: float) -> Iterator[tuple[float, Frame]]:
    """Lockstep timing: one SYNC period per tick (a tick starts at each SYNC, 0x080, on the
    driver's side of the log); the frames of a tick go out back to back."""
    tick = -1
    for f in frames:
        if f.id == 0x080 and f.dir == "tx":
            tick += 1
        yield max(tick, 0) * period_s, f


def wall_schedule(frames: Iterable[Frame]) -> Iterator[tuple[float, Frame]]:
    """Realtime timing: as recorded, from the first frame."""
    t0 = None
    for f in frames:
        t0 = f.t if t0 is None else t0
        yield f.t - t0, f


def replay(
    schedule: Iterable[tuple[float, Frame]],
    send: Callable[[can.Message], None],
    sides: set[str],
    speed: float = 1.0,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """Send the frames of ``sides`` at their scheduled offset / ``speed`` (schedule built
    from every frame, so SYNC ticks count even when only the emulator's side is played)."""
    if not speed > 0:
        raise ConfigError("--speed must be > 0")
    start, n = clock(), 0
    for offset, f in schedule:
        if f.dir not in sides:
            continue
        delay = start + offset / speed - clock()
        if delay > 0:
            sleep(delay)
        msg = f.message()
        msg.timestamp = 0.0  # the bus stamps it when it goes out
        send(msg)
        n += 1
    return n


def run_clock(driver: Path, emulator: Path | None) -> tuple[str, float]:
    """(realtime|lockstep, loop period s) of a recorded run: the emulator's boot event names
    its clock; without it, a loop that was never late is lockstep (lateness is 0 there)."""
    timing = [m for _, _, m in iter_messages(McapScan(driver), {"/driver/timing"})]
    ts = [m["t"] for m in timing]
    steps = sorted(b - a for a, b in zip(ts, ts[1:], strict=False) if b > a)
    period = steps[len(steps) // 2] if steps else 0.01
    if emulator is not None:
        for _, _, m in iter_messages(McapScan(emulator), {"/truth/events"}):
            if m["kind"] == "boot" and "clock " in m["text"]:
                return m["text"].rsplit("clock ", 1)[1].split()[0].strip(","), period
    lockstep = bool(timing) and all(m["lateness_ms"] == 0.0 for m in timing)
    return ("lockstep" if lockstep else "realtime"), period
