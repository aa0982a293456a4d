"""Firmware common to every node: canopen LocalNode (SDO server, EMCY producer) plus our own
NMT slave, heartbeat producer, master-heartbeat consumer and synchronous PDOs.

Device subclasses implement ``sample()`` (the TPDO's typed record at SYNC),
``on_rpdo(name, record)`` and ``physics_step(world, dt)``.  Timing uses the emulator clock
(``ctx.now()``): wall time in realtime, simulated time in lockstep, except heartbeats, which
are wall time as on hardware.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from typing import Any

import canopen
from canopen.nmt import NmtSlave

from firmware_emulator.context import EmulatorContext
from firmware_emulator.physics.ports import Physics
from roburoc_driver.protocol.nmt import COB_HEARTBEAT, NmtCommand, NmtState
from roburoc_driver.protocol.nodes import NodeSpec
from roburoc_driver.protocol.od import object_dictionary, variable
from roburoc_driver.protocol.pdo import PdoLayout, pdo_layouts
from roburoc_driver.protocol.records import Record, record_type
from roburoc_driver.protocol.schedule import sync_due

log = logging.getLogger(__name__)


_NMT_NEXT: dict[int, NmtState] = {
    NmtCommand.START: NmtState.OPERATIONAL,
    NmtCommand.STOP: NmtState.STOPPED,
    NmtCommand.ENTER_PRE_OPERATIONAL: NmtState.PRE_OPERATIONAL,
}


class _Nmt(NmtSlave):
    """canopen's NmtSlave, completed: reset -> boot-up -> PRE-OPERATIONAL, and the heartbeat
    sent by the emulator's service thread instead of one thread per node."""

    def __init__(self, firmware: FirmwareNode) -> None:
        super().__init__(firmware.spec.node_id, firmware.local)
        self.firmware = firmware

    def on_command(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != 2:
            return  # not an NMT command frame
        cmd, node_id = struct.unpack_from("BB", data)
        if node_id in (self.id, 0) and not self.firmware.silenced:
            self.send_command(cmd)

    def send_command(self, code: int) -> None:
        old = self._state
        if code in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            self._state = NmtState.INITIALISING
            self.firmware.on_reset()
            boot_up = bytes([NmtState.INITIALISING])
            self.network.send_message(COB_HEARTBEAT + self.id, boot_up)
            self._state = NmtState.PRE_OPERATIONAL
        elif code in _NMT_NEXT:
            self._state = _NMT_NEXT[code]
        if self._state != old:
            self.firmware.on_nmt(old, self._state)

    def start_heartbeat(self, heartbeat_time_ms: int) -> None:
        self.firmware.heartbeat_ms = heartbeat_time_ms

    def stop_heartbeat(self) -> None:
        self.firmware.heartbeat_ms = 0

    def update_heartbeat(self) -> None:
        pass


class FirmwareNode:
    device_type = ""

    def __init__(self, spec: NodeSpec, ctx: EmulatorContext) -> None:
        self.spec = spec
        self.ctx = ctx
        self.params = ctx.params
        self.od = object_dictionary(spec.device_type, spec.node_id)
        self.local = canopen.LocalNode(spec.node_id, self.od)
        # Replace canopen's NmtSlave (and its 0x1017 write hook) with ours.
        self.local._write_callbacks = [
            cb
            for cb in self.local._write_callbacks
            if getattr(cb, "__self__", None) is not self.local.nmt
        ]
        self.local.nmt = _Nmt(self)
        self.local.add_write_callback(self.local.nmt.on_write)
        self.local.add_write_callback(self._on_sdo_write)
        self.layouts: dict[str, PdoLayout] = pdo_layouts(spec.device_type, spec.node_id)
        tpdos = [(n, lay) for n, lay in self.layouts.items() if n.startswith("tpdo")]
        self.tx_type = {n: lay.transmission_type for n, lay in tpdos}  # 0x180x:2, EDS default
        self.event_timer_ms = {n: lay.event_timer_ms for n, lay in tpdos}  # 0x180x:5
        self.lock = threading.Lock()
        self.heartbeat_ms = int(variable(self.od, 0x1017).default or 0)
        self._next_heartbeat = 0.0
        self.master_timeout_s = 0.0
        self.master_id = 0
        self.last_master_heartbeat: float | None = None
        self.sync_count = 0
        self.silenced = False
        self.errors: list[int] = []
        self.operational_since: float | None = None
        self._pending: dict[str, Record] = {}

    # --- wiring ---------------------------------------------------------------------------
    def attach(self, network: canopen.Network) -> None:
        self.network = network
        network.add_node(self.local)
        for name, layout in self.layouts.items():
            if name.startswith("rpdo"):
                network.subscribe(layout.cob_id, self._rpdo_handler(layout))

    def boot(self) -> None:
        self.local.nmt.send_command(NmtCommand.RESET_COMMUNICATION)

    @property
    def nmt_state(self) -> int:
        return self.local.nmt._state

    def _rpdo_handler(self, layout: PdoLayout) -> Any:
        rec = record_type(self.spec.device_type, layout.name)

        def handler(can_id: int, data: bytearray, timestamp: float) -> None:
            if self.nmt_state != NmtState.OPERATIONAL or self.silenced:
                return
            try:
                values = rec.decode(layout, bytes(data))
            except Exception:
                self.emcy(0x8210)  # PDO not processed due to length error
                return
            with self.lock:
                if layout.transmission_type <= 240:
                    self._pending[layout.name] = values  # actuated at the next SYNC
                else:
                    self.on_rpdo(layout.name, values)

        return handler

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if 0x1800 <= index <= 0x1803 and f"tpdo{index - 0x17FF}" in self.layouts:
            # TPDO communication parameters, kept decoded: read on every SYNC.
            name = f"tpdo{index - 0x17FF}"
            if subindex == 2:
                self.tx_type[name] = data[0]
            elif subindex == 5:
                (self.event_timer_ms[name],) = struct.unpack("<H", data)
        if index == 0x1016 and subindex == 1:
            (word,) = struct.unpack("<I", data)
            self.master_id = (word >> 16) & 0x7F
            self.master_timeout_s = (word & 0xFFFF) / 1000.0
            self.last_master_heartbeat = None
        self.on_sdo_write(index, subindex, data)

    # --- services -------------------------------------------------------------------------
    def on_sync(self, counter: int | None = None) -> None:
        """SYNC: actuate pending synchronous RPDOs, then send the synchronous TPDOs (with a
        SYNC counter, every Nth one is sent when (counter - 1) % N == 0, as the master
        expects; without, every Nth SYNC counted here)."""
        if self.nmt_state != NmtState.OPERATIONAL or self.silenced:
            return
        with self.lock:
            pending, self._pending = self._pending, {}
            for name, values in pending.items():
                self.on_rpdo(name, values)
        self.sync_count += 1
        for name, layout in self.layouts.items():
            if not name.startswith("tpdo"):
                continue
            if sync_due(self.tx_type[name], counter, self.sync_count):
                self.send_tpdo(layout)

    def send_tpdo(self, layout: PdoLayout) -> None:
        record = self.sample(layout.name)
        self.network.send_message(layout.cob_id, record.encode(layout, clip=True))

    def sdo_value(self, index: int, subindex: int = 0) -> int:
        var = variable(self.od, index, subindex)
        try:
            raw = self.local.data_store[index][subindex]
        except KeyError:
            return int(var.default or 0)
        return int(var.decode_raw(raw))

    def on_master_heartbeat(self) -> None:
        self.last_master_heartbeat = time.monotonic()

    def service(self, now_wall: float) -> None:
        """Called every few ms by the service thread: heartbeat and heartbeat consumer."""
        if self.silenced:
            return
        if self.heartbeat_ms and now_wall >= self._next_heartbeat:
            self.network.send_message(COB_HEARTBEAT + self.spec.node_id, bytes([self.nmt_state]))
            self._next_heartbeat = now_wall + self.heartbeat_ms / 1000.0
        last = self.last_master_heartbeat
        if self.master_timeout_s and last is not None and now_wall - last > self.master_timeout_s:
            self.last_master_heartbeat = None
            self.emcy(0x8130)  # life guard / heartbeat error
            self.on_master_lost()

    def emcy(self, code: int, register: int = 0x11) -> None:
        self.errors.append(code)
        self.local.data_store.setdefault(0x1003, {})[0] = bytes([min(len(self.errors), 254)])
        self.local.data_store[0x1003][1] = struct.pack("<I", code)
        self.local.data_store.setdefault(0x1001, {})[0] = bytes([register])
        if not self.silenced:
            self.local.emcy.send(code, register)

    def silence(self) -> None:
        """Fault injection: the node stops sending anything (a dead firmware)."""
        self.silenced = True
        self.ctx.silenced_ids.add(self.spec.node_id)

    # --- device hooks ---------------------------------------------------------------------
    def on_reset(self) -> None:
        self.sync_count = 0
        self._pending = {}
        self.operational_since = None

    def on_nmt(self, old: int, new: int) -> None:
        if new == NmtState.OPERATIONAL:
            self.operational_since = self.ctx.now()

    def on_sdo_write(self, index: int, subindex: int, data: bytes) -> None:
        pass

    def on_master_lost(self) -> None:
        pass

    def on_rpdo(self, name: str, record: Record) -> None:
        pass

    def sample(self, name: str) -> Record:
        raise NotImplementedError

    def physics_step(self, world: Physics, dt: float) -> None:
        """Write this device's actuator command to the world and read its sensors."""
