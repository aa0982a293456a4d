"""The loop's decisions, tick by tick, without a bus: enable, run, safe stop, settle."""

from __future__ import annotations

import math

import pytest

from roburoc_driver.cycle import Cycle, CycleState, Phase, Tick
from roburoc_driver.devices.proxies import DriveState, Snapshot
from roburoc_driver.errors import NetworkError
from roburoc_driver.protocol.cia402 import State402
from roburoc_driver.protocol.nodes import DRIVE_IDS, IMU_ID
from roburoc_driver.vocabulary import Command, DriveMode, Estimate, Reference

T = 0.01


def snap(drive_state=State402.OPERATION_ENABLED, bumper=False) -> Snapshot:
    return Snapshot(
        drives=tuple(DriveState(n, drive_state) for n in DRIVE_IDS),
        pump_pitch=(0.0, 0.0),
        pump_pressure=0.0,
        pump_mode=0,
        inclinometers=((0.0, 0.0),) * 3,
        ranges=(math.inf, math.inf),
        echoes=(False, False),
        bumpers=(bumper, False),
        received=frozenset({IMU_ID}),
    )


class StillEstimator:
    def __init__(self, u: float = 0.0) -> None:
        self.u = u

    def update(self, snapshot: Snapshot, t: float, dt: float) -> Estimate:
        return Estimate(t, 0.0, 0.0, 0.0, self.u, 0.0)


class Planner:
    obstacle = False

    def __init__(self) -> None:
        self.done = False

    def reference(self, x: float, y: float, t: float, range_ahead: float, est=None) -> Reference:
        return Reference(0.0, x, y, 0.0, 0.0, 1.0, 0.0, self.done)


class Controller:
    mode = DriveMode.CSV

    def __init__(self) -> None:
        self.wheels = (1.0,) * 6

    def step(self, est: Estimate, ref: Reference) -> Command:
        return Command(self.mode, self.wheels)


def make(duration: float = 60.0):
    planner, controller = Planner(), Controller()
    cycle = Cycle(
        StillEstimator(),
        planner,
        controller,
        controller_name="test",
        path_spec="line:length=1",
        duration=duration,
    )
    return cycle, planner, controller


def run(cycle, state, k0, k1, **snap_kw):
    outs = []
    for k in range(k0, k1):
        state, out = cycle.step(state, Tick(k, k * T, T, snap(**snap_kw)))
        outs.append(out)
    return state, outs


def test_enable_then_run():
    cycle, *_ = make()
    state, outs = run(cycle, CycleState(), 0, 2, drive_state=State402.SWITCH_ON_DISABLED)
    assert state.phase is Phase.ENABLE
    assert all(o.enable and not o.quick_stop and o.cmd == Command.stop() for o in outs)
    state, (out,) = run(cycle, state, 2, 3)
    assert state.phase is Phase.RUN and state.phase_t == pytest.approx(0.02)
    assert [e.kind for e in out.events] == ["enabled"] and "drives enabled" in out.events[0].say
    state, (out,) = run(cycle, state, 3, 4)
    assert out.cmd.wheels == (1.0,) * 6 and out.ref is not None and out.enable


def test_drives_that_never_enable_fail_the_run():
    cycle, *_ = make()
    with pytest.raises(NetworkError, match="OPERATION ENABLED"):
        run(cycle, CycleState(), 0, 400, drive_state=State402.SWITCH_ON_DISABLED)


def test_a_bumper_is_a_safe_stop_with_quick_stop_then_the_run_ends():
    cycle, *_ = make()
    state, _ = run(cycle, CycleState(), 0, 10)
    state, (out,) = run(cycle, state, 10, 11, bumper=True)
    assert state.phase is Phase.STOPPING and state.stop_reason.kind == "bumper"
    (ev,) = out.events
    assert ev.kind == "safe-stop" and ev.stop_kind == "bumper" and ev.say.startswith("SAFE STOP")
    assert out.quick_stop and not out.enable and out.cmd == Command.stop()
    state, outs = run(cycle, state, 11, 80)
    assert all(o.quick_stop for o in outs)
    finished = [o.finished for o in outs]
    assert finished.index(True) == 50  # tick 61: more than 0.5 s of quick stop, then done


def test_no_supervision_in_the_first_ticks():
    cycle, *_ = make()
    state, _ = run(cycle, CycleState(), 0, 3, bumper=True)
    assert state.stop_reason is None


def test_a_non_finite_command_is_a_controller_safe_stop():
    cycle, _, controller = make()
    state, _ = run(cycle, CycleState(), 0, 5)
    controller.wheels = (math.nan,) * 6
    state, (out,) = run(cycle, state, 5, 6)
    assert state.phase is Phase.STOPPING and out.quick_stop
    assert out.cmd == Command.stop() and out.events[-1].stop_kind == "controller"


def test_path_done_settles_then_stops():
    cycle, planner, _ = make()
    state, _ = run(cycle, CycleState(), 0, 5)
    planner.done = True
    state, outs = run(cycle, state, 5, 40)
    assert state.completed
    kinds = [e.kind for o in outs for e in o.events]
    assert kinds == ["done"]
    assert state.phase is Phase.SETTLE  # standing for 0.3 s at the end, then settle
    state, outs = run(cycle, state, 40, 140)
    enables = [o.enable for o in outs]
    assert enables[0] and not enables[-1]  # hold zero speed, then disabled
    assert not any(o.quick_stop for o in outs)
    assert any(o.finished for o in outs)


def test_duration_reached_settles_without_completion():
    cycle, *_ = make(duration=0.1)
    state, outs = run(cycle, CycleState(), 0, 20)
    outs = outs[3:]  # after the tick the drives are enabled on
    assert state.phase is Phase.SETTLE and not state.completed
    assert [e.text for o in outs for e in o.events] == ["duration reached"]
