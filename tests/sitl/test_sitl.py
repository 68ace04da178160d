"""The service against a real ArduCopter SITL: ArduPilot must report our obstacle.

SITL (tests/sitl/conftest.py `arducopter`) runs with PRX1_TYPE=2 (MAVLink proximity) and
AVOID_ENABLE=7; ``avoid run`` sends from the simulator into SITL's SERIAL1 (as docs/MAVLINK.md
describes); the ground-station link asks SITL for DISTANCE_SENSOR, and the test checks that the
forward 45-degree proximity sector (orientation 0) reports the nearest obstacle of our own
forward sectors, as published on Zenoh, within 0.3 m.
"""

import math
import socket
import time

import numpy as np

from .conftest import PROXIMITY, arducopter, avoid_service, requires_sitl, service_tail

pytestmark = requires_sitl

PARAMS = PROXIMITY  # (the service asks for the vehicle state itself)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _connect(bus_cls, endpoint: str, service, timeout_s: float):
    """A client session on the service's endpoint, retried until it listens (a hang guard)."""
    from service.bus import BusError

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return bus_cls(connect=[endpoint], mode="client")
        except BusError:
            if service.poll() is not None or time.monotonic() >= deadline:
                raise
            time.sleep(0.2)  # the service is still starting: poll its endpoint


def test_arducopter_reports_our_obstacle(tmp_path):
    from service.bus import Bus

    with arducopter(tmp_path, PARAMS, ready=False) as sitl:
        sitl.request(132, 10.0)  # DISTANCE_SENSOR at 10 Hz on the ground-station link
        endpoint = f"tcp/127.0.0.1:{_free_port()}"
        with avoid_service(
            sitl, tmp_path, "sim:aisle,seed=3,n_tx=2", f"zenoh.listen={endpoint}"
        ) as service:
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
                    msg = sitl.gcs.recv_match(type="DISTANCE_SENSOR", blocking=True, timeout=0.2)
                    if msg is not None and msg.orientation == 0 and ours is not None:
                        theirs = msg.current_distance / 100.0
                        if abs(theirs - ours) <= 0.3:
                            break
                context = f"\n{service_tail(service)}\nSTATUSTEXTs:\n{sitl.texts()}"
                assert ours is not None, "the service published no forward obstacle" + context
                assert theirs is not None, (
                    "ArduPilot reported no forward proximity sector" + context
                )
                assert math.isclose(theirs, ours, abs_tol=0.3), (theirs, ours, context)
