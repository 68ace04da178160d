"""Localisation from a T-level map: the arg-max cell (Thai et al. 2019, eqs. 11, 15), the
ambiguity map and the strongest local maxima (the spatial ambiguities of section V-C).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avoid.errors import InputError

__all__ = ["Peak", "Localization", "localize"]


@dataclass(frozen=True)
class Peak:
    """One local maximum of the T-level map.

    Attributes
    ----------
    cell : int
        Cell index (``iy * nx + ix``).
    x_m, y_m : float
        Cell centre [m].
    t_level : float
        T(x, y) (eq. 6 or 12).
    threshold : float
        The cell's threshold lambda(x, y) (eq. 8 or 13).
    detected : bool
        ``t_level > threshold``.
    """

    cell: int
    x_m: float
    y_m: float
    t_level: float
    threshold: float
    detected: bool


@dataclass(frozen=True)
class Localization:
    """T-level map, thresholds, ambiguity map and the strongest local maxima.

    Attributes
    ----------
    t_map : ndarray, float[ny, nx]
        T(x, y); nan where the cell has no usable path (infinite threshold).
    threshold_map : ndarray, float[ny, nx]
    ambiguity_db : ndarray, float[ny, nx]
        ``10 log10(score / max score)`` (0 dB at the estimate, the paper's colour maps).
    peaks : tuple of Peak
        Local maxima by decreasing score; ``peaks[0]`` is the estimate (eqs. 11, 15).
    criterion : str
        ``"t"`` or ``"ratio"`` (see :func:`localize`).
    """

    t_map: np.ndarray
    threshold_map: np.ndarray
    ambiguity_db: np.ndarray
    peaks: tuple[Peak, ...]
    criterion: str

    @property
    def best(self) -> Peak | None:
        """The estimate (the highest peak), or None when no cell has a path."""
        return self.peaks[0] if self.peaks else None


def localize(
    t,
    threshold,
    grid,
    n_peaks: int = 5,
    criterion: str = "t",
    min_separation_m: float | None = None,
) -> Localization:
    """Arg-max localisation (eqs. 11, 15) and the strongest local maxima of a T-level map.

    Parameters
    ----------
    t : array-like, float[C]
        T-level of every cell (:func:`~avoid.multipath.detect.mpf_statistic` or
        :func:`~avoid.multipath.detect.slc_statistic` of one frame, or their sum over frames).
    threshold : array-like, float[C] or scalar
        Threshold of every cell (:func:`~avoid.multipath.detect.chi2_threshold`); cells with
        an infinite threshold (no path) are excluded.
    grid : object with ``cells_m`` float[C, 2] and ``shape`` (ny, nx)
        A :class:`~avoid.multipath.detect.CellBases`,
        :class:`~avoid.multipath.raytrace.PathTable` of a grid, or anything alike.
    n_peaks : int, optional
        Local maxima reported (default 5).
    criterion : {"t", "ratio"}, optional
        ``"t"`` (default) ranks cells by T itself, as eqs. 11 and 15. ``"ratio"`` ranks them
        by ``T / lambda``, which compares cells with different M(x, y) on the same scale.
    min_separation_m : float, optional
        Two reported peaks are at least this far apart (default 1.5 cells): a plateau or a
        ridge gives one peak.

    Returns
    -------
    Localization

    Notes
    -----
    A local maximum is a cell whose score is the largest of its 3 x 3 neighbourhood (cells
    without a path count as -inf).

    Examples
    --------
    >>> class G:
    ...     shape = (3, 4)
    ...     cells_m = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0)), -1).reshape(-1, 2)
    >>> t = np.zeros(12); t[5] = 9.0; t[11] = 4.0
    >>> loc = localize(t, 3.0, G(), n_peaks=2)
    >>> [(p.cell, p.x_m, p.y_m, p.detected) for p in loc.peaks]
    [(5, 1.0, 1.0, True), (11, 3.0, 2.0, True)]
    """
    from scipy.ndimage import maximum_filter  # NLOS only: not at `avoid run` start-up (~0.4 s)

    shape = tuple(grid.shape)
    if len(shape) != 2:
        raise InputError(f"localize needs a 2-D grid, got shape {shape}")
    cells = np.asarray(grid.cells_m, dtype=float)
    n = shape[0] * shape[1]
    tt = np.asarray(t, dtype=float)
    if tt.shape != (n,):
        raise InputError(f"t must be float[{n}] (one value per cell), got shape {tt.shape}")
    thr = np.broadcast_to(np.asarray(threshold, dtype=float), (n,))
    if criterion not in ("t", "ratio"):
        raise InputError(f"criterion must be 't' or 'ratio', got {criterion!r}")
    usable = np.isfinite(thr) & np.isfinite(tt)
    score = tt / thr if criterion == "ratio" else tt.copy()
    score = np.where(usable, score, -np.inf)
    smap = score.reshape(shape)
    local = smap >= maximum_filter(smap, size=3, mode="constant", cval=-np.inf)
    local &= np.isfinite(smap)
    cand = np.flatnonzero(local.ravel())
    cand = cand[np.argsort(-score[cand], kind="stable")]
    if min_separation_m is None:
        step = np.median(np.abs(np.diff(cells[: shape[1], 0]))) if shape[1] > 1 else 1.0
        min_separation_m = 1.5 * float(step)
    peaks: list[Peak] = []
    for c in cand:
        if len(peaks) >= n_peaks:
            break
        if any(np.hypot(*(cells[c] - cells[p.cell])) < min_separation_m for p in peaks):
            continue
        peaks.append(
            Peak(
                int(c),
                float(cells[c, 0]),
                float(cells[c, 1]),
                float(tt[c]),
                float(thr[c]),
                bool(tt[c] > thr[c]),
            )
        )
    top = score.max() if usable.any() else np.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        amb = 10 * np.log10(np.where(usable, score, np.nan) / top)
    return Localization(
        np.where(usable, tt, np.nan).reshape(shape),
        thr.reshape(shape).copy(),
        amb.reshape(shape),
        tuple(peaks),
        criterion,
    )
