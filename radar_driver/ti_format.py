"""Bytes of the TI mmWave out-of-box (OOB) demo: CLI configuration and UART TLV packets (no I/O).

Every format fact names the public source it comes from: a file of TI's mmWave SDK (SDK 1.2 =
mmwave_sdk_01_02_00_05, SDK 3.5 = mmwave_sdk_03_05_00_04, paths under ``packages/ti/``), TI's
mmWave Demo Visualizer, or pymmw (github.com/m6c7l/pymmw); docs/TI.md says more.

Pieces:

* `DEVICES` / `TiDevice`: header size, platform code, guiMonitor arity, radar-cube memory.
* `make_cfg` (our `RadarConfig` -> CLI lines) and `parse_cfg` (a user's ``.cfg`` -> `CfgInfo`).
* `PacketFramer`: magic-word framing of the data port that resynchronises, counts what it
  drops and never raises; `parse_packet` for one packet.
* Decoders of the TLV payloads (`decode_points`, `decode_stats`, ...).
* `encode_packet`: the inverse direction, for tests and fixtures.

From these numbers to a `RadarFrame` (the profile's scale, the heatmap's antenna order, the
frame): `radar_driver.ti_signal`.

Antenna order and angle sign of the azimuth heatmap (TLV 4)
------------------------------------------------------------
TLV 4 holds, per range bin, one ``cmplx16ImRe_t {int16 imag; int16 real}`` per azimuth virtual
antenna, antenna fastest (SDK 3.5 ``common/sys_types.h``). TI's virtual antenna index
is TX-major, ``v = tx * n_rx + rx`` over the azimuth TXs in chirp order (TX0, then TX2 on
xWR14xx/18xx/68xx, TX0 then TX1 on xWR16xx, both 2 lambda apart, so the virtual array is a
lambda/2 ULA). We keep that index unchanged: ``bins[v, r] = real + 1j * imag`` of antenna v at
range bin r. TI's demo estimates azimuth from the FFT peak k over these antennas as
``Wx = 2 k / N`` and ``x = range * Wx`` with x positive to the right (SDK 1.2
``xwr14xx/mmw/data_path.c``, XYZ estimation; our reading, not checked on hardware): an FFT peak at
+k means a phase ramp ``exp(+j 2 pi k v / N) = exp(+j pi v sin(theta))``, which is exactly the
convention of `avoid.beamform` (positive azimuth to the right, ``exp(+j pi v sin theta)``). So the
map is the identity in order and sign; the only trap is the Imag/Real order: reading the first
int16 as real (as the TI Visualizer and pymmw's ``source/app/plot_range_azimuth_heat_map.py``
do) gives ``j conj(x)``, which mirrors every angle. ``tests/unit/test_ti_format.py`` checks a
+20 degree plane wave through hand-packed bytes and `avoid.beamform`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from avoid.errors import InputError
from avoid.frames import SPEED_OF_LIGHT_M_S, RadarConfig
from radar_driver.source import SourceError

__all__ = [
    "MAGIC",
    "TLV_DETECTED_POINTS",
    "TLV_RANGE_PROFILE",
    "TLV_NOISE_PROFILE",
    "TLV_AZIMUTH_STATIC_HEATMAP",
    "TLV_RANGE_DOPPLER_HEATMAP",
    "TLV_STATS",
    "TLV_SIDE_INFO",
    "TLV_AZIMUTH_ELEVATION_HEATMAP",
    "TLV_TEMPERATURE",
    "TiDevice",
    "DEVICES",
    "TiFormatError",
    "TiConfigError",
    "CfgInfo",
    "make_cfg",
    "parse_cfg",
    "Packet",
    "parse_packet",
    "PacketFramer",
    "Points",
    "Stats",
    "SideInfo",
    "Temperature",
    "decode_points",
    "decode_stats",
    "decode_side_info",
    "decode_temperature",
    "decode_profile",
    "decode_range_doppler",
    "encode_packet",
    "uart_seconds_per_frame",
    "sdk_of_version",
    "CPU_CYCLES_HZ",
]

#: Wire bytes of the magic word ``uint16[4] {0x0102, 0x0304, 0x0506, 0x0708}`` (``magicWord``
#: of ``MmwDemo_output_message_header`` in ``mmw_output.h``).
MAGIC = b"\x02\x01\x04\x03\x06\x05\x08\x07"

# TLV types (SDK 1.2 demo/io_interface/mmw_output.h, SDK 3.5 demo/xwr18xx/mmw/include/mmw_output.h).
TLV_DETECTED_POINTS = 1
TLV_RANGE_PROFILE = 2
TLV_NOISE_PROFILE = 3
TLV_AZIMUTH_STATIC_HEATMAP = 4
TLV_RANGE_DOPPLER_HEATMAP = 5
TLV_STATS = 6
TLV_SIDE_INFO = 7
TLV_AZIMUTH_ELEVATION_HEATMAP = 8
TLV_TEMPERATURE = 9

_SEGMENT_BYTES = 32  # MMWDEMO_OUTPUT_MSG_SEGMENT_LEN (mmw_output.h)
_TL = struct.Struct("<II")
_HEAD = struct.Struct("<7I")  # version .. numTLVs, from byte 8 (MmwDemo_output_message_header)
_MAX_TLVS = 64  # TI sends at most 9 types; more is a corrupted header


class TiFormatError(InputError):
    """Bytes that are not a well-formed OOB demo packet or TLV payload."""


class TiConfigError(SourceError):
    """A configuration the OOB demo cannot run, or a ``.cfg`` that cannot be understood."""


@dataclass(frozen=True)
class TiDevice:
    """One OOB demo family.

    Attributes
    ----------
    name : str
        ``"xwr14xx"``, ``"xwr16xx"``, ``"xwr18xx"`` or ``"xwr68xx"``.
    header_bytes : int
        36 (xWR14xx, SDK 1.x/2.x: no subFrameNumber) or 40 (``MmwDemo_output_message_header``
        in ``mmw_output.h``).
    platform : int
        The header's platform code, e.g. 0xA1443 (its ``platform`` field).
    guimonitor_args : int
        6 (xWR14xx) or 7 (leading subFrameIdx) (SDK 1.2 ``xwr14xx/mmw/mmw_cli.c``, SDK 3.5
        ``xwr18xx/mmw/mss/mmw_cli.c``).
    l3_bytes : int
        L3 memory that holds the radar cube. xWR14xx: ``MMWAVE_L3RAM_SIZE = 0x40000`` =
        262,144 B (SDK 1.2 ``common/mmwave_sdk.mak``). xWR16xx and xWR68xx: 0xC0000 =
        786,432 B, xWR18xx: 0x100000 = 1,048,576 B, from the ``--define=MMWAVE_L3RAM_SIZE=``
        flags of public CCS builds of these demos (SOC_XWR16XX / SOC_XWR68XX / SOC_XWR18XX
        DSS projects; secondary sources). These demos also place other buffers in L3, so the
        check is necessary, not sufficient (assumption).
    sdk_versions : tuple of int
        SDK major versions whose demo we can configure (SDK 3.x dropped xWR14xx: TI's SDK 3.x
        release notes).
    max_tx : int
        TX antennas of the device (length of compRangeBiasAndRxChanPhase is 2 * max_tx * 4).
    azimuth_tx_bits : tuple of int
        TX mask bits of the azimuth TXs in virtual-array order (the SDK's example cfgs, e.g.
        ``xwr14xx/mmw/profiles/profile_2d.cfg``: ``chirpCfg ... 1`` and ``... 4`` on 14xx/18xx;
        TX1 is the elevation TX there).
    band_hz : tuple of float
        RF band (start frequency and start + ramp bandwidth must lie inside).
    """

    name: str
    header_bytes: int
    platform: int
    guimonitor_args: int
    l3_bytes: int
    sdk_versions: tuple[int, ...]
    max_tx: int = 3
    azimuth_tx_bits: tuple[int, ...] = (0, 2)
    band_hz: tuple[float, float] = (76e9, 81e9)

    @property
    def default_sdk(self) -> int:
        return self.sdk_versions[-1]


DEVICES: dict[str, TiDevice] = {
    "xwr14xx": TiDevice("xwr14xx", 36, 0xA1443, 6, 0x40000, (1, 2)),
    "xwr16xx": TiDevice(
        "xwr16xx", 40, 0xA1642, 7, 0xC0000, (2, 3), max_tx=2, azimuth_tx_bits=(0, 1)
    ),
    "xwr18xx": TiDevice("xwr18xx", 40, 0xA1843, 7, 0x100000, (2, 3)),
    "xwr68xx": TiDevice("xwr68xx", 40, 0xA6843, 7, 0xC0000, (3,), band_hz=(60e9, 64e9)),
}


def device_of(device: str) -> TiDevice:
    try:
        return DEVICES[device]
    except (KeyError, TypeError):
        raise TiConfigError(f"unknown TI device {device!r}; known: {', '.join(DEVICES)}") from None


def _sdk(dev: TiDevice, sdk) -> float:
    if sdk is None:
        return float(dev.default_sdk)
    if int(sdk) not in dev.sdk_versions:
        raise TiConfigError(
            f"{dev.name}: SDK {sdk} not supported; use one of "
            f"{', '.join(map(str, dev.sdk_versions))}"
        )
    return float(sdk)


#: The clock of the header's timeCpuCycles: the R4F (MSS) cycle counter at 200 MHz. Public
#: xWR16xx SDK 2.1 captures step by a median 2.0e7 cycles per frame at a frameCfg period of
#: 100 ms, which is 200 MHz; the 32-bit counter wraps every 21.5 s.
CPU_CYCLES_HZ = 200e6

KNOWN_SDK_MAJORS = (1, 2, 3)


def sdk_of_version(version: int) -> float:
    """The mmWave SDK of a packet header's version field (``major << 24 | minor << 16 |
    bugfix << 8 | build``) as ``major + minor / 10``: 0x02010004 is 2.1, 0x03050004 is 3.5.

    Raises
    ------
    TiFormatError
        A major version that is not a known SDK (1.x to 3.x).

    Examples
    --------
    >>> sdk_of_version(0x02010004), sdk_of_version(0x03050004)
    (2.1, 3.5)
    """
    major, minor = (int(version) >> 24) & 0xFF, (int(version) >> 16) & 0xFF
    if major not in KNOWN_SDK_MAJORS:
        raise TiFormatError(
            f"header version 0x{int(version):08X} is not a known mmWave SDK "
            f"(SDK {major}.{minor}; known 1.x to 3.x): give sdk= if the "
            "scaling of a known SDK applies"
        )
    return major + min(minor, 9) / 10.0


def _next_pow2(n: int) -> int:
    return 1 << max(int(n) - 1, 0).bit_length()


def _floor_pow2(n: int) -> int:
    return 1 << (int(n).bit_length() - 1) if n >= 1 else 0


# ------------------------------------------------------------------------------------------
# Configuration
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CfgInfo:
    """What a CLI configuration means for the data port (from `parse_cfg`).

    ``config.n_samples`` is the range-FFT size ``n_range_bins`` (the next power of 2 of the
    ADC samples, SDK 1.2 ``xwr14xx/mmw/data_path.c``), so ``config.range_axis_m()`` has one entry
    per transmitted range bin; the ADC sample count is ``n_adc_samples``. ``config.n_tx`` is the
    number of azimuth TXs and ``config.n_chirps`` the chirp loops per frame. The carrier is
    taken as profileCfg's start frequency.
    """

    config: RadarConfig
    n_adc_samples: int
    n_range_bins: int
    n_doppler_bins: int
    n_virtual_azimuth: int
    n_tx_elevation: int
    tlvs: frozenset[int]
    frame_period_ms: float
    sdk3: bool | None = None  # None: the cfg does not tell (no SDK-3-only command)
    gui_monitor: tuple[int, ...] = ()
    lines: tuple[str, ...] = field(default=(), repr=False)

    @property
    def n_tx_total(self) -> int:
        return self.config.n_tx + self.n_tx_elevation


def _fmt(x: float) -> str:
    """Short decimal for a CLI argument (no exponent, trailing zeros stripped)."""
    s = f"{x:.4f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def uart_seconds_per_frame(n_bytes: int, baud_rate: int = 921600) -> float:
    """Time to send ``n_bytes`` over 8N1 UART (10 bits per byte) [s]."""
    return 10.0 * n_bytes / baud_rate


def _packet_bytes(dev: TiDevice, tlv_sizes: Iterable[int]) -> int:
    n = dev.header_bytes + sum(8 + s for s in tlv_sizes)
    return n + (-n) % _SEGMENT_BYTES


def make_cfg(
    config: RadarConfig,
    device: str,
    *,
    frame_period_ms: float,
    sdk: int | None = None,
    noise_profile: bool = False,
    stats: bool = False,
    baud_rate: int | None = 921600,
) -> list[str]:
    """CLI lines that make the OOB demo send the range profile and the azimuth heatmap.

    Parameters
    ----------
    config : RadarConfig
        ``n_samples`` ADC samples at ``sample_period_s``, ``n_chirps`` loops of ``n_tx``
        azimuth TXs, ``n_rx`` RXs, ``chirp_period_s`` = idle + ramp end per chirp, the start
        frequency ``carrier_hz``.
    device : str
        A key of `DEVICES`.
    frame_period_ms : float
        frameCfg periodicity [ms].
    sdk : int, optional
        SDK major version (default: the newest the device supports: 2 for xWR14xx, else 3).
    noise_profile, stats : bool
        Also enable TLV 3 / TLV 6 (TLV 6 and, on SDK 3, TLV 9).
    baud_rate : int or None
        Data-port rate used to refuse a frame period shorter than the packet's UART time
        (e.g. 4672 B take 50.7 ms at 921600); None skips that check.

    Returns
    -------
    list of str
        ``sensorStop``, ``flushCfg`` ... ``sensorStart``, no comments. Command sets follow the
        SDK 1.2 xWR14xx and SDK 3.5 xWR18xx ``mmw/profiles/profile_2d.cfg``; guiMonitor is
        ``0 1 n 1 0 s`` (6 args) or ``-1 0 1 n 1 0 s`` (7 args). The SDK 2.x xWR16xx/18xx
        variant (8-argument cfarCfg, peakGrouping) is derived, not checked on hardware.

    Raises
    ------
    TiConfigError
        The radar cube ``n_range_bins x n_doppler_bins x n_virtual x 4 B`` does not fit
        ``l3_bytes``, the chirp or frame timing or RF band is impossible, or the
        array is not one the demo can form.

    Examples
    --------
    >>> from avoid.frames import RadarConfig
    >>> lines = make_cfg(RadarConfig(n_chirps=32), "xwr14xx", frame_period_ms=100)
    >>> lines[0], lines[-1], [l for l in lines if l.startswith("guiMonitor")]
    ('sensorStop', 'sensorStart', ['guiMonitor 0 1 0 1 0 0'])
    """
    dev = device_of(device)
    sdk_v = _sdk(dev, sdk)
    n_az_tx = len(dev.azimuth_tx_bits)
    if not (1 <= config.n_tx <= n_az_tx):
        raise TiConfigError(
            f"{dev.name}: n_tx={config.n_tx} azimuth TXs; the demo's linear array has 1..{n_az_tx}"
        )
    if not (1 <= config.n_rx <= 4):
        raise TiConfigError(f"{dev.name}: n_rx={config.n_rx}; the device has 1..4 RXs")
    if config.n_samples < 2 or config.n_chirps < 1:
        raise TiConfigError(
            f"need >= 2 samples and >= 1 chirp, got {config.n_samples} x {config.n_chirps}"
        )
    n_range = _next_pow2(config.n_samples)
    n_doppler = _next_pow2(config.n_chirps)
    n_virtual = config.n_virtual
    cube_bytes = n_range * n_doppler * n_virtual * 4
    if cube_bytes > dev.l3_bytes:
        max_chirps = _floor_pow2(dev.l3_bytes // (n_range * n_virtual * 4))
        hint = (
            f"at {config.n_samples} samples use at most {max_chirps} chirps"
            if max_chirps
            else f"use fewer than {config.n_samples} samples"
        )
        raise TiConfigError(
            f"radar cube {config.n_samples} samples x {config.n_chirps} chirps x {n_virtual} "
            f"antennas = {cube_bytes} B does not fit the {dev.name} demo's {dev.l3_bytes} B: "
            f"{hint} (or capture raw ADC with a DCA1000)"
        )
    # -- chirp timing (profileCfg) -------------------------------------------------------
    sample_rate_ksps = 1e-3 / config.sample_period_s
    slope_mhz_us = config.slope_hz_per_s / 1e12
    adc_start_us = 7.0
    ramp_end_us = (
        math.ceil((adc_start_us + config.n_samples * config.sample_period_s * 1e6 + 1.0) * 100)
        / 100
    )
    chirp_us = config.chirp_period_s * 1e6
    idle_us = round(chirp_us - ramp_end_us, 2)
    if idle_us < 2.0:
        raise TiConfigError(
            f"chirp period {chirp_us:g} us is shorter than the ramp "
            f"({ramp_end_us:g} us for {config.n_samples} samples) + 2 us idle"
        )
    f0, f_stop = config.carrier_hz, config.carrier_hz + config.slope_hz_per_s * ramp_end_us * 1e-6
    lo, hi = dev.band_hz
    if not (lo <= f0 and f_stop <= hi):
        raise TiConfigError(
            f"{dev.name}: chirp {f0 / 1e9:g}-{f_stop / 1e9:.3f} GHz is outside "
            f"the {lo / 1e9:g}-{hi / 1e9:g} GHz band"
        )
    active_ms = config.n_chirps * config.n_tx * chirp_us * 1e-3
    if frame_period_ms <= active_ms:
        raise TiConfigError(
            f"frame period {frame_period_ms:g} ms <= the {active_ms:g} ms of "
            f"chirps ({config.n_chirps} x {config.n_tx} x {chirp_us:g} us)"
        )
    sizes = (
        [n_range * 2, n_range * n_virtual * 4]
        + ([n_range * 2] if noise_profile else [])
        + ([24] if stats else [])
    )
    if baud_rate:
        uart_ms = uart_seconds_per_frame(_packet_bytes(dev, sizes), baud_rate) * 1e3
        if uart_ms >= frame_period_ms:
            raise TiConfigError(
                f"{dev.name}: a {_packet_bytes(dev, sizes)} B packet takes "
                f"{uart_ms:.1f} ms at {baud_rate} baud; use a frame period "
                f"> {uart_ms:.1f} ms (got {frame_period_ms:g} ms)"
            )
    rx_mask = (1 << config.n_rx) - 1
    tx_bits = dev.azimuth_tx_bits[: config.n_tx]
    tx_mask = sum(1 << b for b in tx_bits)
    n_slices = max(1, min(127, config.n_samples // 2 - 1))
    profile = (
        f"profileCfg 0 {_fmt(f0 / 1e9)} {_fmt(idle_us)} {_fmt(adc_start_us)} "
        f"{_fmt(ramp_end_us)} 0 0 {_fmt(slope_mhz_us)} 1 {config.n_samples} "
        f"{int(round(sample_rate_ksps))} 0 0 30"
    )
    chirps = [f"chirpCfg {i} {i} 0 0 0 0 0 {1 << b}" for i, b in enumerate(tx_bits)]
    frame = f"frameCfg 0 {config.n_tx - 1} {config.n_chirps} 0 {_fmt(frame_period_ms)} 1 0"
    comp = "compRangeBiasAndRxChanPhase 0.0" + " 1 0" * (dev.max_tx * 4)
    nz, st = int(noise_profile), int(stats)
    if dev.guimonitor_args == 6:  # xWR14xx, SDK 1.x/2.x: SDK 1.2 profile_2d.cfg
        return [
            "sensorStop",
            "flushCfg",
            "dfeDataOutputMode 1",
            f"channelCfg {rx_mask} {tx_mask} 0",
            "adcCfg 2 1",
            "adcbufCfg 0 1 0 1",
            profile,
            *chirps,
            frame,
            f"guiMonitor 0 1 {nz} 1 0 {st}",
            "cfarCfg 0 2 8 4 3 0 1200",
            f"peakGrouping 1 1 1 1 {config.n_samples - 1}",
            "multiObjBeamForming 1 0.5",
            "calibDcRangeSig 0 -5 8 256",
            "clutterRemoval 0",
            comp,
            "measureRangeBiasAndRxChanPhase 0 1.5 0.2",
            "CQRxSatMonitor 0 3 4 127 0",
            f"CQSigImgMonitor 0 {n_slices} 4",
            "analogMonitor 0 0",
            "sensorStart",
        ]
    head = [
        "sensorStop",
        "flushCfg",
        "dfeDataOutputMode 1",
        f"channelCfg {rx_mask} {tx_mask} 0",
        "adcCfg 2 1",
        "adcbufCfg -1 0 1 1 1",
        profile,
        *chirps,
        frame,
        "lowPower 0 0",
        f"guiMonitor -1 0 1 {nz} 1 0 {st}",
    ]
    tail = [
        comp,
        "measureRangeBiasAndRxChanPhase 0 1.5 0.2",
        "CQRxSatMonitor 0 3 5 121 0",
        f"CQSigImgMonitor 0 {n_slices} 4",
        "analogMonitor 0 0",
    ]
    if sdk_v < 3:  # SDK 2.x xWR16xx/18xx (derived)
        return head + [
            "cfarCfg -1 0 2 8 4 3 0 5120",
            "cfarCfg -1 1 0 8 4 4 1 5120",
            f"peakGrouping -1 1 0 0 1 {config.n_samples - 1}",
            "multiObjBeamForming -1 1 0.5",
            "clutterRemoval -1 0",
            "calibDcRangeSig -1 0 -5 8 256",
            "extendedMaxVelocity -1 0",
            *tail,
            "sensorStart",
        ]
    bin_m = SPEED_OF_LIGHT_M_S / (2 * config.slope_hz_per_s * config.sample_period_s * n_range)
    range_fov_m = math.floor(bin_m * (n_range - 1) * 100) / 100
    v_max = config.wavelength_m / (4 * config.n_tx * config.chirp_period_s)
    v_fov = max(math.floor(v_max * 100) / 100, 0.01)
    return head + [
        "cfarCfg -1 0 2 8 4 3 0 15 1",
        "cfarCfg -1 1 0 4 2 3 1 15 1",
        "multiObjBeamForming -1 1 0.5",
        "clutterRemoval -1 0",
        "calibDcRangeSig -1 0 -5 8 256",
        "extendedMaxVelocity -1 0",
        "lvdsStreamCfg -1 0 0 0",
        *tail,
        "aoaFovCfg -1 -90 90 -90 90",
        f"cfarFovCfg -1 0 0 {_fmt(range_fov_m)}",
        f"cfarFovCfg -1 1 -{_fmt(v_fov)} {_fmt(v_fov)}",
        "sensorStart",
    ]


def _clean_lines(lines: Sequence[str] | str) -> list[str]:
    if isinstance(lines, str):
        lines = lines.splitlines()
    out = []
    for raw in lines:
        text = str(raw).split("%", 1)[0].strip()
        if text:
            out.append(" ".join(text.split()))
    return out


def _nums(cmd: str, args: list[str], n_min: int) -> list[float]:
    if len(args) < n_min:
        raise TiConfigError(f"{cmd}: expected at least {n_min} arguments, got {len(args)}")
    try:
        return [float(a) for a in args]
    except ValueError:
        raise TiConfigError(f"{cmd}: non-numeric argument in {' '.join(args)!r}") from None


def parse_cfg(
    lines: Sequence[str] | str, *, device: str | None = None, radar_id: str = "radar0"
) -> CfgInfo:
    """Read a ``.cfg`` (lines or text): the `RadarConfig` and the TLVs the demo will send.

    ``%`` starts a comment, as in the SDK's ``profiles/*.cfg``; blank lines are skipped. The
    facts come from channelCfg (RX/TX masks), profileCfg (start GHz, idle/ramp-end us, slope
    MHz/us, samples, ksps), the chirpCfgs inside frameCfg's chirp range (TX per chirp), frameCfg
    (loops, period ms) and guiMonitor (6 args: ``detectedObjects logMagRange noiseProfile
    rangeAzimuthHeatMap rangeDopplerHeatMap statsInfo``; 7 args: a leading subFrameIdx;
    ``mmw_cli.c``). ``n_range_bins`` and ``n_doppler_bins`` are the next powers of 2 of the
    samples and loops (SDK 1.2 ``xwr14xx/mmw/data_path.c``). The SDK 3 dialect is recognised by
    a 9-argument cfarCfg or aoaFovCfg/cfarFovCfg; there detectedObjects=1 also sends TLV 7 and
    statsInfo also TLV 9 (SDK 3.5 ``mmw_output.h`` and ``xwr18xx/mmw/mss/mmw_cli.c``).

    Azimuth TXs are TX0 and TX2 (TX1 is the elevation TX) except on xWR16xx, where TX0 and TX1
    both are; with ``device=None`` a cfg using TX masks {1, 2} only is read as xWR16xx.

    Raises
    ------
    TiConfigError
        A required command is missing or malformed, or the frame is not a plain frameCfg.

    Examples
    --------
    >>> info = parse_cfg(["channelCfg 15 5 0", "profileCfg 0 77 7 7 58 0 0 68 1 225 4500 0 0 30",
    ...                   "chirpCfg 0 0 0 0 0 0 0 1", "chirpCfg 1 1 0 0 0 0 0 4 % TX2",
    ...                   "frameCfg 0 1 16 0 100 1 0", "guiMonitor 1 1 1 0 0 1"])
    >>> info.n_range_bins, info.n_doppler_bins, info.n_virtual_azimuth, sorted(info.tlvs)
    (256, 16, 8, [1, 2, 3, 6])
    """
    clean = _clean_lines(lines)
    cmds: dict[str, list[list[str]]] = {}
    for text in clean:
        name, *args = text.split(" ")
        cmds.setdefault(name, []).append(args)
    missing = [
        c
        for c in ("channelCfg", "profileCfg", "chirpCfg", "frameCfg", "guiMonitor")
        if c not in cmds
    ]
    if missing:
        raise TiConfigError(f"cfg lacks {', '.join(missing)}")
    if "advFrameCfg" in cmds or any(a and a[0] == "3" for a in cmds.get("dfeDataOutputMode", [])):
        raise TiConfigError(
            "advanced frame configurations (dfeDataOutputMode 3) are not supported; use frameCfg"
        )
    ch = _nums("channelCfg", cmds["channelCfg"][0], 2)
    rx_mask, tx_en = int(ch[0]), int(ch[1])
    n_rx = bin(rx_mask & 0xF).count("1")
    prof = _nums("profileCfg", cmds["profileCfg"][0], 11)
    fr = _nums("frameCfg", cmds["frameCfg"][0], 5)
    chirp_lo, chirp_hi, n_loops, period_ms = int(fr[0]), int(fr[1]), int(fr[2]), fr[4]
    tx_of_chirp: dict[int, int] = {}
    for args in cmds["chirpCfg"]:
        c = _nums("chirpCfg", args, 8)
        for i in range(int(c[0]), int(c[1]) + 1):
            tx_of_chirp[i] = int(c[7])
    masks = []
    for i in range(chirp_lo, chirp_hi + 1):
        if i not in tx_of_chirp:
            raise TiConfigError(f"frameCfg uses chirp {i}, which no chirpCfg defines")
        masks.append(tx_of_chirp[i])
    bits = sorted({b for m in masks for b in range(3) if m >> b & 1})
    gui = [int(float(a)) for a in cmds["guiMonitor"][0]]
    if device is None:
        if len(gui) == 6:
            device = "xwr14xx"
        elif set(bits) <= {0, 1} and 1 in bits and not (tx_en >> 2 & 1):
            device = "xwr16xx"
    az_bits = DEVICES[device].azimuth_tx_bits if device in DEVICES else (0, 2)
    n_tx_az = sum(1 for b in bits if b in az_bits)
    n_tx_el = len(bits) - n_tx_az
    if n_rx < 1 or n_tx_az < 1:
        raise TiConfigError(f"channelCfg/chirpCfg enable {n_rx} RX and {n_tx_az} azimuth TX")
    if len(gui) not in (6, 7):
        raise TiConfigError(f"guiMonitor: expected 6 or 7 arguments, got {len(gui)}")
    flags = gui[-6:]
    sdk3: bool | None = None
    if (
        any(len(a) >= 9 for a in cmds.get("cfarCfg", []))
        or "aoaFovCfg" in cmds
        or "cfarFovCfg" in cmds
    ):
        sdk3 = True
    elif len(gui) == 6 or any(len(a) in (7, 8) for a in cmds.get("cfarCfg", [])):
        sdk3 = False
    tlvs = set()
    if flags[0]:
        tlvs.add(TLV_DETECTED_POINTS)
        if sdk3 and flags[0] == 1:
            tlvs.add(TLV_SIDE_INFO)
    for flag, tlv in zip(
        flags[1:5],
        (
            TLV_RANGE_PROFILE,
            TLV_NOISE_PROFILE,
            TLV_AZIMUTH_STATIC_HEATMAP,
            TLV_RANGE_DOPPLER_HEATMAP,
        ),
    ):
        if flag:
            tlvs.add(tlv)
    if flags[5]:
        tlvs.add(TLV_STATS)
        if sdk3:
            tlvs.add(TLV_TEMPERATURE)
    n_adc = int(prof[9])
    n_range = _next_pow2(n_adc)
    ksps = prof[10]
    if ksps <= 0 or prof[7] == 0 or n_loops < 1 or n_adc < 1:
        raise TiConfigError(
            "profileCfg/frameCfg: sample rate, slope, samples and loops must be positive"
        )
    config = RadarConfig(
        radar_id=radar_id,
        carrier_hz=prof[1] * 1e9,
        slope_hz_per_s=prof[7] * 1e12,
        sample_period_s=1e-3 / ksps,
        n_samples=n_range,
        n_chirps=n_loops,
        chirp_period_s=(prof[2] + prof[4]) * 1e-6,
        n_rx=n_rx,
        n_tx=n_tx_az,
    )
    return CfgInfo(
        config=config,
        n_adc_samples=n_adc,
        n_range_bins=n_range,
        n_doppler_bins=_next_pow2(n_loops),
        n_virtual_azimuth=n_tx_az * n_rx,
        n_tx_elevation=n_tx_el,
        tlvs=frozenset(tlvs),
        frame_period_ms=period_ms,
        sdk3=sdk3,
        gui_monitor=tuple(gui),
        lines=tuple(clean),
    )


# ------------------------------------------------------------------------------------------
# Packets
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Packet:
    """One data-port packet: the header fields (``MmwDemo_output_message_header``) and raw TLVs.

    ``tlvs`` maps TLV type -> payload bytes (the first of each type; unknown types are kept
    too). ``sub_frame_number`` is None for 36-byte (xWR14xx) headers. ``total_len`` is the
    header's totalPacketLen; ``consumed`` is what the framer took from the stream (smaller
    when the next magic word started inside the padding).
    """

    version: int
    total_len: int
    platform: int
    frame_number: int
    time_cpu_cycles: int
    num_detected_obj: int
    num_tlvs: int
    sub_frame_number: int | None
    tlvs: dict[int, bytes]
    consumed: int = 0

    def tlv(self, tlv_type: int) -> bytes | None:
        return self.tlvs.get(tlv_type)


def _plausible_platform(platform: int) -> bool:
    return 0xA0000 <= platform <= 0xAFFFF


def _walk(buf, header_bytes: int, num_tlvs: int, total: int, limit: int):
    """TLV walk inside ``buf[:limit]``: (end, None) done, (None, None) needs bytes, (None, msg)."""
    off = header_bytes
    for _ in range(num_tlvs):
        if off + 8 > limit:
            if off + 8 > total:
                return None, f"TLV header at {off} beyond {total}"
            return None, None
        _, length = _TL.unpack_from(buf, off)
        end = off + 8 + length
        if end > total:
            return None, f"TLV length {length} at {off} runs past totalPacketLen {total}"
        if end > limit:
            return None, None
        off = end
    if off > limit:
        return None, None
    if total - off > _SEGMENT_BYTES:
        return None, f"{total - off} bytes after the last TLV (padding is < 32)"
    return off, None


def _header(buf, header_bytes: int, max_packet_bytes: int):
    fields = _HEAD.unpack_from(buf, 8)
    total, platform, num_tlvs = fields[1], fields[2], fields[6]
    if total % _SEGMENT_BYTES or total < header_bytes or total > max_packet_bytes:
        return (
            None,
            f"totalPacketLen {total} (not a multiple of 32 in [{header_bytes}, "
            f"{max_packet_bytes}])",
        )
    if not _plausible_platform(platform):
        return None, f"platform 0x{platform:X} is not a TI mmWave code"
    if num_tlvs > _MAX_TLVS:
        return None, f"numTLVs {num_tlvs} > {_MAX_TLVS}"
    return fields, None


def _make_packet(buf, fields, header_bytes: int, consumed: int) -> Packet:
    tlvs: dict[int, bytes] = {}
    off = header_bytes
    for _ in range(fields[6]):
        t, length = _TL.unpack_from(buf, off)
        if t not in tlvs:
            tlvs[t] = bytes(buf[off + 8 : off + 8 + length])
        off += 8 + length
    sub = struct.unpack_from("<I", buf, 36)[0] if header_bytes == 40 else None
    return Packet(
        fields[0],
        fields[1],
        fields[2],
        fields[3],
        fields[4],
        fields[5],
        fields[6],
        sub,
        tlvs,
        consumed,
    )


def parse_packet(data: bytes, device: str, max_packet_bytes: int = 1 << 20) -> Packet:
    """Parse exactly one packet (magic at 0, ``totalPacketLen`` bytes); raise `TiFormatError`.

    Header and TLV layout of ``mmw_output.h``, padding as the demo's
    ``MmwDemo_transmitProcessedOutput`` sends it (``length`` excludes the 8-byte type/length
    header; fewer than 32 padding bytes follow the last TLV).
    """
    hb = device_of(device).header_bytes
    if len(data) < hb or data[:8] != MAGIC:
        raise TiFormatError(f"not a packet: {len(data)} B, magic {bytes(data[:8]).hex()}")
    fields, err = _header(data, hb, max_packet_bytes)
    if err:
        raise TiFormatError(err)
    total = fields[1]
    if len(data) < total:
        raise TiFormatError(f"truncated packet: {len(data)} of {total} B")
    end, err = _walk(data, hb, fields[6], total, total)
    if end is None:
        raise TiFormatError(err or "incomplete TLVs")
    return _make_packet(data, fields, hb, total)


class PacketFramer:
    """Incremental framer of the data-port byte stream; `feed` never raises.

    Algorithm: find the magic with ``bytes.find``; with a full header, check
    totalPacketLen (multiple of 32, >= header, <= ``max_packet_bytes``), a TI platform code and
    numTLVs; walk the TLVs (each ``8 + length`` inside the packet). A packet is complete when
    its TLVs are and either ``totalPacketLen`` bytes have arrived or the next magic word
    appears after the last TLV (then the packet is taken up to that magic: a deleted padding
    byte does not cost the next packet). A magic word inside the TLVs of the packet, an
    impossible header or a TLV that runs past the packet makes it a bad packet: its bytes up to
    the next magic are discarded, so the parser is in sync again within one packet.

    Counters: ``packets`` delivered; ``bad_packets`` headers or packets rejected;
    ``bytes_discarded`` every byte not delivered in a packet; ``resyncs`` times the stream was
    found again after discarding; ``dropped_frames`` frameNumber gaps between delivered packets
    (a jump backwards or of >= 65536 is taken as a demo restart, not counted).

    The buffer never holds more than ``max_packet_bytes + CHUNK_BYTES`` bytes (input is taken
    in 4096-byte chunks; a pending packet is at most ``max_packet_bytes``; without a magic
    only the last 7 bytes are kept).
    """

    CHUNK_BYTES = 4096
    MAX_FRAME_GAP = 1 << 16

    def __init__(self, device: str, max_packet_bytes: int = 1 << 20):
        self.device = device_of(device)
        self.header_bytes = self.device.header_bytes
        if max_packet_bytes < 64:
            raise TiConfigError(f"max_packet_bytes must be >= 64, got {max_packet_bytes}")
        self.max_packet_bytes = int(max_packet_bytes)
        self._buf = bytearray()
        self._scan = 8  # next offset to search for a following magic in the pending packet
        self._lost = False
        self._last_frame: int | None = None
        self.packets = 0
        self.resyncs = 0
        self.bytes_discarded = 0
        self.bad_packets = 0
        self.dropped_frames = 0
        self.last_error = ""

    @property
    def buffered_bytes(self) -> int:
        return len(self._buf)

    @property
    def buffer_limit_bytes(self) -> int:
        return self.max_packet_bytes + self.CHUNK_BYTES

    def reset(self) -> None:
        """Forget buffered bytes and the frame-number history (after a reconnect)."""
        self._buf.clear()
        self._scan = 8
        self._last_frame = None

    def feed(self, data: bytes) -> list[Packet]:
        """Add bytes from the port; return the packets completed by them (never raises)."""
        out: list[Packet] = []
        try:
            mv = memoryview(data).cast("B")
            step = self.CHUNK_BYTES
            for pos in range(0, len(mv), step):
                self._buf += mv[pos : pos + step]
                self._drain(out)
        except Exception as exc:  # noqa: BLE001 - the read loop must survive anything
            self.last_error = f"framer: {type(exc).__name__}: {exc}"
            self.bad_packets += 1
            self._discard(len(self._buf))
        return out

    def _discard(self, n: int) -> None:
        if n > 0:
            del self._buf[:n]
            self.bytes_discarded += n
            self._lost = True
            self._scan = 8

    def _bad(self, n: int, msg: str) -> None:
        self.bad_packets += 1
        self.last_error = msg
        self._discard(n)

    def _drain(self, out: list[Packet]) -> None:
        buf = self._buf
        hb = self.header_bytes
        while True:
            i = buf.find(MAGIC)
            if i < 0:
                self._discard(len(buf) - 7)
                return
            if i:
                self._discard(i)
            n = len(buf)
            if n < hb:
                return
            fields, err = _header(buf, hb, self.max_packet_bytes)
            if err:
                self._bad(1, err)
                continue
            total = fields[1]
            limit = min(n, total)
            # a magic word that starts before totalPacketLen (it may end after it)
            nxt = buf.find(MAGIC, max(8, self._scan - 7), min(n, total + 7))
            if 0 < nxt < total:
                end, _ = _walk(buf, hb, fields[6], total, nxt)
                if end is None:
                    self._bad(nxt, f"packet cut at {nxt} of {total} B by the next magic word")
                    continue
                self._deliver(out, fields, nxt)
                continue
            self._scan = limit
            end, err = _walk(buf, hb, fields[6], total, limit)
            if err:
                self._bad(1, err)
                continue
            if end is None or n < total:
                return
            self._deliver(out, fields, total)

    def _deliver(self, out: list[Packet], fields, consumed: int) -> None:
        packet = _make_packet(self._buf, fields, self.header_bytes, consumed)
        del self._buf[:consumed]
        self._scan = 8
        if self._lost:
            self.resyncs += 1
            self._lost = False
        fn = packet.frame_number
        if self._last_frame is not None:
            gap = fn - self._last_frame - 1
            if 0 < gap < self.MAX_FRAME_GAP:
                self.dropped_frames += gap
        self._last_frame = fn
        self.packets += 1
        out.append(packet)


# ------------------------------------------------------------------------------------------
# TLV payloads
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Points:
    """Detected points (TLV 1). Coordinates [m]; SDK 1/2 carry indices, SDK 3 a velocity."""

    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    velocity_m_s: np.ndarray | None = None  # SDK 3 only (+ = moving away)
    range_idx: np.ndarray | None = None  # SDK 1/2 only
    doppler_idx: np.ndarray | None = None  # SDK 1/2 only
    peak_val: np.ndarray | None = None  # SDK 1/2 only
    xyz_q_format: int | None = None  # SDK 1/2 only

    def __len__(self) -> int:
        return int(self.x_m.shape[0])


@dataclass(frozen=True)
class Stats:
    """TLV 6 (``MmwDemo_output_message_stats``, ``mmw_output.h``): 6 x uint32."""

    inter_frame_processing_time_us: int
    transmit_output_time_us: int
    inter_frame_processing_margin_us: int
    inter_chirp_processing_margin_us: int
    active_frame_cpu_load_pct: int
    inter_frame_cpu_load_pct: int


@dataclass(frozen=True, eq=False)
class SideInfo:
    """TLV 7 (SDK 3): per-point SNR and noise [dB] (int16 in 0.1 dB, ``DPIF_PointCloudSideInfo``
    in ``datapath/dpif/dpif_pointcloud.h``)."""

    snr_db: np.ndarray
    noise_db: np.ndarray


@dataclass(frozen=True)
class Temperature:
    """TLV 9 (SDK 3): tempReportValid and ``rlRfTempData_t`` [deg C] (``MmwDemo_temperatureStats``
    in SDK 3.5 ``demo/xwr18xx/mmw/mss/mmw_mss.h``; ``rlRfTempData_t`` in
    ``control/mmwavelink/include/rl_sensor.h``)."""

    valid: bool
    time_ms: int
    rx_c: tuple[int, int, int, int]
    tx_c: tuple[int, int, int]
    pm_c: int
    dig_c: tuple[int, int]


_POINT_Q = np.dtype(
    [
        ("range_idx", "<u2"),
        ("doppler_idx", "<i2"),
        ("peak_val", "<u2"),
        ("x", "<i2"),
        ("y", "<i2"),
        ("z", "<i2"),
    ]
)
_POINT_F = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("v", "<f4")])


def decode_points(payload: bytes, sdk3: bool) -> Points:
    """Decode TLV 1.

    SDK 1.x/2.x (SDK 1.2 ``io_interface/detected_obj.h``): ``uint16 numDetetedObj, uint16
    xyzQFormat``, then N x ``{uint16 rangeIdx; int16 dopplerIdx; uint16 peakVal; int16 x, y,
    z}``, metres = value / 2**xyzQFormat. SDK 3.x (SDK 3.5 ``datapath/dpif/dpif_pointcloud.h``):
    N x ``float32 {x, y, z, velocity}``. A zero-length payload is 0 points (SDK 3 sends it).

    Raises
    ------
    TiFormatError
        The length does not match the encoding.
    """
    if sdk3:
        if len(payload) % _POINT_F.itemsize:
            raise TiFormatError(f"SDK 3 points: {len(payload)} B is not a multiple of 16")
        a = np.frombuffer(payload, _POINT_F)
        return Points(a["x"].copy(), a["y"].copy(), a["z"].copy(), a["v"].copy())
    if len(payload) == 0:
        e = np.zeros(0, np.float32)
        return Points(
            e,
            e,
            e,
            None,
            np.zeros(0, np.uint16),
            np.zeros(0, np.int16),
            np.zeros(0, np.uint16),
            None,
        )
    if len(payload) < 4:
        raise TiFormatError(f"SDK 1/2 points: {len(payload)} B < the 4-byte descriptor")
    n, q = struct.unpack_from("<HH", payload, 0)
    if len(payload) != 4 + n * _POINT_Q.itemsize or q > 15:
        raise TiFormatError(f"SDK 1/2 points: {len(payload)} B for {n} points (Q{q})")
    a = np.frombuffer(payload, _POINT_Q, offset=4)
    s = np.float32(2.0**-q)
    return Points(
        a["x"] * s,
        a["y"] * s,
        a["z"] * s,
        None,
        a["range_idx"].copy(),
        a["doppler_idx"].copy(),
        a["peak_val"].copy(),
        q,
    )


def decode_stats(payload: bytes) -> Stats:
    """Decode TLV 6: six uint32 (``MmwDemo_output_message_stats``); `TiFormatError` unless 24 B."""
    if len(payload) != 24:
        raise TiFormatError(f"stats: {len(payload)} B, expected 24")
    return Stats(*struct.unpack("<6I", payload))


def decode_side_info(payload: bytes) -> SideInfo:
    """Decode TLV 7: N x ``{int16 snr; int16 noise}`` in 0.1 dB (``DPIF_PointCloudSideInfo``)."""
    if len(payload) % 4:
        raise TiFormatError(f"side info: {len(payload)} B is not a multiple of 4")
    a = np.frombuffer(payload, "<i2").reshape(-1, 2).astype(np.float32) * np.float32(0.1)
    return SideInfo(a[:, 0].copy(), a[:, 1].copy())


def decode_temperature(payload: bytes) -> Temperature:
    """Decode TLV 9: int32 tempReportValid, uint32 time [ms], 10 x int16 [deg C] (SDK 3.5).

    28 bytes. ``valid`` is ``tempReportValid == 0``: the demo stores the return code of the
    mmWaveLink temperature query there, 0 = success (assumption from SDK 3.5 ``mss_main.c``).
    """
    if len(payload) != 28:
        raise TiFormatError(f"temperature: {len(payload)} B, expected 28")
    v = struct.unpack("<iI10h", payload)
    return Temperature(v[0] == 0, v[1], v[2:6], v[6:9], v[9], v[10:12])


def decode_profile(payload: bytes, n_range_bins: int) -> np.ndarray:
    """TLV 2 or 3: ``n_range_bins`` x uint16 log2 magnitude (``mmw_output.h``) -> uint16 array."""
    if len(payload) != 2 * n_range_bins:
        raise TiFormatError(
            f"profile: {len(payload)} B, expected {2 * n_range_bins} ({n_range_bins} bins)"
        )
    return np.frombuffer(payload, "<u2")


def decode_range_doppler(payload: bytes, n_range_bins: int, n_doppler_bins: int) -> np.ndarray:
    """TLV 5: uint16 [L, D], range-major, Doppler bin 0 = zero velocity (``mmw_output.h``)."""
    if len(payload) != 2 * n_range_bins * n_doppler_bins:
        raise TiFormatError(
            f"range-Doppler: {len(payload)} B, expected {2 * n_range_bins * n_doppler_bins}"
        )
    return np.frombuffer(payload, "<u2").reshape(n_range_bins, n_doppler_bins)


def _points_payload(points, sdk3: bool, q_format: int) -> bytes:
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] not in (3, 4):
        raise TiFormatError(
            f"points must be [N, 3] (x, y, z) or [N, 4] (+ velocity), got {p.shape}"
        )
    if sdk3:
        a = np.zeros(len(p), _POINT_F)
        a["x"], a["y"], a["z"] = p[:, 0], p[:, 1], p[:, 2]
        if p.shape[1] == 4:
            a["v"] = p[:, 3]
        return a.tobytes()
    a = np.zeros(len(p), _POINT_Q)
    for k, name in enumerate("xyz"):
        a[name] = np.clip(np.rint(p[:, k] * 2.0**q_format), -32768, 32767)
    return struct.pack("<HH", len(p), q_format) + a.tobytes()


def encode_packet(
    device: str,
    frame_number: int,
    *,
    profile_raw=None,
    noise_raw=None,
    heatmap=None,
    points=None,
    stats=None,
    sdk3: bool = False,
    pad_byte: int = 0,
    side_info=None,
    range_doppler_raw=None,
    temperature: bytes | None = None,
    extra_tlvs: Sequence[tuple[int, bytes]] = (),
    version: int | None = None,
    time_cpu_cycles: int = 0,
    sub_frame_number: int = 0,
    q_format: int = 9,
) -> bytes:
    """Build a valid packet (``mmw_output.h``): header, TLVs in TI's order, padding to 32 bytes.

    Parameters
    ----------
    profile_raw, noise_raw : uint16 array, optional
        TLVs 2 and 3.
    heatmap : complex array [V, L], optional
        TLV 4, written as int16 (imag, real) pairs, antenna fastest (values rounded, clipped).
    points : array [N, 3] or [N, 4], optional
        TLV 1: x, y, z [m] (+ velocity for SDK 3); Q``q_format`` int16 for SDK 1/2.
    stats : 6 ints or `Stats`, optional
        TLV 6.
    side_info : array [N, 2] of (snr, noise) [dB], optional
        TLV 7.
    range_doppler_raw : uint16 array [L, D], optional
        TLV 5.
    temperature : bytes, optional
        TLV 9 payload (28 B).
    extra_tlvs : sequence of (type, payload)
        Appended after the known TLVs (e.g. unknown types, zero-length TLVs).
    pad_byte : int
        Value of the padding bytes (SDK 1.2 xWR16xx writes 0x0F: ``MmwDemo_transmitProcessedOutput``
        in ``demo/xwr16xx/mmw/mss/mss_main.c``).
    """
    dev = device_of(device)
    tl: list[tuple[int, bytes]] = []
    n_obj = 0
    if points is not None:
        tl.append((TLV_DETECTED_POINTS, _points_payload(points, sdk3, q_format)))
        n_obj = len(points)
    if side_info is not None:
        s = np.clip(np.rint(np.asarray(side_info, np.float64) * 10), -32768, 32767)
        tl.append((TLV_SIDE_INFO, s.astype("<i2").tobytes()))
    if profile_raw is not None:
        tl.append((TLV_RANGE_PROFILE, np.asarray(profile_raw).astype("<u2").tobytes()))
    if noise_raw is not None:
        tl.append((TLV_NOISE_PROFILE, np.asarray(noise_raw).astype("<u2").tobytes()))
    if heatmap is not None:
        h = np.asarray(heatmap)
        iq = np.empty(h.shape[::-1] + (2,), np.float64)
        iq[..., 0] = h.imag.T
        iq[..., 1] = h.real.T
        tl.append(
            (
                TLV_AZIMUTH_STATIC_HEATMAP,
                np.clip(np.rint(iq), -32768, 32767).astype("<i2").tobytes(),
            )
        )
    if range_doppler_raw is not None:
        tl.append(
            (TLV_RANGE_DOPPLER_HEATMAP, np.asarray(range_doppler_raw).astype("<u2").tobytes())
        )
    if stats is not None:
        vals = (
            [getattr(stats, f) for f in Stats.__dataclass_fields__]
            if isinstance(stats, Stats)
            else list(stats)
        )
        tl.append((TLV_STATS, struct.pack("<6I", *vals)))
    if temperature is not None:
        tl.append((TLV_TEMPERATURE, bytes(temperature)))
    tl.extend((int(t), bytes(p)) for t, p in extra_tlvs)
    body = b"".join(_TL.pack(t, len(p)) + p for t, p in tl)
    n = dev.header_bytes + len(body)
    pad = (-n) % _SEGMENT_BYTES
    total = n + pad
    if version is None:
        version = 0x03050004 if sdk3 else 0x01020005
    head = MAGIC + _HEAD.pack(
        version, total, dev.platform, frame_number & 0xFFFFFFFF, time_cpu_cycles, n_obj, len(tl)
    )
    if dev.header_bytes == 40:
        head += struct.pack("<I", sub_frame_number)
    return head + body + bytes([pad_byte & 0xFF]) * pad
