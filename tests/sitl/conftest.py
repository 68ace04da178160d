"""A real ArduCopter SITL for the tests of this tier: ``arducopter(tmp_path, params)``.

The binary is the one ``ARDUPILOT_SITL`` names, else the ArduCopter SITL shipped beside the
repository (``shared/sitl/arducopter`` next to the clone, with ArduPilot's autotest
``copter.parm``); tests skip with that reason when there is none (`requires_sitl`).

`arducopter` starts SITL in a folder of its own (it writes ``eeprom.bin``, ``logs/`` and
``terrain/``) on the first free instance from 5 up (``-I N`` moves its TCP ports to
5760 + 10 N, 5762 + 10 N, 5763 + 10 N; instances 0-4 are left to whoever else runs SITL on the
machine), connects a ground-station link (source system 255) to SERIAL0 and waits on the
autopilot, never on a sleep: its HEARTBEAT, then SYS_STATUS with the pre-arm check bit
(``MAV_SYS_STATUS_PREARM_CHECK``) healthy, which ArduPilot sets when its pre-arm checks pass,
and EKF_STATUS_REPORT with an absolute position (the pre-arm bit of the start-up mode,
STABILIZE, does not need one; a GUIDED take-off does). Every wait has a deadline; a missed one
fails with ArduPilot's last STATUSTEXTs. `avoid_service` runs the service into SERIAL1.
"""

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil is first imported

from pymavlink import mavutil  # noqa: E402

from . import fly  # noqa: E402

MAV = mavutil.mavlink

#: The folder of the ArduCopter SITL shipped beside the repository (``shared/sitl/`` next to
#: the clone, as on the developers' machines and in CI).
SHIPPED = Path(__file__).resolve().parents[3] / "shared" / "sitl"
FIRST_INSTANCE = 5  # 0-4 are left to other SITLs on the machine
PREARM_CHECK = MAV.MAV_SYS_STATUS_PREARM_CHECK  # 0x10000000 in onboard_control_sensors_*
SERIAL0, SERIAL1, SERIAL2 = 5760, 5762, 5763  # TCP ports of instance 0
# EKF_STATUS_REPORT flags ArduPilot's autotest waits for before an absolute-position flight:
# attitude, horizontal and vertical velocity, relative and absolute horizontal position,
# absolute vertical position, predicted relative and absolute horizontal position
EKF_POSITION = (
    MAV.EKF_ATTITUDE
    | MAV.EKF_VELOCITY_HORIZ
    | MAV.EKF_VELOCITY_VERT
    | MAV.EKF_POS_HORIZ_REL
    | MAV.EKF_POS_HORIZ_ABS
    | MAV.EKF_POS_VERT_ABS
    | MAV.EKF_PRED_POS_HORIZ_REL
    | MAV.EKF_PRED_POS_HORIZ_ABS
)

#: MAVLink proximity on SERIAL1 and simple avoidance: what every test of this tier sets (the
#: service asks for the vehicle state it needs itself, MAV_CMD_SET_MESSAGE_INTERVAL).
PROXIMITY = "PRX1_TYPE 2\nAVOID_ENABLE 7\nSERIAL1_PROTOCOL 2\n"

#: The simple-avoidance parameters docs/INSTALL.md (section 7) gives for stopping at least 1 m
#: short of an obstacle at 2 m/s: a margin that covers the lag of the 0.25 Hz PRX_FILT
#: low-pass (~1.3 m at 2 m/s) and stop instead of slide.
AVOID_STANDOFF = {"AVOID_MARGIN": 3.0, "AVOID_BEHAVE": 1, "AVOID_BACKUP_SPD": 0.0}

#: How much faster than real time SITL runs while its EKF converges (`Sitl.wait_ready`): the
#: ~40 s of simulated GPS lock and alignment before a GUIDED take-off take ~5 s.
WARMUP_SPEEDUP = 10.0


def param_lines(params: dict) -> str:
    """A parameter file's text from ``{name: value}``."""
    return "".join(f"{name} {value:g}\n" for name, value in params.items())


def sitl_binary() -> str:
    """The ArduCopter SITL to run: ``ARDUPILOT_SITL``, else the one shipped beside the repo."""
    return os.environ.get("ARDUPILOT_SITL", "") or str(SHIPPED / "arducopter")


def copter_defaults() -> Path:
    """ArduPilot's autotest ``copter.parm``: beside the binary, else the shipped one."""
    beside = Path(shutil.which(sitl_binary()) or sitl_binary()).with_name("copter.parm")
    return beside if beside.is_file() else SHIPPED / "copter.parm"


def _missing() -> str | None:
    binary = sitl_binary()
    if not (shutil.which(binary) or os.path.isfile(binary)):
        return f"no ArduCopter SITL binary: {binary} is missing and ARDUPILOT_SITL is not set"
    if not copter_defaults().is_file():
        return f"no copter.parm beside {binary} or in {SHIPPED}"
    return None


requires_sitl = pytest.mark.skipif(_missing() is not None, reason=_missing() or "")

_claimed: set[int] = set()
_claim_lock = threading.Lock()


