"""Obstacles of all radars + vehicle attitude -> one body-frame sector map per cycle.

Frames (all right-handed, z down, angles in radians):

- **radar frame**: x along the boresight, y to the radar's right, z down. A detection's
  azimuth is measured in the radar's x-y plane, 0 on the boresight, positive clockwise seen
  from above (towards +y), as `avoid.beamform` produces it. The radar has no elevation: every
  detection is placed on the boresight plane, elevation 0 in the radar frame, direction
  ``u = (cos az, sin az, 0)``.
- **body frame** (FRD): x forward, y right, z down. A radar's `Mount` gives the rotation
  radar -> body, ``R_mount = Rz(yaw) Ry(pitch) Rx(roll)`` (aerospace Z-Y-X order; pitch
  positive = boresight up, so a radar looking down has pitch < 0), and the radar's position
  in the body frame [m].
- **level frame**: the body frame rotated by the vehicle's roll and pitch only, ``R_att =
  Ry(pitch) Rx(roll)``: x is the nose direction projected on the horizontal, z points down
  along gravity. Yaw is left out: the map is body-relative (MAV_FRAME_BODY_FRD).

A detection at slant range r is the point ``p = R_att (position_m + r R_mount u)`` of the level
frame; its horizontal range is ``hypot(p_x, p_y)``, its bearing ``atan2(p_y, p_x)`` (0 = nose,
positive clockwise, the sector map's angle) and its height relative to the vehicle origin
``-p_z`` (positive up). Sector ``i`` is centred on ``angle_offset + i * increment`` and spans
half an increment either side, as ArduPilot and PX4 read OBSTACLE_DISTANCE elements.

See docs/SECTORS.md for the ground rule and the persistence trade-off.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from avoid.beamform import DEFAULT_FOV_RAD
from avoid.errors import InputError
from avoid.frames import N_SECTORS, Detections, Mount, ObstacleMap, RadarConfig, VehicleState

_TWO_PI = 2.0 * np.pi
_DEFAULT_INCREMENT_RAD = _TWO_PI / N_SECTORS
#: Azimuth step [rad] at which a radar's field of view is sampled (coverage, NaN azimuths).
FOV_SAMPLE_STEP_RAD = float(np.deg2rad(0.5))
NAN_AZIMUTH_MODES = ("spread", "boresight")


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def rotation_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rotation matrix ``Rz(yaw) Ry(pitch) Rx(roll)`` of a frame rotated by roll, pitch, yaw.

    It maps a vector's coordinates in the rotated frame to the reference frame (both z down,
    aerospace Z-Y-X order). Pitch positive raises the x axis: ``R @ (1, 0, 0)`` has a negative
    z (up) component for ``pitch_rad > 0``.

    Parameters
    ----------
    roll_rad, pitch_rad, yaw_rad : float
        Angles [rad]; roll positive = right side down, yaw positive = clockwise from above.

    Returns
    -------
    numpy.ndarray
        float64[3, 3].

    Examples
    --------
    >>> import numpy as np
    >>> np.round(rotation_rpy(0.0, np.pi / 6, 0.0) @ [1.0, 0.0, 0.0], 3).tolist()
    [0.866, 0.0, -0.5]
    >>> np.round(rotation_rpy(0.0, 0.0, np.pi / 2) @ [1.0, 0.0, 0.0], 3).tolist()
    [0.0, 1.0, 0.0]
    """
    for name, value in (("roll", roll_rad), ("pitch", pitch_rad), ("yaw", yaw_rad)):
        if not math.isfinite(value):
            raise InputError(f"{name} must be finite, got {value}")
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def radar_to_level(mount: Mount, roll_rad: float = 0.0, pitch_rad: float = 0.0) -> np.ndarray:
    """Rotation radar frame -> level frame: ``Ry(pitch) Rx(roll) @ R_mount``.

    Parameters
    ----------
    mount : Mount
        The radar's mount (yaw, pitch, roll in the body frame).
    roll_rad, pitch_rad : float
        Vehicle attitude [rad] (`VehicleState`); the vehicle's yaw does not enter.

    Returns
    -------
    numpy.ndarray
        float64[3, 3].
    """
    return rotation_rpy(roll_rad, pitch_rad, 0.0) @ rotation_rpy(
        mount.roll_rad, mount.pitch_rad, mount.yaw_rad
    )


