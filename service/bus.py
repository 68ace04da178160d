"""Zenoh transport of the pipeline's messages: loopback-only configs, protobuf payloads.

`zenoh_config` never returns a bare default (which opens multicast scouting and listens on all
interfaces: eclipse-zenoh's DEFAULT_CONFIG.json5, ``scouting.multicast``): multicast scouting is off and the
endpoints are the explicit ones given, by default none (same-process only). `Bus` owns one
session and closes it on exit, on SIGTERM and on errors (a callback-free design: subscribers
use ring or FIFO channels, read from the application's thread, sec. 2.4).
"""

from __future__ import annotations

import json
import logging
import re
import time
from collections.abc import Iterable

import zenoh

from avoid import wire
from avoid.errors import InputError, RadarAvoidError
from avoid.topics import TOPICS, key

log = logging.getLogger("radar_avoid.bus")


def zenoh_config(listen: Iterable[str] = (), connect: Iterable[str] = (), mode: str = "peer"):
    """A Zenoh config with multicast scouting off and only the given endpoints."""
    doc = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
    }
    return zenoh.Config.from_json5(json.dumps(doc))


class BusError(RadarAvoidError):
    """The Zenoh session could not be opened (an endpoint in use, a bad endpoint)."""


_RUST_SOURCE = re.compile(r"\s+at\s+\S+\.rs(?::\d+)+")


def zenoh_reason(exc: BaseException) -> str:
    """Zenoh's error text on one line, without the `` at /path/to/file.rs:LINE:COL`` tails
    (where in zenoh's Rust source the error was raised) and the brackets around its cause::

        Can not create a new TCP listener bound to tcp/127.0.0.1:7447: 127.0.0.1:7447:
        Address already in use (os error 98)
    """
    text = _RUST_SOURCE.sub("", str(exc)).replace("[", "").replace("]", "")
    text = re.sub(r"\.{2,}", ".", " ".join(text.split()))
    return text.rstrip(". ") or type(exc).__name__


class Bus:
    """Publish and subscribe our messages by topic name (`avoid.topics.TOPICS`)."""

    def __init__(self, listen: Iterable[str] = (), connect: Iterable[str] = (), mode: str = "peer"):
        self._zenoh = zenoh
        try:
            self.session = zenoh.open(zenoh_config(listen, connect, mode))
        except Exception as exc:  # noqa: BLE001 (zenoh's ZError, and others, on a bad endpoint)
            raise BusError(
                f"zenoh: cannot open a {mode} session listening on {list(listen)}, "
                f"connecting to {list(connect)}: {zenoh_reason(exc)}"
            ) from None
        self._publishers: dict[str, object] = {}
        self._subscribers: list = []

    def publish(self, name: str, message, radar_id: str = "radar0") -> None:
        """Encode and put ``message`` on topic ``name``."""
        message_type, payload = wire.encode(message)
        if message_type != TOPICS[name].message_type:
            raise InputError(
                f"topic {name} carries {TOPICS[name].message_type}, not {message_type}"
            )
        self.put(key(name, radar_id), message_type, payload)

    def put(self, k: str, message_type: str, payload: bytes) -> None:
        """Put an encoded payload on key ``k`` (its encoding names ``message_type``)."""
        self._publisher(k, message_type).put(payload)

    def subscribe_all(self, key_expr: str = "avoid/**", size: int = 1024):
        """A FIFO subscriber to raw samples of every key (for the logger): ``poll_raw``."""
        sub = self.session.declare_subscriber(key_expr, self._zenoh.handlers.FifoChannel(size))
        self._subscribers.append(sub)
        return RawSubscription(sub)

    def _publisher(self, k: str, message_type: str):
        pub = self._publishers.get(k)
        if pub is None:
            z = self._zenoh
            enc = z.Encoding.APPLICATION_PROTOBUF.with_schema(wire.schema_name(message_type))
            # the safety path must not drop silently: block rather than lose a frame
            pub = self.session.declare_publisher(
                k, encoding=enc, express=True, congestion_control=z.CongestionControl.BLOCK
            )
            self._publishers[k] = pub
        return pub

    def subscribe(self, name: str, radar_id: str = "*", size: int = 64):
        """A `Subscription` to topic ``name`` (``radar_id`` ``*`` = every radar)."""
        z = self._zenoh
        handler = (
            z.handlers.RingChannel(size)
            if TOPICS[name].queue == "ring"
            else z.handlers.FifoChannel(size)
        )
        sub = self.session.declare_subscriber(key(name, radar_id), handler)
        self._subscribers.append(sub)
        return Subscription(sub, TOPICS[name].message_type)

    def close(self) -> None:
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 (the session may be gone; closing must not fail)
                pass
        self._subscribers.clear()
        self._publishers.clear()
        self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Subscription:
    """Decoded messages of one subscriber: `poll` (non-blocking) and `get(timeout_s)`."""

    def __init__(self, sub, message_type: str):
        self._sub = sub
        self.message_type = message_type
        self.malformed = 0  # payloads that did not decode (dropped, logged)

    def poll(self):
        while True:
            sample = self._sub.try_recv()
            if sample is None:
                return None
            try:
                return wire.decode(self.message_type, sample.payload.to_bytes())
            except InputError as exc:
                self.malformed += 1
                if self.malformed <= 3 or self.malformed % 1000 == 0:
                    log.warning(
                        "%s on %s dropped (%d so far): %s",
                        self.message_type,
                        sample.key_expr,
                        self.malformed,
                        exc,
                    )

    def get(self, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.poll()
            if msg is not None or time.monotonic() >= deadline:
                return msg
            time.sleep(0.0005)


class RawSubscription:
    """Raw samples: (key, message type from the encoding's schema, payload bytes) or None."""

    def __init__(self, sub):
        self._sub = sub

    def poll_raw(self):
        sample = self._sub.try_recv()
        if sample is None:
            return None
        schema = str(sample.encoding).partition(";")[2]
        message_type = schema.rpartition(".")[2] if schema.startswith(wire.PACKAGE + ".") else ""
        return str(sample.key_expr), message_type, sample.payload.to_bytes()
