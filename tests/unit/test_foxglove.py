"""Foxglove view messages (replay/foxglove.py): every field decoded with the official schemas,
frames and quaternions against avoid.sectors, an MCAP round trip, the layout file, bad input."""

import io
import json
import logging
import math
import re
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

from avoid import topics, wire
from avoid.errors import InputError
from avoid.frames import Detection, Detections, Mount, ObstacleMap, RadarConfig
from avoid.sectors import project_detections, rotation_rpy
from replay import foxglove as fx

POS_TOL_M = 1e-9
ANGLE_TOL_RAD = 1e-12
T_NS = 1_700_000_000_123_456_789
LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"


def rotate(q, v):
    """Rotate ``v`` by the quaternion ``q`` = (x, y, z, w): q v q* (Hamilton product)."""
    x, y, z, w = q
    qv = np.array([x, y, z])
    v = np.asarray(v, np.float64)
    t = 2.0 * np.cross(qv, v)
    return v + w * t + np.cross(qv, t)


def q_of(tf):
    return (tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w)


def xyz_of(vec):
    return np.array([vec.x, vec.y, vec.z])


def to_parent(tf, p):
    """A child-frame point in the parent frame of ``tf``."""
    return rotate(q_of(tf), p) + xyz_of(tf.translation)


def cfg(radar_id="front", yaw_deg=0.0, pitch_deg=0.0, roll_deg=0.0, position_m=(0.0, 0.0, 0.0)):
    mount = Mount(np.deg2rad(yaw_deg), np.deg2rad(pitch_deg), np.deg2rad(roll_deg), position_m)
    return RadarConfig(radar_id=radar_id, mount=mount)


def sector_map(distances_m, t_ns=T_NS, **kw):
    return ObstacleMap(3, t_ns, t_ns + 10, np.asarray(distances_m, np.float64), 0.2, 20.0, **kw)


def dets(points, radar_id="front", t_ns=T_NS):
    """Detections of ``points`` = [(range_m, azimuth_deg, score, power), ...]."""
    ds = tuple(
        Detection(i, float(r), float(np.deg2rad(a)), float(s), float(p))
        for i, (r, a, s, p) in enumerate(points)
    )
    return Detections(radar_id, 7, t_ns, t_ns + 5, "safa:D=9", ds)


def stamp_ns(ts):
    return ts.seconds * 1_000_000_000 + ts.nanos


# ----------------------------------------------------------------------------------------------
# Schemas, timestamps, quaternions
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [LaserScan, FrameTransform, SceneUpdate, Log])
def test_schemas_are_self_contained_descriptor_sets(cls):
    name = cls.DESCRIPTOR.full_name
    data = fx.SCHEMAS[name]
    assert data == build_file_descriptor_set(cls).SerializeToString()
    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    files = [f.name for f in fds.file]
    assert len(files) == len(set(files))
    if cls is not SceneUpdate:  # SceneUpdate gets its stamps through SceneEntity
        assert "google/protobuf/timestamp.proto" in files
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:  # dependencies first, as a reader adds them
        pool.Add(f)
    decoded = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
    assert decoded.DESCRIPTOR.full_name == name


def test_schemas_cover_the_four_view_types():
    assert sorted(fx.SCHEMAS) == [
        "foxglove.FrameTransform",
        "foxglove.LaserScan",
        "foxglove.Log",
        "foxglove.SceneUpdate",
    ]
    assert fx.ENCODING == "protobuf"


def test_timestamp_splits_nanoseconds():
    assert fx.timestamp(T_NS) == (1_700_000_000, 123_456_789)
    assert fx.timestamp(0) == (0, 0)
    assert fx.timestamp(999_999_999) == (0, 999_999_999)
    assert fx.timestamp(np.int64(2_000_000_001)) == (2, 1)
    assert fx.timestamp(2**63 - 1) == divmod(2**63 - 1, 10**9)


@pytest.mark.parametrize("bad", [-1, -(10**9), 2**63, 1.5, 1e9, True, None, "1", np.float64(3.0)])
def test_timestamp_rejects_negative_and_non_integers(bad):
    with pytest.raises(InputError):
        fx.timestamp(bad)


