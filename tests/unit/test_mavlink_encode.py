"""The OBSTACLE_DISTANCE encoder's rules on hand-made maps, and BridgeLogic's schedule on a
fake clock (no I/O)."""

import math

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.frames import ObstacleMap
from mavlink.bridge import (
    FRESH_TEXT,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    STALE_TEXT,
    BridgeLogic,
)
from mavlink.encode import BridgeParams, encode_obstacle_distance, map_limits_cm

MS = 1_000_000
S = 1_000_000_000


def make_map(
    distances=None, min_m=0.2, max_m=20.0, offset_rad=0.0, inc_rad=2 * math.pi / 72, t_ns=1_000_000
):
    d = np.full(72, np.nan) if distances is None else np.asarray(distances, float)
    return ObstacleMap(
        seq=0,
        t_sample_ns=t_ns,
        t_publish_ns=t_ns,
        distances_m=d,
        min_range_m=min_m,
        max_range_m=max_m,
        increment_rad=inc_rad,
        angle_offset_rad=offset_rad,
    )


def encode(m, **kw):
    kw = {"min_cm": 20, "max_cm": 2000, "time_usec": 7, **kw}
    return encode_obstacle_distance(m, **kw)


def test_every_rule():
    d = np.full(72, np.nan)
    d[:9] = [0.20, 0.10, 20.0, 25.0, np.inf, 0.0, 5.0, 19.995, 0.2049]
    f = encode(make_map(d))
    # (the array starts at -20 deg: the map's sector 0 is its fifth bin)
    assert f["distances"][4:13] == [20, 20, 1999, 1999, 2001, 20, 500, 1999, 20]
    assert f["distances"][:4] + f["distances"][13:] == [65535] * 63
    assert 0 not in f["distances"]
    assert f == {
        **f,
        "time_usec": 7,
        "sensor_type": 3,
        "increment": 5,
        "increment_f": 5.0,
        "min_distance": 20,
        "max_distance": 2000,
        "angle_offset": -20.0,
        "frame": 12,
    }
    assert len(f["distances"]) == 72 and all(isinstance(v, int) for v in f["distances"])


def test_floor_never_farther_than_measured():
    d = np.full(72, 3.456)
    assert set(encode(make_map(d))["distances"]) == {345}
    d[:] = 0.29  # 0.29 * 100 = 28.999999999999996 in floats: still 29 cm
    assert set(encode(make_map(d))["distances"]) == {29}


def bin_angles_deg(f) -> np.ndarray:
    """The direction of each sent bin, as PX4 reads it: angle_offset + j * increment_f."""
    return (f["angle_offset"] + f["increment_f"] * np.arange(len(f["distances"]))) % 360.0


@pytest.mark.parametrize(
    "offset_deg, extra_deg, inc_deg",
    [
        (0.0, 0.0, 5.0),
        (-10.0, 0.0, 5.0),
        (0.0, 5.0, 5.0),
        (0.0, 360.0, 5.0),
        (15.0, 0.0, 5.0),
        (0.0, -180.0, 5.0),
    ],
)
def test_every_bin_keeps_its_direction_and_the_array_starts_a_face(offset_deg, extra_deg, inc_deg):
    n = 72
    d = 1.0 + np.arange(n) / 10.0  # a distinct distance per sector
    f = encode(
        make_map(d, inc_rad=math.radians(inc_deg), offset_rad=math.radians(offset_deg)),
        angle_offset_deg=extra_deg,
    )
    # Then each distance goes out in its own direction (the map's sector angle)
    sector_deg = (offset_deg + extra_deg + inc_deg * np.arange(n)) % 360.0
    sent_cm = np.asarray(f["distances"])
    for j, angle in enumerate(bin_angles_deg(f)):
        k = int(np.argmin(np.abs((sector_deg - angle + 180.0) % 360.0 - 180.0)))
        assert sent_cm[j] == int(np.floor(d[k] * 100 + 1e-6)), (j, angle)
    # and the first bin is the first of ArduPilot's front face: the smallest angle >= -22.5
    assert -22.5 <= f["angle_offset"] < -22.5 + inc_deg


