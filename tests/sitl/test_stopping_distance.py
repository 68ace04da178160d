"""How far short of an obstacle ArduPilot's simple avoidance stops, without the radar service:
the control sender (tests/sitl/wall.py) reports a wall 9.5 m north of home at 10 Hz into
SERIAL1, from the vehicle's own LOCAL_POSITION_NED.

With the defaults (AVOID_MARGIN 2, PRX_FILT 0.25 Hz) a GUIDED approach at 2 m/s stops short
by less than AVOID_MARGIN: simple avoidance brakes on the low-pass filtered face distance,
which lags the true one by about speed / (2 pi PRX_FILT) (docs/INSTALL.md, section 7). With
the parameters docs/INSTALL.md gives for a 1 m stand-off (AVOID_MARGIN 3, AVOID_BEHAVE 1), set
in flight with PARAM_SET, both GUIDED velocity and LOITER stop at least 1 m short.
"""

from . import fly
from .conftest import AVOID_STANDOFF, PROXIMITY, arducopter, requires_sitl
from .wall import WallSender

pytestmark = requires_sitl

WALL_M = 9.5
PARAMS = PROXIMITY


def test_default_margin_is_eaten_by_the_filter_lag_and_documented_params_keep_a_metre(
        tmp_path):
    with arducopter(tmp_path, PARAMS, ready=False) as sitl, \
            WallSender(sitl.serial1_url, WALL_M) as wall:
        sitl.notes.append(lambda: f"wall sender: {wall.sent} sent, error {wall.error!r}")
        sitl.wait_ready()  # its pre-arm checks include the wall's proximity data
        short = {}
        try:
            fly.arm_and_take_off(sitl.gcs)
            # Given the defaults, When GUIDED flies north at 2 m/s toward the wall
            short["defaults"] = WALL_M - fly.fly_north(sitl.gcs, 2.0, 8.0).north_max
            fly.goto(sitl.gcs, 0.0, 0.0)
            # Given the documented parameters, When GUIDED and then LOITER fly toward it
            for name, value in AVOID_STANDOFF.items():
                fly.set_param(sitl.gcs, name, value)
            short["documented, GUIDED"] = WALL_M - fly.fly_north(sitl.gcs, 2.0, 8.0).north_max
            fly.goto(sitl.gcs, 0.0, 0.0)
            short["documented, LOITER"] = WALL_M - fly.push_north(sitl.gcs, 8.0).north_max
            fly.land(sitl.gcs)
        except fly.FlightError as exc:
            sitl.fail(f"{exc}; stopped short so far: {short}")
        print("stopped short of the wall [m]:",
              ", ".join(f"{k} {v:.2f}" for k, v in short.items()))
        # Then with the defaults it stopped, but by less than AVOID_MARGIN (2 m)
        assert 0.0 < short["defaults"] < 2.0, sitl.report(f"stopped short by {short}")
        # And with the documented parameters by at least 1 m, in GUIDED and in LOITER
        assert short["documented, GUIDED"] >= 1.0, sitl.report(f"stopped short by {short}")
        assert short["documented, LOITER"] >= 1.0, sitl.report(f"stopped short by {short}")
