"""The contract type-checks: mypy over the protocol package, the device records' users
(driver proxies, firmware nodes), the vocabulary and the firmware <-> physics port.  A
misspelt record field is an error here, before any run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHECKED = [
    "roburoc_driver/errors.py",
    "roburoc_driver/protocol",
    "roburoc_driver/vocabulary.py",
    "roburoc_driver/devices/proxies.py",
    "firmware_emulator/nodes",
    "firmware_emulator/physics/ports.py",
    "firmware_emulator/physics/world.py",  # World implements the firmware's Physics port
    "firmware_emulator/context.py",
    "firmware_emulator/emulator.py",
]
ARGS = ["--follow-imports=silent", "--ignore-missing-imports", "--no-error-summary"]


def _mypy(*targets: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    pytest.importorskip("mypy", reason="install the dev extra (mypy)")
    return subprocess.run(
        [sys.executable, "-m", "mypy", *ARGS, *targets],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_contract_modules_type_check():
    done = _mypy(*CHECKED)
    assert done.returncode == 0, done.stdout + done.stderr


def test_a_misspelt_record_field_is_a_type_error(tmp_path):
    bad = tmp_path / "bad_record_use.py"
    bad.write_text(
        "from roburoc_driver.protocol.records import DriveStatus\n"
        "DriveStatus(statusword=0, torque_actual=0.0, velocity_actual_value=0.0)\n"
    )
    done = _mypy(str(bad))
    assert done.returncode != 0 and "torque_actual" in done.stdout
