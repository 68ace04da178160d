"""Direction of arrival over a uniform linear array: Bartlett (conventional) and Capon (MVDR).

Convention (shared with the simulator and the drivers): virtual element v sits at
y_v = v * d along the radar's +y (right) axis, d = lambda/2 by default, and a plane wave from
azimuth theta (0 = boresight, positive clockwise seen from above, i.e. to the right) reaches
element v with phase exp(+j 2 pi (d / lambda) v sin theta): the m phi_i term of the paper's
eq. (2) with phi_i = pi sin theta_i.
"""

from __future__ import annotations

import numpy as np

from avoid.errors import InputError

DEFAULT_FOV_RAD = np.deg2rad(60.0)


def angle_grid(fov_rad: float = DEFAULT_FOV_RAD, step_rad: float = np.deg2rad(0.25)) -> np.ndarray:
    """Azimuths from -fov to +fov [rad] at ``step_rad``, both ends included."""
    if not (0 < fov_rad <= np.pi / 2):
        raise InputError(f"field of view must be in (0, 90] degrees, got {np.rad2deg(fov_rad):.1f}")
    n = int(round(2 * fov_rad / step_rad)) + 1
    return np.linspace(-fov_rad, fov_rad, n)


def steering_matrix(n_elements: int, angles_rad, spacing_wavelengths: float = 0.5) -> np.ndarray:
    """Steering vectors a(theta) of a uniform linear array, shape [n_elements, angles].

    ``a_v(theta) = exp(j 2 pi s v sin theta)`` with s the element spacing in wavelengths.

    Examples
    --------
    >>> import numpy as np
    >>> a = steering_matrix(4, [0.0, np.pi / 6])
    >>> np.round(np.angle(a[:, 1]), 3).tolist()  # pi * v * sin(30 deg)
    [0.0, 1.571, 3.142, -1.571]
    """
    if n_elements < 1:
        raise InputError(f"an array needs at least 1 element, got {n_elements}")
    theta = np.asarray(angles_rad, dtype=np.float64)
    v = np.arange(n_elements)[:, None]
    return np.exp(2j * np.pi * spacing_wavelengths * v * np.sin(theta)[None, :])


