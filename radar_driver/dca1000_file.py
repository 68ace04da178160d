"""Raw ADC recorded through a TI DCA1000EVM (mmWave Studio, the DCA1000 CLI), replayed as a source.

``dca1000-file:PATH[,cfg=FILE.cfg|setup=FILE.json,device=xwr16xx,complex=1,iq_swap=0,speed=1,
clutter_tau_s=0,radar_id=radar0]``

What a recording is (TI's DCA1000EVM user guide, spruij4a, and the mmWave Studio user guide):
the capture named ``adc_data.bin`` (or any name the user chose) is written as
``adc_data_Raw_0.bin``, ``adc_data_Raw_1.bin``, ..., one stream split into files of about 1 GB
at arbitrary bytes, not at frame boundaries. In raw logging mode the files hold only the int16
little-endian ADC words the DCA1000 streamed, no packet headers, in the lane order of
`radar_driver.dca1000_signal.deinterleave` (2-lane xWR16xx/18xx/68xx "IIQQ", 4-lane xWR14xx one lane per
RX, or real-only). ``PATH`` may name:

- a single file (``adc_data.bin``), read as it is;
- part 0 of a split recording (``adc_data_Raw_0.bin``): ``_Raw_1``, ``_Raw_2``, ... beside it
  are read after it, in order, as one stream (a frame may start in one part and end in the
  next);
- the base name (``adc_data`` or ``adc_data.bin`` when that file does not exist) whose
  ``_Raw_N.bin`` parts exist.

The files do not say their geometry; it comes from the configuration the radar ran, one of:

- ``cfg=FILE.cfg``: an mmWave SDK CLI configuration, read by `radar_driver.ti_format.parse_cfg`
  (channelCfg, profileCfg, chirpCfg, frameCfg) plus ``adcCfg numADCBits adcOutputFmt`` (16-bit
  words only; output format 0 = real, 1 or 2 = complex). guiMonitor, which only concerns the UART
  output, may be absent.
- ``setup=FILE.json``: mmWave Studio's JSON export, the ``.mmwave.json`` itself or the
  ``.setup.json`` that names it (``configUsed``; looked for beside the setup file when that path
  is from another machine). Read from ``mmWaveDevices[0]``: ``rfConfig.rlChanCfg_t``
  (``rxChannelEn``, ``txChannelEn``), the ``rlProfiles[].rlProfileCfg_t`` the frame's chirps use
  (``startFreqConst_GHz``, ``idleTimeConst_usec``, ``adcStartTimeConst_usec``,
  ``rampEndTime_usec``, ``freqSlopeConst_MHz_usec``, ``numAdcSamples``, ``digOutSampleRate``
  [ksps]), ``rlChirps[].rlChirpCfg_t`` (``chirpStartIdx``, ``chirpEndIdx``, ``profileId``,
  ``txEnable``), ``rlFrameCfg_t`` (``chirpStartIdx``, ``chirpEndIdx``, ``numLoops``,
  ``framePeriodicity_msec``), ``rlAdcOutCfg_t.fmt`` (``b2AdcBits``, ``b2AdcOutFmt``) and, when
  present, ``rawDataCaptureConfig``: ``rlDevLaneEnable_t.laneEn`` (the LVDS lanes),
  ``rlDevDataFmtCfg_t.iqSwapSel`` (1 = Q before I) and ``chInterleave``,
  ``rlDevDataPathCfg_t.transferFmtPkt0`` (0x1 = ADC only). The JSON is turned into the
  equivalent CLI lines and read by the same `parse_cfg`, so a ``.cfg`` and a JSON of the same
  radar configuration give the same frames.

``device``, ``complex`` and ``iq_swap`` are needed only where the configuration does not say
(a ``.cfg`` has no lane count and no IQ order); given where it does, they must agree with it.
Each frame goes through `radar_driver.dca1000_signal.frame_from_words`, the code of the live
``dca1000`` source (range FFT, zero-Doppler bins, profile, the optional ``clutter_tau_s``
`ClutterFilter`). Frames are numbered from 0 and stamped ``t_sample_ns = t0_ns + seq *
frame_period`` with ``t0_ns`` the clock at ``open``. ``speed=1`` (the default) delivers them at
the recorded frame rate, ``speed=X`` X times faster, ``speed=0`` as fast as they are read; the
pacing starts at the first ``read_frame`` (as a log replay does), so a caller that opens the
source and starts reading later gets no burst of overdue frames.

The parts are read in chunks of one frame into one reused buffer, so a recording of many GB
never sits in memory. Refused at ``open`` with one line: a missing or empty file, a ``_Raw_N``
series with a hole, a total that is not a whole number of frames (the line says the remainder,
the nearest frame counts and a geometry that would fit), TDM-MIMO with elevation TXs or with
other than one chirp per TX (the beamformer takes an azimuth array), unknown options.
"""

