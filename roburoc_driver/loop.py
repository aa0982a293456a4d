"""The real-time loop: one tick per SYNC on absolute deadlines.

tick k (deadline t0 + k T): SYNC -> wait for the tick's TPDOs (at most half a period in
realtime) -> snapshot -> estimate -> reference -> safety check -> controller -> RPDOs.
Lateness is the SYNC's delay past its deadline; an overrun is a tick that finished after the
next deadline.  A loop more than a period behind skips the deadlines it missed (counted in
``skipped``) instead of running late forever, as a real-time task would.  In lockstep the
emulator advances one period per SYNC, so the loop runs as fast as the pair allows and
waits for every TPDO.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from roburoc_driver import safety
from roburoc_driver.bus import BusSpec, open_bus
from roburoc_driver.control.registry import check_controller, make_controller
from roburoc_driver.devices.proxies import Devices, Snapshot, controlword_for
from roburoc_driver.errors import ConfigError, NetworkError
from roburoc_driver.estimation.fusion import Fusion
from roburoc_driver.logs.driver_log import DriverLog
from roburoc_driver.model.params import Params
from roburoc_driver.model.terrain import Scene
from roburoc_driver.network import EMCY_TEXT, Master, describe
from roburoc_driver.planning.paths import Path
from roburoc_driver.planning.planner import Planner, SpeedProfile
from roburoc_driver.protocol.budget import measured_load_percent
from roburoc_driver.protocol.cia402 import State402
from roburoc_driver.protocol.nodes import DRIVE_IDS
from roburoc_driver.protocol.schedule import SyncSchedule, sync_counter
from roburoc_driver.vocabulary import Command, DriveMode, Estimate, Reference


@dataclass(frozen=True)
class RunConfig:
    path: Path
    controller: str = "kinematic"
    speed: float = 1.0
    duration: float = 60.0  # s of loop time at most
    rate_hz: float = 100.0
    clock: str = "realtime"  # what the emulator runs: decides how the loop waits
    scene: Scene | None = None  # the terrain map, for controllers that need the ground

    def validate(self, params: Params) -> None:
        """Every option checked before anything opens a bus or writes a file."""
        check_controller(self.controller)
        if not 1.0 <= self.rate_hz <= params.loop.max_rate_hz:
            raise ConfigError(f"--rate must be in [1, {params.loop.max_rate_hz:g}] Hz")
        vmax = params.drive.max_speed * params.geometry.wheel_radius
        if not math.isfinite(self.speed) or not 0 < self.speed <= vmax:
            raise ConfigError(f"--speed must be in (0, {vmax:.2f}] m/s")
        if not self.duration > 0:
            raise ConfigError("--duration must be > 0 s")


@dataclass
class RunResult:
    ticks: int = 0
    lateness_ms: list[float] = field(default_factory=list)
    work_ms: list[float] = field(default_factory=list)
    overruns: int = 0
    skipped: int = 0  # deadlines missed altogether (loop more than a period behind)
    missing_tpdo_ticks: int = 0
    bad_frames: int = 0  # TPDOs that did not decode (wrong length): dropped, never used
    safe_stops: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    bus_load_percent: float = 0.0
    wall_s: float = 0.0
    sim_s: float = 0.0
    completed: bool = False
    final_estimate: Estimate | None = None

    def summary(self) -> dict:
        lat = np.array(self.lateness_ms) if self.lateness_ms else np.zeros(1)
        return {
            "ticks": self.ticks,
            "lateness_p50_ms": float(np.percentile(lat, 50)),
            "lateness_p99_ms": float(np.percentile(lat, 99)),
            "lateness_max_ms": float(lat.max()),
            "overruns": self.overruns,
            "skipped_deadlines": self.skipped,
            "missing_tpdo_ticks": self.missing_tpdo_ticks,
            "bad_frames": self.bad_frames,
            "bus_load_percent": self.bus_load_percent,
            "safe_stops": len(self.safe_stops),
            "safe_stop_reasons": [s["text"] for s in self.safe_stops],
            "completed": self.completed,
            "loop_s": self.sim_s,
            "wall_s": self.wall_s,
            "real_time_factor": self.sim_s / self.wall_s if self.wall_s > 0 else 0.0,
        }


class Loop:
    def __init__(
        self,
        params: Params,
        master: Master,
        devices: Devices,
        cfg: RunConfig,
        log: DriverLog | None,
        progress: Callable[[str], None],
    ) -> None:
        cfg.validate(params)
        self.p, self.master, self.devices, self.cfg, self.log = params, master, devices, cfg, log
        self.progress = progress
        self.T = 1.0 / cfg.rate_hz
        self.controller = make_controller(cfg.controller, params, cfg.path, cfg.scene)
        if hasattr(self.controller, "dt"):
            self.controller.dt = self.T
        self.planner = Planner(
            cfg.path,
            SpeedProfile(
                cfg.speed,
                params.kinematic.accel,
                params.kinematic.lateral_accel,
                params.kinematic.stop_distance,
            ),
        )
        self.odometry = Fusion(params)
        self.result = RunResult()
        self._emcy: list[tuple[int, int]] = []
        master.emcy_callbacks.append(lambda node, code, reg: self._emcy.append((node, code)))
        self.schedule = SyncSchedule.build(cfg.rate_hz, params.sensors.own_rates())

    def _event(self, t: float, kind: str, text: str, node: str | None = None) -> None:
        self.result.events.append({"t": t, "kind": kind, "text": text, "node": node})
        if self.log:
            self.log.event(t, kind, text, node)

    def _send_command(
        self, snap: Snapshot, cmd: Command, *, enable: bool, quick_stop: bool
    ) -> None:
        with self.master.batch():
            self._send_rpdos(snap, cmd, enable=enable, quick_stop=quick_stop)

    def _send_rpdos(self, snap: Snapshot, cmd: Command, *, enable: bool, quick_stop: bool) -> None:
        for i, node in enumerate(DRIVE_IDS):
            cw = controlword_for(snap.drives[i].state, enable=enable, quick_stop=quick_stop)
            if quick_stop or not enable or snap.drives[i].state is not State402.OPERATION_ENABLED:
                torque = velocity = 0.0
            elif cmd.mode is DriveMode.CST:
                torque, velocity = cmd.wheels[i], 0.0
            else:
                torque, velocity = 0.0, cmd.wheels[i]
            self.master.send(*self.devices.drive_rpdo(node, cw, torque, velocity))
        self.master.send(*self.devices.pump_rpdo(cmd.pump_mode, cmd.pump_target))

    def run(self) -> RunResult:
        r, T, cfg = self.result, self.T, self.cfg
        lockstep = cfg.clock == "lockstep"
        phase = "enable"  # enable -> run -> settle -> stopping
        phase_t = 0.0
        stop_reason: safety.StopReason | None = None
        still_since: float | None = None
        enable_deadline = 3.0
        t0 = time.monotonic()
        self.master.tap.take_counts()
        k = 0  # ticks run
        n = 0  # deadline slot of this tick (n >= k once deadlines are skipped)
        last_n = -1
        est: Estimate | None = None
        while True:
            deadline = t0 + n * T
            if not lockstep:
                delay = deadline - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif -delay > T:
                    behind = int(-delay / T)
                    r.skipped += behind
                    n += behind
                    deadline = t0 + n * T
            start = time.monotonic()
            lateness = 0.0 if lockstep else (start - deadline) * 1e3
            self.master.heartbeat()
            counter = sync_counter(k)
            self.master.send_sync(counter)
            t = n * T
            expected = set(self.schedule.expected(counter))
            wait_until = 0.2 if lockstep else max(0.0, deadline + 0.5 * T - time.monotonic())
            t_wait = time.monotonic()
            missing = self.devices.wait_for(expected, wait_until) if expected else set()
            wait_ms = (time.monotonic() - t_wait) * 1e3
            if missing and k > 2:
                r.missing_tpdo_ticks += 1
            snap = self.devices.snapshot()
            est = self.odometry.update(snap, t, (n - last_n) * T if last_n >= 0 else T)
            last_n = n
            ref: Reference | None = None
            cmd = Command.stop()
            enable = phase in ("enable", "run", "settle")
            quick_stop = phase == "stopping" and stop_reason is not None

            # Supervision: heartbeats, NMT states, EMCY, drive faults, bumpers.
            emcy, self._emcy = self._emcy, []
            for node, code in emcy:
                text = f"{describe(node)}: EMCY 0x{code:04X} {EMCY_TEXT.get(code, '')}".strip()
                self._event(t, "emcy", text, describe(node))
            if stop_reason is None and phase in ("enable", "run") and k > 2:
                silent = [h.spec.node_id for h in self.master.silent_nodes()]
                notop = [(h.spec.node_id, h.nmt_state) for h in self.master.not_operational()]
                reason = safety.check(snap, silent, notop, emcy, enabled=phase == "run")
                if reason is not None:
                    stop_reason = reason
                    r.safe_stops.append(
                        {"t": t, "kind": reason.kind, "node": reason.node, "text": reason.text}
                    )
                    self._event(t, "safe-stop", reason.text, reason.node)
                    self.progress(f"SAFE STOP: {reason.text}")
                    phase, phase_t, quick_stop = "stopping", t, True

            if phase == "enable":
                states = [d.state for d in snap.drives]
                if all(s is State402.OPERATION_ENABLED for s in states) and k > 1:
                    phase, phase_t = "run", t
                    self._event(t, "enabled", "all drives OPERATION ENABLED")
                    self.progress(f"drives enabled at t={t:.2f} s; following {cfg.path.spec}")
                elif t > enable_deadline:
                    bad = [
                        f"{describe(n)}: {s.value}"
                        for n, s in zip(DRIVE_IDS, states, strict=True)
                        if s is not State402.OPERATION_ENABLED
                    ]
                    raise NetworkError("drives did not reach OPERATION ENABLED: " + "; ".join(bad))
            elif phase == "run":
                was_held = self.planner.obstacle
                ref = self.planner.reference(est.x, est.y, t, est.ranges[0])
                if self.planner.obstacle != was_held:
                    text = (
                        f"obstacle {est.ranges[0]:.2f} m ahead: holding"
                        if self.planner.obstacle
                        else "obstacle cleared: moving on"
                    )
                    self._event(t, "obstacle", text)
                    self.progress(text)
                cmd = self.controller.step(est, ref)
                if not all(math.isfinite(w) for w in (*cmd.wheels, cmd.pump_target)):
                    text = f"controller {cfg.controller} produced a non-finite command {cmd.wheels}"
                    r.safe_stops.append({"t": t, "kind": "controller", "node": None, "text": text})
                    self._event(t, "safe-stop", text)
                    self.progress(f"SAFE STOP: {text}")
                    stop_reason = safety.StopReason("controller", None, text)
                    phase, phase_t, quick_stop, cmd = "stopping", t, True, Command.stop()
                if ref.done or t - phase_t >= cfg.duration:
                    r.completed = ref.done
                    if abs(est.u) < 0.02:
                        still_since = t if still_since is None else still_since
                    if t - phase_t >= cfg.duration or (
                        still_since is not None and t - still_since > 0.3
                    ):
                        phase, phase_t = "settle", t
                        self._event(t, "done", "path complete" if ref.done else "duration reached")
                        cmd = Command.stop()
            elif phase == "settle":
                enable = t - phase_t < 0.3  # hold zero speed, then shut down (brakes on)
                if t - phase_t > 0.6:
                    phase, phase_t = "stopping", t
            elif phase == "stopping":
                enable = False
                if t - phase_t > (0.5 if stop_reason else 0.1):
                    break

            self._send_command(snap, cmd, enable=enable, quick_stop=quick_stop)
            end = time.monotonic()
            work_ms = (end - start) * 1e3
            overrun = not lockstep and end > t0 + (n + 1) * T
            r.overruns += int(overrun)
            if phase != "enable":
                r.lateness_ms.append(lateness)
                r.work_ms.append(work_ms)
            if self.log:
                self.log.filter(t, self.odometry)
                self.log.tick(
                    t,
                    snap,
                    est,
                    ref,
                    cmd,
                    {
                        "tick": k,
                        "t": t,
                        "lateness_ms": lateness,
                        "work_ms": work_ms,
                        "wait_ms": wait_ms,
                        "overrun": overrun,
                        "missing": sorted(missing),
                    },
                )
            k += 1
            n += 1
            r.ticks = k
        r.wall_s = time.monotonic() - t0
        r.sim_s = n * T
        r.bus_load_percent = measured_load_percent(
            self.master.tap.take_counts(), r.wall_s, self.p.bus.bitrate
        )
        r.final_estimate = est
        r.bad_frames = self.devices.decode_errors
        return r


def run_driver(
    params: Params,
    bus: BusSpec,
    cfg: RunConfig,
    log_path: str | None = None,
    progress: Callable[[str], None] = print,
) -> RunResult:
    """Open the bus, boot the network, run the loop, stop the nodes, close everything."""
    cfg.validate(params)
    # The bus thread must get the GIL quickly when a TPDO arrives (default switch: 5 ms).
    sys.setswitchinterval(0.0005)
    log = DriverLog(log_path) if log_path else None
    can_bus = open_bus(bus)
    master = Master(can_bus, params)
    devices = Devices()
    for cob in devices.tpdo_cob_ids:
        master.network.subscribe(
            cob, lambda can_id, data, ts: devices.on_frame(can_id, bytes(data))
        )
    if log:
        master.tap.sinks.append(log.frame)
    try:
        loop = Loop(params, master, devices, cfg, log, progress)
        progress(f"bus {bus} ({bus.source}); booting the CANopen network")
        if cfg.clock == "lockstep":
            master.for_lockstep()
        master.boot(period_s=loop.T, drive_mode=loop.controller.mode.value, progress=progress)
        if log:
            log.event(0.0, "boot", "all nodes booted, identified, configured and started")
        return loop.run()
    finally:
        master.stop_nodes()
        time.sleep(0.05)
        master.close()
        if log:
            log.close()
