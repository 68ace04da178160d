"""Cell-averaging CFAR and its greatest-of / smallest-of variants (Safa et al. 2021, sec. III-B).

The score is the ratio of the cell under test S to a noise estimate from the training cells
Z_l (left) and Z_r (right) of Fig. 1; the CFAR threshold alpha of ``T = alpha * noise`` is the
threshold on this score. O(L) per profile: window sums come from prefix sums.
"""

from __future__ import annotations

import numpy as np

from avoid.detectors._common import TINY, as_profiles, check_window, window_sums


def _means(profiles, train: int, guard: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = as_profiles(profiles)
    check_window(x.shape[1], train, guard)
    left, right = window_sums(x, train, guard)
    return x, left / train, right / train


def score_ca(profiles, *, train: int = 10, guard: int = 5) -> np.ndarray:
    """Cell-averaging CFAR: S / mean(Z_l, Z_r).

    Parameters
    ----------
    profiles : array_like, shape (frames, bins)
        Linear range-profile magnitudes; each frame is normalised to max 1.
    train, guard : int
        Training and guard cells on each side of the cell under test.

    Returns
    -------
    ndarray, shape (frames, bins)
        The score; a bin is detected where it exceeds the CFAR factor alpha.

    Examples
    --------
    >>> import numpy as np
    >>> float(score_ca(np.array([[1.0, 1, 1, 4, 1, 1, 1]]), train=2, guard=0)[0, 3])
    4.0
    """
    x, left, right = _means(profiles, train, guard)
    return x / np.maximum(0.5 * (left + right), TINY)


def score_go(profiles, *, train: int = 10, guard: int = 5) -> np.ndarray:
    """Greatest-of CA-CFAR: S / max(mean Z_l, mean Z_r); robust at clutter edges."""
    x, left, right = _means(profiles, train, guard)
    return x / np.maximum(np.maximum(left, right), TINY)


def score_so(profiles, *, train: int = 10, guard: int = 5) -> np.ndarray:
    """Smallest-of CA-CFAR: S / min(mean Z_l, mean Z_r); better with close targets."""
    x, left, right = _means(profiles, train, guard)
    return x / np.maximum(np.minimum(left, right), TINY)
