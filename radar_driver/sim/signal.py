"""FMCW signal model of Safa et al. 2021, eqs. (1)-(2), and the range processing after it.

Conventions
-----------
- Chirp time: chirp loop q = 0..N_c-1 holds one chirp per TX (TDM-MIMO), TX t starts at slow
  time ``(q * n_tx + t) * chirp_period_s``. With ``n_tx = 1`` this is the paper's chirp q.
- Virtual element v = t * n_rx + r sits at ``v * lambda / 2`` along the radar's +y (right)
  axis: RX r at ``r * lambda / 2`` and TX t at ``t * n_rx * lambda / 2``.
- IF sample n of chirp (q, t) at RX r, for paths i with round-trip delay tau_i = length_i / c
  (eq. 2 with the array and Doppler terms written out)::

      r[q, v, n] = sum_i xi_i exp(j (-2 pi alpha tau_i n T_f - 2 pi f_c tau_i(q, t)
                                    + pi alpha tau_i^2
                                    + pi t n_rx sin(theta_dep_i) + pi r sin(theta_arr_i)))

  with ``tau_i(q, t) = tau_i + rate_i (q n_tx + t) T_c / c`` (Doppler from the range rate
  ``rate_i = d length_i / dt``); the fast-time delay is frozen over the frame (range
  migration over a 10 ms frame is below a bin indoors, as the paper's section III-A says).
  For a direct path theta_dep = theta_arr = theta and the array term is
  ``exp(+1j pi v sin(theta))``: azimuth positive to the right, as the beamformer expects.
- Range FFT: a periodic Hann window over the L samples, then the DFT with kernel
  ``exp(+2j pi k n / L)`` (``L * numpy.fft.ifft``). Eq. (2)'s beat frequency is negative,
  ``-alpha tau``, so this direction puts a path of one-way range R at bin
  ``k = R / range_resolution_m``, bins increasing with range. The bin's phase is the constant
  phase of eq. (2) plus the array and Doppler terms.

SNR
---
``snr_db`` is the SNR after the range FFT, per chirp and per virtual antenna, of a reference
echo of amplitude xi = 1 at the centre of a bin: a 1 m^2 scatterer at 1 m, on boresight, with
no reflection loss. It sets the noise std of the complex Gaussian ADC noise,
``E|n|^2 = sum(w)^2 / (sum(w^2) 10^(snr_db / 10))`` (see :func:`noise_std_for_snr`). A
scatterer of RCS sigma at range R then has ``snr_db + 10 log10(sigma) - 40 log10(R)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from avoid.errors import InputError
from avoid.frames import SPEED_OF_LIGHT_M_S, RadarConfig

__all__ = [
    "PROFILE_MODES",
    "Paths",
    "hann",
    "noise_std_for_snr",
    "if_signal",
    "range_fft",
    "range_cube",
    "frame_outputs",
    "expected_profile_snr_db",
]

PROFILE_MODES = ("noncoherent", "zero-doppler", "single")


@dataclass(frozen=True)
class Paths:
    """Propagation paths seen by one radar during one frame (all float[P] unless noted).

    Attributes
    ----------
    length_m : round-trip length at the start of the frame [m].
    amplitude : complex or real echo amplitude xi of eq. (2) (antenna gains, spreading,
        reflection losses included) [-].
    range_rate_m_s : d length / dt, positive receding [m/s].
    departure_az_rad, arrival_az_rad : azimuth at the radar (radar frame, 0 = boresight,
        positive to the right) of the outbound and return legs [rad].
    """

    length_m: np.ndarray
    amplitude: np.ndarray
    range_rate_m_s: np.ndarray
    departure_az_rad: np.ndarray
    arrival_az_rad: np.ndarray

    def __post_init__(self) -> None:
        n = np.shape(self.length_m)
        for name in ("amplitude", "range_rate_m_s", "departure_az_rad", "arrival_az_rad"):
            if np.shape(getattr(self, name)) != n:
                raise InputError(
                    f"Paths.{name} has shape {np.shape(getattr(self, name))}, expected {n}"
                )

    def __len__(self) -> int:
        return int(np.shape(self.length_m)[0])

    @classmethod
    def direct(cls, range_m, azimuth_rad=0.0, amplitude=1.0, radial_velocity_m_s=0.0):
        """Direct (monostatic) paths of targets at one-way ``range_m`` [m] and azimuth [rad]."""
        r = np.atleast_1d(np.asarray(range_m, dtype=float))
        b = np.broadcast_arrays(
            r,
            np.asarray(azimuth_rad, dtype=float),
            np.asarray(amplitude),
            np.asarray(radial_velocity_m_s, float),
        )
        r, az, amp, v = (np.array(x) for x in b)
        return cls(2.0 * r, amp.astype(complex), 2.0 * v, az, az)


def hann(n_samples: int) -> np.ndarray:
    """Periodic Hann window, ``0.5 - 0.5 cos(2 pi n / L)``, float64[L]."""
    n = np.arange(n_samples)
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * n / n_samples)


@lru_cache(maxsize=8)
def _hann32(n_samples: int) -> np.ndarray:
    w = hann(n_samples).astype(np.float32)
    w.setflags(write=False)
    return w


def hann_response(offset_bins: np.ndarray, n_samples: int) -> np.ndarray:
    """``|sum_n w[n] exp(-2j pi offset n / L)|`` of the periodic Hann window `hann`, in
    closed form: the windowed DFT of a unit tone ``offset_bins`` off a bin centre.

    With ``w = 1/2 - 1/4 e^{+j 2 pi n/L} - 1/4 e^{-j 2 pi n/L}`` the sum is three Dirichlet
    kernels ``S(x) = sin(pi x) / sin(pi x / L)`` (``S(0) = L``) sharing one phase:
    ``|S(d)/2 + e^{-j pi/L} S(d - 1)/4 + e^{+j pi/L} S(d + 1)/4|``, exact for |d| < L - 1
    (a P x L sum of exponentials before: 5 ms a frame of the simulator's 22).

    >>> float(hann_response(np.array([0.0]), 256)[0])  # sum(w) = L / 2
    128.0
    """
    d = np.asarray(offset_bins, dtype=float)
    L = int(n_samples)

    def dirichlet(x):
        small = np.abs(x) < 1e-12
        safe = np.where(small, 1.0, x)
        return np.where(small, float(L), np.sin(np.pi * safe) / np.sin(np.pi * safe / L))

    rot = np.exp(1j * np.pi / L)
    return np.abs(0.5 * dirichlet(d) + 0.25 * (dirichlet(d - 1.0) / rot + dirichlet(d + 1.0) * rot))


def noise_std_for_snr(config: RadarConfig, snr_db: float) -> float:
    """Std of the complex ADC noise, sqrt(E|n|^2), for the reference SNR ``snr_db``.

    ``snr_db`` is the post-range-FFT SNR per chirp and virtual antenna of a unit-amplitude
    echo at a bin centre (a 1 m^2 scatterer at 1 m): ``|sum w|^2 / (E|n|^2 sum w^2)``.
    """
    w = hann(config.n_samples)
    return float(np.sqrt(w.sum() ** 2 / ((w**2).sum() * 10.0 ** (snr_db / 10.0))))


def _check_paths(paths: Paths) -> None:
    if not isinstance(paths, Paths):
        raise InputError(f"expected Paths, got {type(paths).__name__}")
    for name in ("length_m", "range_rate_m_s", "departure_az_rad", "arrival_az_rad"):
        if not np.all(np.isfinite(getattr(paths, name))):
            raise InputError(f"Paths.{name} has non-finite values")
    if np.any(np.asarray(paths.length_m) < 0):
        raise InputError("Paths.length_m must be >= 0")


def _slow_phasors(config: RadarConfig, paths: Paths) -> np.ndarray:
    """Complex [N_c, n_tx, n_rx, P]: amplitude, constant, Doppler and array terms of eq. (2)."""
    c = SPEED_OF_LIGHT_M_S
    tau = np.asarray(paths.length_m, dtype=float) / c
    base = np.asarray(paths.amplitude, dtype=complex) * np.exp(
        1j * (-2.0 * np.pi * config.carrier_hz * tau + np.pi * config.slope_hz_per_s * tau**2)
    )
    # phase per chirp slot [cycles]; slot q * n_tx + t is when chirp loop q of TX t is sent
    cycles = -config.carrier_hz * np.asarray(paths.range_rate_m_s) / c * config.chirp_period_s
    doppler = _phasor_powers(cycles, config.n_chirps * config.n_tx, time_major=True)
    doppler = doppler.reshape(config.n_chirps, config.n_tx, -1)  # [Nc, ntx, P]
    tx = np.exp(
        1j
        * np.pi
        * config.n_rx
        * np.arange(config.n_tx)[:, None]
        * np.sin(paths.departure_az_rad)[None, :]
    )  # [ntx, P]
    rx = np.exp(
        1j * np.pi * np.arange(config.n_rx)[:, None] * np.sin(paths.arrival_az_rad)[None, :]
    )  # [nrx, P]
    per_tx = (doppler * (tx * base)[None]).astype(np.complex64)
    return per_tx[:, :, None, :] * rx.astype(np.complex64)[None, None]


def _fast_time(config: RadarConfig, paths: Paths) -> np.ndarray:
    """Complex [P, L]: the beat tone exp(-2j pi alpha tau n T_f) of every path."""
    tau = np.asarray(paths.length_m, dtype=float) / SPEED_OF_LIGHT_M_S
    f = config.slope_hz_per_s * tau * config.sample_period_s  # cycles per sample
    return _phasor_powers(-f, config.n_samples)


def _phasor_powers(cycles: np.ndarray, n: int, time_major: bool = False) -> np.ndarray:
    """``exp(2j pi cycles[:, None] * arange(n))``, complex128 [P, n], from two small tables.

    With m = hi * B + lo (B = ceil(sqrt(n))) the phasor is exp(2j pi c hi B) exp(2j pi c lo):
    2 sqrt(n) complex exponentials and n products per path instead of n exponentials.
    ``time_major`` returns the transpose, [n, P], without a copy.
    """
    cycles = np.asarray(cycles, dtype=np.float64)
    block = max(1, int(np.ceil(np.sqrt(n))))
    n_hi = -(-n // block)
    lo = np.exp(2j * np.pi * np.arange(block)[:, None] * cycles[None, :])  # [B, P]
    hi = np.exp(2j * np.pi * (block * np.arange(n_hi))[:, None] * cycles[None, :])  # [H, P]
    if time_major:
        return (hi[:, None, :] * lo[None, :, :]).reshape(-1, len(cycles))[:n]
    return (hi.T[:, :, None] * lo.T[:, None, :]).reshape(len(cycles), -1)[:, :n]


def if_signal(
    config: RadarConfig,
    paths: Paths,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Sampled IF signal r_qm[n] of eq. (2) for every chirp loop, virtual antenna and sample.

    Parameters
    ----------
    config : RadarConfig
    paths : Paths
    noise_std : float, optional
        Std of the complex Gaussian ADC noise (E|n|^2 = noise_std^2); 0 = noiseless.
    rng : numpy.random.Generator, optional
        Noise source (required when ``noise_std > 0``).

    Returns
    -------
    ndarray, complex64[N_c, V, L]
        ``V = n_rx * n_tx``, virtual element v = tx * n_rx + rx.
    """
    _check_paths(paths)
    slow = _slow_phasors(config, paths).reshape(config.n_chirps * config.n_virtual, -1)
    adc = (slow @ _fast_time(config, paths)).astype(np.complex64)
    if noise_std > 0:
        adc += _noise(config, noise_std, rng, adc.shape[0])
    return adc.reshape(config.n_chirps, config.n_virtual, config.n_samples)


def _noise(config: RadarConfig, noise_std: float, rng, rows: int) -> np.ndarray:
    if rng is None:
        raise InputError("noise_std > 0 needs an rng (numpy.random.Generator)")
    # Box-Muller: a complex Gaussian is r e^{j theta} with r Rayleigh and theta uniform, drawn
    # from two float32 uniforms (about 2x faster than numpy's ziggurat here). float32 uniforms
    # cut the Rayleigh tail at sqrt(2 ln 2^24) = 5.8 sigma, a probability of 6e-8 per sample.
    u = rng.random((2, rows, config.n_samples), dtype=np.float32)
    r = np.sqrt(np.float32(-(noise_std**2)) * np.log1p(-u[0]))  # E r^2 = noise_std^2
    theta = np.float32(2.0 * np.pi) * u[1]
    out = np.empty((rows, config.n_samples), dtype=np.complex64)
    out.real = r * np.cos(theta)
    out.imag = r * np.sin(theta)
    return out


def range_fft(adc: np.ndarray) -> np.ndarray:
    """Hann window over the samples, then the range DFT with kernel exp(+2j pi k n / L).

    Parameters
    ----------
    adc : ndarray, complex[..., L]
        IF samples of eq. (2) (negative beat frequency).

    Returns
    -------
    ndarray, complex64[..., L]
        Bin k holds one-way range ``k * RadarConfig.range_resolution_m``.
    """
    adc = np.asarray(adc)
    n = adc.shape[-1]
    x = (adc * _hann32(n)).astype(np.complex64, copy=False)
    out = np.fft.ifft(x, axis=-1)  # single precision for complex64 input
    out *= np.float32(n)
    return out.astype(np.complex64, copy=False)


def range_cube(
    config: RadarConfig,
    paths: Paths,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Range-FFT cube of eq. (2), computed as a matrix product (the fast path).

    Equal to ``range_fft(if_signal(...))`` by linearity: the windowed range DFT of each path's
    beat tone is taken once, ``F = DFT(w * s_p)`` [P, L], and the cube is
    ``[N_c V x P] @ [P x L]``, plus the range DFT of the windowed ADC noise.

    Parameters
    ----------
    config : RadarConfig
    paths : Paths
    noise_std : float, optional
        Std of the complex ADC noise (see :func:`noise_std_for_snr`).
    rng : numpy.random.Generator, optional
        Required when ``noise_std > 0``.

    Returns
    -------
    ndarray, complex64[N_c, V, L]
    """
    _check_paths(paths)
    rows = config.n_chirps * config.n_virtual
    if len(paths):
        slow = _slow_phasors(config, paths).reshape(rows, -1).astype(np.complex64)
        fast = range_fft(_fast_time(config, paths))
        cube = slow @ fast
    else:
        cube = np.zeros((rows, config.n_samples), dtype=np.complex64)
    if noise_std > 0:
        cube += range_fft(_noise(config, noise_std, rng, rows))
    return cube.reshape(config.n_chirps, config.n_virtual, config.n_samples)


def frame_outputs(
    cube: np.ndarray, profile_mode: str = "noncoherent", zero_doppler_removal: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Range profile and single-snapshot virtual-array bins of one frame.

    Parameters
    ----------
    cube : ndarray, complex[N_c, V, L]
        Range-FFT cube (:func:`range_cube`).
    profile_mode : {"noncoherent", "zero-doppler", "single"}
        - ``"noncoherent"`` (default): ``sqrt(mean over chirps and antennas of |X|^2)``;
        - ``"zero-doppler"``: ``|mean over chirps of X|`` averaged over the antennas, the
          zero-Doppler profile of TI's out-of-box demo (static echoes gain N_c in SNR,
          movers are attenuated);
        - ``"single"``: ``sqrt(mean over antennas of |X|^2)`` of the first chirp loop.
    zero_doppler_removal : bool, optional
        Subtract the mean over chirps per antenna and bin first (removes static clutter for a
        static radar); applied to ``bins`` too. Not allowed with ``"zero-doppler"``.

    Returns
    -------
    profile : ndarray, float32[L]
        Linear magnitude.
    bins : ndarray, complex64[V, L]
        First chirp loop (the first chirp of each TX) per virtual antenna.
    """
    if profile_mode not in PROFILE_MODES:
        raise InputError(f"unknown profile_mode {profile_mode!r}; known: {PROFILE_MODES}")
    x = np.asarray(cube)
    if x.ndim != 3:
        raise InputError(f"cube must be [chirps, antennas, bins], got shape {x.shape}")
    if zero_doppler_removal:
        if profile_mode == "zero-doppler":
            raise InputError("zero_doppler_removal leaves nothing for profile_mode 'zero-doppler'")
        x = x - x.mean(axis=0, keepdims=True)
    if profile_mode == "noncoherent":
        p = np.sqrt(np.mean(x.real**2 + x.imag**2, axis=(0, 1)))
    elif profile_mode == "zero-doppler":
        p = np.mean(np.abs(x.mean(axis=0)), axis=0)
    else:
        p = np.sqrt(np.mean(np.abs(x[0]) ** 2, axis=0))
    return p.astype(np.float32), np.ascontiguousarray(x[0], dtype=np.complex64)


def expected_profile_snr_db(
    config: RadarConfig,
    paths: Paths,
    noise_std: float,
    profile_mode: str = "noncoherent",
    zero_doppler_removal: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Expected SNR of each path, alone, at its nearest range bin of the profile.

    The SNR is the ratio of the path's mean power to the noise's mean power in the squared
    profile statistic at the bin ``round(length_m / 2 / range_resolution_m)``, with the Hann
    scalloping loss of an off-centre echo included:

    - noncoherent: ``|xi F|^2 g / sigma_k^2`` with ``g = 1 - |D|^2`` after zero-Doppler
      removal (D = mean over chirp loops of the Doppler phasor) and ``g = 1`` without;
    - zero-doppler: ``|xi F D|^2 N_c / sigma_k^2`` (coherent gain of the chirp mean);
    - single: ``|xi F|^2 |1 - D|^2 / sigma_k^2`` with removal, ``|xi F|^2 / sigma_k^2``
      without;

    where ``F`` is the windowed DFT of the path's tone at the bin and ``sigma_k^2 =
    noise_std^2 sum(w^2)`` the noise variance per bin (times ``1 - 1/N_c`` after removal).
    Interference between paths is ignored.

    Returns
    -------
    bin_index : ndarray, int[P]
        Nearest bin (may be outside 0..L-1 for paths beyond range).
    snr_db : ndarray, float[P]
        ``-inf`` for paths outside the range axis.
    """
    if profile_mode not in PROFILE_MODES:
        raise InputError(f"unknown profile_mode {profile_mode!r}; known: {PROFILE_MODES}")
    L = config.n_samples
    length = np.asarray(paths.length_m, dtype=float)
    pos = length / 2.0 / config.range_resolution_m
    k = np.rint(pos).astype(np.int64)
    w = hann(L)
    resp = hann_response(pos - k, L)  # |F| at bin k, the tone offset pos - k from its centre
    sig = np.abs(np.asarray(paths.amplitude)) ** 2 * resp**2
    noise = noise_std**2 * np.sum(w**2)
    dphi = (
        -2.0
        * np.pi
        * config.carrier_hz
        * np.asarray(paths.range_rate_m_s)
        / SPEED_OF_LIGHT_M_S
        * config.chirp_period_s
        * config.n_tx
    )
    d = np.mean(np.exp(1j * np.arange(config.n_chirps)[:, None] * dphi[None, :]), axis=0)
    if profile_mode == "zero-doppler":
        sig = sig * np.abs(d) ** 2
        noise = noise / config.n_chirps
    elif zero_doppler_removal:
        sig = sig * (1.0 - np.abs(d) ** 2 if profile_mode == "noncoherent" else np.abs(1 - d) ** 2)
        noise = noise * (1.0 - 1.0 / config.n_chirps)
    with np.errstate(divide="ignore"):
        snr = 10.0 * np.log10(sig / noise) if noise > 0 else np.full(len(k), np.inf)
    snr = np.where((k >= 0) & (k < L), snr, -np.inf)
    return k, snr