from __future__ import annotations

import bisect
import json
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path, PureWindowsPath

import numpy as np

from avoid.frames import RadarConfig, RadarFrame
from radar_driver import ti_format
from radar_driver.dca1000_signal import (
    DEVICES,
    check_layout,
    clutter_filter,
    frame_bytes,
    frame_from_words,
)
from radar_driver.source import RadarSource, SourceError, SourceState, take_options
from radar_driver.ti_uart import read_cfg_file

__all__ = ["Dca1000FileSource", "RawLayout", "read_layout", "raw_files", "setup_to_cfg"]

KIND = "dca1000-file"
_RAW_PART = re.compile(r"^(?P<base>.*)_Raw_(?P<n>\d+)\.bin$")
_NEUTRAL_GUI_MONITOR = "guiMonitor -1 0 0 0 0 0 0"  # parse_cfg needs one; raw ADC sends no TLVs


@dataclass(frozen=True)
class RawLayout:
    """The geometry and word order of one recorded frame.

    Attributes
    ----------
    config : RadarConfig
        ``n_samples`` = ADC samples per chirp (also the range-FFT size), ``n_chirps`` = chirp
        loops per frame, ``n_rx``, ``n_tx`` (chirps per loop, one per TX); the chirp parameters
        of the configuration.
    device : str
        Lane layout: ``xwr14xx`` (4 lanes) or a 2-lane part (`radar_driver.dca1000_signal.DEVICES`).
    complex, iq_swap : bool
        IQ (else real-only) words, Q before I.
    frame_period_ns : int
        Frame period of the recording [ns].
    where : str
        The configuration it came from (``cfg FILE`` or ``setup FILE``), for messages.
    """

    config: RadarConfig
    device: str
    complex: bool
    iq_swap: bool
    frame_period_ns: int
    where: str = ""

    @property
    def frame_period_s(self) -> float:
        return self.frame_period_ns / 1e9

    @property
    def frame_bytes(self) -> int:
        c = self.config
        return frame_bytes(c.n_samples, c.n_chirps, c.n_rx, c.n_tx, self.complex)

    def describe(self) -> str:
        c = self.config
        return _describe(c.n_samples, c.n_chirps, c.n_tx, c.n_rx, self.complex)


def _describe(samples: int, chirps: int, tx: int, rx: int, complex_: bool) -> str:
    return (
        f"{samples} samples x {chirps} chirps x {tx} TX x {rx} RX "
        f"{'complex' if complex_ else 'real'} int16"
    )


