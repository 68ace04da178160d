"""The ``fused`` detector: a fitted linear score over the scores of several families, at the
peaks.

Features of a local maximum of the profile (all from one pass over the normalised profile;
the prominence bases come from the C kernel, the window means from block sums):

=========  =============================================================================
``prom``   its prominence in dB, ``20 log10(peak / base)``, capped at ``PROM_CAP_DB``
``level``  its magnitude in dB relative to the frame's maximum, floored at ``LEVEL_FLOOR_DB``
``ca``     the CA-CFAR ratio in dB, ``20 log10(peak / mean(Z_l, Z_r))`` (sec. III-B)
``go``     the GO-CFAR ratio in dB, ``20 log10(peak / max(Z_l, Z_r))``
``so``     the SO-CFAR ratio in dB, ``20 log10(peak / min(Z_l, Z_r))``
=========  =============================================================================

The three CFAR ratios use the model's ``train`` and ``guard`` cells and are clipped to
+-``RATIO_CAP_DB``. The score of a local maximum is the linear form
``bias + sum_k weight_k * feature_k``, so the ROC sweep and the threshold work on it
directly. Every other bin gets one less than the frame's lowest peak score: the detector is
a peak detector, like ``peaks`` and the ``peak=1`` modifier, because an obstacle is one peak
of the profile and the bins on its flanks only add false alarms or duplicate obstacles.

The paper's score is not a feature: with it (version 3) the model scored 0.01-0.03 higher on
the validation ``aisle`` and 0.04-0.05 on ``people``, and cost 3.5-3.9x the paper's detector
per profile, over the 3x the best detector may cost (bench/bench_detectors.py); without it,
2x.

The weights are fitted on simulated datasets only, with seeds kept apart from every test and
result (``tools/fit_fused.py`` refits them and rewrites `avoid.detectors.fused_params`);
nothing is tuned by hand. A parameter module fitted for other feature definitions is refused,
not used. How it compares with the families it fuses: docs/RESULTS.md.
"""

from __future__ import annotations

import numpy as np

from avoid.detectors import peaks
from avoid.detectors._common import TINY, as_profiles, check_window, window_sums
from avoid.errors import SpecError

#: Bumped whenever a feature's definition changes: fitted parameters of another version are
#: stale.
FEATURES_VERSION = "fused-features-4"
FEATURES = ("prom", "level", "ca", "go", "so")
LEVEL_FLOOR_DB = -60.0
PROM_CAP_DB = 60.0
RATIO_CAP_DB = 60.0
REFIT = "python tools/fit_fused.py"


def peak_features(profiles, *, train: int = 10, guard: int = 5):
    """The model's inputs at the local maxima (module docstring).

    Returns
    -------
    is_peak : bool [frames, bins]
        The local maxima (`avoid.detectors.peaks.local_maxima`).
    features : float64 [n_peaks, len(FEATURES)]
        One row per ``True`` of ``is_peak``, in row-major order.
    """
    x = as_profiles(profiles)
    check_window(x.shape[1], train, guard)
    is_peak = peaks.local_maxima(x)
    at = np.flatnonzero(is_peak)
    rows, cols = np.divmod(at, x.shape[1])
    sum_l, sum_r = window_sums(x, train, guard)  # views: gathered in 2-D, not copied whole
    left, right = sum_l[rows, cols] / train, sum_r[rows, cols] / train
    # one logarithm for the peak and its references: [level, base, CA, GO, SO] in dB
    db = np.empty((5, at.size))
    db[0] = x.ravel()[at]
    db[1] = peaks.bases(x).ravel()[at]
    np.add(left, right, out=db[2])
    db[2] *= 0.5
    np.maximum(left, right, out=db[3])
    np.minimum(left, right, out=db[4])
    np.maximum(db, TINY, out=db)
    np.log10(db, out=db)
    db *= 20.0
    out = np.empty((len(FEATURES), at.size))  # feature-major while filled; returned as [n, k]
    np.minimum(db[0] - db[1], PROM_CAP_DB, out=out[0])
    np.maximum(db[0], LEVEL_FLOOR_DB, out=out[1])
    np.subtract(db[0], db[2:], out=out[2:])
    np.clip(out[2:], -RATIO_CAP_DB, RATIO_CAP_DB, out=out[2:])
    out = out.T
    return is_peak, out


def load_params() -> dict:
    """The fitted model (`avoid.detectors.fused_params`); `SpecError` if missing or stale."""
    try:
        from avoid.detectors import (
            fused_params,  # (generated: missing until tools/fit_fused.py has run)
        )
    except ImportError:
        raise SpecError(
            f"fused: no fitted parameters (avoid/detectors/fused_params.py); fit them with: {REFIT}"
        ) from None
    params = getattr(fused_params, "PARAMS", None)
    if (
        not isinstance(params, dict)
        or params.get("features_version") != FEATURES_VERSION
        or tuple(params.get("features", ())) != FEATURES
    ):
        found = params.get("features_version") if isinstance(params, dict) else None
        raise SpecError(
            f"fused: the fitted parameters are stale (fitted for {found!r}, the "
            f"code computes {FEATURES_VERSION!r}); refit with: {REFIT}"
        )
    return params


def score_fused(profiles) -> np.ndarray:
    """The fitted linear score at every local maximum (module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> p = np.full((1, 64), 0.01); p[0, 30] = 1.0; p[0, 10] = 0.02
    >>> s = score_fused(p)[0]
    >>> int(np.argmax(s)), bool(s[10] > s[11])
    (30, True)
    """
    params = load_params()
    is_peak, f = peak_features(profiles, **params["window"])
    value = f @ np.asarray(params["weights"], dtype=np.float64) + float(params["bias"])
    return spread_peak_scores(is_peak, value)


def spread_peak_scores(is_peak: np.ndarray, value: np.ndarray) -> np.ndarray:
    """float64 [frames, bins]: ``value`` (one per peak, row-major) at the peaks, and one less
    than the lowest peak of its frame at every other bin (0 in a frame without a peak)."""
    n_peaks = is_peak.sum(axis=1)
    lowest = np.zeros(is_peak.shape[0])
    has = n_peaks > 0
    if value.size:
        starts = np.concatenate([[0], np.cumsum(n_peaks)[:-1]])[has]
        lowest[has] = np.minimum.reduceat(value, starts) - 1.0
    out = np.empty(is_peak.shape)
    out[...] = lowest[:, None]
    out.ravel()[np.flatnonzero(is_peak)] = value  # a flat index: far faster than the mask
    return out