def project_detections(
    range_m,
    azimuth_rad,
    mount: Mount,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detections on a radar's boresight plane -> horizontal range, bearing and height.

    Each detection is the point at slant ``range_m`` along azimuth ``azimuth_rad`` in the
    radar's x-y plane (elevation 0 in the radar frame: the radar measures no elevation),
    moved by the mount and the vehicle's roll and pitch into the level frame (module
    docstring).

    Parameters
    ----------
    range_m, azimuth_rad : array_like
        Slant range [m] and radar-frame azimuth [rad, + clockwise], same shape, finite.
    mount : Mount
        The radar's mount (rotation and position in the body frame).
    roll_rad, pitch_rad : float
        Vehicle attitude [rad].

    Returns
    -------
    horizontal_range_m : numpy.ndarray
        Distance from the vehicle origin in the horizontal plane [m].
    bearing_rad : numpy.ndarray
        Body-relative bearing in [-pi, pi) [rad], 0 = nose, positive clockwise from above.
    height_m : numpy.ndarray
        Height of the point above the vehicle origin [m] (negative = below).

    Examples
    --------
    >>> import numpy as np
    >>> h, b, z = project_detections([4.0], [0.0], Mount(pitch_rad=np.deg2rad(-30.0)))
    >>> round(float(h[0]), 3), round(float(b[0]), 3), round(float(z[0]), 3)
    (3.464, 0.0, -2.0)
    """
    r = np.asarray(range_m, dtype=np.float64)
    az = np.asarray(azimuth_rad, dtype=np.float64)
    if r.shape != az.shape:
        raise InputError(f"range_m {r.shape} and azimuth_rad {az.shape} must have one shape")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(az))):
        raise InputError("range_m and azimuth_rad must be finite to be projected")
    rot_t, offset = _projection(mount, float(roll_rad), float(pitch_rad))
    u = np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=-1)  # [..., 3]
    p = (u * r[..., None]) @ rot_t + offset
    horizontal = np.hypot(p[..., 0], p[..., 1])
    bearing = wrap_pi(np.arctan2(p[..., 1], p[..., 0]))
    return horizontal, bearing, -p[..., 2]


@functools.lru_cache(maxsize=64)
def _projection(mount: Mount, roll_rad: float, pitch_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """``radar_to_level(...).T`` and the mount position in the level frame, memoised: they
    change only with the attitude (read-only arrays)."""
    rot_t = radar_to_level(mount, roll_rad, pitch_rad).T
    offset = rotation_rpy(roll_rad, pitch_rad, 0.0) @ np.asarray(mount.position_m, np.float64)
    rot_t.setflags(write=False)
    offset.setflags(write=False)
    return rot_t, offset


def wrap_pi(angle_rad):
    """Angles wrapped into [-pi, pi) [rad].

    Examples
    --------
    >>> import numpy as np
    >>> np.round(wrap_pi(np.array([np.pi, 3 * np.pi / 2, -np.pi / 2])), 3).tolist()
    [-3.142, -1.571, -1.571]
    """
    return (np.asarray(angle_rad, dtype=np.float64) + np.pi) % _TWO_PI - np.pi


# --------------------------------------------------------------------------------------------
# Sectors (stateless)
# --------------------------------------------------------------------------------------------


def _check_layout(n_sectors: int, increment_rad: float, angle_offset_rad: float) -> None:
    if int(n_sectors) != n_sectors or n_sectors < 1:
        raise InputError(f"n_sectors must be a positive integer, got {n_sectors}")
    if not (np.isfinite(increment_rad) and increment_rad > 0):
        raise InputError(f"increment_rad must be > 0, got {increment_rad}")
    if n_sectors * increment_rad > _TWO_PI * (1 + 1e-9):
        raise InputError(f"{n_sectors} sectors of {np.rad2deg(increment_rad):g} deg exceed 360 deg")
    if not np.isfinite(angle_offset_rad):
        raise InputError(f"angle_offset_rad must be finite, got {angle_offset_rad}")


def sector_index(
    bearing_rad,
    *,
    n_sectors: int = N_SECTORS,
    increment_rad: float = _DEFAULT_INCREMENT_RAD,
    angle_offset_rad: float = 0.0,
) -> np.ndarray:
    """Sector of each bearing: ``i`` covers ``offset + i * increment +- increment / 2``.

    Parameters
    ----------
    bearing_rad : array_like
        Body-frame bearings [rad], 0 = nose, positive clockwise.
    n_sectors, increment_rad, angle_offset_rad
        The map layout (OBSTACLE_DISTANCE: 72, 5 deg, 0).

    Returns
    -------
    numpy.ndarray
        int64 sector indexes, -1 where the bearing is outside a map narrower than 360 deg.

    Examples
    --------
    >>> import numpy as np
    >>> sector_index(np.deg2rad([0.0, 2.4, 2.6, 12.0, 90.0, -2.6])).tolist()
    [0, 0, 1, 2, 18, 71]
    """
    _check_layout(n_sectors, increment_rad, angle_offset_rad)
    b = np.asarray(bearing_rad, dtype=np.float64)
    rel = (b - angle_offset_rad + 0.5 * increment_rad) % _TWO_PI
    idx = np.floor(rel / increment_rad + 1e-12).astype(np.int64)
    n_full = int(round(_TWO_PI / increment_rad))
    if n_full * increment_rad >= _TWO_PI * (1 - 1e-9):
        idx = idx % n_full  # a full circle: rounding at 360 deg belongs to sector 0
    return np.where(idx < n_sectors, idx, -1)


def sector_ranges(
    bearing_rad,
    range_m,
    *,
    n_sectors: int = N_SECTORS,
    increment_rad: float = _DEFAULT_INCREMENT_RAD,
    angle_offset_rad: float = 0.0,
) -> np.ndarray:
    """Minimum range per sector of a set of points; inf where a sector holds no point.

    Parameters
    ----------
    bearing_rad, range_m : array_like
        Body-frame bearings [rad] and horizontal ranges [m] of the points, same shape.
    n_sectors, increment_rad, angle_offset_rad
        The map layout, as in `sector_index`.

    Returns
    -------
    numpy.ndarray
        float64[n_sectors] [m].

    Examples
    --------
    >>> import numpy as np
    >>> d = sector_ranges(np.deg2rad([12.0, 11.0, 90.0]), [5.0, 3.0, 2.0])
    >>> d[[2, 18, 0]].tolist()
    [3.0, 2.0, inf]
    """
    b = np.asarray(bearing_rad, dtype=np.float64).ravel()
    r = np.asarray(range_m, dtype=np.float64).ravel()
    if b.shape != r.shape:
        raise InputError(f"bearing_rad {b.shape} and range_m {r.shape} must have one shape")
    if np.any(np.isnan(b)) or np.any(np.isnan(r)):
        raise InputError("sector_ranges: NaN bearing or range")
    out = np.full(int(n_sectors), np.inf)
    idx = sector_index(
        b, n_sectors=n_sectors, increment_rad=increment_rad, angle_offset_rad=angle_offset_rad
    )
    keep = idx >= 0
    np.minimum.at(out, idx[keep], r[keep])
    return out


def fov_azimuths_rad(fov_rad: float, step_rad: float = FOV_SAMPLE_STEP_RAD) -> np.ndarray:
    """Radar-frame azimuths sampling ``[-fov_rad, +fov_rad]``, both ends included [rad]."""
    n = max(int(np.ceil(2.0 * fov_rad / step_rad)), 1) + 1
    return np.linspace(-fov_rad, fov_rad, n)


def fov_sectors(
    mount: Mount,
    fov_rad: float,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    *,
    n_sectors: int = N_SECTORS,
    increment_rad: float = _DEFAULT_INCREMENT_RAD,
    angle_offset_rad: float = 0.0,
) -> np.ndarray:
    """Sectors seen by a radar: those whose centre bearing lies inside its horizontal fov.

    The radar's azimuth span ``[-fov_rad, +fov_rad]`` on its boresight plane is projected
    (directions only, the mount position is ignored) into the level frame; its bearings form
    one arc, and a sector is seen when its centre is on that arc (an edge sector is seen when
    at least half of it is). Directions within 1e-6 of vertical have no bearing and see
    nothing.

    Returns
    -------
    numpy.ndarray
        bool[n_sectors].

    Examples
    --------
    >>> import numpy as np
    >>> seen = fov_sectors(Mount(), np.deg2rad(60.0))
    >>> int(seen.sum()), bool(seen[12]), bool(seen[13]), bool(seen[60])
    (25, True, False, True)
    """
    _check_layout(n_sectors, increment_rad, angle_offset_rad)
    az = fov_azimuths_rad(fov_rad)
    u = (
        np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=-1)
        @ radar_to_level(mount, roll_rad, pitch_rad).T
    )
    horizontal = np.hypot(u[:, 0], u[:, 1])
    ok = horizontal > 1e-6
    seen = np.zeros(int(n_sectors), dtype=bool)
    if not np.any(ok):
        return seen
    arc = np.unwrap(np.arctan2(u[ok, 1], u[ok, 0]))
    lo, hi = float(arc.min()), float(arc.max())
    centres = angle_offset_rad + np.arange(int(n_sectors)) * increment_rad
    tol = 1e-9
    if hi - lo >= _TWO_PI - tol:
        seen[:] = True
        return seen
    # the centre, shifted by whole turns to the first value >= lo, is inside [lo, hi]
    shifted = lo + (centres - lo + tol) % _TWO_PI - tol
    seen[:] = shifted <= hi + tol
    return seen


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SectorParams:
    """How detections become the sector map (docs/SECTORS.md explains the choices).

    Attributes
    ----------
    n_sectors : int
        Map elements [-] (OBSTACLE_DISTANCE: 72).
    increment_rad : float
        Element width [rad] (5 deg); ``n_sectors * increment_rad <= 360 deg``.
    angle_offset_rad : float
        Centre of element 0 [rad], body frame, + clockwise (0 = nose).
    min_range_m : float
        Detections at a slant range below this are dropped (radar near field, leakage) [m].
    max_range_m : float
        Detections at a horizontal range beyond the map's maximum are dropped [m]; the map's
        maximum is the smaller of this and every configured radar's ``max_range_m``, so that
        inf ("free") never claims more than the shortest radar can see.
    fov_rad : float
        Default horizontal half field of view of a radar [rad], +-60 deg (the beamformer's
        azimuth search). `RadarConfig` has no field of view, so it comes from here.
    fov_rad_by_radar : tuple of (str, float)
        Per-radar overrides of ``fov_rad``, ``(("radar_id", half_fov_rad), ...)``; a dict is
        accepted and stored as sorted pairs.
    nan_azimuth : str
        Detections without azimuth (no antenna data): ``"spread"`` (default) puts the range
        in every sector of the radar's fov, the conservative minimum since the echo may come
        from anywhere in the beam; ``"boresight"`` puts it on the boresight's sector only.
    ground_reject : bool
        Drop detections that are the floor (see below).
    ground_margin_m : float
        With altitude above ground known: a detection whose height above the ground
        (altitude + height relative to the vehicle) is below this is the floor [m]. It should
        cover the range resolution times the sine of the depression, the altitude error and
        the floor's clutter (carpet, cables).
    no_agl_min_drop_m : float or None
        Without altitude: a detection at least this far below the vehicle origin is called
        ground [m] (an assumed minimum flying height); None (default) disables this test.
        With both no-altitude tests off (the default), nothing is rejected without altitude:
        a floor echo then shows as an obstacle (a false alarm) rather than risking a missed
        one.
    no_agl_max_depression_rad : float or None
        Without altitude: a detection seen more than this below the horizontal (from the
        vehicle origin) is called ground [rad]; None (default) disables this test.
    confirm_m, confirm_n : int
        M-of-N confirmation per sector: a sector is occupied when at least ``confirm_m`` of
        the last ``confirm_n`` cycles (calls of `SectorMapper.update`) had a detection in it.
    hold_s : float
        A confirmed sector stays occupied at its last confirmed range until ``hold_s`` after
        its last hit [s] (sample time); then it goes back to inf (or nan if unseen).
    """

    n_sectors: int = N_SECTORS
    increment_rad: float = _DEFAULT_INCREMENT_RAD
    angle_offset_rad: float = 0.0
    min_range_m: float = 0.1
    max_range_m: float = 20.0
    fov_rad: float = float(DEFAULT_FOV_RAD)
    fov_rad_by_radar: tuple[tuple[str, float], ...] = ()
    nan_azimuth: str = "spread"
    ground_reject: bool = True
    ground_margin_m: float = 0.2
    no_agl_min_drop_m: float | None = None
    no_agl_max_depression_rad: float | None = None
    confirm_m: int = 2
    confirm_n: int = 3
    hold_s: float = 0.5

    def __post_init__(self):
        overrides = self.fov_rad_by_radar
        if isinstance(overrides, dict):
            overrides = tuple(sorted(overrides.items()))
            object.__setattr__(self, "fov_rad_by_radar", overrides)
        _check_layout(self.n_sectors, self.increment_rad, self.angle_offset_rad)
        if not (np.isfinite(self.min_range_m) and self.min_range_m >= 0):
            raise InputError(f"min_range_m must be >= 0, got {self.min_range_m}")
        if not (np.isfinite(self.max_range_m) and self.max_range_m > self.min_range_m):
            raise InputError(
                f"max_range_m must be finite and > min_range_m ({self.min_range_m}), "
                f"got {self.max_range_m}"
            )
        for radar_id, fov in (("default", self.fov_rad),) + tuple(overrides):
            if not (np.isfinite(fov) and 0 < fov <= np.pi):
                raise InputError(f"fov_rad of {radar_id} must be in (0, pi], got {fov}")
        if self.nan_azimuth not in NAN_AZIMUTH_MODES:
            raise InputError(
                f"nan_azimuth must be one of {', '.join(NAN_AZIMUTH_MODES)}, "
                f"got {self.nan_azimuth!r}"
            )
        if not (np.isfinite(self.ground_margin_m) and self.ground_margin_m >= 0):
            raise InputError(f"ground_margin_m must be >= 0, got {self.ground_margin_m}")
        if self.no_agl_min_drop_m is not None and not (
            np.isfinite(self.no_agl_min_drop_m) and self.no_agl_min_drop_m >= 0
        ):
            raise InputError(
                f"no_agl_min_drop_m must be >= 0 or None, got {self.no_agl_min_drop_m}"
            )
        dep = self.no_agl_max_depression_rad
        if dep is not None and not (np.isfinite(dep) and 0 <= dep <= np.pi / 2):
            raise InputError(f"no_agl_max_depression_rad must be in [0, pi/2] or None, got {dep}")
        if int(self.confirm_m) != self.confirm_m or self.confirm_m < 1:
            raise InputError(f"confirm_m must be an integer >= 1, got {self.confirm_m}")
        if int(self.confirm_n) != self.confirm_n or self.confirm_n < self.confirm_m:
            raise InputError(
                f"confirm_n must be an integer >= confirm_m ({self.confirm_m}), "
                f"got {self.confirm_n}"
            )
        if not (np.isfinite(self.hold_s) and self.hold_s >= 0):
            raise InputError(f"hold_s must be >= 0, got {self.hold_s}")

    def fov_of(self, radar_id: str) -> float:
        """Horizontal half field of view of ``radar_id`` [rad]: its override or ``fov_rad``."""
        return dict(self.fov_rad_by_radar).get(radar_id, self.fov_rad)


@functools.lru_cache(maxsize=64)
def _fov_sectors_cached(
    mount: Mount,
    fov_rad: float,
    roll_rad: float,
    pitch_rad: float,
    n_sectors: int,
    increment_rad: float,
    angle_offset_rad: float,
) -> np.ndarray:
    """`fov_sectors`, memoised: a radar's coverage changes only with the attitude (read-only)."""
    out = fov_sectors(
        mount,
        fov_rad,
        roll_rad,
        pitch_rad,
        n_sectors=n_sectors,
        increment_rad=increment_rad,
        angle_offset_rad=angle_offset_rad,
    )
    out.setflags(write=False)
    return out


