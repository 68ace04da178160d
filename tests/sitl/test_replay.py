"""A recorded flight replayed into a real ArduCopter SITL, on the log's own clock.

``tests/data/aisle-flight-8s.mcap`` is 8 s of the service flying the simulated aisle, recorded
with ``avoid run --source sim:aisle,seed=5 --duration 8 --set log.foxglove=false`` (2.3 MB).
``avoid run --source mcap:LOG`` feeds its frames into SITL's SERIAL1 at the recorded rate;
the replay sends exactly the OBSTACLE_DISTANCE the log says were sent, and ArduPilot's 8
sectors agree with them (as in test_sectors.py).
"""

from pathlib import Path

import numpy as np

from .conftest import arducopter, avoid_service, requires_sitl, service_tail
from .test_sectors import DISTANCE_SENSOR_ID, PARAMS, agreement, collect, sent_obstacle_distance

pytestmark = requires_sitl

FIXTURE = Path(__file__).resolve().parents[1] / "data" / "aisle-flight-8s.mcap"


def obstacle_maps(paths) -> dict:
    """Map sample time [ns] -> the 72 distances of every ObstacleMap logged."""
    from replay.reader import open_logs

    out = {}
    for log in open_logs(paths):
        with log:
            for m in log.messages(log.topics_of("ObstacleMap")):
                om = m.decode()
                out[om.t_sample_ns] = np.asarray(om.distances_m)
    return out


def test_a_recorded_flight_replayed_into_ardupilot(tmp_path):
    from replay.replay import logged_obstacle_distance

    with arducopter(tmp_path, PARAMS, ready=False) as sitl:
        sitl.request(DISTANCE_SENSOR_ID, 10.0)
        # (mavlink.state_hz = 0: the recorded flight had no autopilot, so the replay takes no
        # vehicle state from this one either, and its maps are the recorded ones)
        with avoid_service(
            sitl, tmp_path, f"mcap:{FIXTURE}", "mavlink.state_hz=0", "log.foxglove=false"
        ) as service:
            reports, _ = collect(sitl, 7.0, guard_s=40.0)
            service.wait(30)  # the log ends: the replay stops by itself
    assert service.returncode == 0, service_tail(service)
    # Then the replay made the recorded obstacle map of every frame, and sent the very
    # OBSTACLE_DISTANCE the log says was sent for each map both sent (the 15 Hz schedule
    # picks every other 30 Hz map, not always the same ones)
    logs = sorted((tmp_path / "avoid-logs").glob("*.mcap"))
    recorded, made = obstacle_maps([FIXTURE]), obstacle_maps(logs)
    assert len(made) >= 0.95 * len(recorded)
    assert all(np.array_equal(recorded[t], made[t], equal_nan=True) for t in made)
    logged, replayed = logged_obstacle_distance([FIXTURE]), logged_obstacle_distance(logs)
    both = set(logged) & set(replayed)
    assert len(both) >= 0.3 * len(logged), (len(both), len(logged))
    assert all(logged[t] == replayed[t] for t in both)
    # and ArduPilot's sectors over time agree with them, every face
    share, total, with_data = agreement(reports, sent_obstacle_distance(tmp_path / "avoid-logs"))
    print("replay, per-face agreement:", np.round(share, 3).tolist(), total.tolist())
    assert with_data and all(total[k] >= 40 for k in with_data), total
    assert all(total[k] == 0 or share[k] >= 0.95 for k in range(8)), share