# -- the configuration ------------------------------------------------------------------------
def read_layout(opts: dict, given: set[str] | frozenset = frozenset()) -> RawLayout:
    """The `RawLayout` of the options of a ``dca1000-file`` spec (``cfg`` or ``setup``, and
    ``device``, ``complex``, ``iq_swap`` where ``given`` names them, ``radar_id``).

    Raises
    ------
    SourceError
        Neither or both of cfg and setup, an unreadable or incomplete configuration, an option
        that contradicts it, or a chirp plan this source does not read (elevation TXs, other
        than one chirp per TX per loop).
    """

    if "cfg" in opts and "setup" in opts:
        raise SourceError(f"{KIND}: give cfg=FILE.cfg or setup=FILE.json, not both")
    if "cfg" not in opts and "setup" not in opts:
        raise SourceError(
            f"{KIND}: the raw files do not hold the frame geometry: give "
            "cfg=FILE.cfg (mmWave SDK) or setup=FILE.json (mmWave Studio's "
            ".setup.json or .mmwave.json)"
        )
    if "cfg" in opts:
        where = f"cfg {opts['cfg']}"
        try:
            lines, facts = read_cfg_file(opts["cfg"]), {}
        except SourceError as exc:
            raise SourceError(f"{KIND}: {exc}") from None
    else:
        lines, facts = setup_to_cfg(opts["setup"])
        where = f"setup {facts.pop('where')}"
    if not any(line.split(" ", 1)[0] == "guiMonitor" for line in lines):
        lines = [*lines, _NEUTRAL_GUI_MONITOR]
    device_opt = opts.get("device") if "device" in given else None
    if device_opt is not None and device_opt not in DEVICES:
        raise SourceError(f"{KIND}: unknown device {device_opt!r}; known: {', '.join(DEVICES)}")
    lanes = facts.get("lanes")
    parse_device = device_opt or facts.get("device") or ("xwr14xx" if lanes == 4 else None)
    try:
        info = ti_format.parse_cfg(
            lines, device=parse_device, radar_id=opts.get("radar_id", "radar0")
        )
    except SourceError as exc:
        raise SourceError(f"{KIND}: {where}: {exc}") from None
    # the lane layout: named, or the 6-argument guiMonitor of the xWR14xx demos (as parse_cfg)
    device = parse_device or ("xwr14xx" if len(info.gui_monitor) == 6 else "xwr16xx")
    if lanes is not None and DEVICES[device] != lanes:
        raise SourceError(
            f"{KIND}: {where} streams over {lanes} LVDS lanes "
            f"({facts['lanes_from']}), {device} has {DEVICES[device]}"
        )
    chirps_per_loop = _chirps_per_loop(info.lines)
    if info.n_tx_elevation:
        raise SourceError(
            f"{KIND}: {where}: the chirps use {info.n_tx_elevation} elevation TX "
            f"besides {info.config.n_tx} azimuth TX; this source reads an azimuth "
            "array only (TX0 and TX2, or TX0 and TX1 on xWR16xx)"
        )
    if chirps_per_loop != info.n_tx_total:
        raise SourceError(
            f"{KIND}: {where}: frameCfg has {chirps_per_loop} chirps per loop on "
            f"{info.n_tx_total} TX; this source reads TDM-MIMO with one chirp per "
            "TX and loop"
        )
    complex_fact = _adc_format(info.lines, where)
    complex_ = _agree(
        "complex",
        opts,
        given,
        complex_fact,
        f"{where}: {facts.get('complex_from', 'adcCfg')}",
        True,
    )
    iq_swap = _agree(
        "iq_swap", opts, given, facts.get("iq_swap"), f"{where}: rlDevDataFmtCfg_t.iqSwapSel", False
    )
    config = replace(info.config, n_samples=info.n_adc_samples)
    period_ns = int(round(info.frame_period_ms * 1e6))
    if not period_ns > 0:
        raise SourceError(f"{KIND}: {where}: frame period {info.frame_period_ms} ms must be > 0")
    check_layout(
        KIND, device, complex_, config.n_samples, config.n_chirps, config.n_rx, config.n_tx
    )
    return RawLayout(config, device, complex_, iq_swap, period_ns, where)


def _agree(name: str, opts: dict, given, fact, fact_where: str, default: bool) -> bool:
    """An option's value, checked against what the configuration says (``fact``, or None)."""
    if name in given and fact is not None and bool(opts[name]) != bool(fact):
        raise SourceError(
            f"{KIND}: {name}={int(opts[name])} contradicts {fact_where} ({name}={int(fact)})"
        )
    if name in given:
        return bool(opts[name])
    return default if fact is None else bool(fact)


def _command(lines, name: str) -> list[str] | None:
    for line in lines:
        cmd, *args = line.split()
        if cmd == name:
            return args
    return None


def _chirps_per_loop(lines) -> int:
    args = _command(lines, "frameCfg")  # parse_cfg has checked that it is there and numeric
    return int(float(args[1])) - int(float(args[0])) + 1


def _adc_format(lines, where: str) -> bool | None:
    """Complex (True) or real (False) from ``adcCfg numADCBits adcOutputFmt``; None without."""
    args = _command(lines, "adcCfg")
    if args is None:
        return None
    try:
        bits, fmt = int(float(args[0])), int(float(args[1]))
    except (IndexError, ValueError):
        raise SourceError(
            f"{KIND}: {where}: adcCfg needs numADCBits and adcOutputFmt, got {' '.join(args)!r}"
        ) from None
    if bits != 2:
        raise SourceError(
            f"{KIND}: {where}: adcCfg numADCBits={bits}; the DCA1000 words are "
            "read as 16-bit ADC samples (numADCBits 2)"
        )
    if fmt not in (0, 1, 2):
        raise SourceError(
            f"{KIND}: {where}: adcCfg adcOutputFmt={fmt} is not 0 (real), 1 or 2 (complex)"
        )
    return fmt != 0