def ground_mask(
    horizontal_range_m,
    height_m,
    altitude_agl_m: float | None,
    params: SectorParams,
) -> np.ndarray:
    """True where a projected detection is the floor (`SectorParams` documents the rule).

    Parameters
    ----------
    horizontal_range_m, height_m : array_like
        From `project_detections` [m] (height relative to the vehicle origin, + up).
    altitude_agl_m : float or None
        Vehicle origin above the ground [m]; None (or NaN) = unknown.
    params : SectorParams

    Returns
    -------
    numpy.ndarray
        bool, the shape of the inputs; all False when ``params.ground_reject`` is off.

    Examples
    --------
    >>> ground_mask([2.6, 1.7], [-1.5, -1.0], 1.5, SectorParams(ground_margin_m=0.2)).tolist()
    [True, False]
    """
    h = np.asarray(horizontal_range_m, dtype=np.float64)
    z = np.asarray(height_m, dtype=np.float64)
    out = np.zeros(np.broadcast(h, z).shape, dtype=bool)
    if not params.ground_reject:
        return out
    if altitude_agl_m is not None and np.isfinite(altitude_agl_m):
        return (altitude_agl_m + z) < params.ground_margin_m
    if params.no_agl_min_drop_m is not None:
        out |= -z >= params.no_agl_min_drop_m
    if params.no_agl_max_depression_rad is not None:
        out |= np.arctan2(-z, h) > params.no_agl_max_depression_rad
    return out


