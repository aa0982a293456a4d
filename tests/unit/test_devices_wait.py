"""``Devices.wait_for``: the loop wakes when the tick's TPDOs are all in (or the emulator said
it answered the SYNC), not on each frame, and not before."""

from __future__ import annotations

import threading
import time

from roburoc_driver.devices.proxies import Devices
from roburoc_driver.protocol.pdo import pdo_layouts
from roburoc_driver.protocol.records import DriveStatus


def _frame(node: int) -> tuple[int, bytes]:
    layout = pdo_layouts("drive", node)["tpdo1"]
    rec = DriveStatus(statusword=0x27, torque_actual_value=1.0, velocity_actual_value=2.0)
    return layout.cob_id, rec.encode(layout)


def _waiter(
    devices: Devices, nodes: set[int], answers: int | None
) -> tuple[threading.Thread, dict]:
    out: dict = {}

    def run() -> None:
        out["missing"] = devices.wait_for(nodes, 10.0, answers)
        out["at"] = time.monotonic()

    t = threading.Thread(target=run)
    t.start()
    time.sleep(0.05)  # waiting now
    return t, out


def test_the_wait_ends_at_the_last_expected_frame_not_before():
    d = Devices()
    t, out = _waiter(d, {1, 2}, None)
    d.on_frame(*_frame(1))
    t.join(0.2)
    assert t.is_alive()  # one of two: still waiting
    sent = time.monotonic()
    d.on_frame(*_frame(2))
    t.join(2.0)
    assert not t.is_alive() and out["missing"] == set()
    assert out["at"] - sent < 1.0  # woken by the frame, not by the 10 s timeout


def test_an_answered_sync_ends_the_wait_with_the_missing_nodes():
    d = Devices()
    t, out = _waiter(d, {1, 2, 3}, 1)
    d.on_frame(*_frame(2))
    t.join(0.2)
    assert t.is_alive()
    d.on_answer()
    t.join(2.0)
    assert not t.is_alive() and out["missing"] == {1, 3}
