"""Ground truth written off the tick's critical path: the physics thread samples the world,
a writer thread encodes and writes (:class:`roburoc_driver.logs.truth.TruthLog`, format
unchanged).  Records are handed over in batches of :data:`BATCH`, so the writer takes the
GIL once every few ticks rather than once per record (each hand-over between threads is a
wake-up, which costs milliseconds on a loaded machine), and at least every
:data:`MAX_AGE_S` of wall time (the file stays as fresh as the MCAP flush makes it).  The
queue of batches is bounded and blocks when full: a slow disk slows the emulator down, it
never drops a record."""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

from roburoc_driver.logs.truth import EmulatorEvent, TruthLog, TruthState

BATCH = 50  # records per hand-over (0.2 s of simulated truth at 250 Hz)
MAX_AGE_S = 0.05  # wall s a record waits at most before it is handed over
QUEUE = 8  # batches in flight (~2 s of truth)

Item = tuple[str, Any, int]


class TruthWriter:
    def __init__(self, log: TruthLog) -> None:
        self.log = log
        self._pending: list[Item] = []
        self._since = 0.0  # monotonic time of the oldest pending record
        self._lock = threading.Lock()  # states come from the tick, events from any thread
        self._q: queue.Queue[list[Item] | None] = queue.Queue(maxsize=QUEUE)
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="truth-writer", daemon=True)
        self._thread.start()

    def state(self, s: TruthState, t_ns: int) -> None:
        self._add(("state", s, t_ns), flush=False)

    def event(self, e: EmulatorEvent, t_ns: int) -> None:
        self._add(("event", e, t_ns), flush=True)  # rare: on disk soon, in order

    def _add(self, item: Item, flush: bool) -> None:
        if self.error is not None:
            raise self.error
        with self._lock:
            now = time.monotonic()
            if not self._pending:
                self._since = now
            self._pending.append(item)
            fresh = now - self._since < MAX_AGE_S
            if not flush and len(self._pending) < BATCH and fresh:
                return
            batch, self._pending = self._pending, []
            self._q.put(batch)  # under the lock: batches stay in order

    def _run(self) -> None:
        while (batch := self._q.get()) is not None:
            for kind, rec, t_ns in batch:
                if self.error is not None:
                    break  # keep draining so that no put blocks; the next add raises
                try:
                    if kind == "state":
                        self.log.state(rec, t_ns)
                    else:
                        self.log.event(rec, t_ns)
                except BaseException as exc:  # surfaced to the emulator on its next add
                    self.error = exc

    def close(self) -> None:
        """Write what is pending and queued, then close the file."""
        with self._lock:
            batch, self._pending = self._pending, []
            if batch:
                self._q.put(batch)
        if self._thread.is_alive():
            self._q.put(None)
            self._thread.join()
        self.log.close()