def m_of_n_probability(p_hit: float, confirm_m: int, confirm_n: int) -> float:
    """Probability that at least M of N independent cycles are hits, each with ``p_hit``.

    ``sum_{k=M..N} C(N, k) p^k (1 - p)^(N - k)``: the per-cycle, per-sector false-alarm rate
    of the `SectorMapper`'s M-of-N rule (with ``hold_s = 0``) when a sector has a false hit
    with probability ``p_hit`` per cycle, independently from cycle to cycle.

    Examples
    --------
    >>> round(m_of_n_probability(1e-2, 2, 3), 8)
    0.000298
    >>> m_of_n_probability(0.5, 1, 1)
    0.5
    """
    if not (0.0 <= p_hit <= 1.0):
        raise InputError(f"p_hit must be in [0, 1], got {p_hit}")
    if int(confirm_m) != confirm_m or not (1 <= confirm_m <= confirm_n):
        raise InputError(f"need 1 <= confirm_m <= confirm_n, got {confirm_m}, {confirm_n}")
    n = int(confirm_n)
    return float(
        sum(
            math.comb(n, k) * p_hit**k * (1.0 - p_hit) ** (n - k)
            for k in range(int(confirm_m), n + 1)
        )
    )


# --------------------------------------------------------------------------------------------
# The mapper (persistence state)
# --------------------------------------------------------------------------------------------


