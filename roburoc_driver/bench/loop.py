"""Loop benchmark: lateness and overruns of the realtime loop at 100 and 500 Hz and the
lockstep real-time factor, each run against a fresh emulator process (``bench loop``)."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path as FsPath

from roburoc_driver.experiments.simrun import SimSetup, choose_bus, simulate
from roburoc_driver.loop import RunConfig
from roburoc_driver.model.params import Params
from roburoc_driver.planning.paths import parse_path

CONFIGS = (("realtime", 100.0), ("realtime", 500.0), ("lockstep", 100.0))
KEYS = (
    "ticks",
    "lateness_p50_ms",
    "lateness_p99_ms",
    "lateness_max_ms",
    "overruns",
    "skipped_deadlines",
    "bus_load_percent",
    "real_time_factor",
    "missing_tpdo_ticks",
)


def run_loop_bench(
    params: Params,
    params_file: str | None,
    seconds: float,
    base: FsPath,
    bus: str | None,
    say: Callable[[str], None] = lambda m: None,
) -> list[dict]:
    """One row per configuration in :data:`CONFIGS`; the runs' logs go under ``base``."""
    path = parse_path("line:length=1000")
    rows = []
    for clock, rate in CONFIGS:
        d = base / f"{clock}-{rate:g}hz"
        d.mkdir(parents=True, exist_ok=True)
        cfg = RunConfig(path, "kinematic", 0.5, seconds, rate, clock)
        setup = SimSetup(params, params_file, "flat", cfg, choose_bus(bus), d)
        say(f"running {clock} at {rate:g} Hz for {seconds:g} s ...")
        _, s = simulate(setup, progress=lambda m: None)
        rows.append({k: s[k] for k in KEYS} | {"clock": clock, "rate_hz": rate})
    return rows


# A busy loop that dies with its parent (PR_SET_PDEATHSIG = 1, SIGKILL = 9).
_HOG = "import ctypes; ctypes.CDLL(None).prctl(1, 9)\nwhile True: pass"


@contextlib.contextmanager
def cpu_hogs(n: int) -> Iterator[list[int]]:
    """``n`` processes spinning at normal priority beside the bench (``--load N``); each is
    killed by its pid at the end (and dies with this process if it is killed)."""
    hogs = [subprocess.Popen([sys.executable, "-c", _HOG]) for _ in range(n)]
    try:
        yield [h.pid for h in hogs]
    finally:
        for h in hogs:
            h.kill()
            h.wait()
