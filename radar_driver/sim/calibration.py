"""Clutter statistics of simulated range profiles against the paper's (Safa et al. 2021).

Section V-D and Figs. 15-16 of the paper: the distribution of the range-profile (RP) data of
the indoor drone flight fits the usual clutter models badly; the best two of five models are
the log-normal, Kolmogorov-Smirnov (KS) distance 0.048, and the exponential, 0.056.
:data:`PAPER_KS` holds the two numbers; :func:`ks_distances` is the statistic the ``aisle``
scene is calibrated on (``tools/calibrate_aisle.py``, ``docs/CALIBRATION.md``).

Definition
----------
For a set of range profiles (linear magnitudes, ``float[F, L]``) of one recording:

1. keep the *echo bins* ``bins`` of every profile (:func:`echo_bins`: from the first bin a
   scene echo can reach to the last one the simulator fills; default all bins);
2. pool them, without normalising the profiles (one radar, one receiver gain: the RP data of
   a recording share their scale);
3. fit a log-normal and an exponential distribution by maximum likelihood, location fixed at
   0 (``scipy.stats.lognorm.fit(x, floc=0)``, ``scipy.stats.expon.fit(x, floc=0)``);
4. return the one-sample KS distance of the pooled data to each fitted distribution
   (``scipy.stats.kstest``).

Why pooled: the paper calls 0.048 and 0.056 "above one order of magnitude larger than what
is considered to be acceptable in ML-based CFAR estimation", i.e. it reads them as a misfit
of the model, which only a large sample supports. One 256-bin profile cannot: the median KS
distance of 256 samples drawn *from* a log-normal to their own fit is 0.037, and the
range-FFT window correlates neighbouring bins, which raises it further, so per-profile
distances of ~0.05 are mostly sampling noise (:func:`ks_per_profile` gives them, for
comparison). Why not normalised: dividing each profile by its maximum before pooling mixes
the spread of the per-frame maxima into the pooled distribution; on the aisle scene that
moved the pooled distances by 0.02-0.05 between seeds.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from avoid.errors import InputError
from avoid.frames import RadarConfig

__all__ = ["PAPER_KS", "echo_bins", "ks_distances", "ks_per_profile", "fits"]

#: KS distances of the paper's indoor RP data to its best log-normal and exponential fits.
PAPER_KS = (0.048, 0.056)

#: Paths beyond this fraction of the maximum range are dropped by the simulator.
_MAX_RANGE_FRACTION = 0.98


def echo_bins(config: RadarConfig | None = None, min_range_m: float = 0.0) -> slice:
    """The bins a scene echo can reach: from ``min_range_m`` (e.g. the drone's height, the
    nearest surface below it) to the simulator's range cut-off (0.98 of the maximum range).

    The bins outside hold receiver noise only, which the non-coherent profile averages over
    all chirps and antennas to a near-constant level (+-0.2 dB): a point mass that no
    continuous clutter model has, and that a real radar fills with TX-RX leakage and
    anti-alias roll-off.
    """
    cfg = config or RadarConfig()
    first = int(math.ceil(float(min_range_m) / cfg.range_resolution_m - 1e-9))
    stop = int(math.floor(_MAX_RANGE_FRACTION * cfg.n_samples)) + 1
    return slice(max(first, 0), min(stop, cfg.n_samples))


def _pooled(profiles, bins) -> np.ndarray:
    p = np.asarray(profiles, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.size == 0:
        raise InputError(f"profiles must be [frames, bins], got shape {np.shape(profiles)}")
    x = p[:, bins if bins is not None else slice(None)].ravel()
    if x.size < 8:
        raise InputError(f"need at least 8 profile values, got {x.size}")
    if not np.all(np.isfinite(x)) or np.any(x <= 0):
        raise InputError("profile values must be finite and > 0 (linear magnitudes)")
    return x


def fits(x: np.ndarray):
    """ML fits (loc 0) of the values ``x``: ``(lognorm shape, scale), (expon scale)``."""
    s, _, scale = stats.lognorm.fit(x, floc=0)
    _, e_scale = stats.expon.fit(x, floc=0)
    return (float(s), float(scale)), float(e_scale)


def _ks_pair(x: np.ndarray) -> tuple[float, float]:
    (s, scale), e_scale = fits(x)
    d_ln = stats.kstest(x, "lognorm", (s, 0.0, scale)).statistic
    d_ex = stats.kstest(x, "expon", (0.0, e_scale)).statistic
    return float(d_ln), float(d_ex)


def ks_distances(profiles, bins: slice | None = None) -> tuple[float, float]:
    """KS distances ``(log-normal, exponential)`` of the pooled range-profile data.

    Parameters
    ----------
    profiles : array-like, float[F, L] (or float[L])
        Linear-magnitude range profiles of one recording, not normalised.
    bins : slice, optional
        The bins to use (:func:`echo_bins`); default all.

    Returns
    -------
    (float, float)
        Distance of the pooled values to their ML log-normal fit and to their ML exponential
        fit, both with location 0 (see the module docstring).

    Raises
    ------
    InputError
        Not a 2-D array, fewer than 8 values, or values that are not finite and positive.
    """
    return _ks_pair(_pooled(profiles, bins))


def ks_per_profile(profiles, bins: slice | None = None) -> np.ndarray:
    """The same two distances for every profile on its own: float[F, 2] (for comparison;
    each profile normalised to its maximum, which the scale-free fits ignore)."""
    p = np.asarray(profiles, dtype=float)
    p = p[None, :] if p.ndim == 1 else p
    return np.array([_ks_pair(_pooled(row / row.max(), bins)) for row in p])
