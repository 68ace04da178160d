"""Fly an ArduCopter north with pymavlink and report the largest north position reached.

The flights of the SITL tests (tests/sitl/test_closed_loop.py, test_stopping_distance.py), and
a script to fly one by hand toward the simulated shelves:

    # 1. ArduCopter SITL with MAVLink proximity and simple avoidance (PRX1_TYPE 2,
    #    AVOID_ENABLE 7, SERIAL1_PROTOCOL 2; tests/sitl/test_closed_loop.py PARAMS):
    arducopter --model + -I0 --serial0 tcp:0 --defaults copter.parm,avoid.parm
    # 2. The service, its simulated radar riding on the SITL vehicle, into SERIAL1:
    avoid run --source sim:aisle,follow=1 --mavlink tcp:127.0.0.1:5762 --set mavlink.system_id=0
    # 3. This script on SERIAL0 (the ground-station port):
    python tests/sitl/fly.py --url tcp:127.0.0.1:5760 --speed 2 --mode guided

It sets GUIDED, arms, takes off to 1.2 m (the aisle scene's flight height; MAV_CMD_NAV_TAKEOFF),
then either flies north with SET_POSITION_TARGET_LOCAL_NED velocity setpoints re-sent at 10 Hz,
its heading held north (``--mode guided``) or switches to LOITER and pushes the pitch stick forward with
RC_CHANNELS_OVERRIDE (``--mode loiter``), records LOCAL_POSITION_NED (asked for with
MAV_CMD_SET_MESSAGE_INTERVAL on its own link), lands (LAND) and waits for the disarm. The first
shelf of the ``aisle`` scene is 9.5 m north of the start (radar_driver/sim/scenes.py). Exit
status 0 when the copter stayed short of it.
"""

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil picks its wire protocol

from pymavlink import mavutil  # noqa: E402

MAV = mavutil.mavlink
FIRST_SHELF_M = 9.5  # radar_driver/sim/scenes.py aisle(): shelves at x = 9.5, 11, 12.5 m
ALTITUDE_M = 1.2  # the aisle scene's flight height
# SET_POSITION_TARGET_LOCAL_NED type_mask bits: 1|2|4 position, 8|16|32 velocity,
# 64|128|256 acceleration, 1024 yaw, 2048 yaw rate (a set bit = ignore the field)
_IGNORE_POS, _IGNORE_VEL, _IGNORE_ACC = 0b111, 0b111000, 0b111000000
VELOCITY_ONLY = _IGNORE_POS | _IGNORE_ACC | 1024 | 2048
VELOCITY_AND_YAW = _IGNORE_POS | _IGNORE_ACC | 2048
POSITION_AND_YAW = _IGNORE_VEL | _IGNORE_ACC | 2048
LOCAL_POSITION_NED, ATTITUDE = 32, 30  # message ids


class FlightError(RuntimeError):
    """The autopilot did not do what was asked within its deadline."""


@dataclass
class Track:
    """LOCAL_POSITION_NED samples of one leg: (seconds from its start, north, east, down, vn,
    ve); ``ended`` says why the leg ended before its time (``"stalled"``, ``"past"``)."""

    samples: list[tuple[float, float, float, float, float, float]] = field(default_factory=list)
    ended: str = ""

    @property
    def north_max(self) -> float:
        return max((s[1] for s in self.samples), default=-math.inf)

    @property
    def speed_max(self) -> float:
        return max((math.hypot(s[4], s[5]) for s in self.samples), default=0.0)

    def stalled(self, seconds: float, progress_m: float = 0.1) -> bool:
        """The largest north has grown by less than ``progress_m`` over the last ``seconds``
        (the copter stopped, or hovers, creeps or slides without getting closer)."""
        if not self.samples or self.samples[-1][0] - self.samples[0][0] <= seconds:
            return False
        t_end = self.samples[-1][0]
        before = max(s[1] for s in self.samples if s[0] < t_end - seconds)
        return self.north_max - before < progress_m

    def summary(self) -> str:
        if not self.samples:
            return "no LOCAL_POSITION_NED received"
        t_max = max(self.samples, key=lambda s: s[1])[0]
        last = self.samples[-1]
        fast = next((s[0] for s in self.samples if math.hypot(s[4], s[5]) >= 1.0), None)
        return (
            f"largest north {self.north_max:.2f} m at t={t_max:.1f} s, top speed "
            f"{self.speed_max:.2f} m/s"
            + (f" (1 m/s from t={fast:.1f} s)" if fast is not None else "")
            + f", {len(self.samples)} samples over {last[0]:.1f} s, "
            f"last n={last[1]:.2f} e={last[2]:.2f} m"
            + (f" (ended: {self.ended})" if self.ended else "")
        )


