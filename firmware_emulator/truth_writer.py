"""Ground truth written off the tick's critical path: the physics thread samples the world,
a writer thread encodes and writes (:class:`roburoc_driver.logs.truth.TruthLog`, format
unchanged).  Records are handed over in batches of :data:`BATCH`, so the writer takes the
GIL once every few ticks rather than once per record (each hand-over between threads is a
wake-up, which costs milliseconds on a loaded machine), and at least every
:data:`MAX_AGE_S` of wall time (the file stays as fresh as the MCAP flush makes it).  The
queue of batches is bounded and blocks when full: a slow disk slows the emulator down, it
never drops a record.

:class:`TruthWriterProcess` does the same in a child process (``python -m
firmware_emulator.truth_writer PATH``, batches down its stdin, :func:`_encode`): the encoding
then takes none of the emulator's GIL, which its lockstep tick holds nearly all the time, and
nor does making the record: the tick hands over what it read of the physics state
(``physics/truth_sample.py``: :meth:`_Batches.sample`), the writer makes the record.  The
pipe is the bounded queue (a full pipe blocks the tick); the child ends at end of input,
so it never outlives the emulator, and ignores SIGINT/SIGTERM until then (a Ctrl-C reaches
the whole process group: the emulator stops cleanly and closes the pipe, the child writes
to the end).

The child runs at SCHED_IDLE (nice 19 where there is none) and gets small batches
(:data:`PROCESS_BATCH`): on two cores its work then fills the gaps the emulator and the
driver leave instead of taking a core for ~5 ms every 20 ticks (50 records at ~100 us),
which left the driver and the emulator one core between them for those ticks (the
lockstep tick's time outside the emulator's own CPU: 0.43 -> 0.29 ms, docs/architecture.md,
"Fifth look").
The pipe is widened to hold that backlog (:data:`PIPE_BYTES`, ~2 s of truth).  A pipe that
fills all the same means the machine has no idle time to give (other work beside the run):
the child then runs at the normal policy until the batch is in, and always while it drains
at the end, so that the file is whole when the emulator has stopped."""

from __future__ import annotations

import contextlib
import fcntl
import marshal
import os
import pickle
import queue
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import Any

from firmware_emulator.physics.truth_sample import TruthSample, truth_state
from roburoc_driver.errors import ConfigError
from roburoc_driver.logs.truth import EmulatorEvent, TruthLog, TruthState

BATCH = 50  # records per hand-over (0.2 s of simulated truth at 250 Hz)
MAX_AGE_S = 0.05  # wall s a record waits at most before it is handed over
QUEUE = 8  # batches in flight (~2 s of truth)
PROCESS_BATCH = 3  # records per hand-over to the writer process (about one tick's)
PIPE_BYTES = 1 << 20  # the pipe to the writer process, when the kernel allows it
MARSHAL, PICKLE = b"M", b"P"  # how a batch down the pipe is encoded (its header's tag)
HEADER = struct.Struct("<cI")  # tag, length of the batch that follows

Item = tuple[str, Any, int]


class _Batches:
    """Records gathered into batches, handed to :meth:`_put` in order."""

    batch = BATCH

    def __init__(self) -> None:
        self._pending: list[Item] = []
        self._since = 0.0  # monotonic time of the oldest pending record
        self._lock = threading.Lock()  # states come from the tick, events from any thread
        self.error: BaseException | None = None

    def state(self, s: TruthState, t_ns: int) -> None:
        self._add(("state", s, t_ns), flush=False)

    def sample(self, s: TruthSample, t_ns: int) -> None:
        """A physics state as read, made into its record by the writer (``truth_state``)."""
        self._add(("sample", s, t_ns), flush=False)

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
            if not flush and len(self._pending) < self.batch and fresh:
                return
            batch, self._pending = self._pending, []
            self._put(batch)  # under the lock: batches stay in order

    def _put(self, batch: list[Item]) -> None:
        raise NotImplementedError


def _write(log: TruthLog, kind: str, rec: Any, t_ns: int) -> None:
    if kind == "sample":
        log.state(truth_state(rec), t_ns)
    elif kind == "state":
        log.state(rec, t_ns)
    else:
        log.event(rec, t_ns)


class TruthWriter(_Batches):
    def __init__(self, log: TruthLog) -> None:
        super().__init__()
        self.log = log
        self._q: queue.Queue[list[Item] | None] = queue.Queue(maxsize=QUEUE)
        self._thread = threading.Thread(target=self._run, name="truth-writer", daemon=True)
        self._thread.start()

    def _put(self, batch: list[Item]) -> None:
        self._q.put(batch)

    def _run(self) -> None:
        while (batch := self._q.get()) is not None:
            for kind, rec, t_ns in batch:
                if self.error is not None:
                    break  # keep draining so that no put blocks; the next add raises
                try:
                    _write(self.log, kind, rec, t_ns)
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


