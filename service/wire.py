"""Protobuf payloads of the messages on Zenoh (and, later, in MCAP), built without protoc.

The schemas are written here as a `FileDescriptorProto` (package ``radar_avoid``) so that no
code generation step is needed; `FILE_DESCRIPTOR_SET` is the serialized set an MCAP writer
registers as the schema of every channel. Arrays are packed: a 256-bin float32 profile is
1 kB, a complex [8, 256] bins array 16 kB.

Every message carries ``seq``, ``t_sample_ns`` and ``t_publish_ns`` (DESIGN.md). Distances
use IEEE floats, so inf (seen and free) and nan (not seen) survive the round trip exactly.
"""

from __future__ import annotations

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from avoid.errors import InputError
from avoid.multipath.tracker import NlosTarget, NlosTargets
from avoid.frames import (
    Detection,
    Detections,
    Labels,
    Mount,
    ObstacleMap,
    RadarConfig,
    RadarFrame,
    VehicleState,
)

PACKAGE = "radar_avoid"
_F = descriptor_pb2.FieldDescriptorProto
_T = {"double": _F.TYPE_DOUBLE, "float": _F.TYPE_FLOAT, "int64": _F.TYPE_INT64,
      "uint32": _F.TYPE_UINT32, "uint64": _F.TYPE_UINT64, "bool": _F.TYPE_BOOL,
      "string": _F.TYPE_STRING, "bytes": _F.TYPE_BYTES}

# name -> [(field, type or message name, repeated)]
_SCHEMAS: dict[str, list[tuple[str, str, bool]]] = {
    "RadarConfig": [("radar_id", "string", False), ("carrier_hz", "double", False),
                    ("slope_hz_per_s", "double", False), ("sample_period_s", "double", False),
                    ("n_samples", "uint32", False), ("n_chirps", "uint32", False),
                    ("chirp_period_s", "double", False), ("n_rx", "uint32", False),
                    ("n_tx", "uint32", False), ("mount_yaw_rad", "double", False),
                    ("mount_pitch_rad", "double", False), ("mount_roll_rad", "double", False),
                    ("mount_position_m", "double", True), ("range_resolution_m", "double", False),
                    ("max_range_m", "double", False)],
    "RadarFrame": [("radar_id", "string", False), ("seq", "uint64", False),
                   ("t_sample_ns", "int64", False), ("t_publish_ns", "int64", False),
                   ("config", "RadarConfig", False), ("profile", "float", True),
                   ("range_m", "float", True), ("n_virtual", "uint32", False),
                   ("bins_re", "float", True), ("bins_im", "float", True),
                   ("complete", "bool", False)],
    "Detection": [("bin", "uint32", False), ("range_m", "double", False),
                  ("azimuth_rad", "double", False), ("score", "double", False),
                  ("power", "double", False)],
    "Detections": [("radar_id", "string", False), ("seq", "uint64", False),
                   ("t_sample_ns", "int64", False), ("t_publish_ns", "int64", False),
                   ("detector", "string", False), ("detections", "Detection", True)],
    "ObstacleMap": [("seq", "uint64", False), ("t_sample_ns", "int64", False),
                    ("t_publish_ns", "int64", False), ("distances_m", "double", True),
                    ("min_range_m", "double", False), ("max_range_m", "double", False),
                    ("increment_rad", "double", False), ("angle_offset_rad", "double", False)],
    "VehicleState": [("seq", "uint64", False), ("t_sample_ns", "int64", False),
                     ("t_publish_ns", "int64", False), ("roll_rad", "double", False),
                     ("pitch_rad", "double", False), ("yaw_rad", "double", False),
                     ("has_altitude", "bool", False), ("altitude_agl_m", "double", False),
                     ("armed", "bool", False), ("position_ned_m", "double", True)],
    "MavlinkTx": [("seq", "uint64", False), ("t_sample_ns", "int64", False),
                  ("t_publish_ns", "int64", False), ("msg_name", "string", False),
                  ("packet", "bytes", False)],
    "Labels": [("radar_id", "string", False), ("seq", "uint64", False),
               ("t_sample_ns", "int64", False), ("t_publish_ns", "int64", False),
               ("bins", "uint32", True), ("source", "string", False)],
    "FrameTiming": [("radar_id", "string", False), ("seq", "uint64", False),
                    ("t_sample_ns", "int64", False), ("t_publish_ns", "int64", False),
                    ("arrival_ns", "int64", False), ("latency_ns", "int64", False)],
    "NlosTarget": [("x_m", "double", False), ("y_m", "double", False),
                   ("t_level", "double", False), ("threshold", "double", False),
                   ("confirmed", "bool", False)],
    "NlosTargets": [("seq", "uint64", False), ("t_sample_ns", "int64", False),
                    ("t_publish_ns", "int64", False), ("method", "string", False),
                    ("targets", "NlosTarget", True)],
    "Status": [("seq", "uint64", False), ("t_sample_ns", "int64", False),
               ("t_publish_ns", "int64", False), ("node", "string", False),
               ("level", "string", False), ("text", "string", False)],
}


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(name="radar_avoid.proto", package=PACKAGE,
                                            syntax="proto3")
    for name, fields in _SCHEMAS.items():
        msg = fd.message_type.add(name=name)
        for number, (fname, ftype, repeated) in enumerate(fields, start=1):
            f = msg.field.add(name=fname, number=number,
                              label=_F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL)
            if ftype in _T:
                f.type = _T[ftype]
            else:
                f.type = _F.TYPE_MESSAGE
                f.type_name = f".{PACKAGE}.{ftype}"
    return fd


