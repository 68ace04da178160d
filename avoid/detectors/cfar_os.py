"""Ordered-statistics CFAR (Safa et al. 2021, sec. III-B; Rohling 1983)."""

from __future__ import annotations

import math

import numpy as np

from avoid.detectors._common import (
    DOUBLE,
    F64_ARRAY,
    I64,
    TINY,
    as_profiles,
    by_chunks,
    check_window,
    kernel_function,
    training_cells,
)

#: the scores of ``_safa_kernel.c`` (None when the extension was not built): the order
#: statistic, the mirrored borders and the division in one pass over the frames
KERNEL = kernel_function("os_cfar_score", [F64_ARRAY, I64, I64, I64, I64, I64, DOUBLE, F64_ARRAY])


def os_rank(k: float, n_train_cells: int) -> int:
    """0-based index of the order statistic for order ``k`` as a fraction of N_tc.

    The k-th element of the ascending training cells with k = ceil(k * N_tc) (1-based), so
    ``k=1`` is the largest cell and ``k=0.5`` the lower median.
    """
    return min(n_train_cells, max(1, math.ceil(k * n_train_cells - 1e-9))) - 1


def score_os(profiles, *, train: int = 10, guard: int = 5, k: float = 0.7) -> np.ndarray:
    """OS-CFAR: S / z_(k), the k-th smallest of the N_tc = 2 * train training cells.

    Parameters
    ----------
    profiles : array_like, shape (frames, bins)
        Linear range-profile magnitudes; each frame is normalised to max 1.
    train, guard : int
        Training and guard cells on each side of the cell under test.
    k : float
        Order as a fraction of N_tc in (0, 1]; the paper uses 0.5, 0.7 and 0.9.

    Returns
    -------
    ndarray, shape (frames, bins)
        S / z_(k); detected where it exceeds the factor alpha of T = alpha * beta^2.

    Notes
    -----
    A selection per cell, O(L N_tc): the sorting cost the paper contrasts with its O(L D)
    detector. The compiled kernel (``os_cfar_score``) carries the order statistic from bin to
    bin and scans the cells only when it changes, the numpy path selects by ``np.partition``;
    the selected cell is the same value and the division the same, so the scores are
    identical to the bit.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.array([[1.0, 2, 3, 4, 9, 4, 3, 2, 1]])
    >>> float(score_os(p, train=4, guard=0, k=0.5)[0, 4])  # cells 1,2,3,4,4,3,2,1 -> z_(4) = 2
    4.5
    """
    x = as_profiles(profiles)
    check_window(x.shape[1], train, guard)
    r = os_rank(k, 2 * train)
    if KERNEL is not None:
        x = np.ascontiguousarray(x)
        out = np.empty_like(x)
        if KERNEL(x, x.shape[0], x.shape[1], train, guard, r, TINY, out) == 0:
            return out

    def chunk(xc):
        cells = np.concatenate(training_cells(xc, train, guard), axis=-1)
        return xc / np.maximum(np.partition(cells, r, axis=-1)[..., r], TINY)

    return by_chunks(chunk, x)
