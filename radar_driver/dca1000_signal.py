"""The DCA1000's raw ADC samples to a `RadarFrame`: the signal processing of the DCA1000
sources (`radar_driver.dca1000`, live over UDP; `radar_driver.dca1000_file`, a recording),
apart from their protocol.

The LVDS sample orders of the xWR parts (2-lane IIQQ interleave, 4-lane one lane per RX;
TI's "mmWave Sensor Raw Data Capture Using the DCA1000 Board" app note), their inverse for
tests and benchmarks, the range FFT of each chirp and antenna, the static-clutter filter, and
the checks of a capture's layout.
"""

from __future__ import annotations

import math

import numpy as np

from avoid.errors import InputError
from avoid.frames import RadarConfig, RadarFrame
from radar_driver.sim.signal import range_fft
from radar_driver.source import SourceError

# device -> LVDS lanes; 2-lane parts interleave IIQQ, 4-lane parts one lane per RX
DEVICES = {"xwr16xx": 2, "xwr18xx": 2, "xwr68xx": 2, "xwr14xx": 4}


# -- sample orders ----------------------------------------------------------------------------
def lvds_lanes(device: str) -> int:
    try:
        return DEVICES[device]
    except KeyError:
        raise InputError(
            f"unknown DCA1000 device {device!r}; known: {', '.join(DEVICES)}"
        ) from None


def frame_bytes(
    n_samples: int, n_chirps: int, n_rx: int, n_tx: int = 1, complex_: bool = True
) -> int:
    """Bytes of one raw frame: samples x chirp loops x TX x RX x (2 if IQ) x 2 B."""
    return n_samples * n_chirps * n_tx * n_rx * (2 if complex_ else 1) * 2


