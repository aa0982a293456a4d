"""Driver-side device proxies: TPDO frames in -> latest typed record; commands -> RPDO bytes.

Frames are decoded into the device records of :mod:`roburoc_driver.protocol.records`
through the PDO layout compiled from the device's EDS (no key or scale factor is written
here).  ``Devices.snapshot()`` freezes the latest state of all of them for a tick.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from roburoc_driver.errors import ProtocolError
from roburoc_driver.protocol.cia402 import (
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    State402,
    enable_controlword,
    state_from_statusword,
)
from roburoc_driver.protocol.modes import PumpMode
from roburoc_driver.protocol.nodes import (
    BUMPER_IDS,
    DRIVE_IDS,
    GNSS_ID,
    IMU_ID,
    INCLINOMETER_IDS,
    NODES,
    PUMP_ID,
    ULTRASONIC_IDS,
)
from roburoc_driver.protocol.pdo import PdoLayout, pdo_layouts
from roburoc_driver.protocol.records import (
    BumperSample,
    DriveCommand,
    DriveStatus,
    GnssFix,
    ImuSample,
    InclinometerSample,
    PumpCommand,
    PumpStatus,
    Record,
    UltrasonicSample,
    record_type,
)

R = TypeVar("R", bound=Record)


@dataclass(frozen=True)
class DriveState:
    node: int
    state: State402 = State402.NOT_READY_TO_SWITCH_ON
    torque: float = 0.0
    velocity: float = 0.0


@dataclass(frozen=True)
class Snapshot:
    """Every device's latest state, frozen for one tick."""

    drives: tuple[DriveState, ...]
    pump_pitch: tuple[float, float]
    pump_pressure: float
    pump_mode: int
    inclinometers: tuple[tuple[float, float], ...]  # (roll, pitch) front, middle, rear
    ranges: tuple[float, float]
    echoes: tuple[bool, bool]
    bumpers: tuple[bool, bool]
    received: frozenset[int]  # nodes whose TPDO arrived since the previous snapshot
    imu_yaw_rate: float = 0.0  # rad/s, bias included
    imu_accel: tuple[float, float, float] = (0.0, 0.0, 0.0)  # specific force, body frame
    gnss: tuple[float, float] | None = None  # a fix that arrived since the previous snapshot