def ardupilot_faces(f) -> list:
    """What ArduPilot 4.x keeps of an OBSTACLE_DISTANCE per 45-degree face (its
    AP_Proximity_MAV handle_obstacle_distance_msg, as read there): the bins walked in array
    order, a running minimum per face, stored whenever the face changes (a face visited twice
    keeps the second visit)."""
    faces = [None] * 8
    current, best = None, None
    for j, cm in enumerate(f["distances"]):
        yaw = (f["angle_offset"] + j * f["increment_f"]) % 360.0
        face = int(((yaw + 22.5) % 360.0) // 45.0)
        if face != current and current is not None:
            faces[current] = best
            best = None
        current = face
        if f["min_distance"] <= cm <= f["max_distance"] and cm not in (0, 65535):
            best = cm if best is None else min(best, cm)
    faces[current] = best
    return faces


def test_ardupilot_keeps_the_minimum_of_every_face():
    # Given an obstacle ahead-right (10 deg) and a farther one ahead-left (-10 deg)
    d = np.full(72, np.inf)
    d[2], d[70] = 2.74, 7.62
    f = encode(make_map(d))
    # Then ArduPilot's front face keeps the nearer one, each face its own minimum
    faces = ardupilot_faces(f)
    assert faces[0] == 274
    # (an array starting at 0 deg would have lost it: face 0 visited twice, 340-355 last)
    naive = {**f, "angle_offset": 0.0, "distances": list(np.roll(f["distances"], -4))}
    assert ardupilot_faces(naive)[0] == 762
    # and every face's minimum is that of the map's sectors within +-22.5 deg of its centre
    rng = np.random.default_rng(0)
    for _ in range(50):
        d = rng.uniform(0.5, 15.0, 72)
        faces = ardupilot_faces(encode(make_map(d)))
        for k in range(8):
            inside = [i for i in range(72) if abs(((i * 5.0 - k * 45.0) + 180) % 360 - 180) < 22.5]
            assert faces[k] == int(np.floor(d[inside].min() * 100 + 1e-6)), k


def test_offset_and_increment():
    with pytest.raises(InputError, match="multiple"):
        encode(make_map(), angle_offset_deg=2.5)
    with pytest.raises(InputError, match="increment"):
        encode(make_map(inc_rad=math.radians(2.0)))
    f = encode(make_map(inc_rad=math.radians(10.0)))
    assert (f["increment"], f["increment_f"]) == (10, pytest.approx(10.0))


@pytest.mark.parametrize(
    "bad",
    [
        {"min_cm": 0},
        {"min_cm": 2000},
        {"max_cm": 65534},
        {"min_cm": 1.5},
        {"time_usec": -1},
    ],
)
def test_bad_parameters(bad):
    with pytest.raises(InputError):
        encode(make_map(), **bad)


def test_bad_maps():
    with pytest.raises(InputError, match="72"):
        encode(make_map(np.ones(36)))
    with pytest.raises(InputError, match="negative"):
        encode(make_map(np.full(72, -1.0)))
    with pytest.raises(InputError, match="negative"):
        encode(make_map(np.full(72, -np.inf)))


def test_map_limits():
    assert map_limits_cm(make_map(min_m=0.2, max_m=20.0)) == (20, 2000)
    assert map_limits_cm(make_map(min_m=0.0, max_m=18.3456)) == (1, 1834)


@pytest.mark.parametrize(
    "kw",
    [
        {"rate_hz": 0},
        {"stale_after_s": 0},
        {"component_id": 1},
        {"system_id": 0},
        {"min_cm": 10},
        {"min_cm": 10, "max_cm": 5},
        {"signing_key_hex": "zz"},
        {"signing_key_hex": "00" * 31},
        {"require_signing": True},
    ],
)
def test_bad_bridge_params(kw):
    with pytest.raises(InputError):
        BridgeParams(**kw)


def test_params_defaults():
    p = BridgeParams()
    assert (p.rate_hz, p.stale_after_s, p.component_id, p.system_id) == (15.0, 0.3, 196, None)


# --- BridgeLogic on a fake clock --------------------------------------------------------------


def run(logic, t0_ns, t1_ns, step_ns=MS, map_every_ns=None, obstacle_map=None):
    """Tick every step_ns over [t0, t1), feeding a map every map_every_ns; returns (t, name, f)."""
    sent = []
    next_map = t0_ns
    for t in range(t0_ns, t1_ns, step_ns):
        if map_every_ns is not None and t >= next_map:
            logic.on_map(obstacle_map or make_map(t_ns=t), t)
            next_map += map_every_ns
        sent += [(t, name, f) for name, f in logic.tick(t)]
    return sent


def names(sent, name):
    return [s for s in sent if s[1] == name]


def test_rate_and_heartbeat():
    logic = BridgeLogic(BridgeParams(rate_hz=15.0))
    sent = run(logic, 0, 10 * S, map_every_ns=50 * MS)
    od = names(sent, "OBSTACLE_DISTANCE")
    assert len(od) in (150, 151)
    gaps = np.diff([t for t, _, _ in od])
    assert gaps.min() >= 66 * MS and gaps.max() <= 68 * MS
    hb = names(sent, "HEARTBEAT")
    assert len(hb) == 10
    assert np.all(np.diff([t for t, _, _ in hb]) == S)
    assert hb[-1][2] == {
        "type": 18,
        "autopilot": 8,
        "base_mode": 0,
        "custom_mode": 0,
        "system_status": MAV_STATE_ACTIVE,
        "mavlink_version": 3,
    }
    assert not names(sent, "STATUSTEXT")


def test_rate_independent_of_map_rate():
    """A 5 Hz radar still gives 15 Hz OBSTACLE_DISTANCE while fresh (stale after 300 ms)."""
    logic = BridgeLogic(BridgeParams(rate_hz=15.0))
    sent = run(logic, 0, 2 * S, map_every_ns=200 * MS)
    assert len(names(sent, "OBSTACLE_DISTANCE")) in (30, 31)


def test_stale_stops_once_and_resumes_once():
    logic = BridgeLogic(BridgeParams(stale_after_s=0.3))
    sent = run(logic, 0, S, map_every_ns=50 * MS)
    last_map = 950 * MS
    sent += run(logic, S, 3 * S)  # radar stops
    sent += run(logic, 3 * S, 4 * S, map_every_ns=50 * MS)
    texts = names(sent, "STATUSTEXT")
    assert [f["text"].decode() for _, _, f in texts] == [STALE_TEXT, FRESH_TEXT]
    assert [f["severity"] for _, _, f in texts] == [4, 6]
    t_stale, t_fresh = texts[0][0], texts[1][0]
    assert t_stale == last_map + 300 * MS + MS and t_fresh == 3 * S
    od = [t for t, _, _ in names(sent, "OBSTACLE_DISTANCE")]
    assert not [t for t in od if t_stale <= t < t_fresh]
    assert max(t for t in od if t < t_stale) <= last_map + 300 * MS
    assert od[od.index(t_fresh)] == t_fresh  # resumes at once
    hb_status = {
        f["system_status"] for t, _, f in names(sent, "HEARTBEAT") if t_stale <= t < t_fresh
    }
    assert hb_status == {MAV_STATE_CRITICAL}
    assert len(names(sent, "HEARTBEAT")) == 4  # heartbeats never stop


def test_no_radar_at_start_is_stale_once():
    logic = BridgeLogic()
    sent = run(logic, 0, 2 * S)
    assert [f["text"].decode() for _, _, f in names(sent, "STATUSTEXT")] == [STALE_TEXT]
    assert not names(sent, "OBSTACLE_DISTANCE")


def test_gap_in_ticks_does_not_burst():
    logic = BridgeLogic()
    logic.on_map(make_map(), 0)
    assert [n for n, _ in logic.tick(0)] == ["HEARTBEAT", "OBSTACLE_DISTANCE"]
    logic.on_map(make_map(), 250 * MS)
    assert [n for n, _ in logic.tick(250 * MS)] == ["OBSTACLE_DISTANCE"]
    assert logic.tick(251 * MS) == []


def test_limits_from_params_or_map():
    logic = BridgeLogic(BridgeParams(min_cm=50, max_cm=1500))
    logic.on_map(make_map(np.full(72, 16.0)), 0)
    ((_, f),) = [m for m in logic.tick(0) if m[0] == "OBSTACLE_DISTANCE"]
    assert (f["min_distance"], f["max_distance"], f["distances"][0]) == (50, 1500, 1499)
    logic = BridgeLogic()
    logic.on_map(make_map(min_m=0.3, max_m=12.0, t_ns=3_000_999), 0)
    ((_, f),) = [m for m in logic.tick(0) if m[0] == "OBSTACLE_DISTANCE"]
    assert (f["min_distance"], f["max_distance"], f["time_usec"]) == (30, 1200, 3000)


def test_bad_map_raises_at_on_map():
    logic = BridgeLogic()
    with pytest.raises(InputError):
        logic.on_map(make_map(np.full(72, -1.0)), 0)
    assert not logic.fresh(0)


def test_vehicle_state_and_autopilot():
    logic = BridgeLogic()
    assert logic.system_id == 1
    gcs = {"type": 6, "autopilot": 8, "base_mode": 0}
    assert logic.on_vehicle_message("HEARTBEAT", gcs, 0, src_system=255, src_component=190) is None
    assert logic.autopilot is None
    hb = {"type": 2, "autopilot": 3, "base_mode": 128 | 1}
    logic.on_vehicle_message("HEARTBEAT", hb, 0, src_system=7, src_component=1)
    assert logic.autopilot == (7, 1) and logic.system_id == 7
    logic.on_vehicle_message(
        "GLOBAL_POSITION_INT", {"relative_alt": 12500}, 0, src_system=7, src_component=1
    )
    att = {"roll": 0.1, "pitch": -0.2, "yaw": 3.0}
    st = logic.on_vehicle_message("ATTITUDE", att, 5, src_system=7, src_component=1)
    assert (st.roll_rad, st.pitch_rad, st.yaw_rad, st.altitude_agl_m, st.armed) == (
        0.1,
        -0.2,
        3.0,
        12.5,
        True,
    )
    # a downward rangefinder wins while fresh (< 1 s)
    ds = {"orientation": 25, "current_distance": 340, "min_distance": 20, "max_distance": 4000}
    logic.on_vehicle_message("DISTANCE_SENSOR", ds, 10, src_system=7, src_component=1)
    st = logic.on_vehicle_message("ATTITUDE", att, 20, src_system=7, src_component=1)
    assert st.altitude_agl_m == 3.4
    st = logic.on_vehicle_message("ATTITUDE", att, 2 * S, src_system=7, src_component=1)
    assert st.altitude_agl_m == 12.5
    logic.on_vehicle_message("RANGEFINDER", {"distance": 1.25}, 2 * S)
    st = logic.on_vehicle_message("ATTITUDE", att, 2 * S, src_system=7, src_component=1)
    assert st.altitude_agl_m == 1.25
    # the local position rides along once the autopilot sends LOCAL_POSITION_NED
    assert st.position_ned_m is None
    logic.on_vehicle_message(
        "LOCAL_POSITION_NED", {"x": 3.5, "y": -1.0, "z": -2.0}, 2 * S, src_system=7, src_component=1
    )
    st = logic.on_vehicle_message("ATTITUDE", att, 2 * S, src_system=7, src_component=1)
    assert st.position_ned_m == (3.5, -1.0, -2.0)
    # another sender's ATTITUDE is ignored; the first autopilot is locked: a second one does
    # not take over, not even after the first went silent (a spoofer waits for that)
    ignored = logic.ignored
    assert logic.on_vehicle_message("ATTITUDE", att, 0, src_system=9, src_component=1) is None
    logic.on_vehicle_message("HEARTBEAT", hb, S, src_system=9, src_component=1)
    assert logic.autopilot == (7, 1)
    assert not logic.autopilot_alive(5 * S)
    logic.on_vehicle_message(
        "HEARTBEAT", {**hb, "base_mode": 0}, 5 * S, src_system=9, src_component=1
    )
    assert logic.autopilot == (7, 1) and logic.system_id == 7 and logic.ignored == ignored + 3
    # the autopilot itself comes back (a reboot) and is taken again
    logic.on_vehicle_message(
        "HEARTBEAT", {**hb, "base_mode": 0}, 6 * S, src_system=7, src_component=1
    )
    assert logic.autopilot_alive(6 * S)
    assert not logic.on_vehicle_message("ATTITUDE", att, 6 * S, src_system=7, src_component=1).armed


def test_only_the_autopilot_is_trusted():
    att = {"roll": 0.1, "pitch": -0.2, "yaw": 3.0}
    hb = {"type": 2, "autopilot": 3, "base_mode": 0}
    for params in (BridgeParams(), BridgeParams(system_id=1)):
        logic = BridgeLogic(params)
        # vehicle state before any HEARTBEAT of the autopilot: ignored and counted
        assert logic.on_vehicle_message("ATTITUDE", att, 0, src_system=1, src_component=1) is None
        logic.on_vehicle_message(
            "LOCAL_POSITION_NED", {"x": 9.0, "y": 9.0, "z": -9.0}, 0, src_system=66, src_component=1
        )
        assert logic.ignored == 2
        # a HEARTBEAT of a vehicle type from a component other than the autopilot's, and one
        # of a peripheral (a camera), make no autopilot
        logic.on_vehicle_message("HEARTBEAT", hb, 0, src_system=1, src_component=190)
        logic.on_vehicle_message("HEARTBEAT", {**hb, "type": 30}, 0, src_system=1, src_component=1)
        assert logic.autopilot is None
        logic.on_vehicle_message("HEARTBEAT", hb, 0, src_system=1, src_component=1)
        assert logic.autopilot == (1, 1)
        st = logic.on_vehicle_message("ATTITUDE", att, 1, src_system=1, src_component=1)
        assert st is not None and st.position_ned_m is None  # system 66's position not taken


def test_fixed_system_id():
    logic = BridgeLogic(BridgeParams(system_id=3))
    logic.on_vehicle_message(
        "HEARTBEAT", {"type": 2, "autopilot": 3}, 0, src_system=7, src_component=1
    )
    assert logic.autopilot is None and logic.system_id == 3