def _check_inputs(
    detections_by_radar: dict[str, Detections],
    radar_configs: dict[str, RadarConfig],
    vehicle: VehicleState | None,
    now_ns: int,
) -> None:
    if isinstance(now_ns, bool) or not isinstance(now_ns, (int, np.integer)):
        raise InputError(f"now_ns must be integer nanoseconds, got {type(now_ns).__name__}")
    for key, cfg in radar_configs.items():
        if cfg.radar_id != key:
            raise InputError(f"radar_configs[{key!r}] is the config of radar {cfg.radar_id!r}")
    for key, dets in detections_by_radar.items():
        if dets.radar_id != key:
            raise InputError(
                f"detections_by_radar[{key!r}] holds detections of radar {dets.radar_id!r}"
            )
        if key not in radar_configs:
            raise InputError(
                f"detections of radar {key!r} but no config for it "
                f"(configured: {', '.join(sorted(radar_configs)) or 'none'})"
            )
        for d in dets.detections:
            if not (math.isfinite(d.range_m) and d.range_m >= 0):
                raise InputError(
                    f"radar {key!r} seq {dets.seq}: range_m must be finite and >= 0, "
                    f"got {d.range_m}"
                )
            if math.isinf(d.azimuth_rad):
                raise InputError(
                    f"radar {key!r} seq {dets.seq}: azimuth_rad must be finite or NaN, "
                    f"got {d.azimuth_rad}"
                )
    if vehicle is not None:
        check_vehicle(vehicle)