ANGLES_DEG = [
    (0, 0, 0),
    (0, 0, 90),
    (0, 0, -90),
    (0, 0, 180),
    (0, 30, 0),
    (0, -89, 0),
    (45, 0, 0),
    (180, 0, 0),
    (0, 180, 0),
    (170, -20, 135),
    (-60, 45, -170),
    (10, 20, 30),
    (179.9, 0.1, -179.9),
    (90, 90, 0),
    (-120, -60, 75),
]


@pytest.mark.parametrize("roll_deg, pitch_deg, yaw_deg", ANGLES_DEG)
def test_quaternion_rotates_like_rotation_rpy(roll_deg, pitch_deg, yaw_deg):
    r = rotation_rpy(*np.deg2rad([roll_deg, pitch_deg, yaw_deg]))
    q = fx.quaternion_from_matrix(r)
    assert math.isclose(np.linalg.norm(q), 1.0, abs_tol=1e-12)
    assert q[3] >= 0.0
    for v in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.3, -1.2, 2.5]):
        np.testing.assert_allclose(rotate(q, v), r @ v, atol=1e-12)


def test_quaternion_of_the_half_turn_about_x_and_identity():
    assert fx.quaternion_from_matrix(np.diag([1.0, -1.0, -1.0])) == (1.0, 0.0, 0.0, 0.0)
    assert fx.quaternion_from_matrix(np.eye(3)) == (0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize(
    "bad",
    [
        np.eye(2),
        np.diag([1.0, 1.0, -1.0]),
        2.0 * np.eye(3),
        np.full((3, 3), np.nan),
        [[1, 2, 3]],
        "eye",
    ],
)
def test_quaternion_rejects_non_rotations(bad):
    with pytest.raises(InputError):
        fx.quaternion_from_matrix(bad)


# ----------------------------------------------------------------------------------------------
# Frame transforms
# ----------------------------------------------------------------------------------------------


def test_frame_transforms_tree_and_fields():
    configs = {
        "front": cfg(
            "front", yaw_deg=10.0, pitch_deg=-20.0, roll_deg=5.0, position_m=(0.12, -0.03, 0.05)
        ),
        "left": cfg("left", yaw_deg=-90.0, position_m=(0.0, -0.1, 0.0)),
    }
    tfs = [FrameTransform.FromString(b) for b in fx.frame_transforms(configs, T_NS)]
    assert [(t.parent_frame_id, t.child_frame_id) for t in tfs] == [
        ("base_link", "body_frd"),
        ("body_frd", "radar_front"),
        ("body_frd", "radar_left"),
    ]
    for t in tfs:
        assert stamp_ns(t.timestamp) == T_NS
    root = tfs[0]
    assert q_of(root) == (1.0, 0.0, 0.0, 0.0)
    assert xyz_of(root.translation).tolist() == [0.0, 0.0, 0.0]
    for t, c in zip(tfs[1:], configs.values()):
        m = c.mount
        r = rotation_rpy(m.roll_rad, m.pitch_rad, m.yaw_rad)
        for v in np.eye(3):
            np.testing.assert_allclose(rotate(q_of(t), v), r @ v, atol=1e-12)
        np.testing.assert_allclose(xyz_of(t.translation), m.position_m, atol=0)


def test_base_link_is_flu_of_body_frd():
    root = FrameTransform.FromString(fx.frame_transforms({}, T_NS)[0])
    for frd, flu in (
        ((1, 0, 0), (1, 0, 0)),  # forward stays forward
        ((0, 1, 0), (0, -1, 0)),  # right is -left
        ((0, 0, 1), (0, 0, -1)),  # down is -up
        ((2.0, 3.0, -4.0), (2.0, -3.0, 4.0)),
    ):
        np.testing.assert_allclose(to_parent(root, frd), flu, atol=POS_TOL_M)


@pytest.mark.parametrize(
    "yaw_deg, pitch_deg, roll_deg",
    [(0, 0, 0), (90, 0, 0), (-45, -30, 0), (180, 15, 10), (30, -60, -20)],
)
def test_radar_transform_places_detections_as_the_sector_projection(yaw_deg, pitch_deg, roll_deg):
    c = cfg(yaw_deg=yaw_deg, pitch_deg=pitch_deg, roll_deg=roll_deg, position_m=(0.2, 0.1, -0.05))
    radar_tf = FrameTransform.FromString(fx.frame_transforms({"front": c}, T_NS)[1])
    ranges, az = np.array([1.0, 4.0, 7.5]), np.deg2rad([0.0, 25.0, -40.0])
    horizontal, bearing, height = project_detections(ranges, az, c.mount)
    for i in range(ranges.size):
        body = to_parent(radar_tf, [ranges[i] * np.cos(az[i]), ranges[i] * np.sin(az[i]), 0.0])
        assert math.isclose(np.hypot(body[0], body[1]), horizontal[i], abs_tol=POS_TOL_M)
        assert math.isclose(math.atan2(body[1], body[0]), bearing[i], abs_tol=1e-9)
        assert math.isclose(-body[2], height[i], abs_tol=POS_TOL_M)


@pytest.mark.parametrize(
    "configs, match",
    [
        ([cfg()], "dict"),
        ({"front": "front"}, "RadarConfig"),
        ({"rear": cfg("front")}, "differs"),
        ({"front": cfg(yaw_deg=np.nan)}, "finite"),
        ({"front": cfg(position_m=(0.0, np.inf, 0.0))}, "finite"),
        ({"front": cfg(position_m=(0.0, 0.0))}, "3 numbers"),
        ({"a/b": RadarConfig(radar_id="a/b")}, "radar id"),
    ],
)
def test_frame_transforms_bad_input(configs, match):
    with pytest.raises(InputError, match=match):
        fx.frame_transforms(configs, T_NS)


def test_frame_transforms_bad_time():
    with pytest.raises(InputError):
        fx.frame_transforms({"front": cfg()}, -1)


# ----------------------------------------------------------------------------------------------
# LaserScan
# ----------------------------------------------------------------------------------------------


def scan_points_body(scan):
    """Body-frame point of each range, from the decoded fields only (NaN ranges stay NaN)."""
    n = len(scan.ranges)
    angles = scan.start_angle + (scan.end_angle - scan.start_angle) * np.arange(n) / (n - 1)
    r = np.array(scan.ranges)
    return np.stack([r * np.cos(angles), r * np.sin(angles), np.zeros(n)], axis=1), angles


def test_laser_scan_fields():
    d = np.full(72, np.nan)
    d[0], d[18], d[30], d[71] = 1.5, 2.0, np.inf, 0.0
    d[40:50] = np.inf
    scan = LaserScan.FromString(fx.laser_scan(sector_map(d)))
    assert scan.frame_id == "body_frd"
    assert stamp_ns(scan.timestamp) == T_NS
    assert scan.start_angle == 0.0
    assert math.isclose(scan.end_angle, np.deg2rad(355.0), abs_tol=ANGLE_TOL_RAD)
    assert len(scan.ranges) == len(scan.intensities) == 72
    ranges, intensity = np.array(scan.ranges), np.array(scan.intensities)
    obstacle = np.isfinite(d)
    np.testing.assert_array_equal(ranges[obstacle], d[obstacle])
    assert np.all(np.isnan(ranges[~obstacle]))  # inf and nan both undrawn
    assert set(np.flatnonzero(intensity == fx.INTENSITY_OBSTACLE)) == {0, 18, 71}
    assert set(np.flatnonzero(intensity == fx.INTENSITY_FREE)) == {30, *range(40, 50)}
    assert np.all(intensity[np.isnan(d)] == fx.INTENSITY_UNKNOWN)
    assert (fx.INTENSITY_OBSTACLE, fx.INTENSITY_FREE, fx.INTENSITY_UNKNOWN) == (1.0, 0.0, -1.0)
    assert xyz_of(scan.pose.position).tolist() == [0.0, 0.0, 0.0]
    assert (
        scan.pose.orientation.x,
        scan.pose.orientation.y,
        scan.pose.orientation.z,
        scan.pose.orientation.w,
    ) == (0.0, 0.0, 0.0, 1.0)


def test_laser_scan_obstacle_on_the_right_lands_at_minus_y_in_base_link():
    d = np.full(72, np.inf)
    d[18] = 2.0  # bearing +90 deg: the right side (MAVLink, clockwise from above)
    d[0] = 3.0  # the nose
    d[54] = 1.0  # bearing 270 deg: the left side
    scan = LaserScan.FromString(fx.laser_scan(sector_map(d)))
    root = FrameTransform.FromString(fx.frame_transforms({}, T_NS)[0])
    assert (root.parent_frame_id, root.child_frame_id) == ("base_link", scan.frame_id)
    body, angles = scan_points_body(scan)
    assert math.isclose(angles[18], np.pi / 2, abs_tol=ANGLE_TOL_RAD)
    np.testing.assert_allclose(body[18], [0.0, 2.0, 0.0], atol=POS_TOL_M)
    np.testing.assert_allclose(to_parent(root, body[18]), [0.0, -2.0, 0.0], atol=POS_TOL_M)
    np.testing.assert_allclose(to_parent(root, body[0]), [3.0, 0.0, 0.0], atol=POS_TOL_M)
    np.testing.assert_allclose(to_parent(root, body[54]), [0.0, 1.0, 0.0], atol=POS_TOL_M)


def test_laser_scan_other_layouts():
    inc, offset = np.deg2rad(10.0), np.deg2rad(-5.0)
    d = np.arange(1.0, 37.0)
    scan = LaserScan.FromString(
        fx.laser_scan(sector_map(d, increment_rad=inc, angle_offset_rad=offset))
    )
    assert scan.start_angle == offset
    assert math.isclose(scan.end_angle, offset + 35 * inc, abs_tol=ANGLE_TOL_RAD)
    assert list(scan.ranges) == d.tolist()
    one = LaserScan.FromString(fx.laser_scan(sector_map([4.0], angle_offset_rad=0.3)))
    assert one.start_angle == one.end_angle == 0.3


@pytest.mark.parametrize(
    "distances, kw, match",
    [
        ([-1.0] + [np.inf] * 71, {}, ">= 0"),
        ([-np.inf] * 72, {}, ">= 0"),
        (np.ones((2, 36)), {}, "1-D"),
        ([], {}, "1-D"),
        (np.ones(72), {"increment_rad": 0.0}, "> 0"),
        (np.ones(72), {"increment_rad": np.nan}, "finite"),
        (np.ones(72), {"angle_offset_rad": np.inf}, "finite"),
    ],
)
def test_laser_scan_bad_maps(distances, kw, match):
    with pytest.raises(InputError, match=match):
        fx.laser_scan(sector_map(distances, **kw))


def test_laser_scan_bad_types_and_times():
    with pytest.raises(InputError, match="ObstacleMap"):
        fx.laser_scan(np.ones(72))
    with pytest.raises(InputError):
        fx.laser_scan(sector_map(np.ones(72), t_ns=-5))
    with pytest.raises(InputError, match="numbers"):
        fx.laser_scan(ObstacleMap(0, T_NS, T_NS, ["a"] * 72, 0.2, 20.0))


# ----------------------------------------------------------------------------------------------
# SceneUpdate
# ----------------------------------------------------------------------------------------------


def test_scene_update_fields():
    points = [(2.0, 30.0, 5.5, 1.0), (4.0, -45.0, 2.25, 0.0), (3.0, np.nan, 1.0, 0.5)]
    update = SceneUpdate.FromString(fx.scene_update(dets(points), cfg()))
    assert len(update.entities) == 1 and len(update.deletions) == 0
    e = update.entities[0]
    assert e.id == "detections/front"
    assert e.frame_id == "radar_front"
    assert stamp_ns(e.timestamp) == T_NS
    assert e.lifetime.seconds * 10**9 + e.lifetime.nanos == 200_000_000
    assert e.frame_locked
    assert {kv.key: kv.value for kv in e.metadata} == {"detector": "safa:D=9", "seq": "7"}
    assert len(e.spheres) == len(e.texts) == 3
    expected = [
        (2.0 * np.cos(np.deg2rad(30)), 2.0 * np.sin(np.deg2rad(30)), 0.0),
        (4.0 * np.cos(np.deg2rad(45)), -4.0 * np.sin(np.deg2rad(45)), 0.0),
        (3.0, 0.0, 0.0),
    ]  # no azimuth: on the boresight
    for s, t, xyz in zip(e.spheres, e.texts, expected):
        np.testing.assert_allclose(xyz_of(s.pose.position), xyz, atol=POS_TOL_M)
        assert s.pose.orientation.w == 1.0
        assert xyz_of(s.size).tolist() == [fx.SPHERE_SIZE_M] * 3
        np.testing.assert_allclose(xyz_of(t.pose.position)[:2], xyz[:2], atol=POS_TOL_M)
        assert t.pose.position.z < 0  # above the sphere: z is down in the radar frame
        assert t.billboard and t.scale_invariant and t.font_size > 0
    assert e.spheres[0].pose.position.y > 0  # positive azimuth = clockwise = the radar's right
    assert [t.text for t in e.texts] == [
        "2.00 m, score 5.5",
        "4.00 m, score 2.25",
        "3.00 m, score 1",
    ]
    strong, weak, no_az = (s.color for s in e.spheres)
    assert (strong.r, strong.g, strong.b) == (1.0, 0.0, 0.0)
    assert (weak.r, weak.g, weak.b) == (1.0, 1.0, 0.0)
    assert no_az.b > no_az.r  # a different colour for detections without azimuth
    for c in (strong, weak, no_az):
        assert 0 < c.a <= 1


def test_scene_update_without_detections_clears_the_entity():
    e = SceneUpdate.FromString(fx.scene_update(dets([]), cfg())).entities[0]
    assert e.id == "detections/front" and len(e.spheres) == len(e.texts) == 0


def test_scene_sphere_in_base_link_through_the_tree():
    c = cfg("right", yaw_deg=90.0, position_m=(0.0, 0.1, 0.0))  # looks to the right
    e = SceneUpdate.FromString(fx.scene_update(dets([(3.0, 0.0, 1.0, 1.0)], "right"), c))
    root, radar_tf = (FrameTransform.FromString(b) for b in fx.frame_transforms({"right": c}, T_NS))
    assert radar_tf.child_frame_id == e.entities[0].frame_id
    p = xyz_of(e.entities[0].spheres[0].pose.position)
    np.testing.assert_allclose(
        to_parent(root, to_parent(radar_tf, p)), [0.0, -3.1, 0.0], atol=POS_TOL_M
    )


@pytest.mark.parametrize(
    "points, match",
    [
        ([(np.nan, 0.0, 1.0, 1.0)], "range_m"),
        ([(-1.0, 0.0, 1.0, 1.0)], ">= 0"),
        ([(1.0, np.inf, 1.0, 1.0)], "azimuth"),
        ([(1.0, 0.0, np.nan, 1.0)], "score"),
        ([(1.0, 0.0, 1.0, np.inf)], "power"),
    ],
)
def test_scene_update_bad_detections(points, match):
    with pytest.raises(InputError, match=match):
        fx.scene_update(dets(points), cfg())


def test_scene_update_bad_arguments():
    with pytest.raises(InputError, match="radar"):
        fx.scene_update(dets([], "rear"), cfg("front"))
    with pytest.raises(InputError, match="Detections"):
        fx.scene_update([], cfg())
    with pytest.raises(InputError, match="RadarConfig"):
        fx.scene_update(dets([]), "front")
    with pytest.raises(InputError):
        fx.scene_update(dets([], t_ns=-1), cfg())


# ----------------------------------------------------------------------------------------------
# Log
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "level, expected",
    [
        (logging.DEBUG, Log.DEBUG),
        (logging.INFO, Log.INFO),
        (logging.WARNING, Log.WARNING),
        (logging.ERROR, Log.ERROR),
        (logging.CRITICAL, Log.FATAL),
        (25, Log.INFO),
        (5, Log.DEBUG),
        (logging.NOTSET, Log.UNKNOWN),
        (60, Log.FATAL),
        ("debug", Log.DEBUG),
        ("info", Log.INFO),
        ("warning", Log.WARNING),
        ("WARN", Log.WARNING),
        ("error", Log.ERROR),
        ("fatal", Log.FATAL),
        ("Critical", Log.FATAL),
    ],
)
def test_log_levels(level, expected):
    assert Log.FromString(fx.log_record(T_NS, level, "m", "n")).level == expected