def _from_autopilot(conn, msg) -> bool:
    return msg.get_srcSystem() == conn.target_system and msg.get_srcComponent() == 1


def wait_for(conn, types, predicate, timeout_s: float, what: str):
    """The first autopilot message of ``types`` for which ``predicate`` holds; FlightError
    naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=types, blocking=True, timeout=0.2)
        if msg is not None and _from_autopilot(conn, msg) and predicate(msg):
            return msg
    raise FlightError(f"{what}: not within {timeout_s:.0f} s")


def ask_until(conn, send, types, predicate, timeout_s: float, what: str, every_s: float = 1.0):
    """Call ``send()`` again every ``every_s`` until an autopilot message of ``types``
    satisfies ``predicate``; FlightError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        send()
        try:
            return wait_for(conn, types, predicate, min(every_s, timeout_s), what)
        except FlightError:
            if time.monotonic() >= deadline:
                raise FlightError(f"{what}: not within {timeout_s:.0f} s") from None


def wait_autopilot(conn, timeout_s: float = 30.0) -> None:
    """Wait for the autopilot's HEARTBEAT (component 1) and make it the link's target."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if msg is not None and msg.get_srcComponent() == 1:
            conn.target_system, conn.target_component = msg.get_srcSystem(), 1
            return
    raise FlightError(f"no autopilot HEARTBEAT within {timeout_s:.0f} s")


def connect(url: str, timeout_s: float = 30.0):
    """A ground-station link (source system 255) to the autopilot at ``url``."""
    conn = mavutil.mavlink_connection(url, source_system=255)
    wait_autopilot(conn, timeout_s)
    return conn


def command(conn, cmd: int, *params: float) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, 0, *p)


def set_param(conn, name: str, value: float, timeout_s: float = 5.0) -> None:
    """PARAM_SET until the autopilot's PARAM_VALUE echoes the value."""
    ask_until(
        conn,
        lambda: conn.mav.param_set_send(
            conn.target_system,
            conn.target_component,
            name.encode(),
            value,
            MAV.MAV_PARAM_TYPE_REAL32,
        ),
        "PARAM_VALUE",
        lambda m: m.param_id == name and math.isclose(m.param_value, value, abs_tol=1e-4),
        timeout_s,
        f"{name} = {value}",
    )


def request_message(conn, msg_id: int, rate_hz: float) -> None:
    """Ask the autopilot for message ``msg_id`` at ``rate_hz`` on this link
    (MAV_CMD_SET_MESSAGE_INTERVAL)."""
    command(conn, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, round(1e6 / rate_hz))


def request_streams(conn, rate_hz: float = 10.0) -> None:
    """LOCAL_POSITION_NED and ATTITUDE at ``rate_hz`` on this link."""
    for msg_id in (LOCAL_POSITION_NED, ATTITUDE):
        request_message(conn, msg_id, rate_hz)


def set_mode(conn, name: str, timeout_s: float = 30.0) -> None:
    """Switch to flight mode ``name`` (GUIDED, LOITER, LAND, ...), asking again every second
    until the HEARTBEAT shows it (a GPS mode is refused until the EKF has a position)."""
    mode = conn.mode_mapping()[name]
    ask_until(
        conn,
        lambda: command(conn, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode),
        "HEARTBEAT",
        lambda m: m.custom_mode == mode,
        timeout_s,
        f"mode {name}",
    )


def _armed(msg) -> bool:
    return bool(msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)


