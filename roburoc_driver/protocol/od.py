"""EDS loading: the EDS files in ``protocol/eds`` are the single source of truth.

Both the driver and the emulator call :func:`object_dictionary` and :func:`pdo_layouts`, so
object indices, PDO layouts and scale factors exist in exactly one place.
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

import canopen
from canopen.objectdictionary import ObjectDictionary, ODVariable

from roburoc_driver.errors import ProtocolError

DEVICE_TYPES = ("drive", "pump", "inclinometer", "ultrasonic", "bumper", "imu", "gnss")


def eds_path(device_type: str) -> Path:
    if device_type not in DEVICE_TYPES:
        raise ProtocolError(f"unknown device type {device_type!r}")
    return Path(str(resources.files("roburoc_driver") / "protocol" / "eds" / f"{device_type}.eds"))


@functools.cache
def object_dictionary(device_type: str, node_id: int) -> ObjectDictionary:
    """The object dictionary of ``device_type`` with ``$NODEID`` resolved for ``node_id``."""
    try:
        return canopen.import_od(str(eds_path(device_type)), node_id)
    except Exception as exc:  # canopen raises bare configparser/ValueError on bad files
        raise ProtocolError(f"cannot load EDS for {device_type}: {exc}") from None


def variable(od: ObjectDictionary, index: int, subindex: int = 0) -> ODVariable:
    obj = od[index]
    if isinstance(obj, ODVariable):
        return obj
    return obj[subindex]


def key_of(var: ODVariable) -> str:
    """Short snake_case key from the EDS ParameterName ('Target torque' -> 'target_torque')."""
    name = var.name.split(".")[-1]
    return "_".join(name.lower().replace("-", " ").split())
