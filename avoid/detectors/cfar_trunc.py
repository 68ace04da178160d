"""Truncated-statistics CFARs: outlier-robust OR-CFAR and log-normal TS-LN-CFAR.

Safa et al. 2021, sec. III-C, eqs. (3)-(7), after Abu et al. (OR) and Tao et al. (TS-LN).
"""

from __future__ import annotations

import numpy as np

from avoid.detectors._common import TINY, as_profiles, by_chunks, check_window, training_cells


def truncation_constants(gamma: float) -> tuple[float, float, float]:
    """alpha, beta, chi of eq. (6) for truncation depth ``gamma``.

    alpha = phi(gamma) / Phi(gamma) (standard normal pdf over cdf), beta = 1 - gamma alpha,
    chi = 1 / (beta - alpha^2). For a normal N(mu, sigma^2) truncated above mu + gamma sigma,
    the mean is mu - alpha sigma and the variance sigma^2 (beta - alpha^2) = sigma^2 / chi.
    """
    from scipy.special import ndtr  # only OR/TS-LN need scipy.special: ~0.3 s off start-up

    alpha = float(np.exp(-0.5 * gamma**2) / (np.sqrt(2.0 * np.pi) * ndtr(gamma)))
    beta = 1.0 - gamma * alpha
    return alpha, beta, 1.0 / (beta - alpha**2)


def truncated_ml(cells: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """ML clutter mean and deviation from training cells after one truncation, eqs. (3)-(6).

    Parameters
    ----------
    cells : ndarray, shape (..., N_tc)
        Training cells of every cell under test.
    gamma : float
        Truncation depth: cells with Z - mu > gamma sigma are removed, eq. (3), with mu and
        sigma the plain mean and deviation of all N_tc cells.

    Returns
    -------
    mu_hat, sigma_hat : ndarray, shape (...)
        ``sigma_hat = sqrt(chi * var)`` and ``mu_hat = mean + alpha * sigma_hat``, with mean and
        var the moments of the n kept cells.

    Notes
    -----
    Eq. (4) as printed divides the truncated variance by chi; with chi = 1 / (beta - alpha^2)
    of eq. (6) that would shrink the variance of a truncated normal a second time. The ML
    estimate of the untruncated sigma multiplies by chi (the truncated variance is
    sigma^2 / chi), so that is what is computed; the test suite checks that it recovers sigma
    of Gaussian data.
    """
    alpha, _, chi = truncation_constants(gamma)
    mu = cells.mean(axis=-1, keepdims=True)
    sigma = cells.std(axis=-1, keepdims=True)
    keep = (cells - mu) <= gamma * sigma
    n = keep.sum(axis=-1)
    kept = np.where(keep, cells, 0.0)
    m1 = kept.sum(axis=-1) / n
    m2 = (kept * kept).sum(axis=-1) / n
    sigma_hat = np.sqrt(chi * np.maximum(m2 - m1 * m1, 0.0))
    return m1 + alpha * sigma_hat, sigma_hat


def _truncated_score(x: np.ndarray, train: int, guard: int, gamma: float) -> np.ndarray:
    """(x - mu_hat) / sigma_hat with the truncated ML estimates from x's training cells."""
    mu_hat, sigma_hat = truncated_ml(
        np.concatenate(training_cells(x, train, guard), axis=-1), gamma
    )
    return (x - mu_hat) / np.maximum(sigma_hat, TINY)


def score_or(profiles, *, train: int = 10, guard: int = 5, gamma: float = 1.3) -> np.ndarray:
    """OR-CFAR score (S - mu_hat) / sigma_hat; detected where it exceeds t, eqs. (3)-(6).

    Parameters
    ----------
    profiles : array_like, shape (frames, bins)
        Linear range-profile magnitudes; each frame is normalised to max 1.
    train, guard : int
        Training and guard cells on each side of the cell under test.
    gamma : float
        Truncation depth of eq. (3); the paper's Fig. 9 uses 1.3.

    Returns
    -------
    ndarray, shape (frames, bins)
        The score whose threshold is the paper's t in S > mu_hat + t sigma_hat.
    """
    x = as_profiles(profiles)
    check_window(x.shape[1], train, guard)
    return by_chunks(lambda xc: _truncated_score(xc, train, guard, gamma), x)


def score_tsln(profiles, *, train: int = 10, guard: int = 5, gamma: float = 1.8) -> np.ndarray:
    """TS-LN-CFAR score (ln S - mu_ln) / sigma_ln, eq. (7) with the estimates of eqs. (4)-(6).

    The same truncation and ML estimates as `score_or`, on ln Z. Magnitudes below 1e-12 of the
    frame's maximum are floored there before the logarithm.

    Parameters
    ----------
    profiles : array_like, shape (frames, bins)
        Linear range-profile magnitudes; each frame is normalised to max 1.
    train, guard : int
        Training and guard cells on each side of the cell under test.
    gamma : float
        Truncation depth of eq. (7); the paper's Fig. 10 uses 1.8.
    """
    x = np.log(np.maximum(as_profiles(profiles), TINY))
    check_window(x.shape[1], train, guard)
    return by_chunks(lambda xc: _truncated_score(xc, train, guard, gamma), x)