def _snapshots(x) -> np.ndarray:
    x = np.asarray(x)
    if not np.iscomplexobj(x):
        x = x.astype(np.complex128)
    if x.ndim < 1 or x.shape[0] < 1:
        raise InputError(f"antenna data must be [V, ...] with V >= 1, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError("antenna data contain NaN or inf")
    return x


def doa_bartlett(x, steering: np.ndarray) -> np.ndarray:
    """Conventional (Bartlett) beamformer power |a^H x|^2 / V^2 for each angle.

    Parameters
    ----------
    x : array_like, complex, shape (V,) or (V, K)
        One snapshot per element, or K snapshots (e.g. K detected range bins, each its own
        column); columns are beamformed independently.
    steering : ndarray, shape (V, A)
        From `steering_matrix`.

    Returns
    -------
    ndarray, shape (A,) or (A, K)
        Power per angle, equal to |x_v|^2 of a unit plane wave at its own angle.
    """
    x = _snapshots(x)
    if x.shape[0] != steering.shape[0]:
        raise InputError(f"{x.shape[0]} antennas but steering vectors for {steering.shape[0]}")
    v = steering.shape[0]
    return np.abs(steering.conj().T @ x) ** 2 / v**2


def doa_capon(
    x, steering: np.ndarray, *, loading: float = 1e-2, subarray: int | None = None
) -> np.ndarray:
    """Capon (MVDR) spectrum 1 / (a^H R^-1 a) with diagonal loading, for one range bin.

    Parameters
    ----------
    x : array_like, complex, shape (V,) or (V, K)
        Snapshots of one range bin (K >= 1).
    steering : ndarray, shape (V, A)
        From `steering_matrix` for the full array; the first ``subarray`` rows are used when
        spatial smoothing is on.
    loading : float
        Diagonal loading as a fraction of the mean element power, added to R.
    subarray : int, optional
        Length M of the forward-backward spatial-smoothing subarrays (V - M + 1 of them).
        A single snapshot gives a rank-1 R, for which Capon's peaks are Bartlett's; smoothing
        restores the rank needed to resolve two coherent echoes in one range bin. Default:
        ``ceil(3 V / 4)`` when K < V, else no smoothing.

    Returns
    -------
    ndarray, shape (A,)
        Capon power per angle, scaled so that a lone unit plane wave peaks near 1.
    """
    x = _snapshots(x)
    if x.ndim == 1:
        x = x[:, None]
    n_el, n_snap = x.shape
    if n_el != steering.shape[0]:
        raise InputError(f"{n_el} antennas but steering vectors for {steering.shape[0]}")
    if subarray is None:
        subarray = int(np.ceil(3 * n_el / 4)) if n_snap < n_el else n_el
    if not (1 <= subarray <= n_el):
        raise InputError(f"subarray must be in 1..{n_el}, got {subarray}")
    m = subarray
    blocks = [x[i : i + m] for i in range(n_el - m + 1)]
    r = sum(b @ b.conj().T for b in blocks) / (len(blocks) * n_snap)
    if m < n_el:  # forward-backward averaging: J R* J
        r = 0.5 * (r + np.flip(r.conj(), axis=(0, 1)))
    r = r + loading * max(np.real(np.trace(r)) / m, np.finfo(float).tiny) * np.eye(m)
    a = steering[:m]
    r_inv_a = np.linalg.solve(r, a)
    return 1.0 / np.maximum(np.real(np.sum(a.conj() * r_inv_a, axis=0)), np.finfo(float).tiny) / m


def spectrum_peaks(spectrum, angles_rad, *, max_peaks: int = 3, rel_threshold_db: float = 6.0):
    """Azimuths [rad] of the local maxima of a spectrum within ``rel_threshold_db`` of its max.

    Strongest first (equal peaks in grid order), at most ``max_peaks``; each refined by a parabola through the peak sample
    and its neighbours. Endpoints count as maxima when they exceed their one neighbour, so a
    target outside the grid is reported at the edge of the field of view.
    """
    p = np.asarray(spectrum, dtype=np.float64)
    theta = np.asarray(angles_rad, dtype=np.float64)
    if p.ndim != 1 or p.shape != theta.shape or p.size < 2:
        raise InputError(f"spectrum {p.shape} and angles {theta.shape} must be equal 1-D arrays")
    padded = np.r_[-np.inf, p, -np.inf]
    is_max = (p > padded[:-2]) & (p >= padded[2:])
    floor = p.max() * 10 ** (-rel_threshold_db / 10)
    idx = np.flatnonzero(is_max & (p >= floor))
    idx = idx[np.argsort(-p[idx], kind="stable")][:max_peaks]  # equal peaks: lower angle first
    out = []
    step = theta[1] - theta[0]
    for i in idx:
        if 0 < i < p.size - 1:
            out.append(theta[i] + step * parabolic_offset(p[i - 1], p[i], p[i + 1]))
        else:
            out.append(theta[i])
    return np.array(out), p[idx]


def spectra_peaks(spectra, angles_rad, *, max_peaks: int = 3, rel_threshold_db: float = 6.0):
    """`spectrum_peaks` of K spectra at once: [K, A] -> azimuths [K, max_peaks] (NaN-padded).

    The same rule per row (local maxima within ``rel_threshold_db`` of the row's maximum,
    strongest first, parabolic refinement), vectorised over rows for the per-frame path.
    """
    p = np.ascontiguousarray(spectra, dtype=np.float64)  # row-wise work below
    theta = np.asarray(angles_rad, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != theta.size or theta.size < 2:
        raise InputError(f"spectra [K, {theta.size}] expected, got {p.shape}")
    k, a = p.shape
    out = np.full((k, max_peaks), np.nan)
    if k == 0:
        return out
    floor = p.max(axis=1, keepdims=True) * 10 ** (-rel_threshold_db / 10)
    inner = (p[:, 1:-1] > p[:, :-2]) & (p[:, 1:-1] >= p[:, 2:])
    is_max = np.empty(p.shape, dtype=bool)
    is_max[:, 1:-1] = inner
    is_max[:, 0] = p[:, 0] >= p[:, 1]  # an endpoint against its one neighbour, as in
    is_max[:, -1] = p[:, -1] > p[:, -2]  # `spectrum_peaks` (-inf beyond the grid)
    rows, cols = np.divmod(np.flatnonzero(is_max & (p >= floor)), a)  # few candidates
    values = p[rows, cols]
    order = np.lexsort((-values, rows))  # by row, strongest first, stable among equals
    rows, cols = rows[order], cols[order]
    first = np.searchsorted(rows, rows)  # index of each row's first candidate
    rank = np.arange(rows.size) - first
    keep = rank < max_peaks
    rows, cols, rank = rows[keep], cols[keep], rank[keep]
    interior = (cols > 0) & (cols < a - 1)
    left = p[rows, np.maximum(cols - 1, 0)]
    centre = p[rows, cols]
    right = p[rows, np.minimum(cols + 1, a - 1)]
    denom = left - 2.0 * centre + right
    interior &= denom < 0
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.where(interior, np.clip(0.5 * (left - right) / denom, -0.5, 0.5), 0.0)
    out[rows, rank] = theta[cols] + (theta[1] - theta[0]) * offset
    return out


def parabolic_offset(left: float, centre: float, right: float) -> float:
    """Offset in samples, in [-0.5, 0.5], of the vertex of the parabola through three samples."""
    denom = left - 2.0 * centre + right
    if denom >= 0:  # not a strict maximum: no refinement
        return 0.0
    return float(np.clip(0.5 * (left - right) / denom, -0.5, 0.5))


BEAMFORMERS = {"bartlett": doa_bartlett, "capon": doa_capon}
