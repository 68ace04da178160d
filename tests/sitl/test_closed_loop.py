"""Closed-loop flights on a real ArduCopter SITL: the copter flies north toward the ``aisle``
scene's first shelf (9.5 m north of the start, past benches and chairs at random places;
radar_driver/sim/scenes.py), the simulated radar riding on the vehicle position and attitude
the autopilot reports (``sim:aisle,follow=1``).

For each of 3 seeds (3 furniture layouts, 3 noise streams), with the service sending
OBSTACLE_DISTANCE into SERIAL1 and ArduPilot's simple avoidance on (PRX1_TYPE 2, AVOID_ENABLE 7):

- with ArduPilot's defaults (slide, back away at 0.75 m/s), GUIDED velocity north at 2 m/s
  stops at least as far short of the shelf as the hand-written control sender's wall
  (tests/sitl/wall.py, flown last with the same defaults) stops the copter short of it;
- with the stand-off parameters of docs/INSTALL.md section 7 (AVOID_MARGIN 3, AVOID_BEHAVE 1,
  AVOID_BACKUP_SPD 0), GUIDED velocity north (1, 2, 3 m/s: one speed a seed) and LOITER with
  the pitch stick held forward stop at least 1 m short of the shelf;
- no flight comes within 0.5 m of any obstacle of the scene (the scene's own positions: the
  truth, not what the radar saw), benches passed on the way included.

A leg lasts up to 20 s of commanded travel and ends once the copter has got no closer for 2 s
(it has stopped: held longer, a sliding copter goes round the furniture, docs/INSTALL.md) or
is past the shelf; the heading is held north (`fly.fly_velocity`: a forward radar must look
where it flies). Then the radar goes away in flight (the last service's source stops sending,
``fail_after_s``): ArduPilot's proximity goes unhealthy within 0.6 s of the last
OBSTACLE_DISTANCE, the service's STATUSTEXT reaches the ground station, and the same GUIDED
command flies the copter past the shelf (ArduPilot fails open, docs/INSTALL.md): the control
flight. One SITL serves every flight: its start-up is most of the cost of one.
"""

import math
import time

import numpy as np

from radar_driver.sim.scenes import make_scene

from . import fly
from .conftest import AVOID_STANDOFF, MAV, PROXIMITY, arducopter, avoid_service, requires_sitl
from .test_sectors import sent_obstacle_distance
from .wall import WallSender

pytestmark = requires_sitl

FIRST_SHELF_M = fly.FIRST_SHELF_M
#: (seed, GUIDED speed [m/s]) of the flights with the documented parameters
SEEDS_AND_SPEEDS = ((1, 1.0), (2, 2.0), (3, 3.0))
DEFAULTS_SPEED_M_S = 2.0
ARDUPILOT_DEFAULTS = {"AVOID_MARGIN": 2.0, "AVOID_BEHAVE": 0, "AVOID_BACKUP_SPD": 0.75}
SERVICE_SECONDS = 20.0  # a GUIDED leg at most
LOITER_SECONDS = 8.0  # the stick held forward: unhindered, LOITER passes the shelf
CONTROL_SECONDS = 12.0  # unhindered, 6 s at 2 m/s reach the shelf (the leg ends past it)
#: a leg ends once the copter has got no closer for 2 s, or is 0.5 m past the shelf
UNTIL = {"stall_s": 2.0, "past_m": FIRST_SHELF_M + 0.5}
SHORT_M = 1.0  # short of the shelf with the documented parameters
CONTACT_M = 0.5  # never this close to an obstacle (a small quad's radius and some)
LOST_AFTER_S = 4.0  # the radar of the last service fails this long into its run
LOST_GUARD_S = 30.0  # hang guard of the wait for the loss (expected: ~5 s)
SYS_STATUS_ID = 1


def proximity_health(sitl, guard_s: float) -> list[tuple[int, bool]]:
    """(wall ns, healthy) of ArduPilot's proximity from every SYS_STATUS, until it has been
    unhealthy 1 s after having been healthy (the radar lost); ``guard_s`` is a hang guard."""
    health: list[tuple[int, bool]] = []
    deadline = time.monotonic() + guard_s
    lost_at = None
    while time.monotonic() < deadline:
        msg = sitl.gcs.recv_match(type="SYS_STATUS", blocking=True, timeout=0.5)
        if msg is None or msg.get_srcComponent() != 1:
            continue
        ok = bool(msg.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_SENSOR_PROXIMITY)
        health.append((time.time_ns(), ok))
        if ok:
            lost_at = None  # (healthy again: a flicker, not the loss)
        elif lost_at is None and any(h for _, h in health):
            lost_at = time.monotonic()
        elif lost_at is not None and time.monotonic() - lost_at > 1.0:
            break
    return health


