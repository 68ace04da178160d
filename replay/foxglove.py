"""The project's messages as Foxglove messages, so that a flight log opens in Foxglove's panels.

Pure conversions to serialized protobuf of the official Foxglove schemas
(``foxglove_schemas_protobuf``); no file I/O, no Zenoh. The logger writes each payload on its
topic below with the schema of `SCHEMAS` (schema name = message type name, encoding
``"protobuf"``), beside the native channels of `avoid.wire`.

======================  ============================  ==========================
topic                   schema                        made by
======================  ============================  ==========================
``TOPIC_SCAN``          ``foxglove.LaserScan``        `laser_scan`
``scene_topic(id)``     ``foxglove.SceneUpdate``      `scene_update`
``TOPIC_TF``            ``foxglove.FrameTransform``   `frame_transforms`
``TOPIC_LOG``           ``foxglove.Log``              `log_record`
======================  ============================  ==========================

Frames (all right-handed):

- ``base_link``: the vehicle, FLU (x forward, y left, z up), the frame Foxglove's 3D panel
  expects; the root of the tree.
- ``body_frd``: the vehicle, FRD (x forward, y right, z down), MAVLink's body frame and the
  frame of `avoid.frames.ObstacleMap`. base_link -> body_frd is a half turn about x.
- ``radar_<id>``: a radar, x on the boresight, y to its right, z down (`avoid.sectors`).
  body_frd -> radar_<id> is the radar's `Mount`: rotation ``Rz(yaw) Ry(pitch) Rx(roll)``
  (`avoid.sectors.rotation_rpy`) and position [m].

A `FrameTransform` from parent to child maps child coordinates to parent ones,
``p_parent = R(q) p_child + t``, which is exactly what a mount rotation and position do.
"""

from __future__ import annotations

import logging
import math
import numbers
import re

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.duration_pb2 import Duration
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.schema import build_file_descriptor_set

from avoid.errors import InputError
from avoid.frames import Detections, Mount, ObstacleMap, RadarConfig
from avoid.sectors import rotation_rpy

__all__ = [
    "SCHEMAS",
    "ENCODING",
    "TOPIC_SCAN",
    "TOPIC_TF",
    "TOPIC_LOG",
    "scene_topic",
    "FRAME_BASE_LINK",
    "FRAME_BODY_FRD",
    "radar_frame",
    "SCENE_LIFETIME_S",
    "SPHERE_SIZE_M",
    "INTENSITY_OBSTACLE",
    "INTENSITY_FREE",
    "INTENSITY_UNKNOWN",
    "timestamp",
    "quaternion_from_matrix",
    "frame_transforms",
    "laser_scan",
    "scene_update",
    "log_record",
]

#: Message type name -> serialized ``FileDescriptorSet`` (with its dependencies, e.g.
#: google/protobuf/timestamp.proto): the MCAP schema of each Foxglove topic, named by the key.
SCHEMAS: dict[str, bytes] = {
    cls.DESCRIPTOR.full_name: build_file_descriptor_set(cls).SerializeToString()
    for cls in (LaserScan, FrameTransform, SceneUpdate, Log)
}
ENCODING = "protobuf"  # MCAP schema encoding and channel message encoding

TOPIC_SCAN = "foxglove/obstacles/scan"
TOPIC_TF = "foxglove/tf"
TOPIC_LOG = "foxglove/log"

FRAME_BASE_LINK = "base_link"
FRAME_BODY_FRD = "body_frd"

SCENE_LIFETIME_S = 0.2  # a radar's detections vanish this long after their sample time
SPHERE_SIZE_M = 0.15
_LIFETIME = divmod(round(SCENE_LIFETIME_S * 1e9), 1_000_000_000)  # (s, ns)

# LaserScan intensities: what each sector is (its range is NaN unless it holds an obstacle).
INTENSITY_OBSTACLE = 1.0
INTENSITY_FREE = 0.0  # seen and free (inf in the map)
INTENSITY_UNKNOWN = -1.0  # not seen by any radar (nan in the map)