def test_log_fields():
    log = Log.FromString(
        fx.log_record(T_NS, "warning", "radar stale: 0.6 s", "bridge", "mavlink/bridge.py", 123)
    )
    assert stamp_ns(log.timestamp) == T_NS
    assert (log.level, log.message, log.name, log.file, log.line) == (
        Log.WARNING,
        "radar stale: 0.6 s",
        "bridge",
        "mavlink/bridge.py",
        123,
    )
    plain = Log.FromString(fx.log_record(0, logging.INFO, "", "runner"))
    assert (plain.file, plain.line, plain.message) == ("", 0, "")


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"level": "verbose"}, "unknown log level"),
        ({"level": -10}, "level"),
        ({"level": True}, "level"),
        ({"level": 2.5}, "level"),
        ({"message": b"bytes"}, "message"),
        ({"name": None}, "name"),
        ({"file": 3}, "file"),
        ({"line": -1}, "line"),
        ({"line": 2**32}, "line"),
        ({"t_ns": -1}, "t_ns"),
    ],
)
def test_log_bad_input(kw, match):
    args = dict(t_ns=T_NS, level="info", message="m", name="n") | kw
    with pytest.raises(InputError, match=match):
        fx.log_record(**args)


def test_topics_and_frames():
    assert (fx.TOPIC_SCAN, fx.TOPIC_TF, fx.TOPIC_LOG) == (
        "foxglove/obstacles/scan",
        "foxglove/tf",
        "foxglove/log",
    )
    assert fx.scene_topic("front") == "foxglove/radar/front/scene"
    assert fx.radar_frame("left_1") == "radar_left_1"
    assert (fx.FRAME_BASE_LINK, fx.FRAME_BODY_FRD) == ("base_link", "body_frd")
    for bad in ("", "a/b", "a b", None, 3):
        with pytest.raises(InputError, match="radar id"):
            fx.scene_topic(bad)