# -- mmWave Studio's JSON ---------------------------------------------------------------------
def setup_to_cfg(path) -> tuple[list[str], dict]:
    """mmWave Studio's ``.mmwave.json`` (or the ``.setup.json`` naming it) as CLI lines.

    Parameters
    ----------
    path : str or Path
        The ``.mmwave.json``, or a ``.setup.json`` whose ``configUsed`` names it.

    Returns
    -------
    lines : list of str
        ``channelCfg``, ``profileCfg`` (the profile of the frame's chirps), one ``chirpCfg``
        per chirp block, ``frameCfg``, ``adcCfg``: what `parse_cfg` reads.
    facts : dict
        What the CLI lines cannot say: ``lanes`` (with ``lanes_from``), ``iq_swap``,
        ``device`` (from the setup's ``mmWaveDevice``), ``complex_from``, and ``where`` (the
        .mmwave.json read).

    Raises
    ------
    SourceError
        Unreadable JSON, a missing field (named by its path), more than one device, chirps of
        several profiles, ADC words that are not 16 bits, or a capture that is not raw ADC.
    """
    path = Path(path)
    data = _load_json(path)
    facts: dict = {}
    if isinstance(data, dict) and "mmWaveDevices" not in data and "configUsed" in data:
        _check_setup(data, path, facts)
        path = _config_used(path, data["configUsed"])
        data = _load_json(path)
    where = str(path)
    if not isinstance(data, dict) or "mmWaveDevices" not in data:
        raise SourceError(
            f"{KIND}: setup {where}: neither mmWaveDevices (an .mmwave.json) nor "
            "configUsed (a .setup.json)"
        )
    devices = data["mmWaveDevices"]
    if isinstance(devices, list) and len(devices) > 1:
        raise SourceError(
            f"{KIND}: setup {where}: mmWaveDevices holds {len(devices)} devices "
            "(a cascade); this source reads one"
        )

    def at(dotted: str):
        return _at(data, where, dotted)

    def num(dotted: str) -> float:
        return _num(at(dotted), where, dotted)

    rf = "mmWaveDevices[0].rfConfig"
    rx_en, tx_en = num(f"{rf}.rlChanCfg_t.rxChannelEn"), num(f"{rf}.rlChanCfg_t.txChannelEn")
    fr = f"{rf}.rlFrameCfg_t"
    first, last = int(num(f"{fr}.chirpStartIdx")), int(num(f"{fr}.chirpEndIdx"))
    loops, period_ms = int(num(f"{fr}.numLoops")), num(f"{fr}.framePeriodicity_msec")
    chirp_lines, used_profiles = [], set()
    for i, _ in enumerate(_items(at(f"{rf}.rlChirps"))):
        c = f"{rf}.rlChirps[{i}].rlChirpCfg_t"
        lo, hi, profile = (
            int(num(f"{c}.chirpStartIdx")),
            int(num(f"{c}.chirpEndIdx")),
            int(num(f"{c}.profileId")),
        )
        chirp_lines.append(f"chirpCfg {lo} {hi} {profile} 0 0 0 0 {int(num(f'{c}.txEnable'))}")
        if lo <= last and hi >= first:
            used_profiles.add(profile)
    if len(used_profiles) > 1:
        raise SourceError(
            f"{KIND}: setup {where}: the frame's chirps use profiles "
            f"{sorted(used_profiles)}; this source reads frames of one profile"
        )
    profiles = _items(at(f"{rf}.rlProfiles"))
    index = 0
    for i, _ in enumerate(profiles):
        if (
            used_profiles
            and int(num(f"{rf}.rlProfiles[{i}].rlProfileCfg_t.profileId")) in used_profiles
        ):
            index = i
    p = f"{rf}.rlProfiles[{index}].rlProfileCfg_t"
    fields = [
        num(f"{p}.{k}")
        for k in (
            "startFreqConst_GHz",
            "idleTimeConst_usec",
            "adcStartTimeConst_usec",
            "rampEndTime_usec",
            "freqSlopeConst_MHz_usec",
            "numAdcSamples",
            "digOutSampleRate",
        )
    ]
    start, idle, adc_start, ramp_end, slope, samples, ksps = fields
    fmt = f"{rf}.rlAdcOutCfg_t.fmt"
    bits, out_fmt = int(num(f"{fmt}.b2AdcBits")), int(num(f"{fmt}.b2AdcOutFmt"))
    if bits != 2:
        raise SourceError(
            f"{KIND}: setup {where}: {fmt}.b2AdcBits={bits}; the DCA1000 words "
            "are read as 16-bit ADC samples (b2AdcBits 2)"
        )
    facts["complex_from"] = f"{fmt}.b2AdcOutFmt={out_fmt}"
    raw = "mmWaveDevices[0].rawDataCaptureConfig"
    pkt = _get(data, f"{raw}.rlDevDataPathCfg_t.transferFmtPkt0")
    if pkt is not None and int(_num(pkt, where, "transferFmtPkt0")) != 1:
        raise SourceError(
            f"{KIND}: setup {where}: {raw}.rlDevDataPathCfg_t.transferFmtPkt0="
            f"{pkt}: the stream carries more than ADC data (0x1, ADC only, is read)"
        )
    lane_en = _get(data, f"{raw}.rlDevLaneEnable_t.laneEn")
    if lane_en is not None:
        facts["lanes"] = bin(int(_num(lane_en, where, "laneEn"))).count("1")
        facts["lanes_from"] = f"laneEn {lane_en}"
    iq = _get(data, f"{raw}.rlDevDataFmtCfg_t.iqSwapSel")
    if iq is not None:
        facts["iq_swap"] = bool(int(_num(iq, where, "iqSwapSel")))
    inter = _get(data, f"{raw}.rlDevDataFmtCfg_t.chInterleave")
    if inter is not None and "lanes" in facts:
        # 2-lane parts send chirp by chirp, RX by RX (non-interleaved, 1); 4-lane parts one lane
        # per RX, sample by sample (interleaved, 0): the two orders of deinterleave
        want = 1 if facts["lanes"] == 2 else 0
        if int(_num(inter, where, "chInterleave")) != want:
            raise SourceError(
                f"{KIND}: setup {where}: chInterleave={inter} on "
                f"{facts['lanes']} LVDS lanes is not an order the DCA1000 path "
                f"reads (chInterleave={want} is)"
            )
    lines = [
        f"channelCfg {int(rx_en)} {int(tx_en)} 0",
        f"profileCfg 0 {start!r} {idle!r} {adc_start!r} {ramp_end!r} 0 0 {slope!r} 0 "
        f"{int(samples)} {ksps!r} 0 0 30",
        *chirp_lines,
        f"frameCfg {first} {last} {loops} 0 {period_ms!r} 1 0",
        f"adcCfg {bits} {out_fmt}",
    ]
    facts["where"] = where
    return lines, facts


