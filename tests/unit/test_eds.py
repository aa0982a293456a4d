"""The EDS files are standard CiA 306: Lely's checker passes each with no warning, and the
scale factors beside them (scaling.toml) name real objects and reach the PDO codec."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from roburoc_driver.errors import ProtocolError
from roburoc_driver.protocol import od as od_module
from roburoc_driver.protocol.nodes import NODES
from roburoc_driver.protocol.od import DEVICE_TYPES, eds_path, object_dictionary, scaling
from roburoc_driver.protocol.pdo import pdo_layouts


def _dcfchk() -> str:
    exe = Path(sys.executable).with_name("dcfchk")
    found = str(exe) if exe.exists() else shutil.which("dcfchk")
    if found is None:
        pytest.fail("dcfchk not found: install the dev extra (dcf-tools)")
    return found


@pytest.mark.parametrize("device_type", DEVICE_TYPES)
def test_dcfchk_passes_every_eds_with_no_warning(device_type):
    node_id = next(n.node_id for n in NODES if n.device_type == device_type)
    # -n: $NODEID resolved as on the bus (dcfchk cannot build a device without a node id).
    done = subprocess.run(
        [_dcfchk(), "-n", str(node_id), str(eds_path(device_type))],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and done.stdout == "", done.stderr + done.stdout


def test_no_non_standard_entry_is_left_in_an_eds():
    for device_type in DEVICE_TYPES:
        for line in eds_path(device_type).read_text().splitlines():
            key = line.partition("=")[0]
            assert key not in ("Factor", "Unit"), f"{device_type}.eds: {line}"


def test_every_scaled_object_is_applied_once():
    table = scaling()
    assert set(table) <= set(DEVICE_TYPES)
    for device_type, entries in table.items():
        od = object_dictionary(device_type, 1)
        for section, entry in entries.items():
            var = od_module.variable(od, int(section[:4], 16))
            assert var.factor == pytest.approx(entry["factor"]) and var.unit == entry["unit"]


def test_pdo_codec_scales_from_the_table():
    # target torque: 0.04 N m per bit (scaling.toml [drive] 6071)
    rpdo = pdo_layouts("drive", 1)["rpdo1"]
    factor = next(e.factor for e in rpdo.entries if e.key == "target_torque")
    assert factor == pytest.approx(scaling()["drive"]["6071"]["factor"])


def test_a_scaling_key_that_names_no_object_is_an_error(monkeypatch):
    monkeypatch.setattr(od_module, "scaling", lambda: {"drive": {"6999": {"factor": 1.0}}})
    od = od_module.canopen.import_od(str(eds_path("drive")), 1)
    with pytest.raises(ProtocolError, match="6999"):
        od_module._apply_scaling(od, "drive")
