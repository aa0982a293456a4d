"""The one ``NAME[:key=value,...]`` parser, for scenes, paths and faults."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path as FsPath

from roburoc_driver.errors import ConfigError


@dataclass(frozen=True)
class Spec:
    name: str
    items: dict[str, str]  # in the order given, keys and values stripped
    text: str

    def number(self, key: str, what: str) -> float:
        """``items[key]`` as a finite number (ConfigError naming ``what`` otherwise)."""
        try:
            v = float(self.items[key])
        except ValueError:
            raise ConfigError(f"bad {what} {self.text!r}: {key} must be a number") from None
        if not math.isfinite(v):
            raise ConfigError(f"bad {what} {self.text!r}: {key} must be finite")
        return v


def parse_spec(text: str, what: str) -> Spec:
    """``NAME[:key=value,...]``; an item without ``=`` is a :class:`ConfigError`."""
    name, _, rest = text.partition(":")
    items: dict[str, str] = {}
    for part in filter(None, rest.split(",")):
        key, eq, value = part.partition("=")
        if not eq:
            raise ConfigError(f"bad {what} {text!r}: expected key=value, got {part!r}")
        items[key.strip()] = value.strip()
    return Spec(name.strip(), items, text)


MAX_INPUT_BYTES = 8 * 1024 * 1024  # scene/parameter TOML, path CSV: far above any real one


def is_input_file(text: str) -> bool:
    """Whether a spec names an existing file.  A spec that cannot be a path (too long, a
    NUL byte) is not one, rather than an OSError from the check."""
    try:
        return FsPath(text).is_file()
    except (OSError, ValueError):
        return False


def read_input(path: FsPath, what: str, limit: int = MAX_INPUT_BYTES) -> str:
    """The text of an input file, its size checked by stat before anything is read (a 2 GB
    file is one clear error, not a swap storm)."""
    try:
        size = path.stat().st_size
        if size > limit:
            raise ConfigError(
                f"{what} {path}: {size} bytes, larger than the {limit // (1024 * 1024)} MiB "
                "accepted"
            )
        with path.open("rb") as f:
            data = f.read(limit + 1)  # a file that grew since the stat is still bounded
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc.strerror}") from None
    if len(data) > limit:
        raise ConfigError(f"{what} {path}: larger than the {limit // (1024 * 1024)} MiB accepted")
    try:
        return data.decode()
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {path}: not UTF-8 text") from None