def _check_setup(setup: dict, path: Path, facts: dict) -> None:
    """What a ``.setup.json`` says about the capture: raw logging by a DCA1000, the device."""
    hw = setup.get("captureHardware")
    if hw is not None and hw != "DCA1000":
        raise SourceError(f"{KIND}: setup {path}: captureHardware {hw!r}, not DCA1000")
    dca = setup.get("DCA1000Config")
    mode = dca.get("dataLoggingMode") if isinstance(dca, dict) else None
    if mode is not None and mode != "raw":
        raise SourceError(
            f"{KIND}: setup {path}: dataLoggingMode {mode!r}; this source reads "
            "raw logging mode (one stream of ADC words)"
        )
    name = str(setup.get("mmWaveDevice") or "").lower()
    m = re.search(r"wr(\d\d)\d\d", name)
    family = (
        {"12": "xwr14xx", "14": "xwr14xx", "16": "xwr16xx", "18": "xwr18xx", "68": "xwr68xx"}.get(
            m.group(1)
        )
        if m
        else None
    )
    if family:
        facts["device"] = family


def _config_used(setup_path: Path, value) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise SourceError(f"{KIND}: setup {setup_path}: configUsed is not a file name")
    for candidate in (
        Path(value),
        setup_path.parent / value,
        setup_path.parent / PureWindowsPath(value).name,
    ):
        if candidate.is_file():
            return candidate
    raise SourceError(
        f"{KIND}: setup {setup_path}: configUsed {value!r} is not a file, nor "
        f"is {PureWindowsPath(value).name} beside the setup"
    )


def _load_json(path: Path):
    try:
        with open(path, encoding="utf-8-sig") as fh:
            return json.load(fh)
    except OSError as exc:
        raise SourceError(f"{KIND}: setup {path}: {exc.strerror or exc}") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise SourceError(f"{KIND}: setup {path}: not JSON ({exc})") from None


