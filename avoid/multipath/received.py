"""The received-signal model of the around-the-corner detectors (Thai et al. 2019, eqs. 1-3).

What a frame ``z`` is
---------------------
``z`` is one **complex range profile**: the unitary DFT (``np.fft.fft(x, norm="ortho")``, no
window) of the N complex (IQ) fast-time samples ``x`` of one FMCW chirp, after zero-Doppler
(fixed-echo) rejection over several chirps or frames (:func:`zero_doppler_reject`). Bin ``i``
is range ``i * bin_width_m`` with ``bin_width_m = c / (2 B)``, as
:meth:`avoid.frames.RadarConfig.range_axis_m`. For an FMCW radar the range FFT *is* the range
matched filter of eq. 2, sampled at the bandwidth (section II, "the sampling frequency is set at
the signal bandwidth"), and since the DFT is unitary both the noise and the MPF statistic
(a norm, eq. 6) are the same in fast time and in range: working on profiles costs nothing.

How a delay maps to a column of R(x, y)
---------------------------------------
A path of round-trip length ``L`` (delay ``tau = L / c``) gives the dechirped beat tone
``exp(j 2 pi slope tau t_n)``, ``t_n = n T_s``, i.e. ``exp(j 2 pi b n / N)`` with the
*fractional* range bin ``b = B tau = L / (2 bin_width_m)``. Its column of eq. 3 is the unitary
DFT of the unit-norm tone ``exp(j 2 pi b n / N) / sqrt(N)``, the Dirichlet kernel

``r_b[i] = (1 / N) sum_n exp(j 2 pi (b - i) n / N)
         = exp(j pi (b - i) (N - 1) / N) sin(pi (b - i)) / (N sin(pi (b - i) / N))``,

so every column has unit norm (``||r|| = 1`` as in section IV-A), a path on a bin centre is a
unit vector, and a path between bins leaks into its neighbours (scalloping), which the MPF
recovers and the SLC (one bin per path) does not. The kernel is periodic, exactly as complex
sampling aliases beat frequencies; paths with ``b > N - 1`` lie beyond the last bin and are
dropped by the detectors (:func:`avoid.multipath.detect.resolve_paths`). The unknown complex
amplitude ``alpha_k`` of eq. 3 absorbs the carrier phase ``exp(-j 2 pi f_c tau)``, the target's
reflectivity and the propagation losses.

Noise and SNR conventions
-------------------------
``n`` is circular complex white Gaussian with ``E|n_i|^2 = sigma^2`` (``noise_var``), real and
imaginary parts of variance ``sigma^2 / 2`` each, so ``|n_i|^2 / (sigma^2 / 2) ~ chi2(2)``.
The paper's eqs. 8-9 write ``sigma^2`` for the variance *per real component* (their threshold
``2 sigma^2 gamma^-1(...)``); eqs. 16-19 (with ``sigma_n^2 = 1`` and ``sqrt(2 sum|alpha|^2)``)
use ours. The SNR of a frame is eq. 21, ``||R alpha||^2 / sigma^2``; with unit-norm columns the
SNR of path k alone is ``|alpha_k|^2 / sigma^2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avoid.errors import InputError
from avoid.frames import SPEED_OF_LIGHT_M_S, RadarConfig

__all__ = [
    "RangeModel",
    "range_profile",
    "zero_doppler_reject",
    "zero_doppler_noise_factor",
    "estimate_noise_var",
    "complex_noise",
]


@dataclass(frozen=True)
class RangeModel:
    """The range grid of the complex profiles: N bins of ``bin_width_m`` (defaults: the
    paper's N = 300 of Table I and its 800 MHz radar, 0.1875 m per bin, section VI-A)."""

    n_bins: int = 300
    bin_width_m: float = 0.1875
    #: The range FFT's window: ``"none"`` (the model above, white noise, exact chi-square
    #: laws) or ``"hann"`` for profiles made with a periodic Hann window, as our simulator and
    #: TI's demos make them. A Hann-windowed tone is ``0.5 r_b - 0.25 r_{b-1} - 0.25 r_{b+1}``
    #: (w = 0.5 - 0.25 e^{+j theta} - 0.25 e^{-j theta}), normalised to unit norm. Its noise
    #: is coloured (bin correlations 1, -2/3, 1/6 at lags 0, 1, 2, :meth:`noise_lags`); the
    #: thresholds of :func:`avoid.multipath.detect.cell_threshold` take that into account
    #: (a generalised chi-square per cell), those of eqs. 8 and 13 alone would not.
    window: str = "none"

    def __post_init__(self) -> None:
        if self.window not in ("none", "hann"):
            raise InputError(f"window must be 'none' or 'hann', got {self.window!r}")
        if (
            isinstance(self.n_bins, bool)
            or not isinstance(self.n_bins, (int, np.integer))
            or self.n_bins < 2
        ):
            raise InputError(f"n_bins must be an integer >= 2, got {self.n_bins!r}")
        if not (np.isfinite(self.bin_width_m) and self.bin_width_m > 0):
            raise InputError(f"bin_width_m must be > 0, got {self.bin_width_m!r}")

    @classmethod
    def from_radar_config(cls, config: RadarConfig, window: str = "none") -> RangeModel:
        """The range grid of a radar: ``n_samples`` bins of ``range_resolution_m``."""
        return cls(int(config.n_samples), float(config.range_resolution_m), window)

    @property
    def max_range_m(self) -> float:
        """Range of the last bin, ``(N - 1) bin_width_m`` [m] (one way)."""
        return (self.n_bins - 1) * self.bin_width_m

    def bin_of_length(self, length_m) -> np.ndarray:
        """Fractional range bin of a round-trip length [m]: ``L / (2 bin_width_m)``."""
        return np.asarray(length_m, dtype=float) / (2.0 * self.bin_width_m)

    def bin_of_delay(self, delay_s) -> np.ndarray:
        """Fractional range bin of a round-trip delay [s]: ``c tau / (2 bin_width_m)``."""
        return self.bin_of_length(np.asarray(delay_s, dtype=float) * SPEED_OF_LIGHT_M_S)

    def columns(self, bins, dtype=np.complex128) -> np.ndarray:
        """The unit-norm columns ``r_b`` of eq. 3 (module docstring) for fractional bins.

        Parameters
        ----------
        bins : array-like, float[...]
            Fractional range bins; nan gives a zero column.
        dtype : complex dtype, optional

        Returns
        -------
        ndarray, complex[..., N]

        Examples
        --------
        >>> m = RangeModel(8, 1.0)
        >>> np.round(np.abs(m.columns(3.0)), 6).tolist()
        [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
        >>> float(np.round(np.linalg.norm(m.columns(2.4)), 12))
        1.0
        """
        b = np.asarray(bins, dtype=float)[..., None]
        val = self._dirichlet(b)
        if self.window == "hann":
            val = 0.5 * val - 0.25 * self._dirichlet(b - 1.0) - 0.25 * self._dirichlet(b + 1.0)
            norm = np.linalg.norm(val, axis=-1, keepdims=True)
            val = val / np.where(norm > 0, norm, 1.0)
        return np.where(np.isfinite(b), val, 0.0).astype(dtype, copy=False)

    def _dirichlet(self, b: np.ndarray) -> np.ndarray:
        n = self.n_bins
        d = b - np.arange(n)
        small = np.abs(d) < 1e-9
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.sin(np.pi * d) / (n * np.sin(np.pi * d / n))
        return np.where(small, 1.0, ratio) * np.exp(1j * np.pi * d * (n - 1) / n)

    def window_taps(self) -> np.ndarray:
        """The fast-time window ``w[n]``, float64[N]: ones, or the periodic Hann window
        ``0.5 - 0.5 cos(2 pi n / N)`` (the simulator's ``radar_driver.sim.signal.hann``)."""
        n = np.arange(self.n_bins)
        if self.window == "hann":
            return 0.5 - 0.5 * np.cos(2.0 * np.pi * n / self.n_bins)
        return np.ones(self.n_bins)

    def noise_lags(self) -> np.ndarray:
        """Correlation of the profile noise between bins ``d`` apart, complex128[N].

        Complex white noise ``n`` in fast time becomes ``z = DFT(w n)`` in range; every
        bin has the same variance ``sigma^2 = E|z_i|^2`` and ``E[z_i conj(z_j)] = sigma^2
        c[(i - j) mod N]`` with ``c[d] = sum_n w[n]^2 exp(-2j pi d n / N) / sum_n w[n]^2``:
        the covariance is the Hermitian circulant (so Toeplitz) matrix :meth:`noise_covariance`,
        normalised to a unit diagonal. The conjugation of ``z = conj(bins)`` and the sign of
        the DFT kernel do not change it (``w`` is real and even).

        Examples
        --------
        >>> np.round(RangeModel(16, 1.0, window="hann").noise_lags()[:4].real, 4).tolist()
        [1.0, -0.6667, 0.1667, 0.0]
        """
        w2 = self.window_taps() ** 2
        return np.fft.fft(w2) / w2.sum()

    def noise_covariance(self) -> np.ndarray:
        """The noise covariance of a profile over ``sigma^2``, complex128[N, N]:
        ``C[i, j] = noise_lags()[(i - j) mod N]`` (identity without a window)."""
        n = np.arange(self.n_bins)
        return self.noise_lags()[(n[:, None] - n[None, :]) % self.n_bins]

    def fast_time(self, bins, dtype=np.complex128) -> np.ndarray:
        """The unit-norm beat tones ``exp(j 2 pi b n / N) / sqrt(N)``, complex[..., N];
        ``range_profile(fast_time(b)) == columns(b)``."""
        b = np.asarray(bins, dtype=float)[..., None]
        tone = np.exp(2j * np.pi * b * np.arange(self.n_bins) / self.n_bins)
        return np.where(np.isfinite(b), tone / np.sqrt(self.n_bins), 0.0).astype(dtype)

    def synthesize(self, bins, amplitudes) -> np.ndarray:
        """Noise-free profile ``R alpha`` (eq. 3): ``sum_k alpha_k r_{b_k}``.

        Parameters
        ----------
        bins : array-like, float[..., K]
            Fractional bins of the paths (nan = no path).
        amplitudes : array-like, complex[..., K]
            Path amplitudes ``alpha_k``; ``bins`` and ``amplitudes`` broadcast together (e.g.
            bins[K] with amplitudes[F, K] gives F frames).

        Returns
        -------
        ndarray, complex128[..., N]
        """
        b, a = np.broadcast_arrays(np.asarray(bins, dtype=float), np.asarray(amplitudes))
        a = np.where(np.isfinite(b), a, 0.0)
        return np.einsum("...kn,...k->...n", self.columns(b), a)


def range_profile(fast_time) -> np.ndarray:
    """Complex range profiles of fast-time IQ samples: unitary DFT over the last axis, no
    window (a window would colour the noise and break the chi-square laws of eqs. 8, 13)."""
    return np.fft.fft(np.asarray(fast_time), axis=-1, norm="ortho")


def zero_doppler_reject(profiles, block: int | None = None) -> np.ndarray:
    """Fixed-echo (zero-Doppler) rejection: subtract the mean over a block of frames.

    Parameters
    ----------
    profiles : array-like, complex[F, N]
        Complex range profiles, slow time (chirps or frames) on axis 0.
    block : int, optional
        Frames per block; each block of ``block`` consecutive frames has its own mean removed
        (the last block may be shorter). Default: one block of all F frames.

    Returns
    -------
    ndarray, complex[F, N]
        The profiles minus their block mean: a static echo (constant over the block) is
        removed exactly, a moving target whose phase turns from frame to frame survives.

    Notes
    -----
    For white noise of variance ``sigma^2`` the output of a frame in a block of K frames has
    variance ``sigma^2 (1 - 1/K)`` (:func:`zero_doppler_noise_factor`), and the K outputs of
    a block sum to zero. The MPF or SLC statistic summed over the K frames of a block is
    therefore ``sigma^2 / 2`` times a chi-square with ``2 M (K - 1)`` degrees of freedom under
    H0: use ``chi2_threshold(M, pfa, sigma^2, n_frames=K - 1)``
    (:func:`avoid.multipath.detect.chi2_threshold`). A block of one frame returns zeros.

    Examples
    --------
    >>> p = np.array([[1 + 1j, 2.0], [1 + 1j, -2.0]])
    >>> zero_doppler_reject(p).tolist()
    [[0j, (2+0j)], [0j, (-2+0j)]]
    """
    z = np.asarray(profiles)
    if z.ndim != 2:
        raise InputError(f"profiles must be [frames, bins], got shape {z.shape}")
    f = z.shape[0]
    if f == 0:
        raise InputError("profiles has no frames")
    k = f if block is None else int(block)
    if k < 1:
        raise InputError(f"block must be >= 1, got {block}")
    out = np.empty(z.shape, dtype=np.result_type(z.dtype, np.complex64))
    for b0 in range(0, f, k):
        seg = z[b0 : b0 + k]
        out[b0 : b0 + k] = seg - seg.mean(axis=0, keepdims=True)
    return out


def zero_doppler_noise_factor(block: int) -> float:
    """Noise variance after :func:`zero_doppler_reject` over a block of ``block`` frames,
    relative to before: ``1 - 1 / block``."""
    if block < 1:
        raise InputError(f"block must be >= 1, got {block}")
    return 1.0 - 1.0 / block


def estimate_noise_var(z) -> float:
    """Robust noise variance ``sigma^2`` of complex profiles: ``median |z|^2 / ln 2``.

    ``|n|^2`` is exponential with mean ``sigma^2`` for circular complex Gaussian noise, so
    its median is ``sigma^2 ln 2``; a few target bins barely move the median.

    With a window the bins are correlated but each one is still circular Gaussian with the
    same variance, so this is the per-bin variance ``sigma^2 = E|z_i|^2``: exactly the
    ``noise_var`` that :func:`avoid.multipath.detect.cell_threshold` expects, whose noise
    weights are those of the covariance normalised to a unit diagonal
    (:meth:`RangeModel.noise_covariance`). Applied to a frame after a block mean was removed
    (:func:`zero_doppler_reject`, or the sliding mean of the service's NLOS node), it measures
    the variance after the rejection, ``(1 - 1/K)`` times the one before
    (:func:`zero_doppler_noise_factor`): the right ``noise_var`` for that frame's statistic.
    """
    a = np.abs(np.asarray(z)) ** 2
    if a.size == 0:
        raise InputError("no samples to estimate the noise variance from")
    return float(np.median(a) / np.log(2.0))


def complex_noise(
    rng: np.random.Generator, shape, noise_var: float = 1.0, dtype=np.complex128
) -> np.ndarray:
    """Circular complex white Gaussian noise with ``E|n|^2 = noise_var``."""
    s = np.sqrt(noise_var / 2.0)
    return (rng.normal(0.0, s, shape) + 1j * rng.normal(0.0, s, shape)).astype(dtype)
