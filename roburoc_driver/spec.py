"""The one ``NAME[:key=value,...]`` parser, for scenes, paths and faults."""

from __future__ import annotations

import math
from dataclasses import dataclass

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