# ----------------------------------------------------------------------------------------------
# A real MCAP file
# ----------------------------------------------------------------------------------------------


def test_mcap_round_trip_with_the_official_decoder():
    c = cfg(yaw_deg=20.0, pitch_deg=-10.0, position_m=(0.1, 0.0, 0.02))
    d = np.full(72, np.nan)
    d[2] = 5.0
    d[10:20] = np.inf
    written = [
        (fx.TOPIC_TF, "foxglove.FrameTransform", b) for b in fx.frame_transforms({"front": c}, T_NS)
    ]
    written += [
        (fx.TOPIC_SCAN, "foxglove.LaserScan", fx.laser_scan(sector_map(d))),
        (
            fx.scene_topic("front"),
            "foxglove.SceneUpdate",
            fx.scene_update(dets([(2.0, 10.0, 3.0, 0.7), (1.0, np.nan, 2.0, 0.2)]), c),
        ),
        (fx.TOPIC_LOG, "foxglove.Log", fx.log_record(T_NS, "error", "boom", "runner")),
    ]
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start(profile="", library="test")
    schema_ids = {
        name: writer.register_schema(name=name, encoding=fx.ENCODING, data=data)
        for name, data in fx.SCHEMAS.items()
    }
    channel_ids = {}
    for topic, schema, _ in written:
        if topic not in channel_ids:
            channel_ids[topic] = writer.register_channel(
                topic=topic, message_encoding=fx.ENCODING, schema_id=schema_ids[schema]
            )
    for seq, (topic, _, payload) in enumerate(written):
        writer.add_message(
            channel_ids[topic],
            log_time=T_NS + seq,
            data=payload,
            publish_time=T_NS + seq,
            sequence=seq,
        )
    writer.finish()

    buf.seek(0)
    reader = make_reader(buf, decoder_factories=[DecoderFactory()])
    read = list(reader.iter_decoded_messages(log_time_order=True))
    assert len(read) == len(written)
    classes = {
        "foxglove.FrameTransform": FrameTransform,
        "foxglove.LaserScan": LaserScan,
        "foxglove.SceneUpdate": SceneUpdate,
        "foxglove.Log": Log,
    }
    for (schema, channel, message, decoded), (topic, name, payload) in zip(read, written):
        assert channel.topic == topic and schema.name == name and schema.encoding == "protobuf"
        assert message.data == payload
        assert decoded.SerializeToString() == classes[name].FromString(payload).SerializeToString()
    scan = read[2].decoded_message
    assert scan.frame_id == "body_frd" and scan.ranges[2] == 5.0 and math.isnan(scan.ranges[12])
    assert scan.intensities[12] == fx.INTENSITY_FREE
    frames = {
        m.decoded_message.child_frame_id: m.decoded_message.parent_frame_id
        for m in read
        if m.channel.topic == fx.TOPIC_TF
    }
    entity = read[3].decoded_message.entities[0]
    for frame in (scan.frame_id, entity.frame_id):  # every drawn frame reaches base_link
        while frame != "base_link":
            frame = frames[frame]
    assert read[4].decoded_message.level == Log.ERROR