def _items(value) -> list:
    """A JSON array; a lone object as a one-item array (MATLAB-style exports)."""
    return value if isinstance(value, list) else [value]


def _walk(root, dotted: str):
    obj = root
    for token in re.findall(r"\[\d+\]|[^.\[\]]+", dotted):
        if token.startswith("["):
            i = int(token[1:-1])
            if isinstance(obj, list) and i < len(obj):
                obj = obj[i]
            elif not (isinstance(obj, dict) and i == 0):  # a lone object is item 0
                raise KeyError(dotted)
        elif isinstance(obj, dict) and token in obj:
            obj = obj[token]
        else:
            raise KeyError(dotted)
    return obj


def _at(root, where: str, dotted: str):
    try:
        return _walk(root, dotted)
    except KeyError:
        raise SourceError(f"{KIND}: setup {where} lacks {dotted}") from None


def _get(root, dotted: str):
    try:
        return _walk(root, dotted)
    except KeyError:
        return None


def _num(value, where: str, dotted: str) -> float:
    """A JSON number, or a string of one (mmWave Studio writes masks as "0x..." strings)."""
    try:
        if isinstance(value, bool):
            raise ValueError
        if isinstance(value, (int, float)):
            out = float(value)
        else:
            text = str(value).strip()
            out = float(int(text, 16)) if text.lower().startswith("0x") else float(text)
        if not math.isfinite(out):
            raise ValueError
        return out
    except (ValueError, TypeError):
        raise SourceError(f"{KIND}: setup {where}: {dotted}={value!r} is not a number") from None


# -- the files --------------------------------------------------------------------------------
def raw_files(path) -> list[Path]:
    """The files of one recording, in stream order (see the module docstring for ``PATH``).

    Raises
    ------
    SourceError
        No such file or series, part N > 0 named (the parts are split mid-frame), a directory,
        or a series with a hole.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> for n in (0, 1):
    ...     _ = (d / f"adc_data_Raw_{n}.bin").write_bytes(b"\\0\\0")
    >>> [p.name for p in raw_files(d / "adc_data.bin")]
    ['adc_data_Raw_0.bin', 'adc_data_Raw_1.bin']
    """
    p = Path(path)
    m = _RAW_PART.match(p.name)
    if m:
        base = p.parent / m.group("base")
        if int(m.group("n")) != 0:
            raise SourceError(
                f"{KIND}: {p} is part {int(m.group('n'))} of a split recording; "
                f"name part 0 ({base.name}_Raw_0.bin) or {base.name}: the parts "
                "are split mid-frame"
            )
        if not p.is_file():
            raise SourceError(f"{KIND}: {p}: no such file")
        return _series(base)
    if p.is_dir():
        raise SourceError(
            f"{KIND}: {p} is a directory; name the recording (adc_data.bin or adc_data_Raw_0.bin)"
        )
    if p.is_file():
        return [p]
    base = p.with_suffix("") if p.suffix == ".bin" else p
    if not (base.parent / f"{base.name}_Raw_0.bin").is_file() and not _parts_of(base):
        raise SourceError(f"{KIND}: {p}: no such file, nor {base.name}_Raw_0.bin beside it")
    return _series(base)


def _parts_of(base: Path) -> dict[int, Path]:
    if not base.parent.is_dir():
        return {}
    out = {}
    for q in base.parent.iterdir():
        m = _RAW_PART.match(q.name)
        if m and m.group("base") == base.name:
            out[int(m.group("n"))] = q
    return out


def _series(base: Path) -> list[Path]:
    parts = _parts_of(base)
    numbers = sorted(parts)
    for i, n in enumerate(numbers):
        if n != i:
            have = ", ".join(f"_Raw_{k}" for k in numbers)
            raise SourceError(
                f"{KIND}: {base.name}_Raw_{i}.bin is missing: the recording has "
                f"{have} (a split recording is read whole, in order)"
            )
    return [parts[n] for n in numbers]


