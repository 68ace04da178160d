"""The message contract: every message of the pipeline, its fields, units and wire numbers.

SI units inside the code (m, rad, s, Hz); centimetres only at the MAVLink encoder. The body
frame is FRD (x forward, y right, z down); azimuth 0 is the nose, positive clockwise seen from
above (the MAVLink convention). Every message carries ``seq``, ``t_sample_ns`` (when the radar
sampled) and ``t_publish_ns`` (when the message was made), both integer nanoseconds.

Each message class lists its protobuf fields in ``WIRE`` (`WireField`: number, protobuf name,
type); the numbers are frozen, because every log already written uses them: a field may be
added with a new number, never renumbered or given another type
(tests/unit/test_golden_log.py reads a log of every message type written before). `MESSAGES`
is the registry `avoid.wire` derives the schemas and the codec from, and the topic table
(`avoid.topics`) the only other place that names a message. Adding a message: a dataclass
here with its ``WIRE`` (which registers it in `MESSAGES`) and a row in the topic table
(docs/ARCHITECTURE.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

import numpy as np


@dataclass(frozen=True)
class WireField:
    """One protobuf field of a message.

    ``kind`` is a scalar type (``double float int64 uint32 uint64 bool string bytes``) or a
    message class (a nested message). The field takes the attribute ``name`` of the message
    unless ``path`` names another (``"mount.yaw_rad"``: an attribute of a nested dataclass,
    flattened); ``role`` says how it maps when not one to one:

    - ``"derived"``: written from a property, ignored when read;
    - ``"present"``: the presence flag of the optional attribute ``path`` (None when unset), whose
      value is the field of role ``"optional"``;
    - ``"rows"``, ``"real"``, ``"imag"``: the row count and the real and imaginary parts of the
      complex [rows, n] array (or None) ``path``.

    A repeated field reads as a numpy array of its type with ``array``, else as a tuple (empty:
    the attribute's default, if it has one); with ``length`` it is optional and must have that
    many values (else None).
    """

    number: int
    name: str
    kind: str | type
    repeated: bool = False
    path: str = ""
    role: str = ""
    array: bool = False
    length: int = 0


def _stamps(first: int = 1) -> tuple[WireField, ...]:
    return (
        WireField(first, "seq", "uint64"),
        WireField(first + 1, "t_sample_ns", "int64"),
        WireField(first + 2, "t_publish_ns", "int64"),
    )


SPEED_OF_LIGHT_M_S = 299_792_458.0
N_SECTORS = 72


@dataclass(frozen=True)
class Mount:
    """Where a radar sits on the vehicle: body-FRD angles [rad] and position [m]."""

    yaw_rad: float = 0.0
    pitch_rad: float = (
        0.0  # positive = nose up (aerospace convention); a radar looking down has < 0
    )
    roll_rad: float = 0.0
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RadarConfig:
    """Chirp and array parameters of one FMCW radar; defaults are the paper's Table I.

    Table I of Safa et al. 2021: L = 256 samples, T_f = 160 ns, N_c = 128 chirps,
    T_c = 80 us, slope 50 MHz/us, d_max = 18.3 m; 77 GHz carrier, 4 RX at lambda/2.
    """

    MESSAGE_VERSION: ClassVar[int] = 1

    radar_id: str = "radar0"
    carrier_hz: float = 77e9
    slope_hz_per_s: float = 50e6 / 1e-6
    sample_period_s: float = 160e-9
    n_samples: int = 256
    n_chirps: int = 128
    chirp_period_s: float = 80e-6
    n_rx: int = 4
    n_tx: int = 1
    mount: Mount = field(default_factory=Mount)

    @property
    def n_virtual(self) -> int:
        """Virtual antennas of the TDM-MIMO array [-]."""
        return self.n_rx * self.n_tx

    @property
    def wavelength_m(self) -> float:
        return SPEED_OF_LIGHT_M_S / self.carrier_hz

    @property
    def bandwidth_hz(self) -> float:
        """Swept bandwidth over the sampled part of the chirp [Hz]."""
        return self.slope_hz_per_s * self.sample_period_s * self.n_samples

    @property
    def range_resolution_m(self) -> float:
        """Width of one range bin, c / (2 B) [m]."""
        return SPEED_OF_LIGHT_M_S / (2.0 * self.bandwidth_hz)

    @property
    def max_range_m(self) -> float:
        """Range of the last bin of a complex (IQ) range FFT, c f_s / (2 slope) [m]."""
        return SPEED_OF_LIGHT_M_S / (2.0 * self.slope_hz_per_s * self.sample_period_s)

    def range_axis_m(self) -> np.ndarray:
        """Range of every bin [m], shape [n_samples]."""
        return np.arange(self.n_samples) * self.range_resolution_m

    WIRE: ClassVar[tuple[WireField, ...]] = (
        WireField(1, "radar_id", "string"),
        WireField(2, "carrier_hz", "double"),
        WireField(3, "slope_hz_per_s", "double"),
        WireField(4, "sample_period_s", "double"),
        WireField(5, "n_samples", "uint32"),
        WireField(6, "n_chirps", "uint32"),
        WireField(7, "chirp_period_s", "double"),
        WireField(8, "n_rx", "uint32"),
        WireField(9, "n_tx", "uint32"),
        WireField(10, "mount_yaw_rad", "double", path="mount.yaw_rad"),
        WireField(11, "mount_pitch_rad", "double", path="mount.pitch_rad"),
        WireField(12, "mount_roll_rad", "double", path="mount.roll_rad"),
        WireField(13, "mount_position_m", "double", repeated=True, path="mount.position_m"),
        WireField(14, "range_resolution_m", "double", role="derived"),
        WireField(15, "max_range_m", "double", role="derived"),
    )


@dataclass(frozen=True)
class RadarFrame:
    """One radar frame: a range profile and, optionally, per-antenna complex range bins.

    ``profile`` is float32[L], linear magnitude (detectors normalise it to max 1 per frame,
    as in the paper). ``bins`` is complex64[V, L]: one complex range bin per virtual antenna,
    for the beamformer, or None when the source has no per-antenna data. ``complete`` is
    False for a frame that the driver assembled with lost samples zero-filled.
    """

    MESSAGE_VERSION: ClassVar[int] = 1

    radar_id: str
    seq: int
    t_sample_ns: int
    t_publish_ns: int
    profile: np.ndarray
    config: RadarConfig
    bins: np.ndarray | None = None
    complete: bool = True  # False: samples were lost (e.g. UDP packets) and zero-filled

    @property
    def range_m(self) -> np.ndarray:
        """Range of every bin of the profile [m] (on the wire for the log's readers)."""
        return np.arange(np.asarray(self.profile).size) * self.config.range_resolution_m

    WIRE: ClassVar[tuple[WireField, ...]] = (
        WireField(1, "radar_id", "string"),
        *_stamps(2),
        WireField(5, "config", RadarConfig),
        WireField(6, "profile", "float", repeated=True, array=True),
        WireField(7, "range_m", "float", repeated=True, role="derived"),
        WireField(8, "n_virtual", "uint32", path="bins", role="rows"),
        WireField(9, "bins_re", "float", repeated=True, path="bins", role="real"),
        WireField(10, "bins_im", "float", repeated=True, path="bins", role="imag"),
        WireField(11, "complete", "bool"),
    )


class Detection(NamedTuple):
    """One detected obstacle of one radar: range [m], azimuth [rad, radar frame, + clockwise].

    A named tuple, not a dataclass: a frame makes tens of these on the per-frame path, and a
    tuple is built several times faster than a frozen dataclass.
    """

    bin: int
    range_m: float
    azimuth_rad: float  # [@invalid nan] when the frame had no per-antenna bins
    score: float
    power: float  # profile magnitude at the bin, normalised to the frame's max [-]

    WIRE = (
        WireField(1, "bin", "uint32"),
        WireField(2, "range_m", "double"),
        WireField(3, "azimuth_rad", "double"),
        WireField(4, "score", "double"),
        WireField(5, "power", "double"),
    )


@dataclass(frozen=True)
class Detections:
    """The detections of one radar frame, with the spec of the detector that made them."""

    MESSAGE_VERSION: ClassVar[int] = 1

    radar_id: str
    seq: int
    t_sample_ns: int
    t_publish_ns: int
    detector: str
    detections: tuple[Detection, ...] = ()

    WIRE: ClassVar[tuple[WireField, ...]] = (
        WireField(1, "radar_id", "string"),
        *_stamps(2),
        WireField(5, "detector", "string"),
        WireField(6, "detections", Detection, repeated=True),
    )


@dataclass(frozen=True)
class ObstacleMap:
    """72-sector body-frame map: ``distances_m[i]`` covers angle_offset + i * increment.

    inf = seen and free, nan = not seen by any radar.
    """

    MESSAGE_VERSION: ClassVar[int] = 1

    seq: int
    t_sample_ns: int
    t_publish_ns: int
    distances_m: np.ndarray  # float64[72] [m] [@invalid nan] [@frame body_frd]
    min_range_m: float
    max_range_m: float
    increment_rad: float = 2.0 * np.pi / N_SECTORS
    angle_offset_rad: float = 0.0

    WIRE: ClassVar[tuple[WireField, ...]] = (
        *_stamps(1),
        WireField(4, "distances_m", "double", repeated=True, array=True),
        WireField(5, "min_range_m", "double"),
        WireField(6, "max_range_m", "double"),
        WireField(7, "increment_rad", "double"),
        WireField(8, "angle_offset_rad", "double"),
    )


@dataclass(frozen=True)
class VehicleState:
    """Attitude [rad] and, when known, altitude above ground [m] and local position [m] (NED
    from the autopilot's origin, MAVLink LOCAL_POSITION_NED) of the vehicle."""

    MESSAGE_VERSION: ClassVar[int] = 1

    seq: int
    t_sample_ns: int
    t_publish_ns: int
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    altitude_agl_m: float | None = None
    armed: bool = False
    position_ned_m: tuple[float, float, float] | None = None  # [m] local NED from the origin

    WIRE: ClassVar[tuple[WireField, ...]] = (
        *_stamps(1),
        WireField(4, "roll_rad", "double"),
        WireField(5, "pitch_rad", "double"),
        WireField(6, "yaw_rad", "double"),
        WireField(7, "has_altitude", "bool", path="altitude_agl_m", role="present"),
        WireField(8, "altitude_agl_m", "double", role="optional"),
        WireField(9, "armed", "bool"),
        WireField(10, "position_ned_m", "double", repeated=True, length=3),
    )


@dataclass(frozen=True)
class Labels:
    """The true obstacle bins of one radar frame (``seq`` and ``t_sample_ns`` are the frame's):
    the simulator's ground truth, or a reviewer's marks added to a log later."""

    MESSAGE_VERSION: ClassVar[int] = 1

    radar_id: str
    seq: int
    t_sample_ns: int
    t_publish_ns: int
    bins: tuple[int, ...] = ()
    source: str = ""  # "sim" | "reviewer" | free text

    WIRE: ClassVar[tuple[WireField, ...]] = (
        WireField(1, "radar_id", "string"),
        *_stamps(2),
        WireField(5, "bins", "uint32", repeated=True),
        WireField(6, "source", "string"),
    )


@dataclass(frozen=True)
class MavlinkTx:
    """One MAVLink packet the bridge sent (its bytes as on the wire), for the log."""

    MESSAGE_VERSION: ClassVar[int] = 1

    seq: int
    t_sample_ns: int  # an OBSTACLE_DISTANCE: its map's sample time; else when it was sent
    t_publish_ns: int
    msg_name: str
    packet: bytes

    WIRE: ClassVar[tuple[WireField, ...]] = (
        *_stamps(1),
        WireField(4, "msg_name", "string"),
        WireField(5, "packet", "bytes"),
    )


@dataclass(frozen=True)
class FrameTiming:
    """When a radar frame arrived and how long the pipeline took to its OBSTACLE_DISTANCE."""

    MESSAGE_VERSION: ClassVar[int] = 1

    radar_id: str
    seq: int
    t_sample_ns: int
    t_publish_ns: int
    arrival_ns: int  # when the frame was read from the source [ns, the service's clock]
    latency_ns: int  # from arrival to the end of the bridge step [ns]

    WIRE: ClassVar[tuple[WireField, ...]] = (
        WireField(1, "radar_id", "string"),
        *_stamps(2),
        WireField(5, "arrival_ns", "int64"),
        WireField(6, "latency_ns", "int64"),
    )


@dataclass(frozen=True)
class NlosTarget:
    """A track of a target out of line of sight (`avoid.multipath.tracker`): its filtered
    plan position [m], the T level of this frame's detection and the cell's threshold, whether
    the track is confirmed, its id, velocity [m/s] and the standard deviations of its position
    [m] (the constant-velocity Kalman filter's). Logs written before the track fields read
    them as 0 (``track_id`` 0 is no track: those logs have one detection per target)."""

    x_m: float
    y_m: float
    t_level: float
    threshold: float
    confirmed: bool
    track_id: int = 0
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    sigma_x_m: float = 0.0
    sigma_y_m: float = 0.0

    WIRE: ClassVar[tuple[WireField, ...]] = (
        WireField(1, "x_m", "double"),
        WireField(2, "y_m", "double"),
        WireField(3, "t_level", "double"),
        WireField(4, "threshold", "double"),
        WireField(5, "confirmed", "bool"),
        WireField(6, "track_id", "uint32"),
        WireField(7, "vx_mps", "double"),
        WireField(8, "vy_mps", "double"),
        WireField(9, "sigma_x_m", "double"),
        WireField(10, "sigma_y_m", "double"),
    )


@dataclass(frozen=True)
class NlosTargets:
    """The NLOS targets of one frame (``seq`` and stamps are the frame's)."""

    MESSAGE_VERSION: ClassVar[int] = 1

    seq: int
    t_sample_ns: int
    t_publish_ns: int
    method: str
    targets: tuple[NlosTarget, ...] = ()

    WIRE: ClassVar[tuple[WireField, ...]] = (
        *_stamps(1),
        WireField(4, "method", "string"),
        WireField(5, "targets", NlosTarget, repeated=True),
    )


@dataclass(frozen=True)
class Status:
    """A node's status line or event, for the log and the live view."""

    MESSAGE_VERSION: ClassVar[int] = 1

    seq: int
    t_sample_ns: int
    t_publish_ns: int
    node: str
    level: str  # "info" | "warning" | "error"
    text: str

    WIRE: ClassVar[tuple[WireField, ...]] = (
        *_stamps(1),
        WireField(4, "node", "string"),
        WireField(5, "level", "string"),
        WireField(6, "text", "string"),
    )


#: Every message on the wire, nested ones included, by its protobuf name (`avoid.wire`): each
#: class of this module with a ``WIRE`` table, in the order they are defined (a new message is
#: registered by being written here; the order of the schema file does not matter to a reader).
MESSAGES: dict[str, type] = {
    name: obj
    for name, obj in list(globals().items())
    if isinstance(obj, type) and obj.__module__ == __name__ and hasattr(obj, "WIRE")
}