# ----------------------------------------------------------------------------------------------
# The layout file
# ----------------------------------------------------------------------------------------------

# The topic part of a message path, as Foxglove's grammar reads it (message-path grammar.ne:
# ``topicName -> slashID:+ | id slashID:* | quotedID``): the topic name is taken verbatim.
_PATH = re.compile(
    r"(?P<topic>(?:/[A-Za-z0-9_]*)+|[A-Za-z0-9_]+(?:/[A-Za-z0-9_]*)*)"
    r"(?P<fields>(?:\.[A-Za-z0-9_]+(?:\[[0-9]*:?[0-9]*\])?)*)"
)
FOXGLOVE_TOPICS = {fx.TOPIC_SCAN, fx.TOPIC_TF, fx.TOPIC_LOG, fx.scene_topic("front")}
NATIVE_TOPICS = {topics.key(name, "front"): t.message_type for name, t in topics.TOPICS.items()}


def path_topic_fields(path):
    m = _PATH.fullmatch(path)
    assert m, f"not a message path: {path}"
    return m["topic"], [f.split("[")[0] for f in m["fields"].split(".")[1:]]


def layout_leaves(node):
    if isinstance(node, str):
        return [node]
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return layout_leaves(node["first"]) + layout_leaves(node["second"])


@pytest.fixture(scope="module")
def layout():
    return json.loads(LAYOUT.read_text())


