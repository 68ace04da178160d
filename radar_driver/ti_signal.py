"""The TI out-of-box demo's TLVs to a `RadarFrame`: the signal processing of the TI sources
(`radar_driver.ti_uart`), apart from the protocol (`radar_driver.ti_format`).

* `profile_scale`, `profile_to_linear`, `profile_from_linear`: the range profile's log2 Q9
  magnitude and the demo's FFT scaling, per device and SDK, to linear and back (TI's mmWave
  Demo Visualizer, ``mmWave.js``).
* `heatmap_to_bins`: the azimuth heatmap (TLV 4) to per-antenna complex range bins, in TI's
  virtual antenna order (`radar_driver.ti_format`, "Antenna order and angle sign").
* `packet_to_frame`: one parsed packet to a `RadarFrame`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from avoid.frames import RadarFrame
from radar_driver.ti_format import (
    TLV_AZIMUTH_STATIC_HEATMAP,
    TLV_RANGE_PROFILE,
    CfgInfo,
    Packet,
    TiFormatError,
    decode_profile,
    device_of,
)

__all__ = [
    "heatmap_to_bins",
    "packet_to_frame",
    "profile_from_linear",
    "profile_scale",
    "profile_to_linear",
]


def _comp1(fft_min: int, fft: int) -> float:
    """Visualizer ``dspFftScalComp1`` (DSP FFT, radix-4 stage count; mmWave.js)."""

    def s(n):
        return (math.ceil(math.log2(n) / math.log2(4) - 1)) ** 2 / n

    return s(fft) / s(fft_min)


def profile_scale(info: CfgInfo, device: str, sdk) -> tuple[float, float]:
    """``(log2lin_scale, fft_comp_lin)`` of the TI Visualizer for TLVs 2/3 (its
    ``app/mmWave.js`` and ``app/input_validations.js``; docs/TI.md).

    linear = fft_comp_lin * 2 ** (raw * log2lin_scale); dB = 20 log10(linear). With Nv =
    (azimuth + elevation TXs) x RXs (Visualizer 3.6 ``app/input_validations.js``; older copy
    for xWR14xx, arghasen10/demo-visualizer ``app/input_validations.js``):

    ========  ===================================================  =========================
    device    log2lin_scale                                         fft_comp_lin (1D x 2D)
    ========  ===================================================  =========================
    xwr14xx   1/512, x 4/3 with one elevation TX ("MMWSDK-439")      32 / L  x  1
    xwr16xx   (1/256) 2**ceil(log2 Nv) / Nv                          comp1(64, L) x 16 / D
    xwr18xx   as 16xx; (1/512) ... below SDK 3.2                     32 / L  x  1
    xwr68xx   as 18xx                                               32 / L x (16 / D from 3.2)
    ========  ===================================================  =========================

    SDK 1.x and 2.x xWR16xx/18xx send the *sum* of the antennas' log2 magnitudes in Q8 (SDK 1.2
    ``mmw_output.h`` doxygen), which TI's Visualizer of those SDKs converts with
    ``log2lin_scale = 1 / (256 Nv)`` (the older Visualizer copy above); the FFT compensation
    is that of the same DSP/HWA chain in SDK 3.x (an assumption: the 2.x Visualizer's value
    is not public here). On public SDK 2.1 xWR16xx captures this puts the profile at
    47-127 dB, the range of SDK 3.x captures (43-120 dB).

    ``sdk`` is an int major version (a bare 3 means the reference SDK 3.5), or a float
    ``major + minor / 10`` such as the header's (`sdk_of_version`) where the minor matters.
    """
    dev = device_of(device)
    sdk_v = float(sdk) if sdk is not None else float(dev.default_sdk)
    if isinstance(sdk, int) and sdk == 3 or sdk is None and sdk_v == 3.0:
        sdk_v = 3.5  # a bare major 3: the reference SDK 3.5
    n_range, n_dopp = info.n_range_bins, info.n_doppler_bins
    if dev.name == "xwr14xx":
        scale = 1.0 / 512 * (4.0 / 3.0 if info.n_tx_elevation == 1 else 1.0)
        return scale, 32.0 / n_range
    nv = info.n_tx_total * info.config.n_rx
    if sdk_v < 3.0:  # SDK 1.x/2.x: the Q8 sum over the antennas
        comp = _comp1(64, n_range) * (16.0 / n_dopp) if dev.name == "xwr16xx" else 32.0 / n_range
        return 1.0 / (256.0 * nv), comp
    q = 512.0 if dev.name in ("xwr18xx", "xwr68xx") and sdk_v < 3.2 else 256.0
    scale = 2.0 ** math.ceil(math.log2(nv)) / nv / q
    if dev.name == "xwr16xx":
        return scale, _comp1(64, n_range) * (16.0 / n_dopp)
    comp2d = 16.0 / n_dopp if dev.name == "xwr68xx" and sdk_v >= 3.2 else 1.0
    return scale, 32.0 / n_range * comp2d


_MAX_EXP2 = 127.0  # 2**127 is the largest power of 2 below float32 max


def profile_to_linear(raw_u16: np.ndarray, info: CfgInfo, device: str, sdk) -> np.ndarray:
    """Linear magnitude float32 of a TLV 2/3 profile, by the Visualizer formula (`profile_scale`).

    Exponents are clipped at 127 so that any uint16 gives a finite float32 (real profiles are
    far below: log2 magnitudes of a 16-bit ADC chain are < 40).
    """
    scale, comp = profile_scale(info, device, sdk)
    e = np.minimum(np.asarray(raw_u16, np.float32) * np.float32(scale), np.float32(_MAX_EXP2))
    out = np.exp2(e)
    out *= np.float32(comp)
    return out


def profile_from_linear(linear: np.ndarray, info: CfgInfo, device: str, sdk) -> np.ndarray:
    """Inverse of `profile_to_linear`: uint16 raw values (rounded, clipped to 0..65535)."""
    scale, comp = profile_scale(info, device, sdk)
    lin = np.maximum(np.asarray(linear, np.float64) / comp, np.finfo(np.float64).tiny)
    return np.clip(np.rint(np.log2(lin) / scale), 0, 65535).astype(np.uint16)


def heatmap_to_bins(payload: bytes, n_range_bins: int, n_virtual: int) -> np.ndarray:
    """TLV 4 -> complex64 ``bins[V, L]`` in our antenna order and sign (module docstring).

    The payload is ``n_range_bins x n_virtual`` ``{int16 imag; int16 real}``, antenna fastest
    (SDK 3.5 ``common/sys_types.h``); ``bins[v, r] = real + 1j imag``, v = TI's
    virtual index ``tx * n_rx + rx``.

    Examples
    --------
    >>> import struct
    >>> heatmap_to_bins(struct.pack("<4h", 1, 2, -3, 4), 1, 2)[:, 0].tolist()
    [(2+1j), (4-3j)]
    """
    if len(payload) != 4 * n_range_bins * n_virtual:
        raise TiFormatError(
            f"azimuth heatmap: {len(payload)} B, expected "
            f"{4 * n_range_bins * n_virtual} ({n_range_bins} x {n_virtual})"
        )
    iq = np.frombuffer(payload, "<i2").reshape(n_range_bins, n_virtual, 2)
    out = np.empty((n_virtual, n_range_bins), np.complex64)
    out.real = iq[:, :, 1].T
    out.imag = iq[:, :, 0].T
    return out


def packet_to_frame(
    packet: Packet,
    info: CfgInfo,
    device: str,
    sdk,
    *,
    radar_id: str,
    t_sample_ns: int,
    t_publish_ns: int,
) -> RadarFrame | None:
    """A `RadarFrame` from a packet: profile from TLV 2, bins from TLV 4 when present.

    ``seq`` is the packet's frameNumber; ``config`` is ``info.config`` with ``radar_id``.
    Returns None when the packet has no range profile.

    Raises
    ------
    TiFormatError
        TLV 2 or 4 has a size that does not match ``info`` (a cfg/stream mismatch).
    """
    prof = packet.tlvs.get(TLV_RANGE_PROFILE)
    if prof is None:
        return None
    linear = profile_to_linear(decode_profile(prof, info.n_range_bins), info, device, sdk)
    heat = packet.tlvs.get(TLV_AZIMUTH_STATIC_HEATMAP)
    bins = (
        None if heat is None else heatmap_to_bins(heat, info.n_range_bins, info.n_virtual_azimuth)
    )
    config = (
        info.config if info.config.radar_id == radar_id else replace(info.config, radar_id=radar_id)
    )
    return RadarFrame(
        radar_id,
        int(packet.frame_number),
        int(t_sample_ns),
        int(t_publish_ns),
        linear,
        config,
        bins,
    )