class TruthWriterProcess(_Batches):
    """:class:`TruthWriter` with the writing in a child process (see the module doc)."""

    batch = PROCESS_BATCH

    def __init__(self, path: str) -> None:
        super().__init__()
        try:  # a path that cannot be written is a bad option now, as TruthLog makes it
            open(path, "wb").close()  # noqa: SIM115
        except OSError as exc:
            raise ConfigError(f"cannot write log {path}: {exc.strerror}") from None
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "firmware_emulator.truth_writer", str(path)],
            stdin=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        assert self._proc.stdin is not None
        self._fd = self._proc.stdin.fileno()
        with contextlib.suppress(AttributeError, OSError):  # Linux only; capped by the kernel
            fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        os.set_blocking(self._fd, False)  # a full pipe is seen (_write), then waited on

    def _put(self, batch: list[Item]) -> None:
        try:
            self._write(_encode(batch))
        except (BrokenPipeError, ValueError):
            self.error = OSError(f"truth log: {self._child_error()}")
            raise self.error from None

    def _write(self, data: bytes) -> None:
        """All of ``data`` down the pipe.  A full pipe means the writer, which runs only on
        CPU time nothing else wants, is behind: the machine has none to spare (other work
        beside the run).  It then runs as other processes do until this batch is in (the
        tick waits for that room: lockstep waits, nothing is dropped), and goes back to
        idle time after: a writer kept at the normal policy took a few per cent of the
        factor from runs on an idle machine, whose pipe fills now and then."""
        view = memoryview(data)
        behind = False
        while view:
            try:
                view = view[os.write(self._fd, view) :]
            except BlockingIOError:
                if not behind:
                    behind = True
                    self._policy(idle=False)
                select.select([], [self._fd], [])
        if behind:
            self._policy(idle=True)

    def _policy(self, idle: bool) -> None:
        """The child at SCHED_IDLE or the normal policy (nice 19 or 0 where there is no
        SCHED_IDLE; lowering a nice value may need privileges, then it stays as it was)."""
        with contextlib.suppress(AttributeError, OSError):
            policy = os.SCHED_IDLE if idle else os.SCHED_OTHER
            os.sched_setscheduler(self._proc.pid, policy, os.sched_param(0))
            return
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, self._proc.pid, 19 if idle else 0)

    def _child_error(self) -> str:
        self._proc.wait()
        assert self._proc.stderr is not None
        text = self._proc.stderr.read().decode(errors="replace").strip()
        return text.splitlines()[-1] if text else f"writer exited {self._proc.returncode}"

    def close(self) -> None:
        """Hand over what is pending, end the input and wait until the file is closed."""
        with self._lock:
            batch, self._pending = self._pending, []
            if batch and self.error is None:
                with contextlib.suppress(OSError):  # the child's error is raised below
                    self._put(batch)
        assert self._proc.stdin is not None
        with contextlib.suppress(OSError, ValueError):
            self._proc.stdin.close()
        # What is left drains at a fair share: at idle priority, other work on the machine
        # would hold it back, and the caller's stop (a timeout, then a kill) cut the file.
        self._policy(idle=False)
        if self._proc.wait() != 0 and self.error is None:
            self.error = OSError(f"truth log: {self._child_error()}")
            raise self.error


def _encode(batch: list[Item]) -> bytes:
    """A batch for the pipe: a tag, its length and the batch, in marshal when it holds
    samples alone (their fields are plain tuples, floats, ints, bools and None; marshal takes
    about half pickle's time, on the tick's thread and in the writer), else pickle."""
    if all(kind == "sample" for kind, _, _ in batch):
        tag, data = MARSHAL, marshal.dumps([(tuple(rec), t_ns) for _, rec, t_ns in batch])
    else:
        tag, data = PICKLE, pickle.dumps(batch, pickle.HIGHEST_PROTOCOL)
    return HEADER.pack(tag, len(data)) + data


def _decode(inp: Any) -> list[Item] | None:
    """The next batch :func:`_encode` wrote to ``inp``; None at end of input."""
    head = inp.read(HEADER.size)
    if not head:
        return None
    if len(head) < HEADER.size:
        raise EOFError("truth writer: input ended inside a batch")
    tag, n = HEADER.unpack(head)
    data = inp.read(n)
    if len(data) < n:
        raise EOFError("truth writer: input ended inside a batch")
    if tag == MARSHAL:
        return [("sample", TruthSample(*rec), t_ns) for rec, t_ns in marshal.loads(data)]
    if tag == PICKLE:
        return pickle.loads(data)
    raise ValueError(f"truth writer: a batch tagged {tag!r}")


def _idle_priority() -> None:
    """Run only on CPU time nothing else wants (the process inherits the emulator's policy,
    SCHED_FIFO in a realtime run)."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, 0, 19)


def _child(path: str) -> int:
    """The writer process: batches from stdin to the MCAP at ``path`` until end of input."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _idle_priority()
    log = TruthLog(path)
    inp = sys.stdin.buffer
    try:
        while True:
            batch = _decode(inp)
            if batch is None:
                break
            for kind, rec, t_ns in batch:
                _write(log, kind, rec, t_ns)
    except Exception as exc:  # the emulator learns it from the closed pipe and this line
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        log.close()
    return 0


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1]))
