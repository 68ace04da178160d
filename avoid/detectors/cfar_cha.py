"""Censored harmonic-averaging CFAR (Safa et al. 2021, sec. III-C, eq. (8))."""

from __future__ import annotations

import numpy as np

from avoid.detectors._common import TINY, as_profiles, by_chunks, check_window, training_cells


def score_cha(profiles, *, train: int = 10, guard: int = 5, m: float = 0.4) -> np.ndarray:
    """CHA-CFAR score S / omega_hat with omega_hat the censored harmonic mean, eq. (8).

    Parameters
    ----------
    profiles : array_like, shape (frames, bins)
        Linear range-profile magnitudes; each frame is normalised to max 1.
    train, guard : int
        Training and guard cells on each side of the cell under test.
    m : float
        Censored fraction of N_tc = 2 * train: the floor(m N_tc) smallest cells are discarded.
        The paper's Figs. 11 and 14 use 0.65 and 0.4.

    Returns
    -------
    ndarray, shape (frames, bins)
        S / omega_hat, detected where it exceeds t.

    Notes
    -----
    Eq. (8) writes omega_hat = (z_{m+1}^-1 + ... + z_N^-1)^-1; here that sum is multiplied by
    N - m so that omega_hat is the harmonic *mean* of the kept cells and the score of a bin in
    flat noise is about 1 for every m. The constant factor only rescales t. Large cells
    (outliers, neighbouring targets) weigh little in a harmonic mean: the soft censoring the
    paper describes.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.array([[1.0, 1, 2, 4, 8, 4, 2, 1, 1]])
    >>> round(float(score_cha(p, train=4, guard=0, m=0.5)[0, 4]), 6)  # kept 2, 2, 4, 4
    3.0
    """
    x = as_profiles(profiles)
    check_window(x.shape[1], train, guard)
    n_cells = 2 * train
    n_censored = min(int(np.floor(m * n_cells + 1e-9)), n_cells - 1)

    def chunk(xc):
        cells = np.concatenate(training_cells(xc, train, guard), axis=-1)
        kept = np.partition(cells, n_censored, axis=-1)[..., n_censored:] if n_censored else cells
        omega = (n_cells - n_censored) / np.sum(1.0 / np.maximum(kept, TINY), axis=-1)
        return xc / np.maximum(omega, TINY)

    return by_chunks(chunk, x)