_FD = _file_descriptor()
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(_FD)
PROTO = {name: message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.{name}"))
         for name in _SCHEMAS}
FILE_DESCRIPTOR_SET = descriptor_pb2.FileDescriptorSet(file=[_FD]).SerializeToString()


def schema_name(message_type: str) -> str:
    """Full protobuf name of one of our messages, e.g. ``radar_avoid.RadarFrame``."""
    return f"{PACKAGE}.{message_type}"


# --------------------------------------------------------------------------- encode


def _config_pb(c: RadarConfig, pb) -> None:
    pb.radar_id = c.radar_id
    pb.carrier_hz, pb.slope_hz_per_s = c.carrier_hz, c.slope_hz_per_s
    pb.sample_period_s, pb.n_samples, pb.n_chirps = c.sample_period_s, c.n_samples, c.n_chirps
    pb.chirp_period_s, pb.n_rx, pb.n_tx = c.chirp_period_s, c.n_rx, c.n_tx
    pb.mount_yaw_rad, pb.mount_pitch_rad = c.mount.yaw_rad, c.mount.pitch_rad
    pb.mount_roll_rad = c.mount.roll_rad
    pb.mount_position_m[:] = list(c.mount.position_m)
    pb.range_resolution_m, pb.max_range_m = c.range_resolution_m, c.max_range_m


def _stamps(pb, m) -> None:
    pb.seq, pb.t_sample_ns, pb.t_publish_ns = int(m.seq), int(m.t_sample_ns), int(m.t_publish_ns)


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _packed_floats(message_type: str, field_name: str, values: np.ndarray) -> bytes:
    """One packed ``repeated float`` field, as protobuf writes it (tag, length, little-endian
    float32s), made from the array's bytes instead of a Python list."""
    data = np.ascontiguousarray(values, dtype="<f4").tobytes()
    if not data:
        return b""
    number = _FIELD_NUMBERS[message_type][field_name]
    return _varint(number << 3 | 2) + _varint(len(data)) + data


_FIELD_NUMBERS = {name: {f[0]: i for i, f in enumerate(fields, start=1)}
                  for name, fields in _SCHEMAS.items()}


def encode(message) -> tuple[str, bytes]:
    """(schema message type, payload bytes) of one of the messages of `avoid.frames`.

    A RadarFrame's arrays are appended as packed fields built from the arrays' bytes (a
    protobuf parser takes fields in any order), 10x faster than filling repeated fields from
    lists; the bytes decode to the same message.
    """
    if isinstance(message, RadarFrame):
        pb = PROTO["RadarFrame"]()
        pb.radar_id = message.radar_id
        _stamps(pb, message)
        _config_pb(message.config, pb.config)
        profile = np.asarray(message.profile, np.float32)
        parts = [b"", _packed_floats("RadarFrame", "profile", profile),
                 _packed_floats("RadarFrame", "range_m",
                                np.arange(profile.size) * message.config.range_resolution_m)]
        if message.bins is not None:
            b = np.asarray(message.bins, np.complex64)
            pb.n_virtual = b.shape[0]
            parts.append(_packed_floats("RadarFrame", "bins_re", b.real))
            parts.append(_packed_floats("RadarFrame", "bins_im", b.imag))
        pb.complete = bool(message.complete)
        parts[0] = pb.SerializeToString()
        return "RadarFrame", b"".join(parts)
    if isinstance(message, Detections):
        pb = PROTO["Detections"]()
        pb.radar_id, pb.detector = message.radar_id, message.detector
        _stamps(pb, message)
        for d in message.detections:
            pb.detections.add(bin=d.bin, range_m=d.range_m, azimuth_rad=d.azimuth_rad,
                              score=d.score, power=d.power)
        return "Detections", pb.SerializeToString()
    if isinstance(message, ObstacleMap):
        pb = PROTO["ObstacleMap"]()
        _stamps(pb, message)
        pb.distances_m[:] = np.asarray(message.distances_m, np.float64).tolist()
        pb.min_range_m, pb.max_range_m = message.min_range_m, message.max_range_m
        pb.increment_rad, pb.angle_offset_rad = message.increment_rad, message.angle_offset_rad
        return "ObstacleMap", pb.SerializeToString()
    if isinstance(message, VehicleState):
        pb = PROTO["VehicleState"]()
        _stamps(pb, message)
        pb.roll_rad, pb.pitch_rad, pb.yaw_rad = message.roll_rad, message.pitch_rad, message.yaw_rad
        pb.has_altitude = message.altitude_agl_m is not None
        pb.altitude_agl_m = message.altitude_agl_m if pb.has_altitude else 0.0
        pb.armed = bool(message.armed)
        if message.position_ned_m is not None:
            pb.position_ned_m[:] = [float(v) for v in message.position_ned_m]
        return "VehicleState", pb.SerializeToString()
    if isinstance(message, NlosTargets):
        pb = PROTO["NlosTargets"](method=message.method)
        _stamps(pb, message)
        for t in message.targets:
            pb.targets.add(x_m=t.x_m, y_m=t.y_m, t_level=t.t_level, threshold=t.threshold,
                           confirmed=t.confirmed)
        return "NlosTargets", pb.SerializeToString()
    if isinstance(message, Labels):
        pb = PROTO["Labels"](radar_id=message.radar_id, bins=[int(b) for b in message.bins],
                             source=message.source)
        _stamps(pb, message)
        return "Labels", pb.SerializeToString()
    raise InputError(f"no wire format for {type(message).__name__}")


