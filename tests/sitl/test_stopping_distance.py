"""How far short of an obstacle ArduPilot's simple avoidance stops with the parameters
docs/INSTALL.md gives for a 1 m stand-off (AVOID_MARGIN 3, AVOID_BEHAVE 1, AVOID_BACKUP_SPD 0),
without the radar service: the control sender (tests/sitl/wall.py) reports a wall 9.5 m north
of home at 10 Hz into SERIAL1, from the vehicle's own LOCAL_POSITION_NED.

A margin of 3 m covers the lag of the 0.25 Hz PRX_FILT low-pass at 2 m/s (about
speed / (2 pi PRX_FILT) = 1.3 m; docs/INSTALL.md section 7), so both GUIDED velocity at 2 m/s
and LOITER stop at least 1 m short. (With the defaults the same wall stops the copter short by
less than AVOID_MARGIN: the control leg of tests/sitl/test_closed_loop.py.)
"""

from . import fly
from .conftest import AVOID_STANDOFF, PROXIMITY, arducopter, param_lines, requires_sitl
from .wall import WallSender

pytestmark = requires_sitl

WALL_M = 9.5
PARAMS = PROXIMITY + param_lines(AVOID_STANDOFF)
UNTIL = {"stall_s": 2.0, "past_m": WALL_M + 0.5}  # the outcome of a leg is known then


def test_documented_params_keep_a_metre_from_the_wall_in_guided_and_loiter(tmp_path):
    with (
        arducopter(tmp_path, PARAMS, ready=False) as sitl,
        WallSender(sitl.serial1_url, WALL_M) as wall,
    ):
        sitl.notes.append(lambda: f"wall sender: {wall.sent} sent, error {wall.error!r}")
        sitl.wait_ready()  # its pre-arm checks include the wall's proximity data
        short = {}
        try:
            fly.arm_and_take_off(sitl.gcs)
            # Given the documented parameters, When GUIDED and then LOITER fly toward it
            short["GUIDED 2 m/s"] = WALL_M - fly.fly_north(sitl.gcs, 2.0, 8.0, **UNTIL).north_max
            fly.goto(sitl.gcs, 0.0, 0.0)
            short["LOITER"] = WALL_M - fly.push_north(sitl.gcs, 8.0, **UNTIL).north_max
            fly.land(sitl.gcs)
        except fly.FlightError as exc:
            sitl.fail(f"{exc}; stopped short so far: {short}")
        print("stopped short of the wall [m]:", ", ".join(f"{k} {v:.2f}" for k, v in short.items()))
        # Then by at least 1 m, in GUIDED and in LOITER
        assert short["GUIDED 2 m/s"] >= 1.0, sitl.report(f"stopped short by {short}")
        assert short["LOITER"] >= 1.0, sitl.report(f"stopped short by {short}")