def clearance_m(track: fly.Track, seed: int) -> float:
    """The smallest 3-D distance from the copter (LOCAL_POSITION_NED; home is the scene's start
    pose, `radar_driver.source` ``follow=1``) to any labelled obstacle scatterer of the
    ``aisle`` scene of ``seed`` over ``track``."""
    scene = make_scene("aisle", seed)
    scat = scene.scatterers(0.0)
    obstacles = scat.position_m[scat.target]
    x0, y0, _ = scene.radar_pose(0.0).position_m
    pos = np.array([(x0 + s[1], y0 + s[2], s[3]) for s in track.samples])
    if not len(pos):
        return math.inf
    return float(np.linalg.norm(pos[:, None, :] - obstacles[None], axis=2).min())


def test_the_copter_stops_short_of_the_shelves_over_three_seeds_and_flies_past_without(tmp_path):
    with arducopter(tmp_path, PROXIMITY, ready=False) as sitl:
        rows: list[tuple[str, int, fly.Track]] = []  # (leg, seed, track)
        rates: list[str] = []  # the service's own summary: frames and frames/s of its radar

        def summary() -> str:
            return (
                "\n".join(
                    f"  {leg:<34} {FIRST_SHELF_M - t.north_max:6.2f} m short, clearance "
                    f"{clearance_m(t, seed) if seed else math.nan:5.2f} m; {t.summary()}"
                    for leg, seed, t in rows
                )
                or "  none"
            )

        def fail(what: str) -> None:
            sitl.fail(f"{what}; flights so far:\n{summary()}")

        def fly_leg(leg: str, seed: int, flight) -> fly.Track:
            try:
                track = flight()
                fly.set_mode(sitl.gcs, "GUIDED")
                fly.goto(sitl.gcs, 0.0, 0.0)  # (a position target: not limited by avoidance)
            except fly.FlightError as exc:
                fail(f"{leg}, seed {seed}: {exc}")
            rows.append((leg, seed, track))
            return track

        for i, (seed, speed) in enumerate(SEEDS_AND_SPEEDS):
            with avoid_service(
                sitl, tmp_path / f"seed{seed}", f"sim:aisle,follow=1,seed={seed}"
            ) as service:
                if i == 0:
                    sitl.wait_ready()  # its pre-arm checks include the service's proximity data
                    try:
                        fly.arm_and_take_off(sitl.gcs)
                    except fly.FlightError as exc:
                        fail(str(exc))
                # Given ArduPilot's defaults, When GUIDED flies north at 2 m/s
                for name, value in ARDUPILOT_DEFAULTS.items():
                    fly.set_param(sitl.gcs, name, value)
                fly_leg(
                    "GUIDED 2 m/s, defaults",
                    seed,
                    lambda: fly.fly_north(sitl.gcs, DEFAULTS_SPEED_M_S, SERVICE_SECONDS, **UNTIL),
                )
                # Given the documented stand-off, When GUIDED and then LOITER fly north
                for name, value in AVOID_STANDOFF.items():
                    fly.set_param(sitl.gcs, name, value)
                fly_leg(
                    f"GUIDED {speed:g} m/s, documented",
                    seed,
                    lambda speed=speed: fly.fly_north(sitl.gcs, speed, SERVICE_SECONDS, **UNTIL),
                )
                fly_leg(
                    "LOITER, documented",
                    seed,
                    lambda: fly.push_north(sitl.gcs, LOITER_SECONDS, **UNTIL),
                )
            done = [
                line
                for line in service.stderr_path.read_text().splitlines()
                if line.startswith("done:")
            ]
            rates.append(f"seed {seed}: {done[-1] if done else 'no summary line'}")
        # Given the radar lost in flight: a service whose source stops sending 4 s into its run
        # (fail_after_s, an unplugged radar: the service stays up), the copter hovering at home
        sitl.request(SYS_STATUS_ID, 20.0)
        try:  # (the last service's data gone first, so that healthy means the new one's)
            fly.wait_for(
                sitl.gcs,
                "SYS_STATUS",
                lambda m: (
                    not m.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_SENSOR_PROXIMITY
                ),
                10.0,
                "ArduPilot's proximity unhealthy after the last service stopped",
            )
        except fly.FlightError as exc:
            fail(str(exc))
        lost_dir = tmp_path / "radar-lost"
        with avoid_service(
            sitl, lost_dir, f"sim:aisle,follow=1,seed=1,fail_after_s={LOST_AFTER_S}"
        ):
            health = proximity_health(sitl, LOST_GUARD_S)
            # When the same command flies it north with the radar lost
            control = fly_leg(
                "GUIDED 2 m/s, radar lost",
                0,
                lambda: fly.fly_north(
                    sitl.gcs, DEFAULTS_SPEED_M_S, CONTROL_SECONDS, past_m=UNTIL["past_m"]
                ),
            )
        sitl.request(SYS_STATUS_ID, 2.0)
        # Given the hand-written wall sender and the defaults, When GUIDED flies north at 2 m/s
        for name, value in ARDUPILOT_DEFAULTS.items():
            fly.set_param(sitl.gcs, name, value)
        with WallSender(sitl.serial1_url, FIRST_SHELF_M) as wall:
            sitl.notes.append(lambda: f"wall sender: {wall.sent} sent, error {wall.error!r}")
            fly.wait_for(
                sitl.gcs,
                "SYS_STATUS",
                lambda m: m.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_SENSOR_PROXIMITY,
                10.0,
                "the wall's proximity",
            )
            wall_track = fly_leg(
                "GUIDED 2 m/s, defaults, wall sender",
                0,
                lambda: fly.fly_north(sitl.gcs, DEFAULTS_SPEED_M_S, SERVICE_SECONDS, **UNTIL),
            )
        fly.land(sitl.gcs)
        print(f"stopped short of the first shelf at {FIRST_SHELF_M} m:\n{summary()}")
        print(
            "the service's simulated radar (follow=1, nominal 30 frames/s):\n  "
            + "\n  ".join(rates)
        )

        # Then ArduPilot's proximity, healthy while the service sent, went unhealthy within
        # 0.6 s of its last OBSTACLE_DISTANCE, and the service's STATUSTEXT reached the GCS
        sent = sent_obstacle_distance(lost_dir / "avoid-logs")
        if not sent:
            fail("the service with the radar lost sent no OBSTACLE_DISTANCE before the loss")
        last_sent_ns = sent[-1][0]
        unhealthy = [t for t, ok in health if t > last_sent_ns and not ok]
        if not (any(ok for t, ok in health if t < last_sent_ns) and unhealthy):
            fail(f"ArduPilot's proximity health around the radar loss: {health[-10:]}")
        delay_s = (unhealthy[0] - last_sent_ns) / 1e9
        print(
            f"radar lost in flight: proximity unhealthy {delay_s:.2f} s after the last "
            "OBSTACLE_DISTANCE"
        )
        if not delay_s <= 0.6:
            fail(
                f"ArduPilot's proximity went unhealthy {delay_s:.2f} s after the last "
                "OBSTACLE_DISTANCE (<= 0.6 s wanted)"
            )
        if not [t for t in sitl.statustexts if " 1/196 " in t and "stale" in t]:
            fail(
                "the service's 'radar stale' STATUSTEXT (component 196) did not reach the "
                "ground station"
            )
        # And without radar data the copter flew past the shelf: ArduPilot fails open, as
        # docs/INSTALL.md says
        if not control.north_max > FIRST_SHELF_M:
            fail(
                "the control flight with the radar lost did not pass the shelf: the flight "
                "itself is too short"
            )
        # And the control sender's wall stopped it, by less than AVOID_MARGIN (2 m): the lag of
        # the PRX_FILT low-pass (docs/INSTALL.md section 7)
        wall_short = FIRST_SHELF_M - wall_track.north_max
        if not 0.0 < wall_short < ARDUPILOT_DEFAULTS["AVOID_MARGIN"]:
            fail(
                f"the wall sender's flight with the defaults stopped {wall_short:.2f} m short "
                f"of its wall, not within (0, {ARDUPILOT_DEFAULTS['AVOID_MARGIN']:g}) m"
            )
        for leg, seed, track in rows:
            if not seed:
                continue
            short, clear = FIRST_SHELF_M - track.north_max, clearance_m(track, seed)
            # And never in contact with an obstacle
            if not clear >= CONTACT_M:
                fail(
                    f"{leg}, seed {seed}: came within {clear:.2f} m of an obstacle "
                    f"(>= {CONTACT_M:g} m wanted)"
                )
            # And with the defaults never closer to the shelf than the control to its wall
            if leg.endswith("defaults") and not short >= wall_short:
                fail(
                    f"{leg}, seed {seed}: {short:.2f} m short of the shelf, closer than the "
                    f"wall sender's {wall_short:.2f} m with the same defaults"
                )
            # And with the documented parameters at least 1 m short
            if leg.endswith("documented") and not short >= SHORT_M:
                fail(
                    f"{leg}, seed {seed}: {short:.2f} m short of the shelf (>= {SHORT_M:g} m "
                    "wanted)"
                )
