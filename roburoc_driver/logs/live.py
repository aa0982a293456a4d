"""The live view: the log's channels served on a Foxglove WebSocket server (the Foxglove
SDK's, protocol ``foxglove.websocket.v1``) bound to 127.0.0.1.

Every message the MCAP writer takes is handed to the SDK as the same bytes on a channel
with the same schema.  The SDK queues per client in its own (Rust) threads and drops the
oldest message of a client that stops reading (``BACKLOG``), so a viewer never blocks or
slows the caller; with nobody subscribed a message costs one ``log`` call that returns at
once."""

from __future__ import annotations

import threading

import foxglove

from roburoc_driver.errors import ConfigError

DEFAULT_PORT = 8765
HOST = "127.0.0.1"
BACKLOG = 1024  # messages queued per client before the oldest is dropped (SDK default)


class LiveServer:
    """A Foxglove WebSocket server with its own SDK context (only these channels)."""

    def __init__(self, port: int = DEFAULT_PORT, name: str = "roburoc") -> None:
        if not 0 <= port <= 65535:
            raise ConfigError(f"--live port must be in 0..65535 (got {port})")
        self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name=name, host=HOST, port=port, context=self._ctx, message_backlog_size=BACKLOG
            )
        except Exception as exc:  # the port is taken, or cannot be bound
            raise ConfigError(f"--live {port}: cannot serve on {HOST}:{port} ({exc})") from None
        self._channels: dict[str, foxglove.Channel] = {}
        self._lock = threading.Lock()

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}"

    def add_channel(
        self, topic: str, schema_name: str, schema_encoding: str, schema: bytes, encoding: str
    ) -> None:
        with self._lock:
            if topic in self._channels:
                return
            self._channels[topic] = foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=schema_name, encoding=schema_encoding, data=schema),
                message_encoding=encoding,
                context=self._ctx,
            )

    def log(self, topic: str, data: bytes, log_time_ns: int) -> None:
        ch = self._channels.get(topic)
        if ch is not None:
            ch.log(data, log_time=log_time_ns)

    def close(self) -> None:
        self._server.stop()
