"""ArduPilot reports what we send, in every one of its 8 proximity sectors.

First our Bridge (the service's encoder and schedule) sends maps with an obstacle in every
sector for 10 s, then the service runs the simulator into the same SITL's SERIAL1 for 20 s;
the ground station asks for DISTANCE_SENSOR (ArduPilot's 8 faces, orientations 0-7) and
SYS_STATUS. Each report is compared with what was sent just before (for the service, what its
log's MavlinkTx channel says): the minimum of the face's bins (within 15 % or 15 cm). An array whose first bin
does not start a face loses the obstacles ahead-right (docs/MAVLINK.md).
"""

import time

import numpy as np

from .conftest import PROXIMITY, arducopter, avoid_service, requires_sitl, service_tail

pytestmark = requires_sitl

PARAMS = PROXIMITY
PROXIMITY_HEALTH = 0x4000000  # MAV_SYS_STATUS_SENSOR_PROXIMITY
DISTANCE_SENSOR_ID, SYS_STATUS_ID = 132, 1
WINDOW_S = 20.0


def face_minima_cm(fields) -> list:
    """The minimum valid distance [cm] of each of ArduPilot's 8 faces in one OBSTACLE_DISTANCE
    (None: nothing in that face)."""
    out = [None] * 8
    for j, cm in enumerate(fields["distances"]):
        if cm in (0, 65535) or not fields["min_distance"] <= cm <= fields["max_distance"]:
            continue
        yaw = (fields["angle_offset"] + j * fields["increment_f"]) % 360.0
        face = int(((yaw + 22.5) % 360.0) // 45.0)
        out[face] = cm if out[face] is None else min(out[face], cm)
    return out


def sent_obstacle_distance(log_dir):
    """(log time [ns], fields) of every OBSTACLE_DISTANCE the service's log says it sent."""
    from avoid import wire
    from mavlink.encode import decode_obstacle_distance_payload, packet_payload
    from replay.reader import open_logs

    out = []
    for log in open_logs([log_dir]):
        with log:
            for m in log.messages(["avoid/mavlink/tx"]):
                tx = wire.decode("MavlinkTx", m.payload)
                if tx.msg_name == "OBSTACLE_DISTANCE":
                    out.append(
                        (m.log_time_ns, decode_obstacle_distance_payload(packet_payload(tx.packet)))
                    )
    return out


def agrees(reported_cm: int, expected_cm: int) -> bool:
    return abs(reported_cm - expected_cm) <= max(0.15 * expected_cm, 15)


def collect(sitl, seconds: float, guard_s: float = 60.0, step=None):
    """DISTANCE_SENSOR reports (wall ns, face, cm, max cm) and SYS_STATUS proximity health
    (wall ns, healthy) for ``seconds`` from the first report (``guard_s``: a hang guard);
    ``step(now_ns)`` is called between messages (a sender in this process)."""
    reports, health = [], []
    deadline = time.monotonic() + guard_s
    first = None
    while time.monotonic() < deadline:
        if step is not None:
            step(time.monotonic_ns())
        msg = sitl.gcs.recv_match(
            type=["DISTANCE_SENSOR", "SYS_STATUS"],
            blocking=True,
            timeout=0.02 if step is not None else 0.5,
        )
        now = time.time_ns()
        if msg is None:
            continue
        if msg.get_type() == "SYS_STATUS":
            if msg.onboard_control_sensors_present & PROXIMITY_HEALTH:
                health.append((now, bool(msg.onboard_control_sensors_health & PROXIMITY_HEALTH)))
        elif msg.orientation <= 7:
            first = first or now
            reports.append((now, msg.orientation, msg.current_distance, msg.max_distance))
            if now - first >= seconds * 1e9:
                break
    return reports, health


def agreement(reports, sent):
    """Per face: the share of ArduPilot's reports that agree with what we sent last (or the
    one before: its 10 Hz report and our 15 Hz send are not in phase), and their counts; and
    the faces we sent something for."""
    sent_t = np.array([t for t, _ in sent])
    faces = [face_minima_cm(f) for _, f in sent]
    agree, total = np.zeros(8), np.zeros(8)
    for t, face, cm, max_cm in reports:
        i = int(np.searchsorted(sent_t, t)) - 1
        if i < 1:
            continue
        expected = [max_cm if faces[k][face] is None else faces[k][face] for k in (i, i - 1)]
        total[face] += 1
        agree[face] += any(agrees(cm, e) for e in expected)
    with_data = {k for f in faces for k in range(8) if f[k] is not None}
    return agree / np.maximum(total, 1), total, with_data


def test_every_ardupilot_sector_reports_the_minimum_we_sent(tmp_path):
    from avoid.frames import ObstacleMap
    from mavlink.bridge import Bridge, BridgeParams
    from mavlink.encode import decode_obstacle_distance_payload, packet_payload

    with arducopter(tmp_path, PARAMS, ready=False) as sitl:
        sitl.request(DISTANCE_SENSOR_ID, 10.0)
        sitl.request(SYS_STATUS_ID, 5.0)
        # 1. Every face: our bridge and encoder (the service's own) send maps with an obstacle
        # in every sector, new distances every 0.5 s, at the service's 15 Hz
        rng = np.random.default_rng(7)
        bridge = Bridge(sitl.serial1_url, BridgeParams(min_cm=20, max_cm=2000, state_hz=0))
        sent, current = [], {}

        def step(now_ns):
            if not current or now_ns - current["t"] > 500_000_000:
                current.update(
                    t=now_ns,
                    map=ObstacleMap(
                        seq=0,
                        t_sample_ns=time.time_ns(),
                        t_publish_ns=time.time_ns(),
                        distances_m=rng.uniform(0.5, 15.0, 72),
                        min_range_m=0.2,
                        max_range_m=20.0,
                    ),
                )
            bridge.step(now_ns, current["map"])
            for name, packet in bridge.take_sent():
                if name == "OBSTACLE_DISTANCE":
                    sent.append(
                        (time.time_ns(), decode_obstacle_distance_payload(packet_payload(packet)))
                    )

        try:
            reports, _ = collect(sitl, 10.0, step=step)
        finally:
            bridge.close()
        share, total, _ = agreement(reports, sent)
        print("synthetic maps, per-face agreement:", np.round(share, 3).tolist(), total.tolist())
        assert (total >= 50).all() and (share >= 0.95).all(), (share, total, sitl.texts())

        # 2. The service and its simulator for 20 s: the simulated radar flies the aisle at
        # 1.2 m while the copter stands at home, so the ground rule (which takes the copter's
        # altitude, 0) is off here
        with avoid_service(
            sitl, tmp_path, "sim:aisle,seed=3", "sectors.ground_margin_m=0", "log.foxglove=false"
        ) as service:
            reports, health = collect(sitl, WINDOW_S)
        err = service_tail(service)
        sent = sent_obstacle_distance(tmp_path / "avoid-logs")
    assert reports and sent, f"no reports or nothing sent\n{err}"
    share, total, with_data = agreement(reports, sent)
    print(
        "the service, per-face agreement:",
        np.round(share, 3).tolist(),
        total.tolist(),
        "faces with data",
        sorted(with_data),
    )
    # Then every face we sent obstacles in agrees on >= 95 % of ArduPilot's reports (a forward
    # radar fills the front faces; the others get "not seen" and ArduPilot reports nothing)
    assert with_data and all(total[k] >= 0.5 * WINDOW_S * 10 for k in with_data), total
    assert all(share[k] >= 0.95 for k in with_data), (share, err)
    assert all(total[k] == 0 or share[k] >= 0.95 for k in range(8)), share
    # and, from a second after the service's first message, ArduPilot's proximity stayed
    # healthy: no front-face gap above 0.6 s, SYS_STATUS's proximity bit always set
    since = sent[0][0] + 1_000_000_000
    front = np.array([t for t, face, _, _ in reports if face == 0 and t >= since]) / 1e9
    assert front.size > 100 and np.diff(front).max() <= 0.6, np.diff(front).max()
    later = [ok for t, ok in health if t >= since]
    assert later and all(later), health