class _Parts:
    """The files of a recording as one byte stream, read by offset into a caller's buffer."""

    def __init__(self, paths: list[Path]):
        self.paths = paths
        self._files = []
        self.sizes: list[int] = []
        try:
            for p in paths:
                self._files.append(open(p, "rb"))
                size = Path(p).stat().st_size
                if size == 0:
                    raise SourceError(f"{KIND}: {p} is empty")
                self.sizes.append(size)
        except OSError as exc:
            self.close()
            raise SourceError(f"{KIND}: {p}: {exc.strerror or exc}") from None
        except SourceError:
            self.close()
            raise
        self.starts = [0]
        for size in self.sizes[:-1]:
            self.starts.append(self.starts[-1] + size)
        self.total_bytes = sum(self.sizes)

    def describe(self) -> str:
        if len(self.paths) == 1:
            return str(self.paths[0])
        return f"{self.paths[0]} .. {self.paths[-1].name} ({len(self.paths)} files)"

    def read_into(self, offset: int, out: np.ndarray) -> int:
        """Copy the stream's bytes ``[offset, offset + len(out))`` into ``out`` (uint8),
        crossing from one file into the next where the frame does; the bytes copied."""
        mv = memoryview(out).cast("B")
        done, n = 0, len(mv)
        i = bisect.bisect_right(self.starts, offset) - 1
        while done < n and i < len(self._files):
            pos = offset + done - self.starts[i]
            take = min(n - done, self.sizes[i] - pos)
            f = self._files[i]
            f.seek(pos)
            got = f.readinto(mv[done : done + take])
            done += got or 0
            if got != take:  # the file shrank after open
                break
            i += 1
        return done

    def close(self) -> None:
        for f in self._files:
            f.close()
        self._files = []


def _misfit(total: int, layout: RawLayout, files: str) -> str:
    """The one line that refuses a recording of ``total`` bytes: frames, remainder, a fit."""
    fb = layout.frame_bytes
    n, rest = divmod(total, fb)
    c = layout.config
    fits = []
    candidates = [(c.n_samples, c.n_chirps, c.n_tx, c.n_rx, not layout.complex)]
    candidates += [(c.n_samples, c.n_chirps, c.n_tx, r, layout.complex) for r in range(1, 5)]
    candidates += [(c.n_samples, c.n_chirps, t, c.n_rx, layout.complex) for t in range(1, 4)]
    candidates += [
        (c.n_samples, k, c.n_tx, c.n_rx, layout.complex)
        for k in sorted(range(1, 4 * c.n_chirps + 1), key=lambda k: abs(k - c.n_chirps))
    ]
    candidates += [
        (s, c.n_chirps, c.n_tx, c.n_rx, layout.complex)
        for s in sorted(range(1, 4 * c.n_samples + 1), key=lambda s: abs(s - c.n_samples))
    ]
    seen = {(c.n_samples, c.n_chirps, c.n_tx, c.n_rx, layout.complex)}
    changed_chirps = changed_samples = False
    for s, k, t, r, cx in candidates:
        size = frame_bytes(s, k, r, t, cx)
        if (s, k, t, r, cx) in seen or total < size or total % size:
            continue
        if k != c.n_chirps:
            if changed_chirps:
                continue
            changed_chirps = True
        if s != c.n_samples:
            if changed_samples:
                continue
            changed_samples = True
        seen.add((s, k, t, r, cx))
        fits.append(f"{_describe(s, k, t, r, cx)} ({_frames(total // size)})")
        if len(fits) == 3:
            break
    hint = (
        "; a geometry of " + " or ".join(fits) + " would fit"
        if fits
        else "; no geometry with one of samples, chirps, TX, RX or complex/real changed fits "
        "either (a cut recording?)"
    )
    verb = "hold" if files.endswith(" files)") else "holds"
    return (
        f"{KIND}: {files} {verb} {total:,} B, not a whole number of {fb:,}-byte frames of "
        f"{layout.describe()} ({layout.where}): {_frames(n)} and {rest:,} B left over "
        f"(nearest: {_frames(n)} = {n * fb:,} B, {_frames(n + 1)} = {(n + 1) * fb:,} B)"
        f"{hint}"
    )


def _frames(n: int) -> str:
    return f"{n} frame" if n == 1 else f"{n} frames"