def arm(conn, timeout_s: float = 60.0) -> None:
    """Arm, asking again every 2 s until the HEARTBEAT says armed (pre-arm checks can still be
    settling)."""
    ask_until(
        conn,
        lambda: command(conn, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1),
        "HEARTBEAT",
        _armed,
        timeout_s,
        "arm",
        every_s=2.0,
    )


def disarm(conn, force: bool = False) -> None:
    command(conn, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)


def takeoff(conn, altitude_m: float = ALTITUDE_M, timeout_s: float = 30.0) -> float:
    """MAV_CMD_NAV_TAKEOFF (in GUIDED, armed); wait until within 0.1 m of ``altitude_m`` and
    no longer climbing; returns the height reached."""
    command(conn, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, altitude_m)
    msg = wait_for(
        conn,
        "LOCAL_POSITION_NED",
        lambda m: -m.z >= altitude_m - 0.1 and abs(m.vz) < 0.1,
        timeout_s,
        f"take-off to {altitude_m} m",
    )
    return -msg.z


def _fly(
    conn,
    seconds: float,
    rate_hz: float,
    send,
    stall_s: float | None = None,
    past_m: float | None = None,
) -> Track:
    """Call ``send()`` at ``rate_hz`` for ``seconds`` while recording LOCAL_POSITION_NED; end
    early once the copter has got no closer north for ``stall_s`` (`Track.stalled`) or is more
    than ``past_m`` north: the outcome of the leg is known then."""
    track = Track()
    t0 = time.monotonic()
    period = 1.0 / rate_hz
    next_send = t0
    while (now := time.monotonic()) < t0 + seconds:
        if now >= next_send:
            send()
            next_send += period
        msg = conn.recv_match(
            type="LOCAL_POSITION_NED", blocking=True, timeout=max(0.0, next_send - time.monotonic())
        )
        if msg is None or not _from_autopilot(conn, msg):
            continue
        t = time.monotonic() - t0
        track.samples.append((t, msg.x, msg.y, msg.z, msg.vx, msg.vy))
        if stall_s is not None and track.stalled(stall_s):
            track.ended = "stalled"
            break
        if past_m is not None and msg.x > past_m:
            track.ended = "past"
            break
    return track


def fly_velocity(
    conn,
    north_m_s: float,
    east_m_s: float,
    seconds: float,
    rate_hz: float = 10.0,
    yaw_deg: float | None = 0.0,
    **until,
) -> Track:
    """GUIDED: SET_POSITION_TARGET_LOCAL_NED velocity setpoints re-sent at ``rate_hz`` for
    ``seconds`` (``until``: `_fly`'s ``stall_s``, ``past_m``), with the heading held at
    ``yaw_deg`` (None: yaw left to ArduPilot).

    The heading is held because the radar looks ahead only (+-60 deg): with the yaw left to it,
    ArduPilot turns the nose toward the velocity it flies (WP_YAW_BEHAVIOR), and once
    avoidance has made it back away or slide, that velocity, and the radar, point away from
    the obstacle it is still being commanded toward (seen: 118 deg off north while commanded
    north, then into the shelf).
    """
    mask = VELOCITY_ONLY if yaw_deg is None else VELOCITY_AND_YAW
    yaw_rad = 0.0 if yaw_deg is None else math.radians(yaw_deg)

    def send():
        conn.mav.set_position_target_local_ned_send(
            0,
            conn.target_system,
            conn.target_component,
            MAV.MAV_FRAME_LOCAL_NED,
            mask,
            0,
            0,
            0,
            north_m_s,
            east_m_s,
            0,
            0,
            0,
            0,
            yaw_rad,
            0,
        )

    return _fly(conn, seconds, rate_hz, send, **until)


def fly_north(conn, speed_m_s: float, seconds: float, rate_hz: float = 10.0, **until) -> Track:
    """GUIDED velocity north at ``speed_m_s``, heading north, for ``seconds`` (``until``: end
    early, `_fly`); then a zero velocity target."""
    track = fly_velocity(conn, speed_m_s, 0.0, seconds, rate_hz=rate_hz, **until)
    fly_velocity(conn, 0.0, 0.0, 0.3, rate_hz=rate_hz)
    return track