def check_vehicle(vehicle: VehicleState) -> None:
    """`InputError` unless the vehicle's attitude is finite and its altitude >= 0 or None."""
    if not (math.isfinite(vehicle.roll_rad) and math.isfinite(vehicle.pitch_rad)):
        raise InputError(
            f"vehicle attitude must be finite, got roll {vehicle.roll_rad}, "
            f"pitch {vehicle.pitch_rad}"
        )
    alt = vehicle.altitude_agl_m
    if alt is not None and alt < 0:
        raise InputError(f"vehicle altitude_agl_m must be >= 0 or None, got {alt}")


class SectorMapper:
    """Detections of all radars -> `ObstacleMap`, with per-sector M-of-N and hold.

    Persistence, per sector, over cycles (one cycle = one `update` call):

    - a *hit* is a cycle in which at least one kept detection fell in the sector;
    - the sector is *confirmed* while at least ``confirm_m`` of the last ``confirm_n`` cycles
      were hits; it then reports the range of its latest hit, and that range and hit time
      become the sector's confirmed range and time (a newer confirmation replaces them, even
      with a farther range: the current measurement is trusted over memory);
    - once no longer confirmed it stays occupied at the confirmed range until ``hold_s``
      after the confirmed hit's sample time, then reports inf (seen) or nan (not seen).

    So a target is reported ``confirm_m - 1`` cycles after its first hit, and a vanished
    target lingers ``max(hold_s, (confirm_n - confirm_m) cycles)`` after its last hit.

    Parameters
    ----------
    params : SectorParams
    """

    def __init__(self, params: SectorParams = SectorParams()):
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Forget the persistence state (history, confirmed ranges) and restart ``seq`` at 0."""
        n, s = int(self.params.confirm_n), int(self.params.n_sectors)
        self._hits = np.zeros((n, s), dtype=bool)
        self._cycle = 0
        self._last_hit_m = np.full(s, np.inf)
        self._last_hit_ns = np.zeros(s, dtype=np.int64)
        self._confirmed_m = np.full(s, np.inf)
        self._confirmed_ns = np.zeros(s, dtype=np.int64)
        self._has_confirmed = np.zeros(s, dtype=bool)
        self._t_ns: int | None = None
        self._seq = 0

    def _layout(self) -> dict:
        p = self.params
        return {
            "n_sectors": p.n_sectors,
            "increment_rad": p.increment_rad,
            "angle_offset_rad": p.angle_offset_rad,
        }

    def _radar_points(
        self,
        dets: Detections,
        cfg: RadarConfig,
        roll: float,
        pitch: float,
        altitude: float | None,
        max_range_m: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Bearings and horizontal ranges of one radar's kept detections."""
        p = self.params
        if not dets.detections:
            return np.empty(0), np.empty(0)
        table = np.array(dets.detections, dtype=np.float64)  # [N, 5]: Detection's fields
        r, az = table[:, 1], table[:, 2]
        keep = r >= p.min_range_m
        r, az = r[keep], az[keep]
        known = ~np.isnan(az)
        r_all, az_all = [r[known]], [az[known]]
        if np.any(~known):
            r_nan = r[~known]
            if p.nan_azimuth == "spread":
                grid = fov_azimuths_rad(p.fov_of(cfg.radar_id))
                r_all.append(np.repeat(r_nan, grid.size))
                az_all.append(np.tile(grid, r_nan.size))
            else:  # boresight
                r_all.append(r_nan)
                az_all.append(np.zeros_like(r_nan))
        r, az = np.concatenate(r_all), np.concatenate(az_all)
        horizontal, bearing, height = project_detections(r, az, cfg.mount, roll, pitch)
        keep = horizontal <= max_range_m
        keep &= ~ground_mask(horizontal, height, altitude, p)
        return bearing[keep], horizontal[keep]

    def update(
        self,
        detections_by_radar: dict[str, Detections],
        radar_configs: dict[str, RadarConfig],
        vehicle: VehicleState | None,
        now_ns: int,
    ) -> ObstacleMap:
        """One cycle: this cycle's detections of every radar -> the sector map.

        Parameters
        ----------
        detections_by_radar : dict of str to Detections
            The latest `Detections` of each radar that produced a frame this cycle, keyed by
            radar id. A radar absent from it sees nothing this cycle.
        radar_configs : dict of str to RadarConfig
            Config (mount, max range) of every radar, keyed by radar id; it may hold radars
            absent from ``detections_by_radar``.
        vehicle : VehicleState or None
            Attitude and altitude; None = level, altitude unknown.
        now_ns : int
            The caller's clock [ns]; becomes the map's ``t_publish_ns``.

        Returns
        -------
        ObstacleMap
            ``distances_m[i]``: the confirmed or held range of sector i [m]; inf where some
            radar of this cycle sees the sector and nothing is confirmed; nan where no radar
            sees it. ``t_sample_ns`` is the newest detections' sample time (the previous
            map's, or ``now_ns`` on the first cycle, when no radar reported), ``seq`` counts
            from 0, ``max_range_m`` is the smaller of `SectorParams.max_range_m` and every
            configured radar's ``max_range_m``.

        Raises
        ------
        InputError
            Mismatched radar ids, a detection with NaN/inf/negative range or inf azimuth, a
            non-finite attitude, a negative altitude, a non-integer ``now_ns`` or a sample
            time older than the previous cycle's.
        """
        _check_inputs(detections_by_radar, radar_configs, vehicle, now_ns)
        p = self.params
        layout = self._layout()
        if detections_by_radar:
            t_ns = max(int(d.t_sample_ns) for d in detections_by_radar.values())
        else:
            t_ns = self._t_ns if self._t_ns is not None else int(now_ns)
        if self._t_ns is not None and t_ns < self._t_ns:
            raise InputError(
                f"t_sample_ns went backwards: {t_ns} after {self._t_ns} (call reset() on a "
                "new log or a clock jump)"
            )
        roll = vehicle.roll_rad if vehicle is not None else 0.0
        pitch = vehicle.pitch_rad if vehicle is not None else 0.0
        altitude = vehicle.altitude_agl_m if vehicle is not None else None
        max_range_m = min([p.max_range_m] + [c.max_range_m for c in radar_configs.values()])

        seen = np.zeros(p.n_sectors, dtype=bool)
        bearings, ranges = [np.empty(0)], [np.empty(0)]
        for radar_id, dets in detections_by_radar.items():
            cfg = radar_configs[radar_id]
            seen |= _fov_sectors_cached(
                cfg.mount,
                p.fov_of(radar_id),
                float(roll),
                float(pitch),
                p.n_sectors,
                p.increment_rad,
                p.angle_offset_rad,
            )
            b, r = self._radar_points(dets, cfg, roll, pitch, altitude, max_range_m)
            bearings.append(b)
            ranges.append(r)
        raw = sector_ranges(np.concatenate(bearings), np.concatenate(ranges), **layout)

        hit = np.isfinite(raw)
        self._hits[self._cycle % p.confirm_n] = hit
        self._cycle += 1
        self._last_hit_m = np.where(hit, raw, self._last_hit_m)
        self._last_hit_ns = np.where(hit, t_ns, self._last_hit_ns)
        confirmed = self._hits.sum(axis=0) >= p.confirm_m
        self._confirmed_m = np.where(confirmed, self._last_hit_m, self._confirmed_m)
        self._confirmed_ns = np.where(confirmed, self._last_hit_ns, self._confirmed_ns)
        self._has_confirmed |= confirmed
        hold_ns = int(round(p.hold_s * 1e9))
        held = self._has_confirmed & (t_ns - self._confirmed_ns <= hold_ns)
        occupied = confirmed | held
        distances = np.where(occupied, self._confirmed_m, np.where(seen, np.inf, np.nan))

        self._t_ns = t_ns
        out = ObstacleMap(
            seq=self._seq,
            t_sample_ns=t_ns,
            t_publish_ns=int(now_ns),
            distances_m=distances,
            min_range_m=p.min_range_m,
            max_range_m=float(max_range_m),
            increment_rad=p.increment_rad,
            angle_offset_rad=p.angle_offset_rad,
        )
        self._seq += 1
        return out
