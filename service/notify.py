"""sd_notify by hand: readiness, watchdog, stopping and status datagrams to systemd.

systemd passes ``NOTIFY_SOCKET`` (a path, or ``@name`` for the abstract namespace) to a
``Type=notify`` service and ``WATCHDOG_USEC`` when ``WatchdogSec=`` is set. Each message is one
``AF_UNIX`` datagram of ``KEY=VALUE`` lines (sd_notify(3)). Without ``NOTIFY_SOCKET`` every call
is a no-op, so the same code runs from a shell. A socket error never propagates: the service must
keep running if the notification socket goes away; the first failure is logged as a warning, the
rest at debug level.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)


def _address(spec: str) -> str | bytes | None:
    """The ``sendto`` address of a NOTIFY_SOCKET value, None when the form is not supported."""
    if spec.startswith("@"):
        return b"\0" + spec[1:].encode()
    if spec.startswith("/"):
        return spec
    return None


class Notifier:
    """Sends sd_notify messages to ``socket_path``; every method is a no-op without one.

    Parameters
    ----------
    socket_path : str or None
        The ``NOTIFY_SOCKET`` value: an absolute path or ``@abstract-name``; None or "" disables.
    watchdog_s : float
        systemd's watchdog period (``WatchdogSec``, ``WATCHDOG_USEC`` / 1e6); `watchdog` sends at
        most once per ``watchdog_s / 2``. 0 disables the watchdog pings.
    clock : callable
        Monotonic seconds, injectable for tests.
    """

    def __init__(
        self,
        socket_path: str | None,
        watchdog_s: float = 0.0,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.socket_path = socket_path or None
        self.watchdog_s = max(0.0, float(watchdog_s))
        self._clock = clock
        self._last_ping_s: float | None = None
        self._warned = False
        self._address = _address(self.socket_path) if self.socket_path else None
        if self.socket_path and self._address is None:
            log.warning(
                "NOTIFY_SOCKET %r is not a path or @name; systemd notifications are off",
                self.socket_path,
            )
            self._warned = True

    @classmethod
    def from_env(
        cls,
        env: Mapping[str, str] | None = None,
        *,
        watchdog_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> Notifier:
        """A notifier for ``env["NOTIFY_SOCKET"]``; the watchdog period from ``WATCHDOG_USEC``.

        ``WATCHDOG_USEC`` is ignored when ``WATCHDOG_PID`` names another process (as
        sd_watchdog_enabled(3) does); an explicit ``watchdog_s`` (e.g.
        ``config.service.watchdog_s``) wins.
        """
        env = os.environ if env is None else env
        if watchdog_s is None:
            watchdog_s = 0.0
            pid = env.get("WATCHDOG_PID", "").strip()
            if not pid or pid == str(os.getpid()):
                try:
                    watchdog_s = max(0, int(env.get("WATCHDOG_USEC", "0") or 0)) / 1e6
                except ValueError:
                    log.warning(
                        "WATCHDOG_USEC=%r is not an integer; no watchdog pings",
                        env.get("WATCHDOG_USEC"),
                    )
        return cls(env.get("NOTIFY_SOCKET"), watchdog_s, clock=clock)

    @property
    def enabled(self) -> bool:
        """True when messages are sent somewhere."""
        return self._address is not None

    def notify(self, *fields: str) -> bool:
        """Send ``KEY=VALUE`` fields as one datagram; True if it was sent."""
        if self._address is None or not fields:
            return False
        payload = "\n".join(fields).encode()
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
                sock.sendto(payload, self._address)
        except OSError as exc:
            level = logging.DEBUG if self._warned else logging.WARNING
            log.log(level, "sd_notify to %s failed: %s", self.socket_path, exc)
            self._warned = True
            return False
        return True

    def ready(self, status: str | None = None) -> bool:
        """``READY=1`` (with a STATUS line): call once the radar is open and the link is up."""
        return self.notify("READY=1", *([_status(status)] if status else []))

    def watchdog(self) -> bool:
        """``WATCHDOG=1`` from the main loop, at most once per half watchdog period.

        Returns True when a ping was sent; False when it was too early, no watchdog is
        configured or the send failed (the next call retries).
        """
        if self._address is None or self.watchdog_s <= 0:
            return False
        now = self._clock()
        if self._last_ping_s is not None and now - self._last_ping_s < self.watchdog_s / 2:
            return False
        if self.notify("WATCHDOG=1"):
            self._last_ping_s = now
            return True
        return False

    def stopping(self, status: str | None = None) -> bool:
        """``STOPPING=1``: call when SIGTERM arrives, before closing the radar and the logs."""
        return self.notify("STOPPING=1", *([_status(status)] if status else []))

    def status(self, text: str) -> bool:
        """``STATUS=text``: one free-text line shown by ``systemctl status``."""
        return self.notify(_status(text))

    def extend_timeout(self, seconds: float) -> bool:
        """``EXTEND_TIMEOUT_USEC``: ask for more start or stop time (a slow radar bring-up)."""
        return self.notify(f"EXTEND_TIMEOUT_USEC={max(0, int(seconds * 1e6))}")


def _status(text: str) -> str:
    return "STATUS=" + " ".join(str(text).split())
