"""Ground truth written off the tick's critical path: the physics thread samples the world,
a writer thread encodes and writes (:class:`roburoc_driver.logs.truth.TruthLog`, format
unchanged).  The queue is bounded and blocks when full: a slow disk slows the emulator down,
it never drops a record."""

from __future__ import annotations

import queue
import threading
from typing import Any

from roburoc_driver.logs.truth import EmulatorEvent, TruthLog, TruthState

QUEUE = 512  # records (~2 s of truth at 250 Hz)


class TruthWriter:
    def __init__(self, log: TruthLog) -> None:
        self.log = log
        self._q: queue.Queue[tuple[str, Any, int] | None] = queue.Queue(maxsize=QUEUE)
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="truth-writer", daemon=True)
        self._thread.start()

    def state(self, s: TruthState, t_ns: int) -> None:
        self._put(("state", s, t_ns))

    def event(self, e: EmulatorEvent, t_ns: int) -> None:
        self._put(("event", e, t_ns))

    def _put(self, item: tuple[str, Any, int]) -> None:
        if self.error is not None:
            raise self.error
        self._q.put(item)

    def _run(self) -> None:
        while (item := self._q.get()) is not None:
            kind, rec, t_ns = item
            if self.error is not None:
                continue  # keep draining so that no put blocks; the next put raises
            try:
                if kind == "state":
                    self.log.state(rec, t_ns)
                else:
                    self.log.event(rec, t_ns)
            except BaseException as exc:  # surfaced to the physics thread on its next put
                self.error = exc

    def close(self) -> None:
        """Write what is queued, then close the file."""
        if self._thread.is_alive():
            self._q.put(None)
            self._thread.join()
        self.log.close()