_RADAR_ID = re.compile(r"[A-Za-z0-9_-]+")  # as service.config allows
_MAX_T_NS = 2**63 - 1
_BASE_LINK_TO_BODY_FRD = (1.0, 0.0, 0.0, 0.0)  # (x, y, z, w): half turn about x
_COLOUR_NO_AZIMUTH = Color(r=0.2, g=0.6, b=1.0, a=0.9)
_COLOUR_TEXT = Color(r=1.0, g=1.0, b=1.0, a=1.0)
_TEXT_FONT_PX = 14.0
_TEXT_LIFT_M = 0.2  # text above its sphere (-z in the FRD radar frame)
_LEVELS = {
    "debug": Log.DEBUG,
    "info": Log.INFO,
    "warning": Log.WARNING,
    "warn": Log.WARNING,
    "error": Log.ERROR,
    "fatal": Log.FATAL,
    "critical": Log.FATAL,
}
_PY_LEVELS = (
    (logging.CRITICAL, Log.FATAL),
    (logging.ERROR, Log.ERROR),
    (logging.WARNING, Log.WARNING),
    (logging.INFO, Log.INFO),
    (1, Log.DEBUG),
)


def scene_topic(radar_id: str) -> str:
    """Topic of the `scene_update` of radar ``radar_id``: ``foxglove/radar/<id>/scene``."""
    return f"foxglove/radar/{_radar_id(radar_id)}/scene"


def radar_frame(radar_id: str) -> str:
    """Frame id of radar ``radar_id``: ``radar_<id>``."""
    return f"radar_{_radar_id(radar_id)}"


def timestamp(t_ns: int) -> tuple[int, int]:
    """Split integer nanoseconds into Foxglove's (sec, nsec).

    Negative times are rejected rather than normalised: MCAP log times are unsigned and every
    stamp of the project counts from the Unix epoch.

    Parameters
    ----------
    t_ns : int
        Time [ns], 0 <= t_ns < 2**63.

    Returns
    -------
    sec, nsec : int
        ``t_ns == sec * 10**9 + nsec`` with 0 <= nsec < 10**9.

    Examples
    --------
    >>> timestamp(1_700_000_000_123_456_789)
    (1700000000, 123456789)
    """
    if isinstance(t_ns, bool) or not isinstance(t_ns, numbers.Integral):
        raise InputError(f"t_ns must be an integer [ns], got {t_ns!r}")
    t_ns = int(t_ns)
    if not 0 <= t_ns <= _MAX_T_NS:
        raise InputError(f"t_ns must be in [0, 2**63) [ns], got {t_ns}")
    return divmod(t_ns, 1_000_000_000)


