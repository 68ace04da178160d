"""The radar going away: ArduPilot's proximity goes unhealthy within 0.6 s of our last
OBSTACLE_DISTANCE, and the service's STATUSTEXT reaches the ground station.

The simulated radar fails 8 s into the run (``sim:...,fail_after_s=8``: the source stays open
and sends nothing, as an unplugged radar); the service notices within ``stale_after_s``
(0.3 s), stops OBSTACLE_DISTANCE and says so.
"""

import time

from .conftest import arducopter, avoid_service, requires_sitl, service_tail
from .test_sectors import PARAMS, PROXIMITY_HEALTH, sent_obstacle_distance

pytestmark = requires_sitl

SYS_STATUS_ID = 1


def test_ardupilot_sees_the_radar_go_away_and_the_ground_station_is_told(tmp_path):
    with arducopter(tmp_path, PARAMS, ready=False) as sitl:
        sitl.request(SYS_STATUS_ID, 20.0)
        health = []  # (wall ns, healthy)
        with avoid_service(sitl, tmp_path, "sim:aisle,seed=3,fail_after_s=8",
                           "sectors.ground_margin_m=0", "log.foxglove=false") as service:
            deadline = time.monotonic() + 60.0  # hang guard
            lost_at = None
            while time.monotonic() < deadline:
                msg = sitl.gcs.recv_match(type="SYS_STATUS", blocking=True, timeout=0.5)
                if msg is None or not msg.onboard_control_sensors_present & PROXIMITY_HEALTH:
                    continue
                ok = bool(msg.onboard_control_sensors_health & PROXIMITY_HEALTH)
                health.append((time.time_ns(), ok))
                if lost_at is None and not ok and any(h for _, h in health):
                    lost_at = time.monotonic()
                if lost_at is not None and time.monotonic() - lost_at > 2.0:
                    break  # (STATUSTEXTs keep being read by the link's hook meanwhile)
        err = service_tail(service)
        texts = list(sitl.statustexts)
    sent = sent_obstacle_distance(tmp_path / "avoid-logs")
    assert sent, err
    last_sent = sent[-1][0]
    # Then ArduPilot's proximity was healthy while we sent, and unhealthy within 0.6 s after
    assert any(ok for t, ok in health if t < last_sent), health[:5]
    unhealthy = [t for t, ok in health if t > last_sent and not ok]
    assert unhealthy, (health[-10:], err)
    delay_s = (unhealthy[0] - last_sent) / 1e9
    print(f"proximity unhealthy {delay_s:.2f} s after our last OBSTACLE_DISTANCE")
    assert delay_s <= 0.6, delay_s
    # and the service's STATUSTEXT (component 196) reached the ground station
    ours = [t for t in texts if " 1/196 " in t and "stale" in t]
    assert ours, "\n".join(texts[-20:])
