"""Around-the-corner detectors: multipath matched filter (MPF), square-law combiner (SLC),
chi-square thresholds, Marcum-Q detection probability and path-count selection
(Thai et al. 2019, sections III-IV).

Pipeline
--------
1. :func:`resolve_paths`: from the ray-traced :class:`~avoid.multipath.raytrace.PathTable`,
   the candidate columns of R(x, y) of every cell: its strongest paths that fall in the range
   grid, at least ``min_separation_bins`` apart (the paper assumes resolved paths,
   ``|tau_i - tau_j| > 1 / B``, section IV-A).
2. :func:`select_path_count` (eqs. 18-20): how many of them to use, M(x, y); with the
   plan's gains and an assumed SNR, :func:`design_path_count` (what :func:`plan_bases` uses).
3. :func:`build_bases`: once, an orthonormal basis Q(x, y) of every cell's R(x, y) (QR), so
   that the projection of eq. 7 is ``P = Q Q^H`` and a frame costs one matrix product over all
   cells (:func:`mpf_statistic`, eq. 6); the SLC bins ``Omega(x, y)`` (eq. 12).
4. :func:`mpf_statistic` / :func:`slc_statistic` per frame, against :func:`cell_threshold`
   (eqs. 8, 13 for the window's coloured noise; :func:`chi2_threshold` for white noise);
   :func:`detection_probability` (eqs. 9, 14, white noise) for the theory;
   :mod:`avoid.multipath.localize` for the arg-max and the ambiguity map (eqs. 11, 15).

Conventions (see :mod:`avoid.multipath.received` for the signal model): complex noise with
``E|n_i|^2 = sigma^2 = noise_var``; SNR ``||R alpha||^2 / sigma^2`` (eq. 21); unit-norm
columns. Under H0, ``T / (sigma^2 / 2) ~ chi2(2 M)`` for both the MPF and the SLC; under H1
it is non-central with ``nc = 2 E / sigma^2``, ``E = ||P s||^2`` (MPF, equal to
``||R alpha||^2`` when the signal ``s`` lies in the model's subspace) or
``E = sum_{i in Omega} |s_i|^2`` (SLC).

With a window (``RangeModel(window="hann")``) the noise of the bins is correlated,
``E[z z^H] = sigma^2 C`` (:meth:`~avoid.multipath.received.RangeModel.noise_covariance`), and
under H0 ``T / sigma^2 = sum_k mu_k E_k``, a *generalised* chi-square: independent unit
exponentials ``E_k`` weighted by the eigenvalues ``mu_k`` of ``Q^H C Q`` (MPF) or of
``C[Omega, Omega]`` (SLC), stored per cell in :class:`CellBases` (``mpf_noise``,
``slc_noise``; all 1 without a window, where it is the chi-square above).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avoid.errors import InputError
from avoid.multipath.plan import PlanError
from avoid.multipath.raytrace import PathTable, trace_grid
from avoid.multipath.received import RangeModel
from avoid.multipath.sizes import bases_nbytes

__all__ = [
    "ResolvedPaths",
    "CellBases",
    "resolve_paths",
    "paths_from_bins",
    "select_path_count",
    "bases_nbytes",
    "build_bases",
    "mpf_statistic",
    "slc_statistic",
    "estimate_amplitudes",
    "mpf_adaptive",
    "chi2_threshold",
    "noise_threshold",
    "cell_threshold",
    "design_path_count",
    "plan_bases",
    "DESIGN_SNR_DB",
    "detection_probability",
    "marcum_q",
]

_BUILD_BLOCK = 1024  # cells per QR batch while building the bases
_QUANTILE_BLOCK = 256  # distinct weight rows per series while solving the thresholds
DESIGN_SNR_DB = 15.0  # SNR (eq. 21) assumed when the plan chooses M(x, y); see design_path_count


@dataclass(frozen=True)
class ResolvedPaths:
    """Candidate columns of R(x, y) per cell: resolved paths inside the range grid.

    Attributes
    ----------
    model : RangeModel
    cells_m : ndarray, float[C, 2]
    shape : tuple of int
    count : ndarray, int32[C]
        Candidate columns of each cell.
    bins : ndarray, float64[C, K]
        Fractional range bins (``L / (2 bin_width_m)``), strongest path first, nan padding.
    gain : ndarray, float64[C, K]
        Geometric amplitudes of the paths (:class:`~avoid.multipath.raytrace.PathTable`), 0
        padding. The model amplitudes of a target of amplitude ``kappa`` are ``kappa gain``.
    path_index : ndarray, int32[C, K]
        Index of the path in its cell's row of the PathTable, -1 padding.
    min_separation_bins : float
    """

    model: RangeModel
    cells_m: np.ndarray
    shape: tuple[int, ...]
    count: np.ndarray
    bins: np.ndarray
    gain: np.ndarray
    path_index: np.ndarray
    min_separation_bins: float

    @property
    def n_cells(self) -> int:
        return int(self.count.shape[0])


def resolve_paths(
    table: PathTable, model: RangeModel, max_columns: int = 5, min_separation_bins: float = 1.0
) -> ResolvedPaths:
    """The strongest resolved paths of every cell, as candidate columns of R(x, y).

    Paths are taken in decreasing gain; a path is kept when its fractional bin lies in
    ``[0, N - 1]`` (inside the range grid) and is at least ``min_separation_bins`` from every
    path already kept, until ``max_columns`` are kept.

    Parameters
    ----------
    table : PathTable
    model : RangeModel
    max_columns : int, optional
        Largest M(x, y) considered (default 5).
    min_separation_bins : float, optional
        Resolution of the columns (default 1.0 bin = ``1 / B`` in delay). Must be >= 1, which
        also guarantees that the SLC bins (the nearest bin of each path) are distinct.

    Returns
    -------
    ResolvedPaths

    Notes
    -----
    Choice: a path within ``min_separation_bins`` of a stronger kept path is dropped, not
    merged; its energy reaches the detectors as model mismatch (the paper assumes resolved
    paths, section IV-A). Exactly coincident reciprocal paths were already summed by the
    ray tracer (multiplicity 2).
    """
    if max_columns < 1:
        raise InputError(f"max_columns must be >= 1, got {max_columns}")
    if not min_separation_bins >= 1.0:
        raise InputError(f"min_separation_bins must be >= 1, got {min_separation_bins}")
    n_cells, width = table.length_m.shape
    k = int(max_columns)
    bins_all = model.bin_of_length(table.length_m)
    sel_b = np.full((n_cells, k), np.nan)
    sel_g = np.zeros((n_cells, k))
    sel_i = -np.ones((n_cells, k), dtype=np.int32)
    cnt = np.zeros(n_cells, dtype=np.int32)
    rows_all = np.arange(n_cells)
    for p in range(width):
        b = bins_all[:, p]
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(b) & (b <= model.n_bins - 1) & (cnt < k)
            near = np.abs(sel_b - b[:, None]) < min_separation_bins  # nan -> False
        ok &= ~near.any(axis=1)
        rows = rows_all[ok]
        sel_b[rows, cnt[rows]] = b[rows]
        sel_g[rows, cnt[rows]] = table.gain[rows, p]
        sel_i[rows, cnt[rows]] = p
        cnt[rows] += 1
    return ResolvedPaths(
        model,
        table.cells_m,
        tuple(table.shape),
        cnt,
        sel_b,
        sel_g,
        sel_i,
        float(min_separation_bins),
    )


def paths_from_bins(
    model: RangeModel, bins, gain=None, cells_m=None, shape: tuple[int, ...] | None = None
) -> ResolvedPaths:
    """Candidate columns from explicit fractional bins, without a floor plan.

    For tests, Monte Carlo studies and delays that come from elsewhere (another propagation
    model, a measured calibration).

    Parameters
    ----------
    model : RangeModel
    bins : array-like, float[C, K]
        Fractional range bins per cell, strongest first; nan = no path. Not checked for
        separation (that is :func:`resolve_paths`' job).
    gain : array-like, float[C, K], optional
        Model amplitudes (default 1 for every path).
    cells_m : array-like, float[C, 2], optional
        Cell positions (default zeros).
    shape : tuple of int, optional
        Map shape (default ``(C,)``).

    Returns
    -------
    ResolvedPaths
    """
    b = np.atleast_2d(np.asarray(bins, dtype=float))
    ok = np.isfinite(b)
    if np.any(ok & ((b < 0) | (b > model.n_bins - 1))):
        raise InputError(f"bins must lie in [0, {model.n_bins - 1}]")
    if np.any(~ok[:, :-1] & ok[:, 1:]):
        raise InputError("bins: the paths of a cell must come first, nan padding last")
    n_cells = b.shape[0]
    g = np.ones(b.shape) if gain is None else np.broadcast_to(np.asarray(gain, float), b.shape)
    cells = np.zeros((n_cells, 2)) if cells_m is None else np.asarray(cells_m, dtype=float)
    idx = np.where(ok, np.arange(b.shape[1])[None, :], -1).astype(np.int32)
    return ResolvedPaths(
        model,
        cells,
        tuple(shape) if shape else (n_cells,),
        ok.sum(axis=1).astype(np.int32),
        np.where(ok, b, np.nan),
        np.where(ok, g, 0.0),
        idx,
        1.0,
    )


def _check_pfa(pfa) -> np.ndarray:
    p = np.asarray(pfa, dtype=float)
    if not np.all((p > 0) & (p < 1)):
        raise InputError(f"pfa must be in (0, 1), got {pfa}")
    return p


def chi2_threshold(m, pfa: float, noise_var: float = 1.0, n_frames: int = 1) -> np.ndarray:
    """Threshold of the MPF or SLC statistic for a false-alarm probability (eqs. 8, 13).

    ``lambda = sigma^2 Q^-1(M F, P_FA)`` with ``Q^-1`` the inverse regularised upper
    incomplete gamma function (:func:`scipy.special.gammainccinv`): under H0,
    ``T / (sigma^2 / 2) ~ chi2(2 M F)``, i.e. ``T / sigma^2 ~ Gamma(M F, 1)``.

    Parameters
    ----------
    m : int or array-like of int
        Paths M(x, y) (columns of R). M = 0 gives an infinite threshold (no test).
    pfa : float
        False-alarm probability per cell and test, in (0, 1).
    noise_var : float, optional
        ``sigma^2 = E|n_i|^2`` of the complex noise (default 1). The paper's eq. 8,
        ``2 sigma_p^2 gamma^-1(M, Gamma(M)(1 - P_FA))``, is the same number with
        ``sigma_p^2 = sigma^2 / 2`` the variance per real component.
    n_frames : int, optional
        Frames summed into the statistic (default 1): F independent frames, or ``K - 1`` for
        the K frames of one zero-Doppler block (:func:`~avoid.multipath.received.
        zero_doppler_reject`).

    Returns
    -------
    ndarray, float

    Examples
    --------
    >>> float(np.round(chi2_threshold(1, 1e-3), 4))  # -ln(1e-3): exponential |z|^2
    6.9078
    """
    from scipy.special import gammainccinv  # NLOS only: not at `avoid run` start-up (~0.3 s)

    p = _check_pfa(pfa)
    dof = np.asarray(m, dtype=float) * int(n_frames)
    with np.errstate(invalid="ignore"):
        lam = noise_var * gammainccinv(np.maximum(dof, 1.0), p)
    return np.where(dof >= 1, lam, np.inf)


def _gamma_mixture(weights, shape: int, tol: float):
    """Moschopoulos' series of ``Y = sum_k w_k G_k``, ``G_k ~ Gamma(shape, 1)`` independent:
    ``Y / b ~ sum_j p_j Gamma(rho + j, 1)`` with ``b = min w``, ``rho = shape * #(w > 0)``
    and mixture weights ``p_j = c delta_j >= 0`` summing to 1 (Moschopoulos 1985, Ann.
    Inst. Statist. Math. 37), ``c = prod (b / w_k)^shape``. Rows are cells, each with a
    weight > 0. Returns (b, rho, p[C, J], rest[C]): the terms until the mass left,
    ``rest = 1 - sum_j p_j``, is below ``tol`` (or 20000 terms).

    ``delta_j`` are the coefficients of ``prod_k (1 - r_k x)^-shape``, ``r_k = 1 - b / w_k``;
    instead of Moschopoulos' O(J^2) recursion they follow from ``D P' = -shape D' P`` with
    ``D = prod_k (1 - r_k x) = sum_m d_m x^m``: ``(j + 1) delta_{j+1} = -sum_m d_{m+1}
    delta_{j-m} (shape (m + 1) + j - m)``, O(J M), stable (the wanted solution dominates).
    """
    w = np.asarray(weights, dtype=float)
    pos = w > 0
    wp = np.where(pos, w, 1.0)
    b = np.where(pos, w, np.inf).min(axis=1)
    ratio = np.where(pos, 1.0 - b[:, None] / wp, 0.0)  # in [0, 1)
    c = np.exp(shape * np.sum(np.where(pos, np.log(b[:, None] / wp), 0.0), axis=1))
    rho = shape * pos.sum(axis=1)
    n_rows, m = ratio.shape
    d = np.zeros((n_rows, m + 1))
    d[:, 0] = 1.0
    for k in range(m):  # D <- D (1 - r_k x)
        d[:, 1:] = d[:, 1:] - ratio[:, k : k + 1] * d[:, :-1]
    mm = np.arange(m)
    cap = 20000
    delta = np.zeros((n_rows, 64))  # grown by doubling
    delta[:, 0] = 1.0
    total = np.ones(n_rows)  # sum of delta so far
    j = 0
    while j < cap and np.any(1.0 - c * total > tol):
        if j + 1 == delta.shape[1]:
            delta = np.concatenate([delta, np.zeros_like(delta)], axis=1)
        ok = j - mm >= 0
        prev = delta[:, np.where(ok, j - mm, 0)] * ok  # delta_{j-m}, m = 0..M-1
        coef = shape * (mm + 1) + j - mm
        delta[:, j + 1] = -np.sum(d[:, 1:] * prev * coef, axis=1) / (j + 1)
        total += delta[:, j + 1]
        j += 1
    mix = c[:, None] * delta[:, : j + 1]
    return b, rho, mix, np.clip(1.0 - mix.sum(axis=1), 0.0, 1.0)


def _mixture_quantile(uniq: np.ndarray, shape: int, p: float) -> np.ndarray:
    """``lambda`` with ``P(sum_k w_k G_k > lambda) = p`` for each row of weights (each with a
    weight > 0): :func:`_gamma_mixture`, then safeguarded Newton steps in ``log lambda``."""
    from scipy.special import gammaincc, gammainccinv, gammaln  # NLOS only (start-up)

    b, rho, mix, rest = _gamma_mixture(uniq, shape, 1e-4 * p)
    a = rho[:, None] + np.arange(mix.shape[1])[None, :]
    q = gammainccinv(rho.astype(float), p)
    lo, hi = b * q, uniq.max(axis=1) * q * (1 + 1e-9)
    t = np.sqrt(lo * hi)
    todo = hi > lo * (1 + 1e-9)  # equal weights: the gamma threshold itself
    t[~todo] = b[~todo] * q[~todo]
    for _ in range(100):
        if not todo.any():
            break
        k = np.flatnonzero(todo)
        x = t[k, None] / b[k, None]
        sf = np.sum(mix[k] * gammaincc(a[k], x), axis=1) + rest[k]
        log_pdf = (a[k] - 1) * np.log(x) - x - gammaln(a[k])
        pdf = np.sum(mix[k] * np.exp(log_pdf), axis=1) / b[k]
        g = np.log(sf) - np.log(p)
        lo[k] = np.where(g > 0, t[k], lo[k])
        hi[k] = np.where(g > 0, hi[k], t[k])
        new = t[k] * np.exp(np.clip(g * sf / (t[k] * pdf), -1.0, 1.0))  # Newton, log t
        new = np.where((new > lo[k]) & (new < hi[k]), new, np.sqrt(lo[k] * hi[k]))
        todo[k] = np.abs(np.log(new / t[k])) > 1e-10
        t[k] = new
    return t


def noise_threshold(weights, pfa: float, noise_var: float = 1.0, n_frames: int = 1):
    """Threshold of a statistic whose H0 law is a generalised chi-square (eqs. 8, 13 with
    coloured noise).

    Under H0, ``T / sigma^2 = sum_k mu_k G_k`` with ``G_k ~ Gamma(n_frames, 1)`` independent
    (unit exponentials for one frame) and ``mu_k`` the noise weights of a cell
    (:class:`CellBases` ``mpf_noise`` or ``slc_noise``). The threshold solves
    ``P(T > lambda) = P_FA``: the tail is Moschopoulos' series of gamma tails, truncated
    where the mass left is below ``1e-4 P_FA`` and that mass counted as exceeding (so the
    rate lies in ``[P_FA (1 - 1e-4), P_FA]``), solved by safeguarded Newton steps in
    ``log lambda`` between the exact bounds ``min(mu) q`` and ``max(mu) q``,
    ``q = gammainccinv(n_frames #mu, P_FA)``. With all weights equal to 1 (white noise) it
    is :func:`chi2_threshold` (eqs. 8, 13). The work is per distinct row of weights and
    grows with their spread, as ``max(mu) / min(mu)`` terms: 0.05 s for the 1600 cells of
    the Table I problem with the Hann window (spread at most 3.3), 0.6 s for a thousand rows
    spread up to 25-fold, 6.5 s up to 250-fold.

    Parameters
    ----------
    weights : array-like, float[..., M]
        Noise weights per cell, 0 at padding. A cell without a positive weight gets an
        infinite threshold (no test).
    pfa : float
        False-alarm probability per cell and test, in (0, 1).
    noise_var : float, optional
        ``sigma^2 = E|z_i|^2`` per bin (:func:`~avoid.multipath.received.estimate_noise_var`).
    n_frames : int, optional
        As :func:`chi2_threshold`: ``K - 1`` for the sum over the K frames of one
        zero-Doppler block, ``noise_var`` then the variance *before* the rejection.

    Returns
    -------
    ndarray, float[...]

    Examples
    --------
    One Hann-windowed path: its noise weight is ``N sum w^4 / (sum w^2)^2 = 35/18``, so
    the threshold is ``35/18`` times the white one, ``-ln(1e-3) = 6.908``:

    >>> float(np.round(noise_threshold([35 / 18], 1e-3), 2))
    13.43
    """
    p = float(_check_pfa(pfa))
    w = np.atleast_1d(np.asarray(weights, dtype=float))
    shape_out = w.shape[:-1]
    w = w.reshape(-1, w.shape[-1])
    w = np.where(w > 1e-9 * np.max(w, axis=1, keepdims=True, initial=0.0), w, 0.0)
    out = np.full(len(w), np.inf)
    rows = np.flatnonzero((w > 0).any(axis=1))
    if rows.size:
        key = np.round(np.sort(w[rows], axis=1), 12)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        t = np.concatenate(
            [
                _mixture_quantile(uniq[c0 : c0 + _QUANTILE_BLOCK], int(n_frames), p)
                for c0 in range(0, len(uniq), _QUANTILE_BLOCK)
            ]
        )
        out[rows] = t[inv.ravel()]
    return (noise_var * out).reshape(shape_out)


def cell_threshold(
    bases: CellBases,
    pfa: float,
    method: str = "mpf",
    noise_var: float = 1.0,
    n_frames: int = 1,
) -> np.ndarray:
    """Threshold of every cell's MPF or SLC statistic that holds with the bases' window.

    :func:`noise_threshold` of the cells' noise weights (``bases.mpf_noise`` or
    ``bases.slc_noise``); equal to ``chi2_threshold(bases.n_paths, ...)`` without a window.
    The work is per cell, not per frame: compute it once for ``noise_var = 1`` and scale by
    each frame's :func:`~avoid.multipath.received.estimate_noise_var`.

    Returns
    -------
    ndarray, float[C]
        inf where the cell has no path.

    Notes
    -----
    What this changes in the paper. Eqs. 6-8 and 12-13 assume white noise, ``E[n n^H] =
    sigma^2 I`` (section II), so that ``T / (sigma^2 / 2) ~ chi2(2 M)``. A Hann-windowed
    range FFT has ``E[z z^H] = sigma^2 C``, ``C`` the circulant of
    :meth:`~avoid.multipath.received.RangeModel.noise_covariance` (lags 1, -2/3, 1/6). The
    statistics of eqs. 6 and 12 are kept as they are (the same T-level maps, so the same
    arg-max of eqs. 11 and 15); only the laws of eqs. 8 and 13 are replaced by the exact
    ones, ``T / sigma^2 = sum_k mu_k E_k`` with ``mu`` the eigenvalues of ``Q^H C Q`` (MPF)
    or ``C[Omega, Omega]`` (SLC), and the threshold by that law's quantile.

    Choice: the alternative, whitening ``z`` and the columns of R(x, y) by a factor of
    ``C`` so that eqs. 6-8 hold as written, was not taken. The periodic Hann window has
    ``w[0] = 0``, so ``C`` is singular (rank N - 1) and its condition on the rest is
    ``1 / sin^4(pi / N)`` (4e7 for N = 256): whitening is undoing the window, sample by
    sample, which divides the first and last samples by ~1e-4 and so multiplies anything
    that is not the modelled windowed white noise there (float32 rounding of the stored
    bins, the fixed-point FFT of a real radar, leakage of a strong echo) by the same, and it
    changes the detector (the window's sidelobe suppression is lost). The generalised
    chi-square uses only the M x M matrices ``Q^H C Q``, which are well conditioned, and
    costs nothing per frame. What it does not give: eqs. 9 and 14 (P_D by the Marcum Q) and
    eq. 19 stay white-noise theory.
    """
    if method not in ("mpf", "slc"):
        raise InputError(f"method must be 'mpf' or 'slc', got {method!r}")
    weights = bases.mpf_noise if method == "mpf" else bases.slc_noise
    return noise_threshold(weights, pfa, noise_var, n_frames)


def marcum_q(m, a, b) -> np.ndarray:
    """Generalised Marcum Q-function ``Q_M(a, b)`` of eq. 10, as ``ncx2.sf(b^2, 2 M, a^2)``."""
    from scipy.stats import ncx2  # NLOS only: scipy.stats is ~1 s of `avoid run` start-up

    m = np.asarray(m, dtype=float)
    return ncx2.sf(np.asarray(b, dtype=float) ** 2, 2.0 * m, np.asarray(a, dtype=float) ** 2)


def detection_probability(
    energy, m, pfa: float, noise_var: float = 1.0, n_frames: int = 1
) -> np.ndarray:
    """Theoretical P_D of the MPF or SLC (eqs. 9, 14) via the Marcum Q-function.

    ``P_D = Q_{MF}(sqrt(2 E / sigma^2), sqrt(2 lambda / sigma^2))
    = ncx2.sf(2 lambda / sigma^2, 2 M F, 2 E / sigma^2)``.

    Parameters
    ----------
    energy : array-like, float
        Signal energy the test collects, summed over the frames: ``||P s||^2`` for the MPF
        (``mpf_statistic(bases, s)`` of the noise-free signal ``s``; ``||R alpha||^2`` when
        the model is exact) or ``sum_{i in Omega} |s_i|^2`` for the SLC
        (``slc_statistic(bases, s)``).
    m : int or array-like of int
        Paths M(x, y); M = 0 gives P_D = 0.
    pfa, noise_var, n_frames
        As :func:`chi2_threshold`.

    Returns
    -------
    ndarray, float

    Examples
    --------
    Eq. 16 with one path at 10 dB SNR and P_FA = 1e-3:

    >>> float(np.round(detection_probability(10.0, 1, 1e-3), 3))
    0.81
    """
    from scipy.stats import ncx2  # NLOS only: scipy.stats is ~1 s of `avoid run` start-up

    lam = chi2_threshold(m, pfa, noise_var, n_frames)
    dof = 2.0 * np.asarray(m, dtype=float) * int(n_frames)
    e = np.asarray(energy, dtype=float)
    with np.errstate(invalid="ignore"):
        pd = ncx2.sf(2.0 * lam / noise_var, np.maximum(dof, 2.0), 2.0 * e / noise_var)
    return np.where(dof >= 2, pd, 0.0)


def select_path_count(amplitudes, pfa: float, noise_var: float = 1.0, count=None):
    """Number of paths M that maximises the theoretical P_D (eqs. 18-20).

    The amplitudes are sorted by decreasing modulus, ``|a_1| >= |a_2| >= ...``, and
    ``P_d^(M) = Q_M(sqrt(2 sum_{k<=M} |a_k|^2 / sigma^2), sqrt(2 t_M))`` with
    ``t_M = gammainccinv(M, P_FA)`` (eq. 19, which assumes uncorrelated columns) is computed
    for every M; the best M is kept.

    Parameters
    ----------
    amplitudes : array-like, float or complex[..., K]
        Path amplitudes: the model's ``kappa gain`` (eq. 18, Fig. 5) or the estimates of
        :func:`estimate_amplitudes` (eq. 20). nan counts as 0. Any order.
    pfa : float
    noise_var : float, optional
        ``sigma^2`` (default 1).
    count : array-like of int[...], optional
        Paths available per cell; M never exceeds it (default K).

    Returns
    -------
    m_opt : ndarray, int[...]
        The best M, in ``1 .. count`` (0 where ``count`` is 0).
    pd : ndarray, float[..., K]
        ``P_d^(M)`` for M = 1..K (nan where M > count).

    Notes
    -----
    Choice: the arg-max is taken on the miss probability ``ncx2.cdf`` (its minimum), which
    keeps its resolution when ``P_D`` rounds to 1.0; remaining ties go to the smaller M.

    Examples
    --------
    A strong path, a useful one and a weak one (SNR 10, 7 and -10 dB):

    >>> a = np.sqrt(10 ** (np.array([10.0, 7.0, -10.0]) / 10))
    >>> m, pd = select_path_count(a, 1e-3)
    >>> int(m), np.round(pd, 3).tolist()
    (2, [0.81, 0.932, 0.895])
    """
    from scipy.special import gammainccinv  # NLOS only: not at `avoid run` start-up (~0.3 s)
    from scipy.stats import ncx2  # NLOS only: scipy.stats is ~1 s of `avoid run` start-up

    p = _check_pfa(pfa)
    a = np.abs(np.asarray(amplitudes))
    a = np.where(np.isfinite(a), a, 0.0)
    if a.ndim == 0 or a.shape[-1] == 0:
        raise InputError("amplitudes must have at least one path on the last axis")
    k = a.shape[-1]
    srt = -np.sort(-a, axis=-1)
    energy = np.cumsum(srt**2, axis=-1)
    m = np.arange(1, k + 1, dtype=float)
    t = gammainccinv(m, p)  # threshold / sigma^2 for M = 1..K
    nc = 2.0 * energy / noise_var
    pd = ncx2.sf(2.0 * t, 2.0 * m, nc)
    miss = ncx2.cdf(2.0 * t, 2.0 * m, nc)
    if count is None:
        cnt = np.full(a.shape[:-1], k)
    else:
        cnt = np.broadcast_to(np.asarray(count), a.shape[:-1])
    over = m > cnt[..., None]
    pd = np.where(over, np.nan, pd)
    miss = np.where(over, np.inf, miss)
    m_opt = np.argmin(miss, axis=-1) + 1
    return np.where(cnt > 0, m_opt, 0), pd


@dataclass(frozen=True)
class CellBases:
    """Precomputed per-cell state of the MPF and SLC (section III-D, "stacking" done right).

    Attributes
    ----------
    model : RangeModel
    cells_m : ndarray, float[C, 2]
    shape : tuple of int
    n_paths : ndarray, int32[C]
        M(x, y): columns used by each cell (0 = no usable path: T = 0, threshold inf).
    bins : ndarray, float64[C, M]
        Fractional bins of the columns, nan padding.
    gain : ndarray, float64[C, M]
        Model amplitudes of the columns (0 padding).
    slc_bins : ndarray, int64[C, M]
        SLC bins Omega(x, y) (nearest bin, ``floor(b + 1/2)``); padding points at the extra
        zero bin N.
    qh : ndarray, complex[N, C, M]
        Conjugate of the orthonormal basis: ``qh[:, c, :] = conj(Q_c)`` with ``R_c = Q_c U_c``
        (QR), zero columns at padding; stored conjugated and bin-major so that
        ``z @ qh.reshape(N, C M)`` is ``Q^H z`` of every cell at once.
    u : ndarray, complex[C, M, M]
        The triangular factors ``U_c`` (identity at padding), for :func:`estimate_amplitudes`.
    mpf_noise : ndarray, float64[C, M]
        Noise weights of the MPF statistic: the eigenvalues of ``Q_c^H C Q_c`` (``C`` the
        model's :meth:`~avoid.multipath.received.RangeModel.noise_covariance`), ascending,
        0 at padding; all 1 without a window. See :func:`noise_threshold`.
    slc_noise : ndarray, float64[C, M]
        Noise weights of the SLC statistic: the eigenvalues of ``C[Omega, Omega]``.
    """

    model: RangeModel
    cells_m: np.ndarray
    shape: tuple[int, ...]
    n_paths: np.ndarray
    bins: np.ndarray
    gain: np.ndarray
    slc_bins: np.ndarray
    qh: np.ndarray
    u: np.ndarray
    mpf_noise: np.ndarray
    slc_noise: np.ndarray

    @property
    def n_cells(self) -> int:
        return int(self.n_paths.shape[0])

    @property
    def width(self) -> int:
        """Padded columns per cell, max M(x, y)."""
        return int(self.bins.shape[1])

    @property
    def nbytes(self) -> int:
        """Bytes of the precomputed state (equal to :func:`bases_nbytes`)."""
        return int(
            sum(
                getattr(self, k).nbytes
                for k in (
                    "cells_m",
                    "n_paths",
                    "bins",
                    "gain",
                    "slc_bins",
                    "qh",
                    "u",
                    "mpf_noise",
                    "slc_noise",
                )
            )
        )


def build_bases(
    paths: ResolvedPaths, n_paths=None, dtype=np.complex64, memory_budget_mb: float | None = None
) -> CellBases:
    """Orthonormal bases of every cell's R(x, y), computed once (eqs. 6-7 with P = Q Q^H).

    Parameters
    ----------
    paths : ResolvedPaths
        Candidate columns, strongest first (:func:`resolve_paths`).
    n_paths : int or array-like of int[C], optional
        M(x, y): the first ``n_paths`` candidates of each cell are used (capped by the
        candidates available), e.g. the ``m_opt`` of :func:`select_path_count`. Default: all
        candidates.
    dtype : complex dtype, optional
        Of the stored bases (default complex64: half the memory, statistic relative error
        ~1e-7).
    memory_budget_mb : float, optional
        Refuse (PlanError, with the numbers) before allocating when the state would exceed it.

    Returns
    -------
    CellBases
    """
    model = paths.model
    n_cells, n_bins = paths.n_cells, model.n_bins
    m_c = paths.count.astype(np.int32)
    if n_paths is not None:
        req = np.broadcast_to(np.asarray(n_paths), m_c.shape)
        if np.any(req < 0):
            raise InputError("n_paths must be >= 0")
        m_c = np.minimum(m_c, req).astype(np.int32)
    width = max(int(m_c.max()) if n_cells else 1, 1)
    need = bases_nbytes(n_cells, n_bins, width, dtype)
    if memory_budget_mb is not None and need > memory_budget_mb * 1e6:
        raise PlanError(
            f"the MPF bases of {n_cells} cells, N = {n_bins}, M = {width} "
            f"({np.dtype(dtype).name}) need {need / 1e6:.1f} MB, over the memory "
            f"budget of {memory_budget_mb:g} MB"
        )
    used = np.arange(width)[None, :] < m_c[:, None]
    bins = np.where(used, paths.bins[:, :width], np.nan)
    gain = np.where(used, paths.gain[:, :width], 0.0)
    slc = np.where(used, np.floor(np.nan_to_num(bins) + 0.5), n_bins).astype(np.int64)
    qh = np.zeros((n_bins, n_cells, width), dtype=dtype)
    u = np.zeros((n_cells, width, width), dtype=dtype)
    mpf_noise = np.zeros((n_cells, width))
    eye = np.eye(width, dtype=bool)
    lags = model.noise_lags()
    white = model.window == "none"
    spectrum = np.fft.fft(lags)  # eigenvalues of the circulant C, in the DFT basis
    for c0 in range(0, n_cells, _BUILD_BLOCK):
        sl = slice(c0, min(n_cells, c0 + _BUILD_BLOCK))
        a = model.columns(bins[sl])  # [c, M, N], zero columns at padding
        q, r = np.linalg.qr(np.swapaxes(a, 1, 2))  # [c, N, M], [c, M, M]
        us = used[sl]
        q = np.where(us[:, None, :], q, 0.0)
        both = us[:, :, None] & us[:, None, :]
        r = np.where(both, r, eye[None])
        qh[:, sl, :] = np.conj(np.swapaxes(q, 0, 1))
        u[sl] = r
        if white:
            mpf_noise[sl] = us
        else:  # C Q by circular convolution, then the eigenvalues of Q^H C Q
            cq = np.fft.ifft(np.fft.fft(q, axis=1) * spectrum[None, :, None], axis=1)
            g = np.einsum("cnm,cnk->cmk", np.conj(q), cq)
            mpf_noise[sl] = np.clip(np.linalg.eigvalsh(g), 0.0, None)
    ext = np.append(lags, 0.0)  # padding bin N: no noise
    idx = np.where(
        used[:, :, None] & used[:, None, :], (slc[:, :, None] - slc[:, None, :]) % n_bins, n_bins
    )
    slc_noise = np.clip(np.linalg.eigvalsh(ext[idx]), 0.0, None)
    return CellBases(
        model,
        paths.cells_m,
        tuple(paths.shape),
        m_c,
        bins,
        gain,
        slc,
        qh,
        u,
        mpf_noise,
        slc_noise,
    )


def design_path_count(
    paths: ResolvedPaths, pfa: float, snr_db: float = DESIGN_SNR_DB
) -> np.ndarray:
    """M(x, y) of every cell by the paper's model-order selection (eqs. 18-19), once per plan.

    A target in cell (x, y) gives its candidate paths the amplitudes ``kappa gain_k`` of the
    ray tracer (eq. 18 with the propagation model's losses, as the paper's Fig. 5). The
    target's strength ``kappa`` is set per cell so that the frame SNR of eq. 21,
    ``sum_k |kappa gain_k|^2 / sigma^2`` over the candidates, is ``snr_db``; then
    :func:`select_path_count` keeps the M strongest candidates that maximise ``P_d^(M)``
    (eq. 19) at ``pfa``. Equal gains give the most paths (each adds as much energy as
    degrees of freedom); a steep fall of the gains gives fewer.

    Parameters
    ----------
    paths : ResolvedPaths
        Candidates, strongest first (:func:`resolve_paths`, at most ``plan.n_columns``).
    pfa : float
        The false-alarm rate of the detection (eq. 19's ``t_M``).
    snr_db : float, optional
        Assumed SNR of a target's echo (eq. 21) [dB]; default :data:`DESIGN_SNR_DB`, 15 dB,
        the SNR of the paper's localisation study (Figs. 8-10). Per cell, so M(x, y) depends
        on the shape of the losses, not on the range of the cell.

    Returns
    -------
    ndarray, int32[C]
        In ``1 .. paths.count`` (0 where a cell has no candidate).

    Notes
    -----
    Choice: eq. 20 (the M chosen per frame from the estimated amplitudes,
    :func:`mpf_adaptive`) is not used: it makes the false-alarm rate exceed ``pfa``. Eq. 19
    assumes white noise and uncorrelated columns; with the Hann window the real P_D of each
    M differs a little, the ranking of the M much less.
    """
    g = np.where(np.isfinite(paths.bins), np.abs(paths.gain), 0.0)
    energy = np.sum(g**2, axis=1, keepdims=True)
    snr = 10.0 ** (float(snr_db) / 10.0)
    amp = g * np.sqrt(snr / np.where(energy > 0, energy, 1.0))
    m_opt, _ = select_path_count(amp, pfa, 1.0, count=paths.count)
    return m_opt.astype(np.int32)


def plan_bases(plan, model: RangeModel, pfa: float, dtype=np.complex64) -> CellBases:
    """The bases of a floor plan as the service and `avoid locate` use them.

    Ray tracing (:func:`~avoid.multipath.raytrace.trace_grid`), the plan's ``n_columns``
    strongest resolved paths per cell as candidates (:func:`resolve_paths`), M(x, y) by
    :func:`design_path_count` at ``pfa`` and the plan's ``design_snr_db``, and
    :func:`build_bases` within the plan's memory budget.
    """
    paths = resolve_paths(trace_grid(plan), model, max_columns=plan.n_columns)
    m = design_path_count(paths, pfa, plan.design_snr_db)
    return build_bases(paths, n_paths=m, dtype=dtype, memory_budget_mb=plan.memory_budget_mb)


def _frames(bases: CellBases, z) -> tuple[np.ndarray, bool]:
    arr = np.asarray(z)
    single = arr.ndim == 1
    arr = np.atleast_2d(arr)
    if arr.ndim != 2 or arr.shape[1] != bases.model.n_bins:
        raise InputError(
            f"z must be complex[N] or [F, N] with N = {bases.model.n_bins}, got shape {np.shape(z)}"
        )
    return arr, single


def _qhz(bases: CellBases, z: np.ndarray) -> np.ndarray:
    """``Q^H z`` of every cell, complex[F, C, M]."""
    n, c, m = bases.qh.shape
    y = z.astype(bases.qh.dtype, copy=False) @ bases.qh.reshape(n, c * m)
    return y.reshape(z.shape[0], c, m)


def mpf_statistic(bases: CellBases, z) -> np.ndarray:
    """MPF T-level ``T(x, y) = ||P(x, y) z||^2 = ||Q^H z||^2`` of every cell (eq. 6).

    One matrix product ``z @ qh`` over all cells and columns; no per-cell loop.

    Parameters
    ----------
    bases : CellBases
    z : array-like, complex[N] or [F, N]
        Complex range profile(s) after zero-Doppler rejection
        (:mod:`avoid.multipath.received`).

    Returns
    -------
    ndarray, float[C] or [F, C]
        In the real dtype of the bases (float32 for complex64).
    """
    zz, single = _frames(bases, z)
    y = _qhz(bases, zz)
    t = (y.real**2 + y.imag**2).sum(axis=-1)
    return t[0] if single else t


def slc_statistic(bases: CellBases, z) -> np.ndarray:
    """SLC T-level ``T(x, y) = sum_{i in Omega(x, y)} |z(i)|^2`` of every cell (eq. 12).

    Returns float[C] or [F, C] (float64 for a complex128 ``z``).
    """
    zz, single = _frames(bases, z)
    p = np.zeros((zz.shape[0], zz.shape[1] + 1), dtype=np.abs(zz[:1, :1]).dtype)
    p[:, :-1] = zz.real**2 + zz.imag**2
    t = p[:, bases.slc_bins].sum(axis=-1)
    return t[0] if single else t


def estimate_amplitudes(bases: CellBases, z) -> np.ndarray:
    """ML path amplitudes ``alpha_hat = (R^H R)^-1 R^H z = U^-1 Q^H z`` (eq. 4).

    Returns complex[C, M] or [F, C, M], 0 at padding columns.
    """
    zz, single = _frames(bases, z)
    y = _qhz(bases, zz).astype(np.complex128)
    a = np.linalg.solve(bases.u.astype(np.complex128)[None], y[..., None])[..., 0]
    return a[0] if single else a


def mpf_adaptive(bases: CellBases, z, pfa: float, noise_var: float = 1.0):
    """MPF with the path count chosen per frame from the estimated amplitudes (eq. 20).

    Steps of section IV-B: estimate ``alpha_hat`` (eq. 4), sort ``|alpha_hat|``, compute
    ``P_d^(M)`` (eq. 19) and keep the M strongest estimated paths that maximise it; the
    statistic is then ``||P_S z||^2`` for the kept columns S, computed from the Gram matrix
    as ``b_S^H G_SS^-1 b_S`` with ``b = R^H z``, ``G = R^H R``.

    Returns
    -------
    t : ndarray, float[C] or [F, C]
    m_hat : ndarray, int[C] or [F, C]
    threshold : ndarray, float[C] or [F, C]
        ``chi2_threshold(m_hat, pfa, noise_var)``. Nominal only: choosing M from the same
        data makes the statistic larger than a chi-square with ``2 m_hat`` degrees of freedom
        under H0, so the false-alarm rate exceeds ``pfa`` (the paper does not quantify it).
    """
    zz, single = _frames(bases, z)
    y = _qhz(bases, zz).astype(np.complex128)  # [F, C, M]
    u = bases.u.astype(np.complex128)
    a = np.linalg.solve(u[None], y[..., None])[..., 0]
    m_hat, _ = select_path_count(a, pfa, noise_var, count=bases.n_paths[None, :])
    mag = np.where(np.isfinite(bases.bins)[None], np.abs(a), -1.0)
    rank = np.argsort(np.argsort(-mag, axis=-1, kind="stable"), axis=-1)
    keep = rank < m_hat[..., None]  # [F, C, M]
    b = np.einsum("cji,fcj->fci", np.conj(u), y)  # R^H z = U^H Q^H z
    g = np.einsum("cji,cjk->cik", np.conj(u), u)  # R^H R = U^H U
    both = keep[..., :, None] & keep[..., None, :]
    gm = np.where(both, g[None], np.eye(bases.width)[None, None])
    bm = np.where(keep, b, 0.0)
    x = np.linalg.solve(gm, bm[..., None])[..., 0]
    t = np.real(np.sum(np.conj(bm) * x, axis=-1))
    thr = chi2_threshold(m_hat, pfa, noise_var)
    if single:
        return t[0], m_hat[0], thr[0]
    return t, m_hat, thr
