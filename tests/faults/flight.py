"""A simulated flight of the whole service in simulated time, for the fault suite.

`fly` runs `service.runner.run` in this process, exactly as `avoid run` does, with the paced
simulator as the radar and a real UDP MAVLink peer on loopback, but on a `SimulatedTime`: one
clock for every stamp, deadline and pacing wait, advanced only by the service's own sleeps. So a
flight of 12 s takes about 2 s of this machine's time, and what is measured (the gap between
two OBSTACLE_DISTANCE messages) does not depend on the machine's load.

The peer is drained at every sleep, before time advances: a datagram sent on loopback is in the
peer's socket when ``sendto`` returns, so each message is stamped with the simulated time at
which it was sent. Faults are scheduled on the same time line (`SimulatedTime.at`).
"""

from __future__ import annotations

import errno
import io
import os
import socket
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")

T0_NS = 1_800_000_000 * 10**9  # the simulated flight's start [ns since the Unix epoch]


class SimulatedTime:
    """A clock (`now_ns`) advanced only by `sleep`; ``at(t_s, action)`` schedules an action,
    ``every_sleep(hook)`` runs ``hook(now_ns)`` at every sleep, before time moves."""

    def __init__(self, start_ns: int = T0_NS):
        self.start_ns = start_ns
        self._now_ns = start_ns
        self._hooks = []
        self._due: list[tuple[int, object]] = []

    def now_ns(self) -> int:
        return self._now_ns

    @property
    def elapsed_s(self) -> float:
        return (self._now_ns - self.start_ns) / 1e9

    def at(self, t_s: float, action) -> None:
        self._due.append((self.start_ns + int(t_s * 1e9), action))
        self._due.sort(key=lambda d: d[0])

    def every_sleep(self, hook) -> None:
        self._hooks.append(hook)

    def sleep(self, seconds: float) -> None:
        for hook in self._hooks:
            hook(self._now_ns)
        self._now_ns += max(int(seconds * 1e9), 1)
        while self._due and self._due[0][0] <= self._now_ns:
            self._due.pop(0)[1]()


class Peer:
    """The far end of the service's MAVLink link: a UDP socket on loopback that parses what it
    receives (every message stamped with the simulated time it was sent at) and can answer as
    an autopilot, or as anyone else, from its own socket."""

    def __init__(self, clock: SimulatedTime):
        from pymavlink.dialects.v20 import ardupilotmega as mav

        self.mav = mav
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.parser = mav.MAVLink(None)
        self.received: list[tuple[int, object]] = []  # (simulated ns, message)
        self.service_address = None  # where the service's datagrams come from
        self.closed = False
        clock.every_sleep(self.drain)

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def drain(self, now_ns: int) -> None:
        while not self.closed:
            try:
                data, self.service_address = self.sock.recvfrom(65536)
            except BlockingIOError:
                return
            self.received += [(now_ns, m) for m in self.parser.parse_buffer(data) or []]

    def times_s(self, message_type: str) -> list[float]:
        return [
            (t - self.clock.start_ns) / 1e9
            for t, m in self.received
            if m.get_type() == message_type
        ]

    def send(self, msg, system_id: int, component_id: int = 1) -> None:
        """``msg`` (a pymavlink message object) from (system_id, component_id)."""
        if self.service_address is None:
            return
        sender = self.mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.sock.sendto(msg.pack(sender), self.service_address)

    def close(self) -> None:
        """Go away: the port is closed (a sender to it gets ICMP port unreachable)."""
        self.closed = True
        self.sock.close()

    def reopen(self) -> None:
        """Come back on the same port."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.setblocking(False)
        self.closed = False


def largest_gap_s(times_s: list[float], start_s: float = 0.0, end_s: float = float("inf")):
    """The largest interval between consecutive times within [start_s, end_s]."""
    inside = [t for t in times_s if start_s <= t <= end_s]
    return max((b - a for a, b in zip(inside, inside[1:])), default=float("inf"))


@dataclass
class Flight:
    stats: object
    peer: Peer
    clock: SimulatedTime
    out: str
    records: list = field(default_factory=list)  # the service's log records (logging)

    def lines(self, level: str = "WARNING") -> list[str]:
        import logging

        floor = logging.getLevelName(level)
        return [r.getMessage() for r in self.records if r.levelno >= floor]


def fly(
    overrides: list[str],
    duration_s: float,
    *,
    clock: SimulatedTime | None = None,
    peer: Peer | None = None,
    source: str = "sim:aisle,seed=2",
) -> Flight:
    """`avoid run` for ``duration_s`` of simulated time with ``--set`` overrides, sending to a
    `Peer`; the run's statistics, the peer (what it received), and every log record."""
    import logging

    from service.config import load_config
    from service.runner import run

    clock = clock or SimulatedTime()
    peer = peer or Peer(clock)
    cfg = load_config(
        None,
        {},
        [f"radar.source={source}", f"mavlink.url={peer.url}", "zenoh.enabled=false", *overrides],
    )
    records = []

    class Keep(logging.Handler):
        def emit(self, record):
            records.append(record)

    keep = Keep(logging.DEBUG)
    root = logging.getLogger("radar_avoid")
    old_level = root.level
    root.setLevel(logging.INFO)
    root.addHandler(keep)
    out = io.StringIO()
    try:
        stats = run(cfg, duration_s, out=out, clock=clock.now_ns, sleep=clock.sleep)
        peer.drain(clock.now_ns())
    finally:
        root.removeHandler(keep)
        root.setLevel(old_level)
    return Flight(stats, peer, clock, out.getvalue(), records)


class FailingFiles:
    """The log directory's file system failing on demand: while ``error`` is an errno, opening
    a new log file and writing to an open one fail with it (``ENOSPC``: the disk is full;
    ``EROFS``: the card was remounted read-only). Installed over `replay.logger`'s ``open``."""

    def __init__(self, monkeypatch):
        import replay.logger as logger_module

        self.error: int | None = None
        fault = self

        class File(io.FileIO):
            def write(self, b):
                fault.check()
                return super().write(b)

        def failing_open(path, mode="rb", *args, **kwargs):
            if "x" in mode or "w" in mode:
                fault.check()
                return io.BufferedWriter(File(path, mode.replace("b", "")))
            return open(path, mode, *args, **kwargs)

        monkeypatch.setattr(logger_module, "open", failing_open, raising=False)

    def check(self) -> None:
        if self.error is not None:
            raise OSError(self.error, os.strerror(self.error))

    def fail(self, error: int = errno.ENOSPC):
        return lambda: setattr(self, "error", error)

    def heal(self):
        return lambda: setattr(self, "error", None)


def mcap_files(directory) -> list:
    from pathlib import Path

    return sorted(Path(directory).glob("*.mcap"))


def read_back(path) -> int:
    """The number of messages of a complete MCAP file (its summary read with the mcap
    reader); raises if the file is not complete."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    if summary is None or summary.statistics is None:
        raise AssertionError(f"{path}: no summary (an unfinished file)")
    return summary.statistics.message_count