def goto(
    conn,
    north_m: float,
    east_m: float,
    altitude_m: float = ALTITUDE_M,
    timeout_s: float = 30.0,
    yaw_deg: float = 0.0,
) -> None:
    """GUIDED position target (local NED, fixed yaw); wait until within 0.3 m and slow."""
    conn.mav.set_position_target_local_ned_send(
        0,
        conn.target_system,
        conn.target_component,
        MAV.MAV_FRAME_LOCAL_NED,
        POSITION_AND_YAW,
        north_m,
        east_m,
        -altitude_m,
        0,
        0,
        0,
        0,
        0,
        0,
        math.radians(yaw_deg),
        0,
    )
    wait_for(
        conn,
        "LOCAL_POSITION_NED",
        lambda m: math.hypot(m.x - north_m, m.y - east_m) < 0.3 and math.hypot(m.vx, m.vy) < 0.2,
        timeout_s,
        f"go to n={north_m} e={east_m}",
    )


def rc_override(
    conn, pitch: int = 1500, throttle: int = 1500, roll: int = 1500, yaw: int = 1500
) -> None:
    """RC_CHANNELS_OVERRIDE of channels 1-4 (roll, pitch, throttle, yaw; 0 releases them)."""
    conn.mav.rc_channels_override_send(
        conn.target_system, conn.target_component, roll, pitch, throttle, yaw, 0, 0, 0, 0
    )


def push_north(
    conn, seconds: float, pitch_pwm: int = 1300, rate_hz: float = 10.0, **until
) -> Track:
    """LOITER: switch to it (sticks centred, so it holds height) and push the pitch stick
    forward (channel 2 low = forward) for ``seconds`` (``until``: end early, `_fly`); then
    centre the sticks."""
    _fly(conn, 0.5, rate_hz, lambda: rc_override(conn))  # centred sticks before the switch
    set_mode(conn, "LOITER")
    track = _fly(conn, seconds, rate_hz, lambda: rc_override(conn, pitch=pitch_pwm), **until)
    _fly(conn, 1.0, rate_hz, lambda: rc_override(conn))
    return track


def land(conn, timeout_s: float = 60.0) -> bool:
    """LAND (overrides released) and wait for the auto-disarm; force a disarm after
    ``timeout_s`` and return False."""
    rc_override(conn, 0, 0, 0, 0)
    set_mode(conn, "LAND")
    try:
        wait_for(conn, "HEARTBEAT", lambda m: not _armed(m), timeout_s, "disarm after LAND")
        return True
    except FlightError:
        disarm(conn, force=True)
        return False


def arm_and_take_off(conn, altitude_m: float = ALTITUDE_M, timeout_s: float = 90.0) -> float:
    """Streams, GUIDED, arm and take off; returns the height reached."""
    request_streams(conn)
    set_mode(conn, "GUIDED", timeout_s)
    arm(conn, timeout_s)
    return takeoff(conn, altitude_m)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="tcp:127.0.0.1:5760", help="the autopilot's GCS link")
    ap.add_argument("--mode", choices=("guided", "loiter"), default="guided")
    ap.add_argument("--speed", type=float, default=2.0, help="GUIDED speed north [m/s]")
    ap.add_argument("--seconds", type=float, default=8.0, help="how long to fly north [s]")
    ap.add_argument("--pitch-pwm", type=int, default=1300, help="LOITER pitch stick [us]")
    ap.add_argument("--altitude-m", type=float, default=ALTITUDE_M, help="flight height [m]")
    args = ap.parse_args()
    conn = connect(args.url)
    conn.message_hooks.append(
        lambda _c, m: m.get_type() == "STATUSTEXT" and print(f"STATUSTEXT: {m.text}")
    )
    arm_and_take_off(conn, args.altitude_m)
    if args.mode == "guided":
        track = fly_north(conn, args.speed, args.seconds)
    else:
        track = push_north(conn, args.seconds, args.pitch_pwm)
    land(conn)
    approach = FIRST_SHELF_M - track.north_max
    print(
        f"{track.summary()}; closest approach to the first shelf {approach:.2f} m"
        + (" (flew through it)" if approach < 0 else "")
    )
    return 0 if approach > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
