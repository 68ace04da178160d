"""Fly an ArduCopter SITL toward the simulated shelves with avoidance on; report the closest
approach. A script, not a test (pytest does not collect it).

    # 1. ArduCopter SITL with MAVLink proximity and simple avoidance (see test_sitl.py PARAMS):
    arducopter --model quad -I0 --defaults avoid.parm        # TCP 5760, 5762, 5763
    # 2. The service, its simulated radar riding on the SITL vehicle:
    avoid run --source sim:aisle,follow=1 --mavlink tcp:127.0.0.1:5762 --set mavlink.system_id=0
    # 3. This script (pip install 'radar-avoid[sitl]'):
    python tests/system/sitl_fly.py [--url tcpout://127.0.0.1:5763] [--target-m 15]

It arms, takes off to 1.2 m (the aisle scene's flight height), flies GUIDED toward a point
``--target-m`` north of home, through the shelves 9.5 m ahead of the start, and prints the
largest northward position reached and the closest approach to the first shelf. With the
service stopped the copter should fly through (the reference notes ArduPilot's simple
avoidance stops GUIDED flight about 2 m short of a wall fed at 10 Hz).

Not run in this workplace: no SITL binary can be had here (issue 4's closing note).
"""

import argparse
import asyncio
import math
import sys

FIRST_SHELF_M = 9.5  # radar_driver/sim/scenes.py aisle(): shelves at x = 9.5, 11, 12.5 m


async def fly(url: str, target_m: float, altitude_m: float, timeout_s: float) -> int:
    from mavsdk import System  # optional dependency: pip install 'radar-avoid[sitl]'

    drone = System()
    await drone.connect(system_address=url)
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            break
    home = None
    async for home in drone.telemetry.home():
        break
    await drone.action.set_takeoff_altitude(altitude_m)
    await drone.action.arm()
    await drone.action.takeoff()
    await asyncio.sleep(8.0)
    lat = home.latitude_deg + target_m / 111_320.0  # metres north -> degrees
    await drone.action.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + altitude_m,
                                     0.0)
    north_max, t0 = -math.inf, asyncio.get_event_loop().time()
    async for pv in drone.telemetry.position_velocity_ned():
        north_max = max(north_max, pv.position.north_m)
        speed = math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s)
        elapsed = asyncio.get_event_loop().time() - t0
        if elapsed > timeout_s or north_max >= target_m - 0.5 or (elapsed > 10 and speed < 0.05):
            break
    await drone.action.land()
    approach = FIRST_SHELF_M - north_max
    print(f"reached {north_max:.2f} m north; closest approach to the first shelf "
          f"{approach:.2f} m" + (" (flew through it)" if approach < 0 else ""))
    return 0 if approach > 0 else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="tcpout://127.0.0.1:5763", help="MAVSDK system address")
    ap.add_argument("--target-m", type=float, default=15.0, help="goal north of home [m]")
    ap.add_argument("--altitude-m", type=float, default=1.2, help="flight height [m]")
    ap.add_argument("--timeout-s", type=float, default=60.0, help="give up after [s]")
    args = ap.parse_args()
    return asyncio.run(fly(args.url, args.target_m, args.altitude_m, args.timeout_s))


if __name__ == "__main__":
    sys.exit(main())
