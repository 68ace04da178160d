"""A control sender for SITL flights without the radar service: a flat wall across the whole
hall, ``wall_north_m`` north of the EKF origin, reported as OBSTACLE_DISTANCE (72 bins x 5 deg,
body frame, 10 Hz) from the vehicle's own LOCAL_POSITION_NED and ATTITUDE, so ArduPilot's
stopping distance can be measured apart from the radar pipeline.

    python tests/sitl/wall.py --url tcp:127.0.0.1:5762 [--wall-north-m 9.5]

The array starts at -20 deg (bins centred on -20, -15, ..., 335 deg), on the first bin of
ArduPilot's front face (faces are 45 deg wide, centred on 0, 45, ... deg), so that no face is
split between the two ends of the array (libraries/AP_Proximity/AP_Proximity_MAV.cpp,
``handle_obstacle_distance_msg``).
"""

import argparse
import math
import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")  # OBSTACLE_DISTANCE's extension fields need MAVLink 2

from pymavlink import mavutil  # noqa: E402

if __package__:
    from . import fly
else:  # run as a script: python tests/sitl/wall.py
    import fly

MAV = mavutil.mavlink
BINS, INCREMENT_DEG, OFFSET_DEG = 72, 5.0, -20.0
MIN_CM, MAX_CM = 20, 2000
NO_OBSTACLE = MAX_CM + 1


def wall_distances(north_m: float, east_m: float, yaw_rad: float, wall_north_m: float) -> list[int]:
    """The 72 OBSTACLE_DISTANCE values [cm] of a wall along ``x = wall_north_m`` seen from
    (``north_m``, ``east_m``) heading ``yaw_rad``: the ray length to the wall where it is within
    range, ``max_distance + 1`` (no obstacle) elsewhere.

    >>> d = wall_distances(0.0, 0.0, 0.0, 9.5)
    >>> d[4], d[0], d[8], d[40]  # ahead, 20 deg left, 20 deg right, behind
    (950, 1011, 1011, 2001)
    """
    ahead_m = wall_north_m - north_m
    out = []
    for j in range(BINS):
        c = math.cos(yaw_rad + math.radians(OFFSET_DEG + j * INCREMENT_DEG))
        d_cm = round(100.0 * ahead_m / c) if c > 1e-3 and ahead_m > 0 else NO_OBSTACLE
        out.append(max(MIN_CM, d_cm) if d_cm < MAX_CM else NO_OBSTACLE)
    return out


class WallSender:
    """A thread that reports the wall at ``rate_hz`` over its own link to the autopilot
    (``url``, e.g. SITL's SERIAL1), as system ``system_id`` component 196
    (MAV_COMP_ID_OBSTACLE_AVOIDANCE), with a 1 Hz HEARTBEAT. It asks for LOCAL_POSITION_NED and
    ATTITUDE at 20 Hz on that link and sends nothing until both have arrived."""

    def __init__(
        self, url: str, wall_north_m: float = 9.5, rate_hz: float = 10.0, system_id: int = 1
    ):
        self.url, self.wall_north_m, self.period_s = url, wall_north_m, 1.0 / rate_hz
        self.system_id = system_id
        self.sent = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="wall-sender", daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 (kept for the test to report)
            self.error = exc

    def _loop(self) -> None:
        conn = mavutil.mavlink_connection(
            self.url,
            source_system=self.system_id,
            source_component=MAV.MAV_COMP_ID_OBSTACLE_AVOIDANCE,
        )
        conn.target_system, conn.target_component = self.system_id, 1
        try:
            position = yaw = None
            next_send = next_beat = next_ask = time.monotonic()
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= next_ask:  # (again every 5 s, in case a request was lost)
                    fly.request_streams(conn, 20.0)
                    next_ask = now + 5.0
                if now >= next_beat:
                    conn.mav.heartbeat_send(
                        MAV.MAV_TYPE_ONBOARD_CONTROLLER,
                        MAV.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        MAV.MAV_STATE_ACTIVE,
                    )
                    next_beat = now + 1.0
                if now >= next_send:
                    next_send = max(next_send + self.period_s, now)
                    if position is not None and yaw is not None:
                        self._send(conn, position, yaw)
                msg = conn.recv_match(
                    type=["LOCAL_POSITION_NED", "ATTITUDE"],
                    blocking=True,
                    timeout=max(0.0, min(next_send, next_beat) - now),
                )
                if msg is None or msg.get_srcComponent() != 1:
                    continue
                if msg.get_type() == "LOCAL_POSITION_NED":
                    position = (msg.x, msg.y)
                else:
                    yaw = msg.yaw
        finally:
            conn.close()

    def _send(self, conn, position, yaw) -> None:
        distances = wall_distances(position[0], position[1], yaw, self.wall_north_m)
        conn.mav.obstacle_distance_send(
            int(time.time() * 1e6),
            MAV.MAV_DISTANCE_SENSOR_RADAR,
            distances,
            int(INCREMENT_DEG),
            MIN_CM,
            MAX_CM,
            INCREMENT_DEG,
            OFFSET_DEG,
            MAV.MAV_FRAME_BODY_FRD,
        )
        self.sent += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="tcp:127.0.0.1:5762", help="a MAVLink port of the autopilot")
    ap.add_argument("--wall-north-m", type=float, default=9.5)
    ap.add_argument("--rate-hz", type=float, default=10.0)
    args = ap.parse_args()
    with WallSender(args.url, args.wall_north_m, args.rate_hz) as sender:
        try:
            while sender._thread.is_alive():
                time.sleep(1.0)
                print(f"sent {sender.sent} OBSTACLE_DISTANCE", flush=True)
        except KeyboardInterrupt:
            pass
    if sender.error is not None:
        raise sender.error


if __name__ == "__main__":
    main()