# -- the source -------------------------------------------------------------------------------
class Dca1000FileSource(RadarSource):
    """``dca1000-file:PATH[,cfg=FILE.cfg|setup=FILE.json,...]``: a DCA1000 recording as frames.

    Options (see the module docstring for PATH and the configuration):

    ==================  ==================  ======================================================
    ``cfg``             (one of the two)    the mmWave SDK ``.cfg`` the radar ran
    ``setup``                               mmWave Studio's ``.setup.json`` or ``.mmwave.json``
    ``device``          from the setup,     xwr16xx, xwr18xx, xwr68xx (2-lane), xwr14xx (4-lane)
                        else xwr16xx
    ``complex``         from the config,    IQ capture (0 = real-only)
                        else 1
    ``iq_swap``         from the setup,     Q before I
                        else 0
    ``speed``           1                   1 = the recorded frame rate, X = X times faster,
                                            0 = as fast as frames are read
    ``clutter_tau_s``   0 (off)             static-clutter time constant, see `ClutterFilter`
    ``radar_id``        radar0              id of the frames
    ==================  ==================  ======================================================

    After ``open``: ``paths`` (the files), ``layout`` (`RawLayout`), ``frame_bytes``,
    ``frames_total``, ``config``, ``frame_period_s``. ``read_frame`` waits (with the injected
    ``sleep``) until a frame is due, but never longer than its timeout (then it returns None,
    status "no data"); ``exhausted`` is set when the last frame has been delivered.
    """

    kind = KIND
    OPTIONS = {
        "cfg": str,
        "setup": str,
        "device": str,
        "complex": bool,
        "iq_swap": bool,
        "speed": float,
        "clutter_tau_s": float,
        "radar_id": str,
    }
    DEFAULTS = {
        "device": "xwr16xx",
        "complex": True,
        "iq_swap": False,
        "speed": 1.0,
        "clutter_tau_s": 0.0,
        "radar_id": "radar0",
    }

    def _open(self) -> None:
        if len(self.spec.args) != 1:
            raise SourceError(
                f"{KIND}: expected one recording "
                f"({KIND}:adc_data_Raw_0.bin,cfg=FILE.cfg), got "
                f"{len(self.spec.args)} file names"
            )
        o = take_options(self.spec, self.OPTIONS, self.DEFAULTS)
        if not (o["speed"] >= 0 and math.isfinite(o["speed"])):
            raise SourceError(f"{KIND}: speed={o['speed']} must be >= 0 (0 = as fast as possible)")
        self.paths = raw_files(self.spec.args[0])
        self.layout = read_layout(o, set(self.spec.options))
        self._clutter = clutter_filter(KIND, o["clutter_tau_s"], self.layout.frame_period_s)
        self._parts = _Parts(self.paths)
        self.frame_bytes = self.layout.frame_bytes
        total = self._parts.total_bytes
        if total % self.frame_bytes or total == 0:
            self._parts.close()
            raise SourceError(_misfit(total, self.layout, self._parts.describe()))
        self.frames_total = total // self.frame_bytes
        self.speed = o["speed"]
        self.config = self.layout.config
        self.frame_period_s = self.layout.frame_period_s
        self._buf = np.empty(self.frame_bytes, dtype=np.uint8)
        self._words = self._buf.view("<i2")
        self._seq = 0
        self._t0_ns = self.clock()
        self._pace0_ns: int | None = None  # the clock at the first read: frame 0 is due then
        self._status.state = SourceState.NO_DATA

    def _read(self, timeout_s: float | None) -> RadarFrame | None:
        seq = self._seq
        period_ns = self.layout.frame_period_ns
        t_sample_ns = self._t0_ns + seq * period_ns
        if self.speed > 0:
            if self._pace0_ns is None:
                self._pace0_ns = self.clock()
            due_ns = self._pace0_ns + int(round(seq * period_ns / self.speed))
            wait_s = (due_ns - self.clock()) / 1e9
            if timeout_s is not None and wait_s > timeout_s:
                self.sleep(max(float(timeout_s), 0.0))
                self._status.state = SourceState.NO_DATA
                return None
            if wait_s > 0:
                self.sleep(wait_s)
        got = self._parts.read_into(seq * self.frame_bytes, self._buf)
        if got != self.frame_bytes:  # the recording changed under us: end it, say why
            self._status.last_error = (
                f"{KIND}: frame {seq}: read {got} of {self.frame_bytes} B "
                "(a file shrank after open)"
            )
            self.exhausted = True
            return None
        lay = self.layout
        frame = frame_from_words(
            self._words,
            self.config,
            lay.device,
            lay.complex,
            lay.iq_swap,
            seq=seq,
            t_sample_ns=t_sample_ns,
            t_publish_ns=max(self.clock(), t_sample_ns),
            clutter=self._clutter,
        )
        self._seq += 1
        self.exhausted = self._seq >= self.frames_total
        return frame

    def _close(self) -> None:
        parts = getattr(self, "_parts", None)
        if parts is not None:
            parts.close()
