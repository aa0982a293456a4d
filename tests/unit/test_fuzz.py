"""A short fuzzing run of every outside-input target (the long one: `roburoc bench fuzz`), and
the bounds on hostile sizes."""

from __future__ import annotations

import os

import pytest

from roburoc_driver.bench.fuzz import TARGETS, Target, run_fuzz, run_target
from roburoc_driver.errors import ConfigError
from roburoc_driver.model.terrain import parse_scene
from roburoc_driver.planning.paths import parse_path


def test_every_target_holds_on_a_short_run():
    rows = run_fuzz(len(TARGETS) * 150, seed=1, say=lambda m: None)
    assert [r["failure"] for r in rows] == [None] * len(TARGETS), rows
    assert all(r["cases"] > 0 for r in rows)


def test_the_harness_reports_an_exception_outside_the_tree():
    def broken(text: str) -> None:
        if "x" in text:
            raise ValueError("a parser bug")

    t = Target("broken", "a parser that leaks ValueError", broken, TARGETS[3].strategy)
    assert "ValueError" in run_target(t, 500, seed=0)["failure"]


def test_hostile_sizes_are_clear_errors_before_any_allocation(tmp_path):
    with pytest.raises(ConfigError, match="steps"):
        parse_scene("stairs:steps=1000000000")
    big = tmp_path / "big.csv"
    with big.open("wb") as f:
        f.truncate(2 * 1024**3)  # sparse: 2 GB by stat, no disk used
    with pytest.raises(ConfigError, match="2147483648 bytes"):
        parse_path(str(big))
    far = tmp_path / "far.csv"
    far.write_text("0,0\n1e9,0\n")  # 1e9 m: 5e10 resampled points if it were accepted
    with pytest.raises(ConfigError, match="within"):
        parse_path(str(far))
    assert os.path.getsize(big) == 2 * 1024**3
