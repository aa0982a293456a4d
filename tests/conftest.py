"""Suite-wide: no process a test started outlives the test session (issue 12: after 2 of 4
full runs an emulator child was left running).

Every process the session starts inherits :data:`SESSION_ENV` (children keep it in their
initial environment, ``/proc/PID/environ``, even after a reparenting); at the end of the
session any such process still alive after a grace is listed, killed by its pid, and the
session fails.  This process's own children are left alone (multiprocessing's resource
tracker lives until the interpreter exits; a child still tied to pytest dies with it): what
is flagged is what has lost its parent or belongs to another process.
"""

from __future__ import annotations

import os
import signal
import time
import uuid
from pathlib import Path

import pytest

SESSION_ENV = "ROBUROC_TEST_SESSION"
GRACE_S = 5.0  # a clean stop that began as the last test ended may take this long


def _tagged(tag: bytes) -> list[int]:
    """Live processes whose initial environment holds ``tag``, but for this one's children."""
    me, found = os.getpid(), []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            env = (d / "environ").read_bytes()
            state, ppid = (d / "stat").read_text().rsplit(")", 1)[1].split()[:2]
        except (OSError, ValueError):
            continue
        if tag in env.split(b"\0") and state != "Z" and int(ppid) != me:
            found.append(int(d.name))
    return found


def pytest_sessionstart(session: pytest.Session) -> None:
    os.environ[SESSION_ENV] = uuid.uuid4().hex


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    tag = f"{SESSION_ENV}={os.environ.get(SESSION_ENV, '')}".encode()
    deadline = time.monotonic() + GRACE_S
    while (left := _tagged(tag)) and time.monotonic() < deadline:
        time.sleep(0.2)
    if not left:
        return
    lines = []
    for pid in left:
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            os.kill(pid, signal.SIGKILL)
        except OSError:
            continue
        lines.append(f"  {pid}: {cmd[:160]}")
    if lines:
        print(
            "\nprocesses started by the tests outlived the session (killed):\n" + "\n".join(lines)
        )
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