def quaternion_from_matrix(rotation) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix, with w >= 0 (Shepperd's method).

    Parameters
    ----------
    rotation : array_like
        float[3, 3], orthonormal with determinant +1 (to 1e-6).

    Returns
    -------
    tuple of float
        (x, y, z, w): ``R v`` equals ``q v q*``.

    Examples
    --------
    >>> import numpy as np
    >>> [round(c, 4) for c in quaternion_from_matrix(rotation_rpy(0.0, 0.0, np.pi / 2))]
    [0.0, 0.0, 0.7071, 0.7071]
    """
    try:
        r = np.asarray(rotation, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"rotation must be a 3x3 matrix of numbers: {exc}") from None
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise InputError(f"rotation must be a finite 3x3 matrix, got shape {r.shape}")
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise InputError("rotation must be orthonormal with determinant +1")
    trace = np.trace(r)
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4)
    elif r[0, 0] >= r[1, 1] and r[0, 0] >= r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = (s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s)
    elif r[1, 1] >= r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4, (r[1, 0] - r[0, 1]) / s)
    q = np.asarray(q) / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(c) + 0.0 for c in q)  # + 0.0: no negative zeros


def frame_transforms(radar_configs: dict[str, RadarConfig], t_ns: int) -> list[bytes]:
    """The transform tree: base_link -> body_frd, then body_frd -> radar_<id> per radar.

    Parameters
    ----------
    radar_configs : dict of str to RadarConfig
        Radar id -> its config; each key must equal the config's ``radar_id``. Its `Mount`
        gives the rotation radar -> body (``rotation_rpy(roll, pitch, yaw)``) and the radar's
        position in body_frd [m].
    t_ns : int
        Stamp of every transform [ns] (see `timestamp`).

    Returns
    -------
    list of bytes
        Serialized ``foxglove.FrameTransform``, base_link -> body_frd first, then the radars
        in the dict's order; publish each on ``TOPIC_TF``.
    """
    if not isinstance(radar_configs, dict):
        raise InputError(
            f"radar_configs must be a dict of radar id to RadarConfig, got "
            f"{type(radar_configs).__name__}"
        )
    stamp = _stamp(t_ns)
    out = [
        _transform(stamp, FRAME_BASE_LINK, FRAME_BODY_FRD, (0.0, 0.0, 0.0), _BASE_LINK_TO_BODY_FRD)
    ]
    for radar_id, config in radar_configs.items():
        if not isinstance(config, RadarConfig):
            raise InputError(
                f"radar_configs[{radar_id!r}] must be a RadarConfig, got {type(config).__name__}"
            )
        if radar_id != config.radar_id:
            raise InputError(
                f"radar_configs key {radar_id!r} differs from its radar_id {config.radar_id!r}"
            )
        mount = config.mount
        if not isinstance(mount, Mount):
            raise InputError(f"radar {radar_id!r}: mount must be a Mount")
        q = quaternion_from_matrix(rotation_rpy(mount.roll_rad, mount.pitch_rad, mount.yaw_rad))
        out.append(
            _transform(
                stamp,
                FRAME_BODY_FRD,
                radar_frame(radar_id),
                _position(mount.position_m, f"radar {radar_id!r} position_m"),
                q,
            )
        )
    return out


def laser_scan(obstacle_map: ObstacleMap) -> bytes:
    """The sector map as a ``foxglove.LaserScan`` in body_frd, one point per sector.

    Point ``i`` is at bearing ``angle_offset_rad + i * increment_rad``. body_frd has z down, so
    Foxglove's positive rotation about z is clockwise seen from above: MAVLink's bearing, which
    needs no negation. ``end_angle`` is the bearing of the last point (not 2 pi).

    Parameters
    ----------
    obstacle_map : ObstacleMap
        ``distances_m`` [m]: finite >= 0 (an obstacle), inf (seen and free) or nan (not seen).

    Returns
    -------
    bytes
        Serialized ``foxglove.LaserScan`` stamped ``t_sample_ns``; publish on ``TOPIC_SCAN``.
        ``ranges`` [m] holds the obstacle distances and NaN for free and unseen sectors (no
        point drawn); ``intensities`` tells them apart: ``INTENSITY_OBSTACLE`` (1),
        ``INTENSITY_FREE`` (0), ``INTENSITY_UNKNOWN`` (-1).
    """
    if not isinstance(obstacle_map, ObstacleMap):
        raise InputError(f"expected an ObstacleMap, got {type(obstacle_map).__name__}")
    try:
        d = np.asarray(obstacle_map.distances_m, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"distances_m must be numbers [m]: {exc}") from None
    if d.ndim != 1 or d.size == 0:
        raise InputError(f"distances_m must be a non-empty 1-D array, got shape {d.shape}")
    if np.any(d < 0):  # nan compares False; -inf is caught
        raise InputError("distances_m must be >= 0, inf (free) or nan (not seen)")
    inc, offset = (
        _finite(obstacle_map.increment_rad, "increment_rad"),
        _finite(obstacle_map.angle_offset_rad, "angle_offset_rad"),
    )
    if inc <= 0:
        raise InputError(f"increment_rad must be > 0, got {inc}")
    obstacle = np.isfinite(d)
    intensity = np.where(
        obstacle, INTENSITY_OBSTACLE, np.where(np.isnan(d), INTENSITY_UNKNOWN, INTENSITY_FREE)
    )
    msg = LaserScan(
        timestamp=_stamp(obstacle_map.t_sample_ns),
        frame_id=FRAME_BODY_FRD,
        pose=_pose((0.0, 0.0, 0.0)),
        start_angle=offset,
        end_angle=offset + inc * (d.size - 1),
        ranges=np.where(obstacle, d, np.nan).tolist(),
        intensities=intensity.tolist(),
    )
    return msg.SerializeToString()


def scene_update(detections: Detections, config: RadarConfig, max_labels: int = 5) -> bytes:
    """One radar's detections as a ``foxglove.SceneUpdate``: a sphere each, and a label on the
    ``max_labels`` nearest (labels on all of a cluttered frame hide each other and cost as
    much as the spheres).

    The entity ``detections/<radar_id>`` is drawn in frame ``radar_<radar_id>``: x on the
    boresight, y to the radar's right, z down. Azimuth is positive clockwise seen from above
    (towards +y), so a detection at range r and azimuth az is the sphere at
    ``(r cos az, r sin az, 0)``. Without per-antenna data (az NaN) the sphere is on the
    boresight, ``(r, 0, 0)``, in blue; others go from yellow (power 0) to red (power 1). The
    label reads range and score. The entity is frame-locked and lives ``SCENE_LIFETIME_S``
    after ``t_sample_ns``; a frame without detections replaces it with an empty one.

    Parameters
    ----------
    detections : Detections
        Ranges finite >= 0 [m]; azimuths finite or NaN [rad]; scores and powers finite.
    config : RadarConfig
        The config of the radar that made them (same ``radar_id``).
    max_labels : int
        Labels drawn, nearest detections first (0: none).

    Returns
    -------
    bytes
        Serialized ``foxglove.SceneUpdate``; publish on ``scene_topic(radar_id)``.
    """
    if not isinstance(detections, Detections):
        raise InputError(f"expected Detections, got {type(detections).__name__}")
    if not isinstance(config, RadarConfig):
        raise InputError(f"expected a RadarConfig, got {type(config).__name__}")
    if detections.radar_id != config.radar_id:
        raise InputError(
            f"detections of radar {detections.radar_id!r} with the config of {config.radar_id!r}"
        )
    entity = SceneEntity(
        timestamp=_stamp(detections.t_sample_ns),
        frame_id=radar_frame(config.radar_id),
        id=f"detections/{config.radar_id}",
        lifetime=Duration(seconds=_LIFETIME[0], nanos=_LIFETIME[1]),
        frame_locked=True,
        metadata=[
            KeyValuePair(key="detector", value=str(detections.detector)),
            KeyValuePair(key="seq", value=str(detections.seq)),
        ],
    )
    by_range = sorted(
        range(len(detections.detections)), key=lambda j: detections.detections[j].range_m
    )
    labelled = set(by_range[: max(int(max_labels), 0)])
    for i, det in enumerate(detections.detections):
        r, az = _finite(det.range_m, f"detection {i} range_m"), float(det.azimuth_rad)
        score, power = (
            _finite(det.score, f"detection {i} score"),
            _finite(det.power, f"detection {i} power"),
        )
        if r < 0:
            raise InputError(f"detection {i} range_m must be >= 0, got {r}")
        if math.isinf(az):
            raise InputError(f"detection {i} azimuth_rad must be finite or nan, got {az}")
        if math.isnan(az):
            xyz, colour = (r, 0.0, 0.0), _COLOUR_NO_AZIMUTH
        else:
            p = min(max(power, 0.0), 1.0)
            xyz, colour = (
                (r * math.cos(az), r * math.sin(az), 0.0),
                Color(r=1.0, g=1.0 - p, b=0.0, a=0.9),
            )
        entity.spheres.add(
            pose=_pose(xyz),
            color=colour,
            size=Vector3(x=SPHERE_SIZE_M, y=SPHERE_SIZE_M, z=SPHERE_SIZE_M),
        )
        if i in labelled:
            entity.texts.add(
                pose=_pose((xyz[0], xyz[1], -_TEXT_LIFT_M)),
                billboard=True,
                font_size=_TEXT_FONT_PX,
                scale_invariant=True,
                color=_COLOUR_TEXT,
                text=f"{r:.2f} m, score {score:.3g}",
            )
    return SceneUpdate(entities=[entity]).SerializeToString()


def log_record(
    t_ns: int, level: str | int, message: str, name: str, file: str = "", line: int = 0
) -> bytes:
    """A log line as a ``foxglove.Log`` for Foxglove's Log panel.

    Parameters
    ----------
    t_ns : int
        When it was logged [ns] (see `timestamp`).
    level : str or int
        A Python logging level (an int maps to the highest standard level not above it:
        DEBUG..CRITICAL -> DEBUG..FATAL, a custom 25 -> INFO, NOTSET 0 -> UNKNOWN) or, in any
        case, ``"debug"``, ``"info"``, ``"warning"`` (``"warn"``), ``"error"``, ``"fatal"``
        (``"critical"``).
    message, name : str
        The text and the logger or node name.
    file : str
        Source file, "" if unknown.
    line : int
        Line in ``file``, 0 if unknown, < 2**32.

    Returns
    -------
    bytes
        Serialized ``foxglove.Log``; publish on ``TOPIC_LOG``.
    """
    for label, value in (("message", message), ("name", name), ("file", file)):
        if not isinstance(value, str):
            raise InputError(f"{label} must be a str, got {type(value).__name__}")
    if isinstance(line, bool) or not isinstance(line, numbers.Integral) or not 0 <= line < 2**32:
        raise InputError(f"line must be an integer in [0, 2**32), got {line!r}")
    return Log(
        timestamp=_stamp(t_ns),
        level=_level(level),
        message=message,
        name=name,
        file=file,
        line=int(line),
    ).SerializeToString()


def _level(level) -> int:
    if isinstance(level, str):
        if level.lower() not in _LEVELS:
            raise InputError(f"unknown log level {level!r}; expected one of {sorted(_LEVELS)}")
        return _LEVELS[level.lower()]
    if isinstance(level, bool) or not isinstance(level, numbers.Integral) or level < 0:
        raise InputError(f"level must be a level name or a logging level >= 0, got {level!r}")
    return next((fox for py, fox in _PY_LEVELS if level >= py), Log.UNKNOWN)


def _radar_id(radar_id) -> str:
    if not isinstance(radar_id, str) or not _RADAR_ID.fullmatch(radar_id):
        raise InputError(f"radar id must match [A-Za-z0-9_-]+, got {radar_id!r}")
    return radar_id


def _finite(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise InputError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _position(position_m, name: str) -> tuple[float, float, float]:
    if not isinstance(position_m, (tuple, list, np.ndarray)) or len(position_m) != 3:
        raise InputError(f"{name} must be 3 numbers [m], got {position_m!r}")
    return tuple(_finite(v, name) for v in position_m)


def _stamp(t_ns) -> Timestamp:
    sec, nsec = timestamp(t_ns)
    return Timestamp(seconds=sec, nanos=nsec)


def _pose(xyz) -> Pose:
    return Pose(position=Vector3(x=xyz[0], y=xyz[1], z=xyz[2]), orientation=Quaternion(w=1.0))


def _transform(stamp, parent: str, child: str, xyz, q) -> bytes:
    return FrameTransform(
        timestamp=stamp,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=xyz[0], y=xyz[1], z=xyz[2]),
        rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    ).SerializeToString()
