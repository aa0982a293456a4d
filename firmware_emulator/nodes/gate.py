"""The emulator's receive path: what no CANopen node would act on stops here, counted.

canopen's ``MessageListener`` drops remote and error frames but hands an extended-id frame
to the subscribers of the standard id of the same number (an extended 0x603 would be an SDO
request to node 3).  CANopen (CiA 301) uses 11-bit identifiers only, so this gate counts and
drops extended, remote and error frames, and counts frames on identifiers no node listens
on; everything else goes to the subscribers exactly as before.  A subscriber that raises is
counted (``handler_errors``), never printed: one bad frame must not flood stderr.
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any

import can
from canopen.network import MessageListener

from roburoc_driver.protocol.batch import Frame

log = logging.getLogger(__name__)


class Gate(MessageListener):
    def __init__(self, network: Any) -> None:
        super().__init__(network)
        self.counters: Counter[str] = Counter()

    def deliver(self, frames: list[Frame]) -> None:
        """Frames from the batched link, as its tuples, in order: no ``can.Message`` a frame
        (the link carries no error frames, and no receive time, as their messages had)."""
        on_frame = self.on_frame
        for can_id, data, ext, rtr in frames:
            on_frame(can_id, data, ext, rtr, 0.0)

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.counters["error_frames"] += 1
            return
        self.on_frame(
            msg.arbitration_id, msg.data, msg.is_extended_id, msg.is_remote_frame, msg.timestamp
        )

    def on_frame(self, can_id: int, data: Any, ext: bool, rtr: bool, timestamp: float) -> None:
        """The check of one frame: counted and dropped, or to its subscribers."""
        if ext:
            self.counters["extended"] += 1
        elif rtr:
            self.counters["remote"] += 1
        elif can_id not in self.network.subscribers:
            self.counters["unused_id"] += 1
        else:
            try:
                self.network.notify(can_id, data, timestamp)
            except Exception as exc:  # a handler bug: count it, keep the bus running
                self.counters["handler_errors"] += 1
                log.debug("handler for 0x%03X failed: %r", can_id, exc)

    def stop(self) -> None:
        """Nothing to release."""
