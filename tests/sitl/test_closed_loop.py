"""Closed-loop flights on a real ArduCopter SITL: the copter flies GUIDED velocity north toward
the ``aisle`` scene's first shelf (9.5 m north of the start, radar_driver/sim/scenes.py); the
simulated radar rides on the vehicle position the autopilot reports (``sim:aisle,follow=1``).

With the service sending OBSTACLE_DISTANCE into SERIAL1, ArduPilot's simple avoidance
(PRX1_TYPE 2, AVOID_ENABLE 7, and the stand-off parameters of docs/INSTALL.md section 7:
AVOID_MARGIN 3, AVOID_BEHAVE 1) must keep the copter short of the shelf for 20 s of commanded
travel (40 m) or until it has come to rest; in the control flight
of the same SITL, after the copter has flown back home and the service has stopped (ArduPilot's
proximity health bit clears), the same command must fly it past. One SITL serves both flights:
its start-up (~40 s to an EKF position) is most of the cost of a flight.
"""

from . import fly
from .conftest import (AVOID_STANDOFF, MAV, PROXIMITY, arducopter, avoid_service, param_lines,
                       requires_sitl)

pytestmark = requires_sitl

FIRST_SHELF_M = fly.FIRST_SHELF_M
SPEED_M_S, SECONDS = 2.0, 8.0  # unhindered, 8 s at 2 m/s reach ~14 m, past the shelf
# with the service: up to 20 s (40 m of commanded travel), or until it has been at rest 2 s
SERVICE_SECONDS, SETTLE_S = 20.0, 2.0
LOITER_SECONDS = 8.0  # the stick held forward: unhindered, LOITER would pass the shelf
SEED = 1
# the stand-off parameters docs/INSTALL.md gives (with the defaults, AVOID_BEHAVE 0 = slide, the
# copter slides sideways between the four scatterers of a simulated shelf); no stream-rate
# parameters: the service asks for the vehicle state itself
PARAMS = PROXIMITY + param_lines(AVOID_STANDOFF)


def test_guided_north_stops_short_of_the_shelf_and_flies_past_without_service(tmp_path):
    with arducopter(tmp_path, PARAMS, ready=False) as sitl:
        tracks = {}

        def what_happened(leg: str) -> str:
            done = "; ".join(f"{name}: {t.summary()}" for name, t in tracks.items())
            return f"{leg}; flights so far: {done or 'none'}"

        with avoid_service(sitl, tmp_path, f"sim:aisle,follow=1,seed={SEED}"):
            sitl.wait_ready()  # its pre-arm checks include the service's proximity data
            try:
                fly.arm_and_take_off(sitl.gcs)
                # Given the service, When GUIDED flies north at 2 m/s
                tracks["with service"] = fly.fly_north(sitl.gcs, SPEED_M_S, SERVICE_SECONDS,
                                                       settle_s=SETTLE_S)
                fly.goto(sitl.gcs, 0.0, 0.0)  # (a position target: not limited by avoidance)
                # When LOITER pushes the pitch stick toward the shelves from home
                tracks["LOITER with service"] = fly.push_north(sitl.gcs, LOITER_SECONDS)
                fly.set_mode(sitl.gcs, "GUIDED")
                fly.goto(sitl.gcs, 0.0, 0.0)
            except fly.FlightError as exc:
                sitl.fail(what_happened(str(exc)))
        try:
            fly.wait_for(sitl.gcs, "SYS_STATUS", lambda m: not m.onboard_control_sensors_health
                         & MAV.MAV_SYS_STATUS_SENSOR_PROXIMITY, 10.0,
                         "ArduPilot's proximity unhealthy after the service stopped")
            # Given no service, When the same command flies it north again from home
            tracks["control"] = fly.fly_north(sitl.gcs, SPEED_M_S, SECONDS)
            fly.land(sitl.gcs)
        except fly.FlightError as exc:
            sitl.fail(what_happened(str(exc)))
        # Then it stopped short of the shelf with the service, and flew past without
        margin = FIRST_SHELF_M - tracks["with service"].north_max
        print(f"with the service: {tracks['with service'].summary()}, {margin:.2f} m short "
              f"of the shelf at {FIRST_SHELF_M} m; control: {tracks['control'].summary()}")
        assert margin > 0, sitl.report(what_happened(
            f"with the service the copter reached the shelf ({-margin:.2f} m past it)"))
        loiter = FIRST_SHELF_M - tracks["LOITER with service"].north_max
        print(f"LOITER with the service: {tracks['LOITER with service'].summary()}, "
              f"{loiter:.2f} m short")
        assert loiter > 0, sitl.report(what_happened(
            f"in LOITER with the service the copter reached the shelf ({-loiter:.2f} m past)"))
        assert tracks["control"].north_max > FIRST_SHELF_M, sitl.report(what_happened(
            "the control flight without the service did not pass the shelf: the flight "
            "itself is too short"))
