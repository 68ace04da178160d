"""The ``fused`` detector: a logistic model over the scores of several families.

Features of a bin (all cheap: the paper's score and the prominence come from the C kernels):

=========  =============================================================================
``safa``   the paper's one-hot score, eq. (20), with the model's ``train``, ``guard``, ``D``
``prom``   prominence in dB of the bin if it is a local maximum of the profile, else 0
``level``  the bin's magnitude in dB relative to the frame's maximum (floored at -60 dB)
``peak``   1 at the profile's local maxima, else 0
=========  =============================================================================

The score is the model's log-odds ``bias + sum_k weight_k * feature_k``; it ranks bins as the
probability would, so the ROC sweep and the threshold work on it directly. The weights are
fitted on simulated datasets only, with seeds kept apart from every test and result
(``docs/fit_fused.py`` refits them and rewrites `avoid.detectors.fused_params`); nothing is
tuned by hand. A parameter module fitted for other feature definitions is refused, not used.

Status (issue 7, open): fitted on the current ``aisle`` and ``people`` scenes, it gives on
held-out ``aisle`` (seed 2021, 300 frames, peak labels) P_D 0.897 at P_FA 0.5 % against 0.928
for the paper's detector and 0.922 for ``peaks``, and on ``people`` (seed 2022) 0.505
against CHA-CFAR's 0.841: it does not beat them yet. The fit puts its weight on the level
and the peak flag (``python docs/fit_fused.py`` prints the weights).
"""

from __future__ import annotations

import numpy as np

from avoid.detectors import peaks, safa
from avoid.detectors._common import as_profiles
from avoid.errors import SpecError

#: Bumped whenever a feature's definition changes: fitted parameters of another version are
#: stale.
FEATURES_VERSION = "fused-features-1"
FEATURES = ("safa", "prom", "level", "peak")
LEVEL_FLOOR_DB = -60.0
REFIT = "python docs/fit_fused.py"


def features(profiles, *, train: int = 10, guard: int = 5, D: int = 15) -> np.ndarray:
    """float64 [frames, bins, len(FEATURES)]: the model's inputs (module docstring)."""
    x = as_profiles(profiles)
    out = np.empty(x.shape + (len(FEATURES),))
    out[..., 0] = safa.score_safa(x, train=train, guard=guard, D=D)
    is_peak = peaks.local_maxima(x)
    out[..., 1] = peaks.score_peaks(x, mode="log")
    with np.errstate(divide="ignore"):
        out[..., 2] = np.maximum(20.0 * np.log10(x), LEVEL_FLOOR_DB)
    out[..., 3] = is_peak
    return out


def load_params() -> dict:
    """The fitted model (`avoid.detectors.fused_params`); `SpecError` if missing or stale."""
    try:
        from avoid.detectors import fused_params
    except ImportError:
        raise SpecError(f"fused: no fitted parameters (avoid/detectors/fused_params.py); fit "
                        f"them with: {REFIT}") from None
    params = getattr(fused_params, "PARAMS", None)
    if not isinstance(params, dict) or params.get("features_version") != FEATURES_VERSION \
            or tuple(params.get("features", ())) != FEATURES:
        found = params.get("features_version") if isinstance(params, dict) else None
        raise SpecError(f"fused: the fitted parameters are stale (fitted for {found!r}, the "
                        f"code computes {FEATURES_VERSION!r}); refit with: {REFIT}")
    return params


def score_fused(profiles) -> np.ndarray:
    """Log-odds of the fitted logistic model at every bin (module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> p = np.full((1, 64), 0.01); p[0, 30] = 1.0
    >>> int(np.argmax(score_fused(p)[0]))
    30
    """
    params = load_params()
    w = np.asarray(params["weights"], dtype=np.float64)
    mean = np.asarray(params["mean"], dtype=np.float64)
    scale = np.asarray(params["scale"], dtype=np.float64)
    f = features(profiles, **params["window"])
    return (f - mean) / scale @ w + float(params["bias"])
