"""The typed messages of the pipeline (DESIGN.md, "Messages").

SI units inside the code (m, rad, s, Hz); centimetres only at the MAVLink encoder. The body
frame is FRD (x forward, y right, z down); azimuth 0 is the nose, positive clockwise seen from
above (the MAVLink convention). Every message carries ``seq``, ``t_sample_ns`` (when the radar
sampled) and ``t_publish_ns`` (when the message was made), both integer nanoseconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

import numpy as np

SPEED_OF_LIGHT_M_S = 299_792_458.0
N_SECTORS = 72


@dataclass(frozen=True)
class Mount:
    """Where a radar sits on the vehicle: body-FRD angles [rad] and position [m]."""

    yaw_rad: float = 0.0
    pitch_rad: float = 0.0  # positive = nose up (aerospace convention); a radar looking down has < 0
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

