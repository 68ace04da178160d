"""Detected range bins -> obstacles: clusters, one obstacle per peak, refined range, azimuth."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from avoid.beamform import (
    BEAMFORMERS,
    DEFAULT_FOV_RAD,
    angle_grid,
    doa_bartlett,
    doa_capon,
    parabolic_offset,
    spectra_peaks,
    steering_matrix,
)
from avoid.errors import InputError
from avoid.frames import Detection, Detections, RadarFrame


@dataclass(frozen=True)
class ObstacleParams:
    """How detected bins become obstacles."""

    beamformer: str = "bartlett"  # bartlett | capon
    fov_rad: float = float(DEFAULT_FOV_RAD)  # azimuth search +-fov [rad]
    # Spectrum grid step [rad]. The parabolic refinement of `spectra_peaks` leaves at most
    # 0.012 deg of error for a lone source on an 8-element array at 1 deg (0.0008 deg at
    # 0.25 deg), far below a 5 deg sector, at a quarter of the cost of a 0.25 deg grid.
    angle_step_rad: float = float(np.deg2rad(1.0))
    max_targets_per_bin: int = 2  # azimuth peaks kept per range peak
    rel_threshold_db: float = 6.0  # azimuth peaks within this of the strongest one

    def __post_init__(self):
        if self.beamformer not in BEAMFORMERS:
            raise InputError(
                f"unknown beamformer {self.beamformer!r}; known: {', '.join(BEAMFORMERS)}"
            )
        if self.max_targets_per_bin < 1:
            raise InputError("max_targets_per_bin must be >= 1")


@lru_cache(maxsize=16)
def _grid(n_elements: int, fov_rad: float, step_rad: float) -> tuple[np.ndarray, np.ndarray]:
    angles = angle_grid(fov_rad, step_rad)
    steering = steering_matrix(n_elements, angles).astype(np.complex64)
    steering.setflags(write=False)
    return angles, steering


def cluster_peak_mask(profile: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """`cluster_peaks` as a boolean mask, for arrays of any shape [..., bins] (frames at once)."""
    p = np.asarray(profile, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    if p.shape != m.shape or p.ndim < 1:
        raise InputError(f"profile {p.shape} and mask {m.shape} must be equal arrays")
    left = np.full(p.shape, -np.inf)
    right = np.full(p.shape, -np.inf)
    inside_left = m[..., 1:] & m[..., :-1]  # bin i and its left neighbour i-1 both detected
    left[..., 1:] = np.where(inside_left, p[..., :-1], -np.inf)
    right[..., :-1] = np.where(inside_left, p[..., 1:], -np.inf)
    return m & (p > left) & (p >= right)


def cluster_peaks(profile: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Peak bins of the detected clusters: the local maxima of ``profile`` inside each run.

    A run is a maximal set of adjacent detected bins. A bin is a peak when it is greater than
    its left neighbour and not smaller than its right one, neighbours outside the run counting
    as -inf; so a monotonic run gives its top bin and a plateau gives its first bin.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.array([0, 1, 3, 2, 4, 1, 0, 5, 0.0])
    >>> m = np.array([0, 1, 1, 1, 1, 1, 0, 1, 0], bool)
    >>> cluster_peaks(p, m).tolist()
    [2, 4, 7]
    """
    if np.ndim(profile) != 1 or np.shape(profile) != np.shape(mask):
        raise InputError(
            f"profile {np.shape(profile)} and mask {np.shape(mask)} must be equal 1-D arrays"
        )
    return np.flatnonzero(cluster_peak_mask(profile, mask))


