"""The service against a real ArduCopter SITL: ArduPilot must report our obstacle.

Runs with the ArduCopter SITL shipped beside the repository (``shared/sitl/arducopter``), or
the binary ``ARDUPILOT_SITL`` names; skipped with that reason when there is none. It starts SITL with
PRX1_TYPE=2 (MAVLink proximity) and AVOID_ENABLE=7 in a defaults file, runs ``avoid run`` from
the simulator into SITL's second serial port (TCP 5762, as docs/MAVLINK.md describes), asks SITL for DISTANCE_SENSOR on the ground-station port
(5760), and checks that the forward 45-degree proximity sector (orientation 0) reports the
nearest obstacle of our own forward sectors, as logged on Zenoh, within 0.3 m.
"""

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

#: The ArduCopter SITL shipped beside the repository (``shared/sitl/`` next to the clone, as
#: on the developers' machines and in CI), unless ``ARDUPILOT_SITL`` names another binary.
SHIPPED = Path(__file__).resolve().parents[3] / "shared" / "sitl"
SITL = os.environ.get("ARDUPILOT_SITL", "") or str(SHIPPED / "arducopter")
pytestmark = pytest.mark.skipif(
    not (shutil.which(SITL) or os.path.isfile(SITL)),
    reason=f"no ArduCopter SITL binary: {SITL} is missing and ARDUPILOT_SITL is not set",
)

PARAMS = """\
FRAME_CLASS 1
PRX1_TYPE 2
AVOID_ENABLE 7
SERIAL1_PROTOCOL 2
SR0_EXTRA3 10
SR1_EXTRA1 10
SR1_POSITION 10
"""  # SR1_*: ATTITUDE and LOCAL_POSITION_NED to the service's port, for its vehicle state


def _wait_port(port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"SITL did not open TCP {port} within {timeout_s} s")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _connect(bus_cls, endpoint: str, service: subprocess.Popen, timeout_s: float):
    """A client session on the service's endpoint, retried until it listens (a hang guard)."""
    from service.bus import BusError

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return bus_cls(connect=[endpoint], mode="client")
        except BusError:
            if service.poll() is not None or time.monotonic() >= deadline:
                raise
            time.sleep(0.2)


def test_arducopter_reports_our_obstacle(tmp_path):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from service.bus import Bus

    defaults = tmp_path / "avoid.parm"
    defaults.write_text(PARAMS)
    sitl = subprocess.Popen([SITL, "--model", "quad", "--speedup", "1", "-I0",
                             "--defaults", str(defaults)], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    service = gcs = None
    try:
        _wait_port(5760, 60.0)
        gcs = mavutil.mavlink_connection("tcp:127.0.0.1:5760", source_system=255)
        assert gcs.wait_heartbeat(timeout=30) is not None
        # DISTANCE_SENSOR (id 132) at 10 Hz on the ground-station link
        gcs.mav.command_long_send(gcs.target_system, gcs.target_component,
                                  mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 132, 100_000,
                                  0, 0, 0, 0, 0)
        zport = _free_port()
        endpoint = f"tcp/127.0.0.1:{zport}"
        env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
        service = subprocess.Popen(
            [sys.executable, "-m", "avoid.cli", "run", "--source", "sim:aisle,seed=3,n_tx=2",
             "--mavlink", "tcp:127.0.0.1:5762", "--set", "mavlink.system_id=0",
             "--set", f"zenoh.listen={endpoint}"], env=env, stderr=subprocess.PIPE)
        bus = _connect(Bus, endpoint, service, 30.0)  # once the service listens
        with bus:
            maps = bus.subscribe("obstacles", size=8)
            deadline = time.monotonic() + 60.0
            ours = theirs = None
            while time.monotonic() < deadline:
                m = maps.poll()
                if m is not None:
                    d = np.asarray(m.distances_m)
                    forward = np.r_[d[-4:], d[:5]]  # sectors -20 .. +20 deg
                    finite = forward[np.isfinite(forward)]
                    ours = float(finite.min()) if finite.size else None
                msg = gcs.recv_match(type="DISTANCE_SENSOR", blocking=True, timeout=0.2)
                if msg is not None and msg.orientation == 0 and ours is not None:
                    theirs = msg.current_distance / 100.0
                    if abs(theirs - ours) <= 0.3:
                        break
            assert ours is not None, "the service published no forward obstacle"
            assert theirs is not None, "ArduPilot reported no forward proximity sector"
            assert math.isclose(theirs, ours, abs_tol=0.3), (theirs, ours)
    finally:
        if service is not None:
            service.send_signal(signal.SIGTERM)
            try:
                service.wait(15)
            except subprocess.TimeoutExpired:
                service.kill()
        if gcs is not None:
            gcs.close()
        sitl.terminate()
        try:
            sitl.wait(15)
        except subprocess.TimeoutExpired:
            sitl.kill()
