"""Scenes: the terrain map shared by the emulator (which builds it in pybullet) and the
driver (which knows the map, not the truth).

A scene is ``NAME[:key=value,...]`` or a TOML file with ``scene = "NAME"`` and the same keys.
Every scene takes ``mu`` and one friction patch ``patch_mu, patch_x, patch_length``
(mu = patch_mu for patch_x <= x <= patch_x + patch_length).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from roburoc_driver.errors import ConfigError

# Keys each scene accepts beyond the friction keys, with their defaults.
SCENES: dict[str, dict[str, float]] = {
    "flat": {},
    "step": {"height": 0.15, "x": 2.0},
    "stairs": {"rise": 0.12, "run": 0.35, "steps": 3, "x": 2.0},
    "sine-ground": {"amplitude": 0.05, "wavelength": 3.0, "x": 1.0},
    "friction": {},
}
FRICTION_KEYS = {"mu": None, "patch_mu": None, "patch_x": 0.0, "patch_length": 0.0}


@dataclass(frozen=True)
class Scene:
    name: str
    values: dict[str, float] = field(default_factory=dict)
    mu: float = 0.8
    patch_mu: float | None = None
    patch_x: float = 0.0
    patch_length: float = 0.0

    def get(self, key: str) -> float:
        return self.values.get(key, SCENES[self.name][key])

    def spec(self) -> str:
        items = dict(self.values)
        items["mu"] = self.mu
        if self.patch_mu is not None:
            items.update(
                patch_mu=self.patch_mu, patch_x=self.patch_x, patch_length=self.patch_length
            )
        return self.name + ":" + ",".join(f"{k}={v:g}" for k, v in items.items())

    def height(self, x: float, y: float = 0.0) -> float:
        """Ground height at (x, y), m."""
        if self.name == "step":
            return self.get("height") if x >= self.get("x") else 0.0
        if self.name == "stairs":
            k = math.floor((x - self.get("x")) / self.get("run")) + 1
            return self.get("rise") * min(max(k, 0), int(self.get("steps")))
        if self.name == "sine-ground":
            x0 = self.get("x")
            if x < x0:
                return 0.0
            return self.get("amplitude") * math.sin(2 * math.pi * (x - x0) / self.get("wavelength"))
        return 0.0

    def slope(self, x: float, y: float = 0.0) -> float:
        """dh/dx, 0 on the flats of steps and stairs (their edges are corners)."""
        if self.name == "sine-ground" and x >= self.get("x"):
            w = self.get("wavelength")
            return (
                self.get("amplitude")
                * 2
                * math.pi
                / w
                * math.cos(2 * math.pi * (x - self.get("x")) / w)
            )
        return 0.0

    def mu_at(self, x: float, y: float = 0.0) -> float:
        if self.patch_mu is not None and self.patch_x <= x <= self.patch_x + self.patch_length:
            return self.patch_mu
        return self.mu

    def boxes(self) -> list[tuple[float, float, float]]:
        """Steps and stairs as boxes (x_start, x_end, top height) for the physics engine."""
        if self.name == "step":
            return [(self.get("x"), self.get("x") + 50.0, self.get("height"))]
        if self.name == "stairs":
            x0, run, rise, n = (
                self.get("x"),
                self.get("run"),
                self.get("rise"),
                int(self.get("steps")),
            )
            out = [(x0 + i * run, x0 + (i + 1) * run, rise * (i + 1)) for i in range(n - 1)]
            out.append((x0 + (n - 1) * run, x0 + 50.0, rise * n))
            return out
        return []


def _number(key: str, text: object) -> float:
    if isinstance(text, bool):
        raise ConfigError(f"scene key {key}: expected a number, got {text!r}")
    try:
        v = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"scene key {key}: expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"scene key {key}: must be finite, got {text!r}")
    return v


def scene_from_mapping(name: str, items: dict[str, object], default_mu: float = 0.8) -> Scene:
    if name not in SCENES:
        raise ConfigError(
            f"unknown scene {name!r}: choose one of {', '.join(SCENES)} or a .toml file"
        )
    allowed = set(SCENES[name]) | set(FRICTION_KEYS)
    values: dict[str, float] = {}
    friction: dict[str, float] = {}
    for key, raw in items.items():
        if key not in allowed:
            raise ConfigError(
                f"scene {name!r} takes no key {key!r} (keys: {', '.join(sorted(allowed))})"
            )
        (friction if key in FRICTION_KEYS else values)[key] = _number(key, raw)
    mu = friction.get("mu", default_mu)
    if not 0 < mu <= 3:
        raise ConfigError(f"scene mu must be in (0, 3], got {mu:g}")
    patch_mu = friction.get("patch_mu")
    if patch_mu is not None and not 0 < patch_mu <= 3:
        raise ConfigError(f"scene patch_mu must be in (0, 3], got {patch_mu:g}")
    if ("patch_x" in friction or "patch_length" in friction) and patch_mu is None:
        raise ConfigError("scene patch_x/patch_length given without patch_mu")
    length = friction.get("patch_length", 0.0)
    if length < 0:
        raise ConfigError("scene patch_length must be >= 0")
    checks = {
        "height": (0.0, 1.0),
        "rise": (0.0, 0.5),
        "run": (0.05, 10.0),
        "steps": (1, 50),
        "amplitude": (0.0, 0.5),
        "wavelength": (0.2, 100.0),
    }
    for key, (lo, hi) in checks.items():
        if key in values and not lo <= values[key] <= hi:
            raise ConfigError(f"scene {name} {key}={values[key]:g} outside [{lo:g}, {hi:g}]")
    if "steps" in values and values["steps"] != int(values["steps"]):
        raise ConfigError("scene stairs steps must be an integer")
    return Scene(name, values, mu, patch_mu, friction.get("patch_x", 0.0), length)


def parse_scene(text: str, default_mu: float = 0.8) -> Scene:
    """``NAME[:key=value,...]`` or the path of a TOML scene file."""
    if text.endswith(".toml") or Path(text).is_file():
        path = Path(text)
        try:
            data = tomllib.loads(path.read_text())
        except OSError as exc:
            raise ConfigError(f"cannot read scene file {path}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"scene file {path}: not valid TOML: {exc}") from None
        name = data.pop("scene", None)
        if not isinstance(name, str):
            raise ConfigError(f'scene file {path}: needs scene = "NAME"')
        return scene_from_mapping(name, data, default_mu)
    name, _, rest = text.partition(":")
    items: dict[str, object] = {}
    for part in filter(None, rest.split(",")):
        key, eq, value = part.partition("=")
        if not eq:
            raise ConfigError(f"bad scene {text!r}: expected key=value, got {part!r}")
        items[key.strip()] = value.strip()
    return scene_from_mapping(name.strip(), items, default_mu)
