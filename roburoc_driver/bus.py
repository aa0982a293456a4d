"""Bus spec -> python-can bus.

Specs: ``socketcan:CHANNEL``, ``remote:ws://127.0.0.1:PORT`` (python-can-remote),
``virtual:NAME`` (one process).  With no spec: python-can's own configuration if it names an
interface (CAN_INTERFACE / CAN_CHANNEL, ~/.canrc), else ``socketcan:vcan0`` if that interface
exists, else python-can-remote on 127.0.0.1 at the default port, which the emulator serves.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from urllib.parse import urlparse

import can

from roburoc_driver.errors import BusError, ConfigError, ProtocolError
from roburoc_driver.protocol.batch import (
    ANSWER,
    LENGTH,
    MAX_PAYLOAD,
    PATH,
    SUBPROTOCOL,
    Frame,
    decode_batch,
    encode_batch,
)

DEFAULT_REMOTE_PORT = 54701  # python-can-remote's own default
INTERFACES = ("socketcan", "remote", "virtual")
_DONTWAIT: int | None = getattr(socket, "MSG_DONTWAIT", None)  # not on Windows


def message_frame(msg: can.Message) -> Frame:
    """A python-can message as the batched link carries it."""
    return (msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_remote_frame)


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


def open_bus(
    spec: BusSpec, *, receive_own_messages: bool = False, batched: bool = True
) -> can.BusABC:
    """Open the bus a spec names; a failure is one clear :class:`BusError`.

    On ``remote:`` the private batched link to the emulator is used when the server offers
    it (``batched``), else python-can-remote's own client; either way every frame is on the
    emulator's bus, where python-can-remote clients see it."""
    kwargs: dict[str, object] = {}
    if spec.interface == "virtual":
        kwargs["receive_own_messages"] = receive_own_messages
    if spec.interface == "socketcan" and not os.path.exists(f"/sys/class/net/{spec.channel}"):
        raise BusError(
            f"socketcan interface {spec.channel!r} does not exist (this kernel "
            f"{'has no SocketCAN' if not os.path.exists('/proc/net/can') else 'lacks it'}); "
            "use --bus remote:ws://127.0.0.1:PORT"
        )
    if spec.interface == "remote" and batched and not os.environ.get("ROBUROC_NO_LINK"):
        link = connect_link(spec)
        if link is not None:
            return BatchBus(link, str(spec))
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


# --- the private batched link (roburoc.batch.v1) ---------------------------------------------
class LinkSocket:
    """One end of the batched link: whole messages in and out of a connected TCP socket."""

    def __init__(self, sock: socket.socket, pending: bytes = b"", *, eager: bool = False) -> None:
        """``eager``: try a non-blocking receive before waiting in select, for the side whose
        peer's messages are usually in already (the emulator's, in lockstep: one system call
        a read where select and recv were two; on the driver's side, which waits for the
        answer, it would be one more)."""
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(True)
        self.sock = sock
        self._buf = bytearray(pending)
        self._send_lock = threading.Lock()
        self._dontwait = _DONTWAIT if eager and _DONTWAIT is not None else 0  # 0: not eager

    def send(self, frames: list[Frame], answer: bool = False) -> None:
        data = encode_batch(frames, answer)
        with self._send_lock:
            self.sock.sendall(data)

    def _fill(self, need: int, deadline: float | None) -> bool:
        while len(self._buf) < need:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False  # a timeout of 0: only what is read already
            chunk = self._ready() if self._dontwait else None
            if chunk is None:
                if left is not None and not select.select([self.sock], [], [], left)[0]:
                    return False
                chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("batched link closed by the peer")
            self._buf += chunk
        return True

    def _ready(self) -> bytes | None:
        """What has come already (None: nothing yet), without waiting."""
        try:
            return self.sock.recv(65536, self._dontwait)
        except BlockingIOError:
            return None

    def read(self, timeout: float | None) -> tuple[list[Frame], bool] | None:
        """The next message's frames and its ANSWER flag; None when none is complete within
        ``timeout``.
        :class:`ConnectionError` when the peer closed, :class:`ProtocolError` on garbage."""
        deadline = None if timeout is None else time.monotonic() + timeout
        if not self._fill(LENGTH.size, deadline):
            return None
        (word,) = LENGTH.unpack_from(self._buf)
        n = word & ~ANSWER
        if n > MAX_PAYLOAD:
            raise ProtocolError(f"batched link: message of {n} bytes")
        # A message that started is read to its end (its sender wrote it in one go).
        self._fill(LENGTH.size + n, None)
        payload = bytes(self._buf[LENGTH.size : LENGTH.size + n])
        del self._buf[: LENGTH.size + n]
        return decode_batch(payload), bool(word & ANSWER)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        self.sock.close()