def encode_raw(message_type: str, **fields) -> bytes:
    """Payload of a message that has no dataclass (MavlinkTx, FrameTiming, Status)."""
    return PROTO[message_type](**fields).SerializeToString()


# --------------------------------------------------------------------------- decode


def _config(pb) -> RadarConfig:
    return RadarConfig(radar_id=pb.radar_id, carrier_hz=pb.carrier_hz,
                       slope_hz_per_s=pb.slope_hz_per_s, sample_period_s=pb.sample_period_s,
                       n_samples=pb.n_samples, n_chirps=pb.n_chirps,
                       chirp_period_s=pb.chirp_period_s, n_rx=pb.n_rx, n_tx=pb.n_tx,
                       mount=Mount(pb.mount_yaw_rad, pb.mount_pitch_rad, pb.mount_roll_rad,
                                   tuple(pb.mount_position_m) or (0.0, 0.0, 0.0)))


def decode(message_type: str, payload: bytes):
    """The `avoid.frames` message of a payload; `InputError` when it does not parse."""
    if message_type not in PROTO:
        raise InputError(f"unknown message type {message_type!r}")
    pb = PROTO[message_type]()
    try:
        pb.ParseFromString(bytes(payload))
    except Exception as exc:  # protobuf raises its own DecodeError (and others on garbage)
        raise InputError(f"{message_type}: payload does not parse ({exc})") from None
    if message_type == "RadarFrame":
        profile = np.array(pb.profile, np.float32)
        bins = None
        if pb.n_virtual:
            shape = (pb.n_virtual, profile.size)
            bins = (np.array(pb.bins_re, np.float32) + 1j * np.array(pb.bins_im, np.float32))
            if bins.size != shape[0] * shape[1]:
                raise InputError(f"RadarFrame: bins of size {bins.size} for shape {shape}")
            bins = bins.astype(np.complex64).reshape(shape)
        return RadarFrame(pb.radar_id, pb.seq, pb.t_sample_ns, pb.t_publish_ns, profile,
                          _config(pb.config), bins, complete=pb.complete)
    if message_type == "Detections":
        dets = tuple(Detection(d.bin, d.range_m, d.azimuth_rad, d.score, d.power)
                     for d in pb.detections)
        return Detections(pb.radar_id, pb.seq, pb.t_sample_ns, pb.t_publish_ns, pb.detector, dets)
    if message_type == "ObstacleMap":
        return ObstacleMap(pb.seq, pb.t_sample_ns, pb.t_publish_ns, np.array(pb.distances_m),
                           pb.min_range_m, pb.max_range_m, pb.increment_rad, pb.angle_offset_rad)
    if message_type == "VehicleState":
        position = tuple(pb.position_ned_m) if len(pb.position_ned_m) == 3 else None
        return VehicleState(pb.seq, pb.t_sample_ns, pb.t_publish_ns, pb.roll_rad, pb.pitch_rad,
                            pb.yaw_rad, pb.altitude_agl_m if pb.has_altitude else None, pb.armed,
                            position)
    if message_type == "NlosTargets":
        return NlosTargets(pb.seq, pb.t_sample_ns, pb.t_publish_ns, pb.method, tuple(
            NlosTarget(t.x_m, t.y_m, t.t_level, t.threshold, t.confirmed) for t in pb.targets))
    if message_type == "Labels":
        return Labels(pb.radar_id, pb.seq, pb.t_sample_ns, pb.t_publish_ns, tuple(pb.bins),
                      pb.source)
    return pb  # MavlinkTx, FrameTiming, Status: the protobuf object itself