def _port_free(port: int) -> bool:
    """Nothing listens on (or is bound to) TCP ``port``; a closed one in TIME_WAIT is free."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _claim_instance() -> int:
    """The first instance from 5 whose four TCP ports are free (and not claimed here)."""
    with _claim_lock:
        for n in range(FIRST_INSTANCE, FIRST_INSTANCE + 40):
            ports = range(SERIAL0 + 10 * n, SERIAL2 + 10 * n + 1)
            if n not in _claimed and all(_port_free(p) for p in ports):
                _claimed.add(n)
                return n
    raise RuntimeError("no free SITL instance: TCP 5760 + 10 N .. 5763 + 10 N all taken")


@dataclass
class Sitl:
    """A running ArduCopter SITL and the ground-station link to it.

    ``statustexts`` collects every STATUSTEXT the link has read (ArduPilot's own and those
    it forwards from the service), as ``"t=12.3s 1/1 sev 6: text"`` lines; ``notes`` are
    callables whose text `fail` adds (e.g. the service's stderr tail).
    """

    instance: int
    workdir: Path
    process: subprocess.Popen
    gcs: object = None
    statustexts: list[str] = field(default_factory=list)
    notes: list = field(default_factory=list)
    started: float = field(default_factory=time.monotonic)

    @property
    def gcs_url(self) -> str:
        return f"tcp:127.0.0.1:{SERIAL0 + 10 * self.instance}"

    @property
    def serial1_url(self) -> str:
        """SERIAL1, the port the service (or another companion) connects to."""
        return f"tcp:127.0.0.1:{SERIAL1 + 10 * self.instance}"

    @property
    def serial2_url(self) -> str:
        return f"tcp:127.0.0.1:{SERIAL2 + 10 * self.instance}"

    def _hook(self, _conn, msg) -> None:
        if msg.get_type() == "STATUSTEXT":
            self.statustexts.append(
                f"t={time.monotonic() - self.started:.1f}s {msg.get_srcSystem()}/"
                f"{msg.get_srcComponent()} sev {msg.severity}: {msg.text}"
            )

    def texts(self, last: int = 15) -> str:
        """The last STATUSTEXTs, one a line, for failure messages."""
        shown = self.statustexts[-last:]
        return "\n".join(shown) if shown else "(no STATUSTEXT)"

    def report(self, what: str) -> str:
        """``what``, the notes, ArduPilot's last STATUSTEXTs and, if SITL has exited, the end
        of its own output: the message of a failed check."""
        tail = ""
        if self.process.poll() is not None:
            out = (self.workdir / "sitl.out").read_text(errors="replace")[-1500:]
            tail = f"\nSITL exited with {self.process.returncode}; its output ends:\n{out}"
        notes = "".join(f"\n{note()}" for note in self.notes)
        return f"{what}{notes}\nSTATUSTEXTs:\n{self.texts()}{tail}"

    def fail(self, what: str) -> None:
        """Fail the test with `report` of ``what``."""
        pytest.fail(self.report(what), pytrace=False)

    def _connect(self, deadline: float) -> None:
        while True:
            if self.process.poll() is not None:
                self.fail(f"SITL instance {self.instance} exited before SERIAL0 listened")
            try:
                self.gcs = mavutil.mavlink_connection(self.gcs_url, source_system=255, retries=0)
                break
            except OSError:
                if time.monotonic() >= deadline:
                    self.fail(f"SITL did not listen on {self.gcs_url}")
                time.sleep(0.2)  # the port is not listening yet: poll it
        self.gcs.message_hooks.append(self._hook)
        try:
            fly.wait_autopilot(self.gcs, max(0.0, deadline - time.monotonic()))
        except fly.FlightError as exc:
            self.fail(f"{self.gcs_url}: {exc}")

    def request(self, msg_id: int, rate_hz: float) -> None:
        """Ask for a message at a rate on the ground-station link."""
        fly.request_message(self.gcs, msg_id, rate_hz)

    def wait_ready(
        self,
        timeout_s: float = 120.0,
        position: bool = True,
        warmup_speedup: float = WARMUP_SPEEDUP,
    ) -> float:
        """Wait until ArduPilot's pre-arm checks pass (SYS_STATUS) and, with ``position``, its
        EKF has an absolute horizontal position (EKF_STATUS_REPORT, not in constant-position
        mode), which GUIDED take-off needs and the pre-arm bit of a non-GPS mode does not
        include; returns the seconds since SITL started.

        Until the EKF is there (its attitude, or with ``position`` its absolute position:
        ~40 s of simulated GPS lock and alignment) SITL runs ``warmup_speedup`` times faster
        than real time (``SIM_SPEEDUP``, as MAVProxy's ``sitl_autospeedup`` module does);
        then back at real time (``SIM_SPEEDUP 1``, confirmed by its PARAM_VALUE) before the
        pre-arm bit is read, because the companions whose data the checks include (the
        service, a proximity sender) run on the wall clock. Every test flies in real time.
        """
        deadline = time.monotonic() + timeout_s
        need = EKF_POSITION if position else MAV.EKF_ATTITUDE
        asked = 0.0
        prearm = ekf = False
        fast = warmup_speedup != 1.0
        if fast:
            fly.set_param(self.gcs, "SIM_SPEEDUP", warmup_speedup)
        while time.monotonic() < deadline:
            if time.monotonic() - asked > 5.0:  # (again, in case a request was lost)
                self.request(1, 2.0)  # SYS_STATUS
                self.request(193, 2.0)  # EKF_STATUS_REPORT
                asked = time.monotonic()
            msg = self.gcs.recv_match(
                type=["SYS_STATUS", "EKF_STATUS_REPORT"], blocking=True, timeout=0.5
            )
            if msg is None or msg.get_srcComponent() != 1:
                pass
            elif msg.get_type() == "SYS_STATUS":
                prearm = bool(msg.onboard_control_sensors_health & PREARM_CHECK) and not fast
            else:
                ekf = msg.flags & need == need and not msg.flags & MAV.EKF_CONST_POS_MODE
            if ekf and fast:
                fly.set_param(self.gcs, "SIM_SPEEDUP", 1.0)
                fast = False  # a pre-arm bit from here on is one read in real time
            if prearm and ekf:
                return time.monotonic() - self.started
            if self.process.poll() is not None:
                break
        self.fail(
            f"ArduPilot not ready within {timeout_s:.0f} s (pre-arm checks "
            f"{'pass' if prearm else 'fail'}, EKF {'position' if position else 'attitude'}"
            f" {'yes' if ekf else 'no'})"
        )

    def stop(self) -> None:
        if self.gcs is not None:
            self.gcs.close()
        stop_process(self.process)


def stop_process(proc: subprocess.Popen, grace_s: float = 15.0) -> None:
    """SIGTERM, then SIGKILL after ``grace_s``."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextlib.contextmanager
def arducopter(
    tmp_path: Path, params: str, *, ready: bool = True, timeout_s: float = 120.0, model: str = "+"
):
    """An ArduCopter SITL with ``params`` (a parameter file's text) after ``copter.parm``.

    Yields a `Sitl` once the autopilot's HEARTBEAT has arrived on the ground-station link and,
    with ``ready``, its pre-arm checks pass (``ready=False``: call ``wait_ready()`` once the
    companions its checks need, e.g. a MAVLink proximity sender, run). Stops SITL with SIGTERM
    (SIGKILL after 15 s) at exit and prints every STATUSTEXT seen (pytest shows it on failure).
    """
    reason = _missing()
    if reason is not None:
        pytest.skip(reason)
    instance = _claim_instance()
    workdir = tmp_path / f"sitl{instance}"
    workdir.mkdir(parents=True, exist_ok=True)
    (workdir / "extra.parm").write_text(params)
    with open(workdir / "sitl.out", "wb") as out:
        proc = subprocess.Popen(
            [
                sitl_binary(),
                "--model",
                model,
                "--speedup",
                "1",
                "-I",
                str(instance),
                "--serial0",
                "tcp:0",
                "--defaults",
                f"{copter_defaults()},{workdir / 'extra.parm'}",
            ],
            cwd=workdir,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
    sitl = Sitl(instance, workdir, proc)
    try:
        sitl._connect(time.monotonic() + 60.0)
        if ready:
            sitl.wait_ready(timeout_s)
        yield sitl
    finally:
        sitl.stop()
        with _claim_lock:
            _claimed.discard(instance)
        print(f"SITL instance {instance} STATUSTEXTs:\n{sitl.texts(last=10_000)}")


REPO = Path(__file__).resolve().parents[2]


@contextlib.contextmanager
def avoid_service(sitl: Sitl, tmp_path: Path, source: str, *sets: str):
    """``avoid run`` from ``source`` into SITL's SERIAL1 as a subprocess (its MAVLink system id
    following the autopilot's, no Zenoh endpoint unless ``sets`` gives one, logs under
    ``tmp_path``); stderr goes to ``service.err`` (`service_tail`). SIGTERM at exit."""
    args = [
        sys.executable,
        "-m",
        "avoid.cli",
        "run",
        "--source",
        source,
        "--mavlink",
        sitl.serial1_url,
        "--set",
        "mavlink.system_id=0",
        "--set",
        "zenoh.listen=",
        "--set",
        f"log.dir={tmp_path / 'avoid-logs'}",
    ]
    for item in sets:
        args += ["--set", item]
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    tmp_path.mkdir(parents=True, exist_ok=True)
    with open(tmp_path / "service.err", "wb") as err:
        proc = subprocess.Popen(
            args, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=err, stdin=subprocess.DEVNULL
        )
    proc.stderr_path = tmp_path / "service.err"
    sitl.notes.append(lambda: service_tail(proc))
    try:
        yield proc
    finally:
        stop_process(proc)


def service_tail(proc: subprocess.Popen, chars: int = 2000) -> str:
    """The end of the service's stderr (and its exit status if it has exited)."""
    text = proc.stderr_path.read_text(errors="replace")[-chars:]
    status = "running" if proc.poll() is None else f"exited with {proc.returncode}"
    return f"service {status}; its stderr ends:\n{text or '(empty)'}"