class Devices:
    """All proxies; ``on_frame`` is called from the bus thread, the rest from the loop."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._tpdo: dict[int, tuple[int, PdoLayout, type[Record]]] = {}
        self._rpdo: dict[int, PdoLayout] = {}
        for spec in NODES:
            for name, layout in pdo_layouts(spec.device_type, spec.node_id).items():
                if name == "tpdo1":
                    rec = record_type(spec.device_type, name)
                    self._tpdo[layout.cob_id] = (spec.node_id, layout, rec)
                elif name == "rpdo1":
                    self._rpdo[spec.node_id] = layout
        self._values: dict[int, Record] = {}
        self._received: set[int] = set()
        self._arrived = threading.Condition(self._lock)
        self._answers = 0  # SYNCs the emulator said it answered in full (batched link)
        self._lost = False  # the bus went away: nothing more will come, waits end at once
        # The waiting loop's condition: a frame wakes the loop only when it completes it
        # (a wake-up per frame is a thread switch and a GIL hand-over each, 16 a tick).
        self._ready: Callable[[], bool] | None = None
        self.decode_errors = 0

    @property
    def tpdo_cob_ids(self) -> list[int]:
        return list(self._tpdo)

    def on_frame(self, can_id: int, data: bytes) -> None:
        node, layout, rec = self._tpdo[can_id]
        try:
            values = rec.decode(layout, data)
        except ProtocolError:
            self.decode_errors += 1  # a malformed frame never reaches the controller
            return
        with self._arrived:
            self._values[node] = values
            self._received.add(node)
            if self._ready is not None and self._ready():
                self._arrived.notify_all()

    def on_lost(self) -> None:
        """Bus thread: the bus is gone (``Network.bus_lost``)."""
        with self._arrived:
            self._lost = True
            self._arrived.notify_all()

    def on_answer(self) -> None:
        """Bus thread: the emulator has sent everything it answers one more SYNC with."""
        with self._arrived:
            self._answers += 1
            self._arrived.notify_all()

    def wait_for(self, nodes: set[int], timeout: float, answers: int | None = None) -> set[int]:
        """Wait until every node in ``nodes`` sent a TPDO since the last snapshot, or (given
        ``answers``) until that many SYNCs were answered in full; the nodes still missing then
        (or at the timeout) are returned."""

        def done() -> bool:
            if self._lost:
                return True
            return nodes <= self._received or (answers is not None and self._answers >= answers)

        with self._arrived:
            self._ready = done
            try:
                self._arrived.wait_for(done, timeout=max(timeout, 0.0))
            finally:
                self._ready = None
            return nodes - self._received

    def snapshot(self) -> Snapshot:
        with self._lock:
            v = dict(self._values)
            received = frozenset(self._received)
            self._received = set()
        drives = []
        for node in DRIVE_IDS:
            d = _get(v, node, DriveStatus)
            if d is None:
                drives.append(DriveState(node))
            else:
                drives.append(
                    DriveState(
                        node,
                        state_from_statusword(d.statusword),
                        d.torque_actual_value,
                        d.velocity_actual_value,
                    )
                )
        pump = _get(v, PUMP_ID, PumpStatus)
        incl = []
        for n in INCLINOMETER_IDS:
            i = _get(v, n, InclinometerSample)
            incl.append((0.0, 0.0) if i is None else (i.slope_lateral16, i.slope_long16))
        ranges, echoes = [], []
        for n in ULTRASONIC_IDS:
            u = _get(v, n, UltrasonicSample)
            echo = bool(u and u.range_status & 1)
            echoes.append(echo)
            ranges.append(u.range if u is not None and echo else float("inf"))
        bumpers = []
        for n in BUMPER_IDS:
            b = _get(v, n, BumperSample)
            bumpers.append(bool(b is not None and b.read_input_1h_to_8h & 1))
        imu = _get(v, IMU_ID, ImuSample)
        gnss = _get(v, GNSS_ID, GnssFix)
        return Snapshot(
            imu_yaw_rate=imu.yaw_rate if imu else 0.0,
            imu_accel=(
                (imu.acceleration_x, imu.acceleration_y, imu.acceleration_z)
                if imu
                else (0.0, 0.0, 0.0)
            ),
            gnss=(gnss.position_east, gnss.position_north)
            if gnss is not None and GNSS_ID in received
            else None,
            drives=tuple(drives),
            pump_pitch=(pump.front_pitch_angle, pump.rear_pitch_angle) if pump else (0.0, 0.0),
            pump_pressure=pump.pressure if pump else 0.0,
            pump_mode=pump.pump_mode_actual if pump else 0,
            inclinometers=tuple(incl),
            ranges=(ranges[0], ranges[1]),
            echoes=(echoes[0], echoes[1]),
            bumpers=(bumpers[0], bumpers[1]),
            received=received,
        )

    # --- commands -------------------------------------------------------------------------
    def drive_rpdo(
        self, node: int, controlword: int, torque: float, velocity: float
    ) -> tuple[int, bytes]:
        layout = self._rpdo[node]
        # Saturating (clip) on purpose: a too-large command becomes the largest one.
        data = DriveCommand(controlword, torque, velocity).encode(layout, clip=True)
        return layout.cob_id, data

    def pump_rpdo(self, mode: PumpMode, target: float, torque: float = 0.0) -> tuple[int, bytes]:
        layout = self._rpdo[PUMP_ID]
        rec = PumpCommand(mode.value, target, torque)
        return layout.cob_id, rec.encode(layout, clip=True)


def controlword_for(state: State402, *, enable: bool, quick_stop: bool) -> int:
    """The controlword a drive gets this tick."""
    if quick_stop:
        return CW_QUICK_STOP
    if not enable:
        return CW_SHUTDOWN
    return enable_controlword(state)


def _get(values: dict[int, Record], node: int, kind: type[R]) -> R | None:
    """The latest record of ``node`` if it is of ``kind`` (None before its first TPDO)."""
    rec = values.get(node)
    return rec if isinstance(rec, kind) else None