def refine_range_bins(profile: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """`refine_range_bin` of several peaks at once (fractional bins, float64)."""
    p = np.asarray(profile, dtype=np.float64)
    k = np.asarray(peaks, dtype=np.intp)
    out = k.astype(np.float64)
    inner = (k > 0) & (k < p.size - 1)
    if not inner.any():
        return out
    ki = k[inner]
    with np.errstate(divide="ignore"):
        y = 20.0 * np.log10(np.maximum(np.stack([p[ki - 1], p[ki], p[ki + 1]]), 1e-300))
    denom = y[0] - 2.0 * y[1] + y[2]
    with np.errstate(invalid="ignore", divide="ignore"):
        off = np.where(denom < 0, np.clip(0.5 * (y[0] - y[2]) / denom, -0.5, 0.5), 0.0)
    out[inner] = ki + off
    return out


def refine_range_bin(profile: np.ndarray, k: int) -> float:
    """Fractional bin of the peak at ``k``: parabolic interpolation of the log power.

    The log of a windowed FFT main lobe is close to a parabola, so the vertex through bins
    k-1, k, k+1 (in dB) is a good sub-bin estimate; the offset is clipped to +-0.5 bin.
    """
    if k <= 0 or k >= len(profile) - 1:
        return float(k)
    with np.errstate(divide="ignore"):
        y = 20.0 * np.log10(
            np.maximum(np.asarray(profile[k - 1 : k + 2], dtype=np.float64), 1e-300)
        )
    return k + parabolic_offset(y[0], y[1], y[2])


def frame_obstacles(
    frame: RadarFrame,
    mask: np.ndarray,
    scores: np.ndarray,
    detector: str,
    *,
    params: ObstacleParams = ObstacleParams(),
    t_publish_ns: int | None = None,
) -> Detections:
    """The `Detections` of one frame from its detected-bin ``mask`` and detector ``scores``.

    Adjacent detected bins form a cluster; each local maximum of the profile in a cluster is
    one range peak, refined by `refine_range_bin`; when the frame has per-antenna ``bins``,
    the beamformer gives up to ``max_targets_per_bin`` azimuths per range peak (several
    obstacles at one range), otherwise the azimuth is NaN.
    """
    profile = np.asarray(frame.profile, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    scores = np.asarray(scores, dtype=np.float64)
    if mask.shape != profile.shape or scores.shape != profile.shape:
        raise InputError(
            f"mask {mask.shape} and scores {scores.shape} must match the profile {profile.shape}"
        )
    peak = float(profile.max())
    scale = 1.0 / peak if peak > 0 else 1.0  # power is the profile normalised to its max
    bin_m = frame.config.range_resolution_m
    peaks = cluster_peaks(profile, mask)
    out: list[Detection] = []
    ranges_m = refine_range_bins(profile, peaks) * bin_m
    if frame.bins is not None and peaks.size:
        bins = np.asarray(frame.bins)
        if bins.ndim != 2 or bins.shape[1] != profile.size:
            raise InputError(f"bins must be [V, {profile.size}], got {bins.shape}")
        angles, steering = _grid(bins.shape[0], params.fov_rad, params.angle_step_rad)
        if params.beamformer == "bartlett":
            spectra = doa_bartlett(bins[:, peaks], steering).T  # [K, A]
        else:
            spectra = np.stack([doa_capon(bins[:, k], steering) for k in peaks])
        azimuths = spectra_peaks(
            spectra,
            angles,
            max_peaks=params.max_targets_per_bin,
            rel_threshold_db=params.rel_threshold_db,
        )
        score_at = scores[peaks].tolist()
        power_at = (profile[peaks] * scale).tolist()
        for k, r, row, sc, pw in zip(
            peaks.tolist(), ranges_m.tolist(), azimuths.tolist(), score_at, power_at
        ):
            for az in row:
                if az == az:  # not NaN: a found azimuth
                    out.append(Detection(k, r, az, sc, pw))
    else:
        for k, r, sc, pw in zip(
            peaks.tolist(),
            ranges_m.tolist(),
            scores[peaks].tolist(),
            (profile[peaks] * scale).tolist(),
        ):
            out.append(Detection(k, r, float("nan"), sc, pw))
    return Detections(
        radar_id=frame.radar_id,
        seq=frame.seq,
        t_sample_ns=frame.t_sample_ns,
        t_publish_ns=frame.t_publish_ns if t_publish_ns is None else t_publish_ns,
        detector=detector,
        detections=tuple(out),
    )
