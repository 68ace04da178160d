"""ObstacleMap -> OBSTACLE_DISTANCE fields, and the bridge's parameters (pure, no I/O).

Rules and sources: docs/MAVLINK.md, which names the public sources (MAVLink's common.xml,
ArduPilot's ``AP_Proximity_MAV.cpp``, PX4's ``mavlink_receiver.cpp`` and
``CollisionPrevention.cpp``) and the parameter references of both autopilots: what is said
below of ArduPilot, PX4 or the spec comes from these, of SITL from ``tests/sitl/``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from avoid.errors import InputError
from avoid.frames import N_SECTORS, ObstacleMap

UINT16_MAX = 65535
MAV_FRAME_BODY_FRD = 12
MAV_DISTANCE_SENSOR_RADAR = 3
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_OBSTACLE_AVOIDANCE = 196
MIN_INCREMENT_DEG = 5.0  # PX4 reads out of bounds below 5 deg (mavlink_receiver.cpp)
AP_FACE_DEG = 45.0  # ArduPilot's proximity faces: 8 of 45 deg, face 0 centred on the nose


@dataclass(frozen=True)
class BridgeParams:
    """Parameters of the MAVLink bridge.

    Parameters
    ----------
    rate_hz : float
        OBSTACLE_DISTANCE rate while the radar is fresh; both autopilots time out after
        500 ms, so 10-20 Hz.
    stale_after_s : float
        A map older than this (by receipt time) is stale: OBSTACLE_DISTANCE stops.
    min_cm, max_cm : int or None
        Reported sensor limits [cm]; None takes them from each ObstacleMap (honest limits:
        PX4 derives its stand-off from min_distance and its speed cap from max_distance).
    system_id : int or None
        Our MAVLink system id; None follows the autopilot's (1 until one is seen).
    component_id : int
        196 = MAV_COMP_ID_OBSTACLE_AVOIDANCE (ArduPilot, PX4; SITL accepts it); never 1.
    signing_key_hex : str or None
        64 hex digits (32 bytes): sign every outgoing message with this key.
    require_signing : bool
        Drop incoming unsigned or badly signed messages (needs ``signing_key_hex``).
    heartbeat_hz : float
        HEARTBEAT rate (1 Hz).
    state_hz : float
        The rate the bridge asks the autopilot to stream its state at (ATTITUDE,
        LOCAL_POSITION_NED, GLOBAL_POSITION_INT; MAV_CMD_SET_MESSAGE_INTERVAL); 0 = do not
        ask (the autopilot's stream parameters are then the only source).
    """

    rate_hz: float = 15.0
    stale_after_s: float = 0.3
    min_cm: int | None = None
    max_cm: int | None = None
    system_id: int | None = None
    component_id: int = MAV_COMP_ID_OBSTACLE_AVOIDANCE
    signing_key_hex: str | None = None
    require_signing: bool = False
    heartbeat_hz: float = 1.0
    state_hz: float = 20.0

    def __post_init__(self):
        if not (0.0 < self.rate_hz <= 100.0):
            raise InputError(f"mavlink rate_hz must be in (0, 100], got {self.rate_hz}")
        if not (0.0 < self.stale_after_s <= 10.0):
            raise InputError(f"mavlink stale_after_s must be in (0, 10], got {self.stale_after_s}")
        if not (0.0 <= self.state_hz <= 100.0):
            raise InputError(f"mavlink state_hz must be in [0, 100], got {self.state_hz}")
        if not (0.0 < self.heartbeat_hz <= 10.0):
            raise InputError(f"mavlink heartbeat_hz must be in (0, 10], got {self.heartbeat_hz}")
        if (self.min_cm is None) != (self.max_cm is None):
            raise InputError("mavlink min_cm and max_cm must be given together or not at all")
        if self.min_cm is not None:
            _check_limits(self.min_cm, self.max_cm)
        if self.system_id is not None and not (1 <= self.system_id <= 255):
            raise InputError(f"mavlink system_id must be in 1..255, got {self.system_id}")
        if not (2 <= self.component_id <= 255):
            raise InputError(
                f"mavlink component_id must be in 2..255 (1 is the autopilot), "
                f"got {self.component_id}"
            )
        if self.signing_key_hex is not None:
            signing_key_bytes(self.signing_key_hex)
        if self.require_signing and self.signing_key_hex is None:
            raise InputError("mavlink require_signing needs signing_key_hex")


def signing_key_bytes(key_hex: str) -> bytes:
    """The 32-byte MAVLink 2 signing key of 64 hex digits; InputError otherwise."""
    try:
        key = bytes.fromhex(key_hex)
    except ValueError:
        raise InputError("mavlink signing key is not hexadecimal") from None
    if len(key) != 32:
        raise InputError(f"mavlink signing key must be 32 bytes (64 hex digits), got {len(key)}")
    return key


def _check_limits(min_cm: int, max_cm: int) -> None:
    if not (isinstance(min_cm, (int, np.integer)) and isinstance(max_cm, (int, np.integer))):
        raise InputError(f"min_cm/max_cm must be integers, got {min_cm!r}, {max_cm!r}")
    # min >= 1 so a clamped obstacle is never 0; max + 1 must stay below UINT16_MAX.
    if not (1 <= min_cm < max_cm <= UINT16_MAX - 2):
        raise InputError(
            f"need 1 <= min_cm < max_cm <= {UINT16_MAX - 2}, got min_cm={min_cm}, max_cm={max_cm}"
        )


def map_limits_cm(obstacle_map: ObstacleMap) -> tuple[int, int]:
    """The map's own range limits in whole centimetres: (ceil(min), floor(max)), min >= 1."""
    min_cm = max(1, math.ceil(round(obstacle_map.min_range_m * 100.0, 6)))
    max_cm = math.floor(round(obstacle_map.max_range_m * 100.0, 6))
    return min_cm, max_cm


def encode_obstacle_distance(
    obstacle_map: ObstacleMap,
    *,
    min_cm: int,
    max_cm: int,
    time_usec: int,
    angle_offset_deg: float = 0.0,
) -> dict:
    """The exact OBSTACLE_DISTANCE (id 330) fields for one ObstacleMap.

    ==========================  ================================  ============================
    Map value (metres)          ``distances[i]`` (cm)              Why
    ==========================  ================================  ============================
    finite d >= 0 (obstacle)    clamp(floor(100 d), min, max - 1)  ArduPilot drops 0, < min
                                                                   and > max; PX4 takes
                                                                   ``>= max`` as free
    d == 0                      min_distance (never 0)             ArduPilot drops 0
    inf (seen, free)            max_distance + 1                   spec "no obstacle"; PX4
                                                                   free; ArduPilot drops
    nan (not seen)              UINT16_MAX                         spec unknown; PX4 blocks
                                                                   unless CP_GO_NO_DATA
    ==========================  ================================  ============================

    Other fields: ``increment_f`` = map increment in degrees (> 0, clockwise; PX4 reads it
    only if > 0, ArduPilot if != 0) and ``increment`` = the same rounded to uint8, for
    MAVLink 1 readers and PX4 builds that ignore ``increment_f`` (mavlink/mavros#1361);
    ``angle_offset`` = map offset + ``angle_offset_deg``, a multiple of the increment (PX4's
    mapping is wrong otherwise), and then moved by whole bins (the distances rotated
    with it) so that the array's first bin is the first bin of ArduPilot's front face: the
    smallest bin angle >= -22.5 deg (-20 deg for 5-degree bins). ArduPilot 4.x
    (``AP_Proximity_MAV.cpp``, ``handle_obstacle_distance_msg``) walks the bins in array
    order, keeps a running minimum per 45-degree face (``get_face(yaw) = wrap_360(yaw + 22.5)
    / 45``) and stores it whenever the face changes; an array starting at 0 deg visits face 0
    twice (0..20 deg first, 340..355 deg last) and the second visit overwrites the first, so
    what is ahead-right would be lost. PX4 reads any offset as given; ``frame`` = MAV_FRAME_BODY_FRD (12; ArduPilot
    ignores it, PX4 rotates north-aligned frames by yaw); ``sensor_type`` =
    MAV_DISTANCE_SENSOR_RADAR (3); ``min_distance``/``max_distance`` the honest sensor limits
    (PX4 stand-off and speed cap); ``time_usec`` is passed through (both autopilots
    ignore it and use receipt time).

    Parameters
    ----------
    obstacle_map : ObstacleMap
        72 distances [m], inf = seen and free, nan = not seen; increment >= 5 deg.
    min_cm, max_cm : int
        Sensor limits [cm], 1 <= min_cm < max_cm <= 65533.
    time_usec : int
        Timestamp [us], 0 <= time_usec < 2**64.
    angle_offset_deg : float
        Added to the map's angle offset [deg, clockwise from the nose].

    Returns
    -------
    dict
        Keyword arguments of pymavlink's ``MAVLink_obstacle_distance_message``.

    Raises
    ------
    InputError
        Wrong number of distances, a negative or -inf distance, bad limits, an increment
        below 5 deg or above 255 deg, or an offset that is not a multiple of the increment.
    """
    _check_limits(min_cm, max_cm)
    if not (0 <= int(time_usec) < 2**64):
        raise InputError(f"time_usec out of uint64 range: {time_usec}")
    d_m = np.asarray(obstacle_map.distances_m, dtype=np.float64)
    if d_m.shape != (N_SECTORS,):
        raise InputError(f"ObstacleMap needs {N_SECTORS} distances, got shape {d_m.shape}")
    if np.any(d_m < 0.0):  # nan compares False; -inf is caught here
        raise InputError("ObstacleMap has negative distances")
    increment_deg = math.degrees(obstacle_map.increment_rad)
    if not (MIN_INCREMENT_DEG - 1e-6 <= increment_deg <= 255.0):
        raise InputError(f"increment must be in [5, 255] deg, got {increment_deg:.4g}")
    offset_deg = math.degrees(obstacle_map.angle_offset_rad) + float(angle_offset_deg)
    steps = offset_deg / increment_deg
    if not math.isfinite(steps) or abs(steps - round(steps)) > 1e-6:
        raise InputError(
            f"angle_offset {offset_deg:.4g} deg is not a multiple of the increment "
            f"{increment_deg:.4g} deg (PX4 maps such data wrongly)"
        )
    offset_deg = round(steps) * increment_deg
    # ArduPilot's faces: the array starts on the first bin of its front face (see below)
    shift = math.ceil(round((-AP_FACE_DEG / 2.0 - offset_deg) / increment_deg, 6)) % N_SECTORS
    d_m = np.roll(d_m, -shift)
    offset_deg += shift * increment_deg
    offset_deg = (offset_deg + 180.0) % 360.0 - 180.0

    out = np.full(N_SECTORS, UINT16_MAX, dtype=np.int64)
    finite = np.isfinite(d_m)
    # floor(): a reported obstacle is never farther than measured (1e-6 guards 0.29*100).
    cm = np.floor(np.where(finite, d_m, 0.0) * 100.0 + 1e-6)
    out[finite] = np.clip(cm[finite], min_cm, max_cm - 1).astype(np.int64)
    out[np.isposinf(d_m)] = max_cm + 1
    return {
        "time_usec": int(time_usec),
        "sensor_type": MAV_DISTANCE_SENSOR_RADAR,
        "distances": [int(v) for v in out],
        "increment": int(round(increment_deg)),
        "min_distance": int(min_cm),
        "max_distance": int(max_cm),
        "increment_f": float(increment_deg),
        "angle_offset": float(offset_deg),
        "frame": MAV_FRAME_BODY_FRD,
    }


def packet_payload(packet: bytes) -> bytes:
    """The payload of one MAVLink 1 or 2 packet, trailing zero bytes removed.

    MAVLink 2 truncates a payload's trailing zeros on the wire and MAVLink 1 does not, so
    stripping them makes the fields' bytes comparable whichever was sent (the payload, not the
    header: sequence number, ids and signature differ between two sends of the same fields).

    Raises
    ------
    InputError
        Not a MAVLink packet (unknown start byte, or shorter than its header says).
    """
    data = bytes(packet)
    if len(data) < 2 or data[0] not in (0xFD, 0xFE):
        raise InputError("not a MAVLink packet (start byte)")
    header = 10 if data[0] == 0xFD else 6
    n = data[1]
    if len(data) < header + n:
        raise InputError(f"MAVLink packet of {len(data)} bytes, its header says {header + n}+")
    return data[header : header + n].rstrip(b"\0")


def obstacle_distance_time_usec(packet: bytes) -> int:
    """``time_usec`` of an OBSTACLE_DISTANCE packet (the first field of its payload)."""
    return int.from_bytes(packet_payload(packet)[:8].ljust(8, b"\0"), "little")


def obstacle_distance_payload(fields: dict) -> bytes:
    """The MAVLink 2 payload of OBSTACLE_DISTANCE ``fields`` as `packet_payload` returns it:
    the bytes a replay compares with those logged, whatever the header said."""
    from pymavlink.dialects.v20 import common  # (~40 ms to import: only to decode a payload)

    msg = common.MAVLink_obstacle_distance_message(**fields)
    return packet_payload(msg.pack(common.MAVLink(None, srcSystem=1, srcComponent=1)))


def decode_obstacle_distance_payload(payload: bytes) -> dict:
    """Fields of an OBSTACLE_DISTANCE payload (as `packet_payload` gives it), ``distances`` a
    list of 72 centimetre values."""
    from pymavlink.dialects.v20 import common  # (~40 ms to import: only to decode a payload)

    cls = common.MAVLink_obstacle_distance_message
    size = cls.unpacker.size
    if len(payload) > size:
        raise InputError(f"OBSTACLE_DISTANCE payload of {len(payload)} bytes (at most {size})")
    values = list(cls.unpacker.unpack(bytes(payload).ljust(size, b"\0")))
    out, i = {}, 0
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
        if n:
            out[name], i = values[i : i + n], i + n
        else:
            out[name], i = values[i], i + 1
    return out
