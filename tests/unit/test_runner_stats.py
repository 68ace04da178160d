"""The service's latency window: bounded memory, chronological order, percentiles."""

import numpy as np

from service.runner import LatencyWindow, RunStats


def test_window_keeps_the_latest_values_oldest_first():
    w = LatencyWindow(size=4)
    assert len(w) == 0 and np.asarray(w).size == 0
    for v in range(1, 4):
        w.append(v)
    assert np.asarray(w).tolist() == [1, 2, 3]
    for v in range(4, 11):
        w.append(v)
    assert len(w) == 4
    assert np.asarray(w).tolist() == [7, 8, 9, 10]
    w.clear()
    assert len(w) == 0


def test_status_percentiles_come_from_the_latest_frames():
    stats = RunStats()
    assert np.isnan(stats.latency_ms(99))
    for _ in range(20_000):
        stats.latency_ns.append(5_000_000)  # 5 ms, older than the last 10,000
    for _ in range(10_000):
        stats.latency_ns.append(1_000_000)
    assert stats.latency_ms(99) == 1.0


def test_summary_says_what_was_sent_the_autopilot_the_stale_time_and_the_log():
    # Given a run of 10 s: 200 frames of a 30 Hz source, 120 OBSTACLE_DISTANCE asked at
    # 15 Hz, the radar stale twice (1 s, then 1 s still open at the end)
    s = 1_000_000_000
    stats = RunStats(started_ns=0, frames=200, nominal_hz=30.0, rate_hz=15.0)
    stats.link = "udpout:127.0.0.1:14550"
    stats.note_stale(True, 2 * s)
    stats.note_stale(True, 2 * s + 5)  # (still the same period)
    stats.note_stale(False, 3 * s)
    stats.note_stale(True, 9 * s)
    stats.finish(10 * s)
    stats.sent_by_type = {"OBSTACLE_DISTANCE": 120, "HEARTBEAT": 10, "STATUSTEXT": 4}
    stats.log_on, stats.log_paths = True, ["logs/a.mcap"]
    # When the summary is written, Then each line says one of them
    done, sent, autopilot, stale, log = stats.summary()
    assert done.startswith("done: after 10.0 s, frames 200 (20.0/s delivered")
    assert "nominal rate 30.0/s" in done
    assert sent == (
        "sent to udpout:127.0.0.1:14550: OBSTACLE_DISTANCE 120 (15.0 Hz over the 8.0 s the "
        "radar was fresh; asked 15 Hz); HEARTBEAT 10, STATUSTEXT 4"
    )
    assert autopilot == "autopilot: no autopilot heartbeat seen"
    assert stale == "radar stale: 2 periods, 2.0 s in all"
    assert log == "log: logs/a.mcap"
    # and an autopilot seen, a radar never stale, no log
    stats = RunStats(started_ns=0, autopilot=(1, 1, "MAV_TYPE_QUADROTOR"))
    stats.finish(s)
    assert stats.summary()[2:] == [
        "autopilot: sysid 1, compid 1, MAV_TYPE_QUADROTOR",
        "radar stale: never",
        "log: off",
    ]


def test_the_autopilot_seen_is_named_by_its_mav_type():
    from mavlink.bridge import LinkStatus
    from service.runner import _autopilot_seen

    assert _autopilot_seen(LinkStatus("udpin:127.0.0.1:14550")) is None
    status = LinkStatus("udpin:127.0.0.1:14550", autopilot_sysid=7, autopilot_compid=1)
    status.autopilot_type = 2
    assert _autopilot_seen(status) == (7, 1, "MAV_TYPE_QUADROTOR")
