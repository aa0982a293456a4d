"""The switching supervisor: six or four wheels through the pump's ACTIVE (position) mode.

Pure, one call a tick (:meth:`Reconfigurer.step`): given the estimate, the bus facts of the
pump and the configuration the planner wants, it limits the reference speed, commands the
pump and logs every switch as an event with its reason.

* A switch starts only below ``max_switch_speed`` (0.2 m/s): the reference speed is ramped
  down to ``switch_speed`` first and held there until the pitch joints are at their target.
* Lifting: pump ACTIVE, target ``+psi`` (the pump ramps at its own rate limit); four wheels
  once both joint angles are within ``angle_tolerance`` of ``+psi`` / ``-psi``.  Lowering:
  ACTIVE to 0, then PASSIVE (the differential again).
* In four-wheel mode the lifted middle wheels follow their side (velocity mode: the side's
  mean target; torque mode: a small torque toward the side's mean speed), so they touch
  down rolling.
* Any fault - the pump silent or sending EMCY, the pump reporting another mode than
  commanded, the joints not following or asymmetric, a joint near its limit, a module's
  inclinometer beyond ``max_roll``/``max_pitch``, moving too fast during a switch, a switch
  taking too long - sets the pump PASSIVE (six wheels) for the rest of the run.
* The pump belongs to a crossing controller while one drives: any command whose pump mode
  is not PASSIVE comes from such a controller and passes unchanged.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

from roburoc_driver.model.configuration import (
    ConfigurationParams,
    configuration,
    configuration_params,
    four_wheel_pitch,
)
from roburoc_driver.model.params import Params
from roburoc_driver.model.terrain import Scene
from roburoc_driver.planning.configuration import Choice, ConfigurationPlanner
from roburoc_driver.planning.paths import Path
from roburoc_driver.protocol.modes import PumpMode
from roburoc_driver.protocol.nodes import PUMP_ID
from roburoc_driver.vocabulary import LEFT, RIGHT, Command, DriveMode, Estimate, Reference

MIDDLE = (2, 3)  # ML, MR
SPREAD_SPEED = 0.1  # m/s, front wheels faster and rear slower while the middle comes down
SPREAD_UNTIL = 0.005  # rad of coupled pitch: the middle wheels carry their load below ~0.01


class Stage(Enum):
    SIX = "six"
    LIFTING = "lifting"
    FOUR = "four"
    LOWERING = "lowering"
    FAULT = "fault"  # pump passive for the rest of the run


@dataclass(frozen=True)
class PumpFacts:
    """What the bus says about the pump this tick."""

    mode: int  # PumpMode value the pump reports
    angles: tuple[float, float]  # front, rear pitch joint, rad
    fault: str | None = None  # silent node or EMCY, as text
    fresh: bool = True  # its status TPDO arrived this tick


class Reconfigurer:
    """Six <-> four wheels on request, safely; ``events`` collects (t, text) per call."""

    def __init__(
        self,
        cfg: ConfigurationParams,
        psi: float,
        pitch_limit: float,
        accel: float,
        pump_rate: float,
        wheel_radius: float = 0.234,
    ) -> None:
        self.c, self.psi, self.pitch_limit = cfg, psi, pitch_limit
        self.wheel_radius = wheel_radius
        self._angles = (0.0, 0.0)  # the pitch joints as last reported
        self.accel, self.pump_rate = accel, pump_rate
        self.stage = Stage.SIX
        self.since = 0.0  # when the stage began, s
        self.events: list[tuple[float, str]] = []
        self._v: float | None = None  # speed limit in force, m/s (None: none)
        self._mode_bad_since: float | None = None
        self._track_bad_since: float | None = None
        self._stale_since: float | None = None
        self._ramp = 0.0  # where the pump's rate-limited target is, rad
        self._t: float | None = None

    @property
    def four(self) -> bool:
        return self.stage is Stage.FOUR

    @property
    def pump_mode(self) -> PumpMode:
        return PumpMode.PASSIVE if self.stage in (Stage.SIX, Stage.FAULT) else PumpMode.ACTIVE

    @property
    def target(self) -> float:
        return self.psi if self.stage in (Stage.LIFTING, Stage.FOUR) else 0.0

    # --- one tick --------------------------------------------------------------------------
    def step(
        self, t: float, est: Estimate, ref: Reference, pump: PumpFacts, want_four: bool, why: str
    ) -> Reference:
        """Supervise, advance the switch, and return the reference with its speed limited."""
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t, self._angles = t, pump.angles
        fault = self._fault(t, est, pump)
        if fault is not None:
            self._enter(t, Stage.FAULT, f"fault: {fault}; pump PASSIVE, six wheels")
        hold = self._advance(t, est, pump, want_four, why)
        step = self.pump_rate * dt
        goal = self.target if self.pump_mode is PumpMode.ACTIVE else pump.angles[0]
        self._ramp += max(-step, min(step, goal - self._ramp))
        return self._limited(dt, est, ref, hold)

    def apply(self, cmd: Command, est: Estimate) -> Command:
        """The controller's command with the pump's mode and target, the lifted middle wheels
        following their side; a crossing controller's pump command passes unchanged."""
        if cmd.pump_mode is not PumpMode.PASSIVE:
            return cmd
        wheels = list(cmd.wheels)
        if self.stage is Stage.FOUR:
            w, c = est.wheel_speeds, self.c
            for side, mid in ((LEFT, MIDDLE[0]), (RIGHT, MIDDLE[1])):
                outer = [i for i in side if i != mid]
                if cmd.mode is DriveMode.CSV:
                    wheels[mid] = sum(wheels[i] for i in outer) / len(outer)
                else:  # free, a torque-mode wheel would spin up or stop
                    err = sum(w[i] for i in outer) / len(outer) - w[mid]
                    lim = c.middle_torque_max
                    wheels[mid] = max(-lim, min(lim, c.middle_torque_gain * err))
        elif (
            self.stage in (Stage.LOWERING, Stage.FAULT)
            and cmd.mode is DriveMode.CSV
            and abs(self._angles[0]) > SPREAD_UNTIL
        ):
            # Down again, the wheelbase grows by 2 l (1 - cos psi): the outer wheels must
            # roll apart, which velocity-held wheels would not let the middle's weight do.
            dw = SPREAD_SPEED / self.wheel_radius
            for i, sign in ((0, 1.0), (1, 1.0), (4, -1.0), (5, -1.0)):
                wheels[i] += sign * dw
        return dataclasses.replace(
            cmd, wheels=tuple(wheels), pump_mode=self.pump_mode, pump_target=self.target
        )

    # --- the stages ------------------------------------------------------------------------
    def _enter(self, t: float, stage: Stage, text: str) -> None:
        self.stage, self.since = stage, t
        self.events.append((t, text))
        self._track_bad_since = None
        self._mode_bad_since = None

    def _advance(self, t: float, est: Estimate, pump: PumpFacts, want_four: bool, why: str) -> bool:
        """Move the switch on; True while the speed must be held down for it."""
        c, s = self.c, self.stage
        slow = abs(est.u) < c.max_switch_speed
        front, rear = pump.angles
        tol = c.angle_tolerance
        if s is Stage.SIX and want_four:
            if slow:
                self._enter(t, Stage.LIFTING, f"six -> four wheels: {why}")
            return True
        if s is Stage.FOUR and not want_four:
            if slow:
                self._enter(t, Stage.LOWERING, f"four -> six wheels: {why}")
            return True
        if s is Stage.LIFTING:
            if abs(front - self.psi) < tol and abs(rear + self.psi) < tol:
                self._enter(t, Stage.FOUR, f"four wheels: middle lifted, pitch {front:.3f} rad")
                return False
            return True
        if s is Stage.LOWERING:
            if abs(front) < tol and abs(rear) < tol:
                self._enter(t, Stage.SIX, "six wheels: middle down, pump PASSIVE")
                return False
            return True
        return False

    def _limited(self, dt: float, est: Estimate, ref: Reference, hold: bool) -> Reference:
        """While a switch waits or runs the speed ramps down to ``switch_speed`` (at the
        profile's deceleration, from where the robot is); afterwards back up at the same
        rate until the planner's own speed is reached."""
        if hold and self.stage in (Stage.LIFTING, Stage.LOWERING):
            self._v = self.c.switch_speed
        elif hold:
            v = abs(est.u) if self._v is None else min(self._v, abs(est.u))
            self._v = max(self.c.switch_speed, v - self.accel * dt)
        elif self._v is not None:
            self._v += self.accel * dt
            if self._v >= ref.speed:
                self._v = None
        if self._v is None:
            return ref
        return dataclasses.replace(ref, speed=min(ref.speed, self._v))

    # --- faults ----------------------------------------------------------------------------
    def _fault(self, t: float, est: Estimate, pump: PumpFacts) -> str | None:
        """The first reason to give the pump up; checked whenever the pump is commanded."""
        c = self.c
        if self.stage is Stage.FAULT:
            return None
        if pump.fault is not None:
            return pump.fault
        if self.stage is Stage.SIX:
            return None
        front, rear = pump.angles
        if not pump.fresh:
            self._stale_since = t if self._stale_since is None else self._stale_since
            if t - self._stale_since > c.mode_time:
                return f"no pump status for {t - self._stale_since:.2f} s"
            return None  # the rest would judge an old status
        self._stale_since = None
        if self.pump_mode.value != pump.mode:
            self._mode_bad_since = t if self._mode_bad_since is None else self._mode_bad_since
            if t - self._mode_bad_since > c.mode_time:
                return f"pump reports mode {pump.mode}, commanded {self.pump_mode.name}"
        else:
            self._mode_bad_since = None
        for name, a in (("front", front), ("rear", rear)):
            if abs(a) > self.pitch_limit - c.limit_margin:
                return f"{name} pitch joint at {a:.3f} rad, near its limit {self.pitch_limit:g}"
        if abs(front + rear) > c.tracking_tolerance:
            return f"pitch joints asymmetric ({front:.3f}, {rear:.3f} rad)"
        if abs(front - self._ramp) > c.tracking_tolerance:
            self._track_bad_since = t if self._track_bad_since is None else self._track_bad_since
            if t - self._track_bad_since > c.tracking_time:
                return f"pitch joints not following ({front:.3f} rad, target {self._ramp:.3f})"
        else:
            self._track_bad_since = None
        for i, (roll, pitch) in enumerate(zip(est.roll, est.pitch, strict=True)):
            if abs(roll) > c.max_roll or abs(pitch) > c.max_pitch:
                module = ("front", "middle", "rear")[i]
                return f"{module} module tilted (roll {roll:.2f}, pitch {pitch:.2f} rad)"
        switching = self.stage in (Stage.LIFTING, Stage.LOWERING)
        if switching and abs(est.u) > 1.5 * c.max_switch_speed:
            return f"moving at {est.u:.2f} m/s during a switch"
        if switching and t - self.since > c.switch_timeout:
            return f"switch not done after {c.switch_timeout:g} s"
        return None


