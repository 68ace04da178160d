"""systemd integration without systemd as PID 1: sd_notify against a fake NOTIFY_SOCKET, watchdog
pacing with an injected clock, and the unit checked by systemd-analyze (skipped when absent)."""

import logging
import os
import shutil
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from service.notify import Notifier

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "avoid.service"
SYSUSERS = ROOT / "systemd" / "sysusers-avoid.conf"
INSTALLED_EXEC = "/opt/avoid/venv/bin/avoid"
# Exposure reached by the unit: 1.8 "OK" with systemd 252. --threshold takes the 0..100 scale
# (exposure x 10), so 25 allows 2.5 for scoring changes between systemd releases.
SECURITY_THRESHOLD = 25

needs_analyze = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed"
)


class FakeSupervisor:
    """The systemd side of NOTIFY_SOCKET: a bound AF_UNIX datagram socket."""

    def __init__(self, address):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(address)
        self.sock.settimeout(2.0)

    def recv(self) -> str:
        return self.sock.recv(4096).decode()

    def pending(self) -> list[str]:
        self.sock.setblocking(False)
        out = []
        try:
            while True:
                out.append(self.sock.recv(4096).decode())
        except BlockingIOError:
            return out
        finally:
            self.sock.settimeout(2.0)

    def close(self):
        self.sock.close()


@pytest.fixture
def path_socket(tmp_path):
    path = tmp_path / "notify.sock"
    sup = FakeSupervisor(str(path))
    yield str(path), sup
    sup.close()


@pytest.fixture
def abstract_socket():
    name = f"avoid-test-{uuid.uuid4().hex}"
    sup = FakeSupervisor(b"\0" + name.encode())
    yield "@" + name, sup
    sup.close()


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class TestNotifier:
    @pytest.mark.parametrize("which", ["path_socket", "abstract_socket"])
    def test_messages(self, which, request):
        # Given a supervisor socket (a path, or '@name' in the abstract namespace)
        spec, sup = request.getfixturevalue(which)
        n = Notifier.from_env({"NOTIFY_SOCKET": spec, "WATCHDOG_USEC": "5000000"})
        # When the service goes through its life cycle, Then systemd gets each message
        assert n.enabled
        assert n.ready("radar open, link up")
        assert sup.recv() == "READY=1\nSTATUS=radar open, link up"
        assert n.watchdog()
        assert sup.recv() == "WATCHDOG=1"
        assert n.status("15 Hz\nfresh")
        assert sup.recv() == "STATUS=15 Hz fresh"  # one line, whatever the caller passes
        assert n.extend_timeout(2.5)
        assert sup.recv() == "EXTEND_TIMEOUT_USEC=2500000"
        assert n.stopping()
        assert sup.recv() == "STOPPING=1"

    def test_no_socket_is_a_no_op(self):
        n = Notifier.from_env({})
        assert not n.enabled
        assert not n.ready() and not n.watchdog() and not n.stopping() and not n.status("x")

    def test_watchdog_pacing(self, path_socket):
        # Given WatchdogSec=4s: pings at most every 2 s of the injected clock
        spec, sup = path_socket
        clock = FakeClock()
        n = Notifier.from_env({"NOTIFY_SOCKET": spec, "WATCHDOG_USEC": "4000000"}, clock=clock)
        assert n.watchdog_s == 4.0
        sent = []
        for _ in range(48):  # the main loop at 8 Hz (exact binary steps) for 6 s
            sent.append(n.watchdog())
            clock.t += 0.125
        assert sum(sent) == 3  # t = 0, 2, 4 s
        assert [i for i, s in enumerate(sent) if s] == [0, 16, 32]
        assert sup.pending() == ["WATCHDOG=1"] * 3

    def test_watchdog_off_without_usec(self, path_socket):
        spec, sup = path_socket
        n = Notifier.from_env({"NOTIFY_SOCKET": spec})
        assert not n.watchdog()
        assert sup.pending() == []

    def test_watchdog_for_another_pid(self, path_socket):
        spec, _ = path_socket
        env = {
            "NOTIFY_SOCKET": spec,
            "WATCHDOG_USEC": "4000000",
            "WATCHDOG_PID": str(os.getpid() + 1),
        }
        assert Notifier.from_env(env).watchdog_s == 0.0
        env["WATCHDOG_PID"] = str(os.getpid())
        assert Notifier.from_env(env).watchdog_s == 4.0

    def test_explicit_watchdog_period_wins(self, path_socket):
        spec, _ = path_socket
        env = {"NOTIFY_SOCKET": spec, "WATCHDOG_USEC": "4000000"}
        assert Notifier.from_env(env, watchdog_s=1.0).watchdog_s == 1.0

    def test_socket_error_never_raises_and_logs_once(self, tmp_path, caplog):
        # Given a NOTIFY_SOCKET nobody listens on
        clock = FakeClock()
        n = Notifier(str(tmp_path / "gone.sock"), 1.0, clock=clock)
        with caplog.at_level(logging.DEBUG, logger="service.notify"):
            assert not n.ready()
            assert not n.watchdog()
            clock.t += 0.1
            assert not n.watchdog()  # a failed ping is retried on the next call
            assert not n.stopping()
        warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 1
        assert "gone.sock" in warnings[0].getMessage()

    def test_failed_ping_then_recovers(self, tmp_path):
        path = tmp_path / "late.sock"
        clock = FakeClock()
        n = Notifier(str(path), 4.0, clock=clock)
        assert not n.watchdog()
        sup = FakeSupervisor(str(path))
        try:
            assert n.watchdog()  # no wait imposed by the failed attempt
            assert sup.recv() == "WATCHDOG=1"
        finally:
            sup.close()

    def test_unsupported_socket_form(self, caplog):
        with caplog.at_level(logging.WARNING, logger="service.notify"):
            n = Notifier("vsock:2:1234")
        assert not n.enabled and not n.ready()
        assert len(caplog.records) == 1