def connect_link(spec: BusSpec, timeout: float = 5.0) -> LinkSocket | None:
    """Ask the emulator at a ``remote:`` spec for the batched link (an HTTP upgrade on the
    python-can-remote port); None when the server does not offer it."""
    try:
        sock = socket.create_connection((spec.remote_host, spec.remote_port), timeout=timeout)
    except OSError as exc:
        raise BusError(
            f"cannot open bus {spec}: {exc.strerror or exc} (is `roburoc emulate` running and "
            "serving this port?)"
        ) from None
    try:
        sock.sendall(
            f"GET {PATH} HTTP/1.1\r\nHost: {spec.remote_host}\r\nConnection: Upgrade\r\n"
            f"Upgrade: {SUBPROTOCOL}\r\n\r\n".encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = sock.recv(4096)
            if not chunk or len(head) > 16384:
                break
            head += chunk
    except OSError:
        sock.close()
        return None
    status, _, rest = head.partition(b"\r\n\r\n")
    if not status.startswith(b"HTTP/1.1 101"):
        sock.close()
        return None
    return LinkSocket(sock, rest)


class BatchBus(can.BusABC):
    """python-can bus over the batched link: frames sent inside :meth:`batch` leave as one
    message; a received message's frames are handed out one by one.  Once every frame of an
    ANSWER message was handed out (and so dispatched by the notifier), each ``on_answer``
    callback runs: the emulator has answered one more SYNC."""

    def __init__(self, link: LinkSocket, channel: str) -> None:
        self.link = link
        self.channel = channel
        self.channel_info = f"roburoc batched link on {channel}"
        self._rx: deque[can.Message] = deque()
        self._out: list[Frame] | None = None
        self._depth = 0
        self._lock = threading.Lock()
        self._answer_pending = False
        self.on_answer: list[Callable[[], None]] = []
        super().__init__(channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_frame(message_frame(msg))

    def send_frame(self, frame: Frame) -> None:
        """:meth:`send` without a ``can.Message`` (the link carries tuples)."""
        with self._lock:
            if self._out is not None:
                self._out.append(frame)
                return
        self.link.send([frame])

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Frames sent inside (by any thread) leave together when the outermost one ends."""
        with self._lock:
            self._depth += 1
            if self._out is None:
                self._out = []
        try:
            yield
        finally:
            with self._lock:
                self._depth -= 1
                out = self._out if self._depth == 0 else None
                if out is not None:
                    self._out = None
            if out:
                self.link.send(out)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._rx and self._answer_pending:
            self._answer_pending = False
            for cb in self.on_answer:
                cb()
        if not self._rx:
            try:
                got = self.link.read(timeout)
            except (ConnectionError, OSError) as exc:
                raise can.CanOperationError(f"batched link: {exc}") from None
            if got is None:
                return None, False
            frames, self._answer_pending = got
            if not frames and self._answer_pending:
                return self._recv_internal(0.0)
            now = time.time()
            for can_id, data, ext, rtr in frames:
                self._rx.append(
                    can.Message(
                        timestamp=now,
                        arbitration_id=can_id,
                        is_extended_id=ext,
                        is_remote_frame=rtr,
                        data=data,
                        channel=self.channel,
                    )
                )
        if not self._rx:
            return None, False
        return self._rx.popleft(), False

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        self.link.close()
        super().shutdown()


class LinkReader:
    """What ``can.Notifier`` does for a :class:`BatchBus`, without a ``can.Message`` per
    frame: each message's frames go to ``deliver`` as the link's tuples, with one receive
    time, then (an ANSWER message) the bus's ``on_answer`` callbacks run.  A lockstep tick
    brings ~13 frames; the message objects and the notifier's dispatch cost ~4 us a frame on
    the driver's CPU, which the emulator's truth writer shares.

    Duck-types the parts of ``can.Notifier`` canopen uses: ``exception`` (raised by
    ``Network.check``), ``stop``; ``_stopped`` ends the loop, as on a notifier."""

    def __init__(
        self,
        bus: BatchBus,
        deliver: Callable[[list[Frame], float], None],
        on_error: Callable[[BaseException], None],
        timeout: float = 0.5,
    ) -> None:
        self.bus = bus
        self.exception: BaseException | None = None
        self._stopped = False
        self._deliver, self._on_error, self._timeout = deliver, on_error, timeout
        self._thread = threading.Thread(
            target=self._run, name=f"link reader for {bus.channel}", daemon=True
        )
        self._thread.start()

    def _run(self) -> None:
        while not self._stopped:
            try:
                self._once()
            except Exception as exc:  # the link failed, or a listener did (as on a notifier)
                if self._stopped:
                    return  # closed under us by stop()
                if isinstance(exc, (ConnectionError, OSError, ProtocolError)):
                    exc = can.CanOperationError(f"batched link: {exc}")
                self.exception = exc
                self._on_error(exc)
                return

    def _once(self) -> None:
        got = self.bus.link.read(self._timeout)
        if got is None:
            return
        frames, answer = got
        if frames:
            self._deliver(frames, time.time())
        if answer:
            for cb in self.bus.on_answer:
                cb()

    def stop(self, timeout: float = 5.0) -> None:
        self._stopped = True
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