def test_layout_structure(layout):
    assert {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"} <= set(layout)
    panels = layout["configById"]
    assert sorted(layout_leaves(layout["layout"])) == sorted(panels)
    assert sorted(p.split("!")[0] for p in panels) == ["3D", "Plot", "RawMessages", "RosOut"]


def test_layout_names_only_logged_topics(layout):
    panels = {p.split("!")[0]: c for p, c in layout["configById"].items()}
    three_d = panels["3D"]
    assert three_d["followTf"] == fx.FRAME_BASE_LINK
    assert set(three_d["topics"]) == FOXGLOVE_TOPICS - {fx.TOPIC_LOG}
    assert panels["RosOut"]["topicToRender"] == fx.TOPIC_LOG
    raw_topic, raw_fields = path_topic_fields(panels["RawMessages"]["topicPath"])
    assert (raw_topic, raw_fields) == (topics.key("mavlink_tx"), [])
    plot = panels["Plot"]
    assert plot["xAxisVal"] == "currentCustom"
    frame_fields = wire.PROTO["RadarFrame"].DESCRIPTOR.fields_by_name
    for path in [p["value"] for p in plot["paths"]] + [plot["xAxisPath"]["value"]]:
        topic, fields = path_topic_fields(path)
        assert topic == topics.key("frame", "front") and NATIVE_TOPICS[topic] == "RadarFrame"
        assert len(fields) == 1 and frame_fields[fields[0]].is_repeated
        assert path.endswith("[:]")  # one point per element of the latest message
    assert [path_topic_fields(p["value"])[1] for p in plot["paths"]] == [["profile"]]
    assert path_topic_fields(plot["xAxisPath"]["value"])[1] == ["range_m"]
    assert not any(t.startswith("/") for t in FOXGLOVE_TOPICS | set(NATIVE_TOPICS))


def test_scene_labels_only_the_nearest_detections():
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from avoid.frames import Detection, Detections, RadarConfig
    from replay.foxglove import scene_update

    ranges = [5.0, 1.0, 3.0, 0.5, 4.0, 2.0]
    dets = Detections(
        "front",
        1,
        10,
        11,
        "safa",
        tuple(Detection(i, r, 0.1, 1.0, 0.5) for i, r in enumerate(ranges)),
    )
    (entity,) = SceneUpdate.FromString(
        scene_update(dets, RadarConfig(radar_id="front"), max_labels=3)
    ).entities
    assert len(entity.spheres) == len(ranges)
    assert [t.text.split(" m")[0] for t in entity.texts] == ["1.00", "0.50", "2.00"]
