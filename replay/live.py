"""The live view: the channels of the MCAP log served to Foxglove over its WebSocket protocol
while the service runs (`avoid run --foxglove`, the ``[foxglove]`` section), by the official
foxglove-sdk (the ``live`` extra).

`LiveView` is a sink like `replay.logger.McapLogger`: `LiveView.write` takes the same key,
message type and payload bytes (the protobuf of `avoid.wire`, encoded once by the pipeline for
Zenoh, the log and this view), on a channel of the same name, encoding ``"protobuf"`` and
schema (name and ``FileDescriptorSet``) as in the log (`replay.logger.schema`). Its
`FoxgloveViews` write the view channels of `replay.foxglove` into it (the sector map as a
LaserScan, the detections as a SceneUpdate, the transforms); a `McapLogHandler` on it serves
the log lines. So ``docs/foxglove-layout.json`` opens a running service as it opens its log.

Cost: a channel is advertised at its first message, and a message is sent only on a channel
that a client subscribed to (`LiveView.wants`, asked before anything is encoded or drawn for
the view). With no client the service pays a dict look-up and one call into the SDK per
message. Sending never blocks: the SDK queues up to ``backlog`` messages per client and drops
the oldest beyond.
"""

from __future__ import annotations

from avoid.errors import InputError
from replay.foxglove import ENCODING
from replay.logger import FoxgloveViews, schema

__all__ = ["LiveView"]


def _sdk():
    """The foxglove-sdk package; `InputError` saying what to install when it is missing."""
    try:
        import foxglove  # (optional: the live extra, imported when the live view starts)
    except ImportError:
        raise InputError(
            "the live view needs foxglove-sdk: pip install 'radar-avoid[live]'"
        ) from None
    return foxglove


class LiveView:
    """A Foxglove WebSocket server on ``host:port`` (0: any free port) serving what it is
    written, as the log stores it.

    Parameters
    ----------
    host : str
        Address to listen on (the config allows loopback only).
    port : int
        TCP port; 0 picks a free one (``port`` then holds it).
    views : bool
        Also serve the Foxglove view channels (`FoxgloveViews`, drawn only for a subscriber).
    name : str
        The server's name, shown by Foxglove.
    backlog : int
        Messages queued per client; the oldest is dropped beyond (a slow client never slows
        the service).

    Attributes
    ----------
    url : str
        ``ws://host:port``, what Foxglove opens.
    sent : int
        Messages handed to the server for at least one subscriber.

    Raises
    ------
    InputError
        foxglove-sdk is missing, or the address cannot be listened on (a port in use).
    """

    _busy = False  # (what `McapLogHandler` checks: a write here never logs, so never busy)

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        *,
        views: bool = True,
        name: str = "radar-avoid",
        backlog: int = 1024,
    ):
        self._sdk = _sdk()
        self._context = self._sdk.Context()  # its own: nothing else of the process logs here
        try:
            self._server = self._sdk.start_server(
                name=name,
                host=host,
                port=int(port),
                context=self._context,
                message_backlog_size=int(backlog),
            )
        except RuntimeError as exc:
            raise InputError(f"live view: cannot listen on {host}:{port}: {exc}") from None
        self.host, self.port = host, int(self._server.port)
        self.url = f"ws://{host}:{self.port}"
        self._channels: dict = {}  # key -> foxglove.Channel
        self._types: dict[str, str] = {}  # key -> message type
        self.sent = 0
        self.closed = False
        self.views = FoxgloveViews(self) if views else None

    def wants(self, key: str, message_type: str) -> bool:
        """Whether a client subscribed to channel ``key`` (advertised here if new, with the
        schema of ``message_type``): what `write` would send."""
        channel = self._channels.get(key)
        if channel is None:
            channel = self._advertise(key, message_type)
        elif self._types[key] != message_type:
            raise InputError(f"key {key!r} is served as {self._types[key]}, not {message_type}")
        return channel.has_sinks()

    def write(
        self,
        key: str,
        message_type: str,
        payload: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int = 0,
        sequence: int = 0,
    ) -> None:
        """Send one message to the clients subscribed to ``key`` (the signature of
        `McapLogger.write`; ``log_time_ns`` is the message's time in Foxglove, the publish time
        and sequence are not part of the protocol). Nothing is sent without a subscriber."""
        if self.wants(key, message_type):
            self._channels[key].log(payload, log_time=int(log_time_ns))
            self.sent += 1

    def on_message(self, message, log_time_ns: int) -> None:
        """Draw the Foxglove views of one pipeline message, for their subscribers."""
        if self.views is not None:
            self.views.on_message(message, log_time_ns)

    def close(self) -> None:
        """Stop the server (the clients are disconnected). Idempotent."""
        if not self.closed:
            self.closed = True
            self._server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _advertise(self, key: str, message_type: str):
        name, data = schema(message_type)
        channel = self._sdk.Channel(
            key,
            schema=self._sdk.Schema(name=name, encoding=ENCODING, data=data),
            message_encoding=ENCODING,
            context=self._context,
        )
        self._channels[key], self._types[key] = channel, message_type
        return channel