def unit_copy(tmp_path) -> Path:
    """The unit with ExecStart's binary replaced by one that exists here.

    ``systemd-analyze verify`` fails on a missing ExecStart binary (reference section 3.5); the
    installed path /opt/avoid/venv/bin/avoid does not exist on a build machine, so the copy runs
    this Python instead. Every other line is verified as written.
    """
    text = UNIT.read_text()
    assert f"ExecStart={INSTALLED_EXEC} " in text
    copy = tmp_path / "avoid.service"  # the same name: verify checks the unit name too
    copy.write_text(text.replace(f"ExecStart={INSTALLED_EXEC} ", f"ExecStart={sys.executable} "))
    return copy


def run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, SYSTEMD_PAGER="", SYSTEMD_COLORS="0", LC_ALL="C")
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=60)


@needs_analyze
def test_unit_verifies_without_output(tmp_path):
    # verify exits 0 on parse warnings ("..., ignoring"), so any output is a failure.
    res = run(
        "systemd-analyze", "verify", "--man=no", "--recursive-errors=no", str(unit_copy(tmp_path))
    )
    assert res.returncode == 0 and res.stdout + res.stderr == "", res.stdout + res.stderr


@needs_analyze
def test_unit_security_below_threshold(tmp_path):
    res = run(
        "systemd-analyze",
        "security",
        "--offline=yes",
        f"--threshold={SECURITY_THRESHOLD}",
        str(unit_copy(tmp_path)),
    )
    last = [line for line in res.stdout.splitlines() if "Overall exposure" in line]
    assert res.returncode == 0, "\n".join(last) or res.stderr


@needs_analyze
def test_verify_catches_a_typo(tmp_path):
    # The check above would see a misspelled key: systemd prints it and still exits 0.
    copy = unit_copy(tmp_path)
    copy.write_text(copy.read_text().replace("ProtectSystem=strict", "ProtectSytem=strict"))
    res = run("systemd-analyze", "verify", "--man=no", "--recursive-errors=no", str(copy))
    assert "ProtectSytem" in res.stdout + res.stderr


@pytest.mark.skipif(
    shutil.which("systemd-sysusers") is None, reason="systemd-sysusers is not installed"
)
def test_sysusers_creates_drone_in_dialout(tmp_path):
    (tmp_path / "etc").mkdir()
    (tmp_path / "etc" / "passwd").write_text("root:x:0:0:root:/root:/bin/sh\n")
    (tmp_path / "etc" / "group").write_text("root:x:0:\ndialout:x:20:\n")
    res = subprocess.run(
        ["systemd-sysusers", f"--root={tmp_path}", "-"],
        input=SYSUSERS.read_text(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    passwd = (tmp_path / "etc" / "passwd").read_text()
    group = (tmp_path / "etc" / "group").read_text()
    assert any(
        line.startswith("drone:") and ":/var/lib/avoid:" in line for line in passwd.splitlines()
    )
    assert "dialout:x:20:drone" in group.splitlines()


def test_unit_settings():
    text = UNIT.read_text()
    for line in (
        "Type=notify",
        "NotifyAccess=main",
        "WatchdogSec=5s",
        "Restart=on-failure",
        "User=drone",
        "SupplementaryGroups=dialout",
        "StateDirectory=avoid",
        "LogsDirectory=avoid",
        "ProtectSystem=strict",
        "DevicePolicy=closed",
        "ExecStart=/opt/avoid/venv/bin/avoid run --config /etc/avoid/avoid.toml",
    ):
        assert line in text.splitlines(), line
    assert "PrivateDevices=yes" not in text.splitlines()  # it would hide the serial ports