def deinterleave(
    words,
    device: str = "xwr16xx",
    complex: bool = True,
    iq_swap: bool = False,
    n_samples: int = 256,
    n_chirps: int = 128,
    n_rx: int = 4,
    n_tx: int = 1,
) -> np.ndarray:
    """ADC words of one frame -> complex64 [chirp loops, virtual antennas, samples].

    Parameters
    ----------
    words : array_like, int16[n]
        One frame in wire order, ``n = frame_bytes(...) / 2``.
    device : {"xwr16xx", "xwr18xx", "xwr68xx", "xwr14xx"}
        2-lane parts stream chirp by chirp, RX by RX, samples in pairs "IIQQ":
        ``I0 I1 Q0 Q1 I2 I3 Q2 Q3 ...``, sample 0 = w0 + j w2, sample 1 = w1 + j w3
        (reference section 4: OpenRadar ``DCA1000.organize``, TI readDCA1000 "2I is followed
        by 2Q"). 4-lane parts (xWR14xx) stream chirp by chirp, sample by sample,
        ``I_rx0 .. I_rx{R-1} Q_rx0 .. Q_rx{R-1}`` (TI readDCA1000 for 4 lanes: rows 1-4 in
        phase, rows 5-8 quadrature).
    complex : bool
        IQ capture; False = real-only, one word per sample and lane (imaginary part 0).
    iq_swap : bool
        Q before I (``adcbufCfg`` SampleSwap = 1, MSB_LSB_IQ): sample 0 = w2 + j w0 on 2-lane
        parts, the Q block first on 4-lane parts (reference section 4, xwr ``RadarFrame``).
    n_samples, n_chirps, n_rx, n_tx : int
        Samples per chirp, chirp loops per frame, RX and TX antennas. With TDM-MIMO the chirps
        are interleaved by TX (loop q, TX t is chirp ``q * n_tx + t``) and virtual element
        ``v = t * n_rx + rx``.

    Returns
    -------
    ndarray, complex64[n_chirps, n_tx * n_rx, n_samples]

    Examples
    --------
    >>> deinterleave([1, 2, 10, 20], n_samples=2, n_chirps=1, n_rx=1).tolist()
    [[[(1+10j), (2+20j)]]]
    """
    lanes = lvds_lanes(device)
    w = np.asarray(words)
    n_slots = n_chirps * n_tx
    per = 2 if complex else 1
    expected = n_samples * n_slots * n_rx * per
    if w.ndim != 1 or w.size != expected:
        raise InputError(
            f"a frame of {n_samples} samples x {n_chirps} chirps x {n_tx} TX x "
            f"{n_rx} RX {'IQ' if complex else 'real'} is {expected} words, "
            f"got shape {w.shape}"
        )
    if lanes == 2 and complex and (n_samples * n_rx) % 2:
        raise InputError("2-lane IIQQ needs an even number of samples per chirp and RX")
    out = np.empty((n_slots, n_rx, n_samples), dtype=np.complex64)
    if lanes == 2:
        if complex:
            quad = w.reshape(n_slots, n_rx, n_samples // 2, 2, 2)  # [.., pair, I/Q, lane]
            a, b = (
                (quad[:, :, :, 1, :], quad[:, :, :, 0, :])
                if iq_swap
                else (quad[:, :, :, 0, :], quad[:, :, :, 1, :])
            )
            o = out.reshape(n_slots, n_rx, n_samples // 2, 2)
            o.real = a
            o.imag = b
        else:
            out.real = w.reshape(n_slots, n_rx, n_samples)
            out.imag = 0
    else:
        if complex:
            x = w.reshape(n_slots, n_samples, 2, n_rx)
            i_part, q_part = (
                (x[:, :, 1, :], x[:, :, 0, :]) if iq_swap else (x[:, :, 0, :], x[:, :, 1, :])
            )
            out.real = i_part.transpose(0, 2, 1)
            out.imag = q_part.transpose(0, 2, 1)
        else:
            out.real = w.reshape(n_slots, n_samples, n_rx).transpose(0, 2, 1)
            out.imag = 0
    return out.reshape(n_chirps, n_tx * n_rx, n_samples)


def interleave(
    adc,
    device: str = "xwr16xx",
    complex: bool = True,
    iq_swap: bool = False,
    n_tx: int = 1,
    scale: float = 1.0,
) -> np.ndarray:
    """The inverse of `deinterleave`: [chirp loops, V, samples] -> int16 words in wire order.

    Values are multiplied by ``scale``, rounded and clipped to int16 (what an ADC does); for
    real-only capture the real part is sent. For tests and benchmarks.
    """
    lanes = lvds_lanes(device)
    x = np.asarray(adc) * scale
    n_chirps, v, n_samples = x.shape
    if v % n_tx:
        raise InputError(f"{v} virtual antennas is not a multiple of n_tx={n_tx}")
    n_rx = v // n_tx
    x = x.reshape(n_chirps * n_tx, n_rx, n_samples)

    def q16(a):
        return np.clip(np.rint(a), -32768, 32767).astype("<i2")

    re, im = q16(x.real), q16(x.imag)
    if lanes == 2:
        if not complex:
            return re.reshape(-1)
        first, second = (im, re) if iq_swap else (re, im)
        quad = np.stack(
            [first.reshape(*first.shape[:2], -1, 2), second.reshape(*second.shape[:2], -1, 2)],
            axis=3,
        )
        return quad.reshape(-1)
    if not complex:
        return np.ascontiguousarray(re.transpose(0, 2, 1)).reshape(-1)
    first, second = (im, re) if iq_swap else (re, im)
    blocks = np.stack([first.transpose(0, 2, 1), second.transpose(0, 2, 1)], axis=2)
    return blocks.reshape(-1)


# -- DSP --------------------------------------------------------------------------------------
class ClutterFilter:
    """Static-clutter removal: subtract a slow exponential average over frames of the bins.

    Output ``z_k - b_{k-1}``, then ``b_k = b_{k-1} + a (z_k - b_{k-1})`` with
    ``a = 1 - exp(-frame_period_s / tau_s)``, ``z_k`` the zero-Doppler bins [V, L] of frame k
    and ``b_0 = 0`` (the first frame passes unchanged): echoes that
    do not change over many ``tau_s`` (walls, the radar's own leakage) fade, with time constant
    ``tau_s``; things that move or appear stay. It is not the within-frame mean subtraction,
    which would make the zero-Doppler bins exactly zero.
    """

    def __init__(self, tau_s: float, frame_period_s: float):
        if not (tau_s > 0 and frame_period_s > 0):
            raise InputError(
                f"clutter time constant and frame period must be > 0, got {tau_s}, {frame_period_s}"
            )
        self.tau_s = float(tau_s)
        self.alpha = float(-math.expm1(-frame_period_s / tau_s))
        self.background: np.ndarray | None = None

    def __call__(self, bins: np.ndarray) -> np.ndarray:
        if self.background is None or self.background.shape != bins.shape:
            self.background = np.zeros_like(bins)
        out = bins - self.background
        self.background += np.complex64(self.alpha) * out
        return out


def frame_from_adc(
    adc: np.ndarray,
    config: RadarConfig,
    seq: int = 0,
    t_sample_ns: int = 0,
    t_publish_ns: int | None = None,
    clutter: ClutterFilter | None = None,
    complete: bool = True,
) -> RadarFrame:
    """Range FFT of every chirp and virtual antenna, zero-Doppler bins and profile.

    Parameters
    ----------
    adc : ndarray, complex[N_c, V, L]
        From `deinterleave`.
    config : RadarConfig
        Chirp parameters (``radar_id`` and the range axis of the frame).
    seq, t_sample_ns, t_publish_ns : int
        Stamps of the frame (``t_publish_ns`` defaults to ``t_sample_ns``).
    clutter : ClutterFilter, optional
        Static-clutter removal on the zero-Doppler bins (see `ClutterFilter`).
    complete : bool
        False when the frame was assembled with lost packets zero-filled.

    Returns
    -------
    RadarFrame
        ``bins`` complex64[V, L] = mean over chirps of the range FFT (the zero-Doppler column
        of TI's demo, reference section 1.4/4), ``profile`` float32[L] = mean over virtual
        antennas of ``|bins|``. The window and FFT direction are those of
        `radar_driver.sim.signal.range_fft` (periodic Hann, kernel exp(+2j pi k n / L)), so a
        target at range R is at bin ``R / range_resolution_m`` with phase
        ``exp(+j pi v sin theta)`` across the virtual elements. The FFT is linear, so the mean
        over chirps is taken before it (one FFT per antenna instead of one per chirp; same
        result to rounding).
    """
    x = np.asarray(adc)
    if x.ndim != 3 or x.shape[1:] != (config.n_virtual, config.n_samples):
        raise InputError(
            f"adc must be [chirps, {config.n_virtual}, {config.n_samples}], got {x.shape}"
        )
    bins = range_fft(x.mean(axis=0, dtype=np.complex64))
    if clutter is not None:
        bins = clutter(bins)
    bins = np.ascontiguousarray(bins, dtype=np.complex64)
    profile = np.abs(bins).mean(axis=0).astype(np.float32)
    return RadarFrame(
        config.radar_id,
        int(seq),
        int(t_sample_ns),
        int(t_sample_ns if t_publish_ns is None else t_publish_ns),
        profile,
        config,
        bins,
        complete=bool(complete),
    )


def frame_from_words(
    words,
    config: RadarConfig,
    device: str = "xwr16xx",
    complex: bool = True,
    iq_swap: bool = False,
    *,
    seq: int = 0,
    t_sample_ns: int = 0,
    t_publish_ns: int | None = None,
    clutter: ClutterFilter | None = None,
    complete: bool = True,
) -> RadarFrame:
    """One frame of ADC words in wire order -> `RadarFrame`: `deinterleave`, then
    `frame_from_adc`. What every DCA1000 source (UDP, recorded file) does with a frame.

    Parameters
    ----------
    words : array_like, int16[frame_bytes / 2]
        One frame as the DCA1000 sent it.
    config : RadarConfig
        ``n_samples`` (ADC samples per chirp), ``n_chirps`` (loops), ``n_rx``, ``n_tx`` give
        the frame's geometry; ``radar_id`` and the range axis go into the frame.
    device, complex, iq_swap : see `deinterleave`
    seq, t_sample_ns, t_publish_ns, clutter, complete : see `frame_from_adc`

    Examples
    --------
    A beat tone of one bin in 8 samples (negative beat frequency, as `if_signal` makes it)
    peaks at range bin 1:

    >>> cfg = RadarConfig(n_samples=8, n_chirps=1, n_rx=1)
    >>> tone = 100 * np.exp(-2j * np.pi * np.arange(8) / 8)[None, None]
    >>> f = frame_from_words(interleave(tone), cfg, seq=3)
    >>> f.seq, int(np.argmax(f.profile))
    (3, 1)
    """
    adc = deinterleave(
        words, device, complex, iq_swap, config.n_samples, config.n_chirps, config.n_rx, config.n_tx
    )
    return frame_from_adc(
        adc,
        config,
        seq=seq,
        t_sample_ns=t_sample_ns,
        t_publish_ns=t_publish_ns,
        clutter=clutter,
        complete=complete,
    )


def check_layout(
    kind: str, device: str, complex: bool, n_samples: int, n_chirps: int, n_rx: int, n_tx: int
) -> None:
    """`SourceError` (one line, starting with ``kind``) for a frame geometry the DCA1000's lanes
    cannot carry: an unknown device, a count outside 1..65536, more than 4 RX on a 4-lane part,
    or an odd ``samples * rx`` in 2-lane IQ (its samples go in pairs)."""
    if device not in DEVICES:
        raise SourceError(f"{kind}: unknown device {device!r}; known: {', '.join(DEVICES)}")
    for key, value in (("samples", n_samples), ("chirps", n_chirps), ("rx", n_rx), ("tx", n_tx)):
        if not 1 <= value <= 65536:
            raise SourceError(f"{kind}: {key}={value} must be in 1..65536")
    if DEVICES[device] == 4 and n_rx > 4:
        raise SourceError(f"{kind}: {device} has 4 LVDS lanes, rx={n_rx} > 4")
    if DEVICES[device] == 2 and complex and (n_samples * n_rx) % 2:
        raise SourceError(f"{kind}: 2-lane IQ capture needs samples * rx even")


def clutter_filter(kind: str, tau_s: float, frame_period_s: float) -> ClutterFilter | None:
    """The ``clutter_tau_s`` option of a DCA1000 source: a `ClutterFilter`, None for 0 (off),
    `SourceError` for a negative or non-finite value."""
    if not (tau_s >= 0 and math.isfinite(tau_s)):
        raise SourceError(f"{kind}: clutter_tau_s={tau_s} must be >= 0 (0 = off)")
    return ClutterFilter(tau_s, frame_period_s) if tau_s > 0 else None
