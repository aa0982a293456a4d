"""Bus spec -> python-can bus.

Specs: ``socketcan:CHANNEL``, ``remote:ws://127.0.0.1:PORT`` (python-can-remote),
``virtual:NAME`` (one process).  With no spec: python-can's own configuration if it names an
interface (CAN_INTERFACE / CAN_CHANNEL, ~/.canrc), else ``socketcan:vcan0`` if that interface
exists, else python-can-remote on 127.0.0.1 at the default port, which the emulator serves.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from urllib.parse import urlparse

import can

from roburoc_driver.errors import BusError, ConfigError

DEFAULT_REMOTE_PORT = 54701  # python-can-remote's own default
INTERFACES = ("socketcan", "remote", "virtual")


@dataclass(frozen=True)
class BusSpec:
    interface: str
    channel: str
    source: str = "--bus"  # where the spec came from, for messages

    def __str__(self) -> str:
        return f"{self.interface}:{self.channel}"

    @property
    def remote_port(self) -> int:
        return urlparse(self.channel).port or DEFAULT_REMOTE_PORT

    @property
    def remote_host(self) -> str:
        return urlparse(self.channel).hostname or "127.0.0.1"


def parse_bus_spec(text: str) -> BusSpec:
    interface, sep, channel = text.partition(":")
    if not sep or not channel:
        raise ConfigError(
            f"bad --bus {text!r}: expected socketcan:CHANNEL, remote:ws://127.0.0.1:PORT "
            "or virtual:NAME"
        )
    if interface not in INTERFACES:
        raise ConfigError(f"bad --bus {text!r}: interface must be one of {', '.join(INTERFACES)}")
    if interface == "remote":
        url = urlparse(channel)
        if url.scheme not in ("ws", "wss") or not url.hostname:
            raise ConfigError(f"bad --bus {text!r}: remote needs ws://HOST:PORT")
        try:
            url.port  # noqa: B018 - raises on a non-numeric port
        except ValueError:
            raise ConfigError(f"bad --bus {text!r}: port is not a number") from None
    return BusSpec(interface, channel)


def vcan0_present() -> bool:
    return os.path.exists("/sys/class/net/vcan0")


def default_bus_spec(remote_port: int = DEFAULT_REMOTE_PORT) -> BusSpec:
    # python-can's own sources, without its validation (which raises when nothing is set).
    config = {**can.util.load_file_config(), **can.util.load_environment_config()}
    interface = config.get("interface") or config.get("bustype")
    if interface:
        channel = str(config.get("channel") or "")
        if interface == "remote" and channel and "://" not in channel:
            channel = "ws://" + channel
        return BusSpec(interface, channel, source="python-can configuration")
    if vcan0_present():
        return BusSpec("socketcan", "vcan0", source="vcan0 present")
    return BusSpec("remote", f"ws://127.0.0.1:{remote_port}", source="default")


def resolve_bus_spec(text: str | None) -> BusSpec:
    return parse_bus_spec(text) if text else default_bus_spec()


def open_bus(spec: BusSpec, *, receive_own_messages: bool = False) -> can.BusABC:
    """Open the bus a spec names; a failure is one clear :class:`BusError`."""
    kwargs: dict[str, object] = {}
    if spec.interface == "virtual":
        kwargs["receive_own_messages"] = receive_own_messages
    if spec.interface == "socketcan" and not os.path.exists(f"/sys/class/net/{spec.channel}"):
        raise BusError(
            f"socketcan interface {spec.channel!r} does not exist (this kernel "
            f"{'has no SocketCAN' if not os.path.exists('/proc/net/can') else 'lacks it'}); "
            "use --bus remote:ws://127.0.0.1:PORT"
        )
    try:
        bus = can.Bus(interface=spec.interface, channel=spec.channel, **kwargs)
    except Exception as exc:  # python-can raises many types (OSError, CanError, ...)
        hint = ""
        if spec.interface == "remote":
            hint = " (is `roburoc emulate` running and serving this port?)"
        raise BusError(f"cannot open bus {spec}: {exc}{hint}") from None
    sock = getattr(bus, "socket", None)
    if spec.interface == "remote" and isinstance(sock, socket.socket):
        # python-can-remote's client leaves Nagle on: with delayed ACKs every small frame
        # waits ~40 ms. The server side already disables it.
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return bus