def pump_facts(
    mode: int,
    angles: tuple[float, float],
    silent: tuple[int, ...],
    emcy: tuple[tuple[int, int], ...],
    received: frozenset[int] = frozenset({PUMP_ID}),
) -> PumpFacts:
    """The pump's facts from the tick: a silent pump or its EMCY is a fault."""
    fault = None
    if PUMP_ID in silent:
        fault = "the pump is silent"
    for node, code in emcy:
        if node == PUMP_ID:
            fault = f"pump EMCY 0x{code:04X}"
    return PumpFacts(mode, angles, fault, PUMP_ID in received)


class ConfigurationControl:
    """The planner's choice and the supervisor together, as the cycle calls them: ``before``
    the controller (the reference's speed), ``after`` it (the pump and middle wheels)."""

    def __init__(self, planner: ConfigurationPlanner, supervisor: Reconfigurer) -> None:
        self.planner, self.supervisor = planner, supervisor
        self.choice: Choice = planner.current

    @classmethod
    def build(
        cls,
        params: Params,
        path: Path,
        scene: Scene | None,
        mode: str,
        drive_mode: DriveMode = DriveMode.CST,
    ) -> ConfigurationControl:
        c = configuration_params(params)
        psi = four_wheel_pitch(params)
        half_base = configuration(params, four=True, psi=psi).axle_x[0]
        torque = drive_mode is DriveMode.CST
        planner = ConfigurationPlanner(path, scene, c, mode, half_base, torque)
        sup = Reconfigurer(
            c,
            psi,
            params.joints.pitch_limit,
            params.kinematic.accel,
            params.hydraulics.pump_rate_limit,
            params.geometry.wheel_radius,
        )
        return cls(planner, sup)

    def before(self, t: float, est: Estimate, ref: Reference, pump: PumpFacts) -> Reference:
        self.choice = self.planner.choose(ref.s)
        return self.supervisor.step(t, est, ref, pump, self.choice.four, self.choice.reason)

    def after(self, cmd: Command, est: Estimate) -> Command:
        return self.supervisor.apply(cmd, est)

    def stopped(self, t: float, why: str) -> None:
        """A safe stop: its command sets the pump PASSIVE; say so when that leaves four."""
        sup = self.supervisor
        if sup.stage not in (Stage.SIX, Stage.FAULT):
            sup._enter(t, Stage.FAULT, f"fault: safe stop ({why}); pump PASSIVE, six wheels")

    def take_events(self) -> list[tuple[float, str]]:
        out, self.supervisor.events = self.supervisor.events, []
        return out
