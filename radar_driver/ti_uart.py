"""TI mmWave out-of-box demo over its two UARTs, and raw captures of its data port.

- CLI port (115200 8N1): the configuration goes one line at a time; the demo echoes the line,
  answers ``Done`` (or ``Error <n>``, or ``'<cmd>' is not recognized as a CLI command``) and
  prints its prompt ``mmwDemo:/>`` (SDK 3.5
  ``utils/cli/src/cli.c``). `send_config` waits for each answer and fails with the device's
  own text.
- Data port (921600 8N1 by default): the TLV packet stream, framed and decoded by
  `radar_driver.ti_format`.

Sources: ``ti-uart:CLI_PORT,DATA_PORT[,device=xwr18xx,sdk=3,cfg=FILE,...]`` configures the
radar (from our `RadarConfig`, or a user's ``.cfg`` sent verbatim) and reads frames;
``ti-capture:FILE[,device=...,cfg=...]`` replays what ``cat /dev/ttyACM1 > FILE`` recorded,
through the same parser. On a lost device (unplug) the UART source reports "not connected",
retries every ``retry_s`` and, once the ports are back, sends the configuration again.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from pathlib import Path

from avoid.frames import RadarConfig, RadarFrame
from radar_driver import ti_format, ti_signal
from radar_driver.source import RadarSource, SourceError, SourceState, take_options

PROMPT = b"mmwDemo:/>"
log = logging.getLogger("radar_avoid.ti")


class TiCliError(SourceError):
    """The demo rejected a configuration line, or did not answer it in time."""


def read_cfg_file(path) -> list[str]:
    """The command lines of a ``.cfg`` file: ``%`` comments and blank lines dropped."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError as exc:
        raise SourceError(
            f"{path}: cannot read the configuration ({exc.strerror or exc})"
        ) from None
    lines = []
    for raw in text.splitlines():
        line = raw.split("%", 1)[0].strip()
        if line:
            lines.append(line)
    if not lines:
        raise SourceError(f"{path}: no configuration commands in the file")
    return lines


def send_config(port, lines: list[str], timeout_s: float = 2.0) -> list[str]:
    """Send ``lines`` to the demo's CLI ``port`` (a pyserial-like object), one at a time.

    Each line waits for the prompt; an answer with ``Error`` or ``not recognized`` raises
    `TiCliError` with the device's own text, no prompt within ``timeout_s`` raises it with
    what was received. Returns the answers, one per line.
    """
    answers = []
    port.reset_input_buffer()
    for line in lines:
        port.write(line.encode("ascii", "replace") + b"\n")
        buf = bytearray()
        deadline = time.monotonic() + timeout_s
        while PROMPT not in buf:
            if time.monotonic() > deadline:
                got = buf.decode("ascii", "replace").strip() or "nothing"
                raise TiCliError(f"no answer to {line!r} within {timeout_s:g} s (got: {got})")
            chunk = port.read(max(1, port.in_waiting))
            buf += chunk
        text = buf[: buf.index(PROMPT)].decode("ascii", "replace")
        # the echo of the command comes first; the rest is the demo's answer
        answer = " ".join(s.strip() for s in text.replace("\r", "\n").split("\n") if s.strip())
        if answer.startswith(line):
            answer = answer[len(line) :].strip()
        if "Error" in answer or "not recognized" in answer:
            raise TiCliError(f"the radar rejected {line!r}: {answer}")
        if "Done" not in answer:
            raise TiCliError(f"unexpected answer to {line!r}: {answer or 'nothing'}")
        answers.append(answer)
    return answers


def _infer_info(packet, device: str, sdk, frame_period_s: float | None = None):
    """A `CfgInfo` from the TLV sizes of a packet, when no cfg file was given: range bins from
    the range profile, azimuth antennas from the heatmap; chirp timing from `RadarConfig`;
    the frame period measured on the radar's clock when known (else 100 ms)."""
    profile = packet.tlv(ti_format.TLV_RANGE_PROFILE)
    if not profile:
        return None
    n_bins = len(profile) // 2
    heat = packet.tlv(ti_format.TLV_AZIMUTH_STATIC_HEATMAP)
    n_virtual = len(heat) // (4 * n_bins) if heat else 4
    n_rx = min(4, max(n_virtual, 1))
    config = RadarConfig(n_samples=n_bins, n_rx=n_rx, n_tx=max(n_virtual // n_rx, 1))
    tlvs = frozenset(
        t
        for t in (ti_format.TLV_RANGE_PROFILE, ti_format.TLV_AZIMUTH_STATIC_HEATMAP)
        if packet.tlv(t)
    )
    period_ms = 1e3 * frame_period_s if frame_period_s else 100.0
    return ti_format.CfgInfo(
        config=config,
        n_adc_samples=n_bins,
        n_range_bins=n_bins,
        n_doppler_bins=config.n_chirps,
        n_virtual_azimuth=n_virtual,
        n_tx_elevation=0,
        tlvs=tlvs,
        frame_period_ms=period_ms,
        sdk3=float(sdk) >= 3,
    )


def _sdk_option(text):
    """``sdk=3`` (a major: int) or ``sdk=2.1`` (major.minor: float), as `profile_scale`
    takes them."""
    value = float(text)
    return int(value) if value == int(value) and "." not in str(text) else value


_sdk_option.__name__ = "SDK version (3 or 2.1)"  # how take_options names the expected type


class _TiStream(RadarSource):
    """Shared part of the two TI sources: the framer and the packet -> frame conversion.

    Counters: ``dropped_frames`` are the gaps in the radar's frame numbers (frames it made
    that never came), ``shed_frames`` frames that came but were shed because the reader fell
    behind (live only: the queue holds `LIVE_QUEUE_FRAMES`, the newest win), ``bad_frames``
    packets whose TLVs do not match the cfg. The SDK (which sets the profile's scaling) is
    ``sdk=`` when given, else the first packet's header version (`ti_format.sdk_of_version`).
    """

    OPTIONS = {"device": str, "sdk": _sdk_option, "cfg": str, "radar_id": str}
    LIVE_QUEUE_FRAMES = 4
    queue_frames: int | None = LIVE_QUEUE_FRAMES  # None: keep every frame (a file)

    def _setup_format(self, opts: dict, lines: list[str] | None) -> None:
        device = opts.get("device", "xwr18xx")
        if device not in ti_format.DEVICES:
            raise SourceError(
                f"{self.kind}: unknown device {device!r}; known: {', '.join(ti_format.DEVICES)}"
            )
        self.device = device
        self.sdk_option = opts.get("sdk")
        self.sdk = self.sdk_option or ti_format.DEVICES[device].default_sdk
        self._sdk_known = self.sdk_option is not None
        self.info = ti_format.parse_cfg(lines, device=device) if lines else None
        self.cfg_period_s = None
        if self.info is not None:
            self.config = self.info.config
            self.frame_period_s = self.cfg_period_s = self.info.frame_period_ms / 1000.0
        self.radar_id = opts.get("radar_id", "radar0")
        self._base_resyncs = self._base_discarded = self._base_dropped = 0
        self.framer = None
        self._new_framer()
        self._pending: deque[RadarFrame] = deque()

    def _counters(self) -> None:
        st = self._status
        st.resyncs = self._base_resyncs + self.framer.resyncs
        st.bytes_discarded = self._base_discarded + self.framer.bytes_discarded
        st.dropped_frames = self._base_dropped + self.framer.dropped_frames

    def _new_framer(self) -> None:
        """A fresh framer for a new stream (after a reconnect); its counts carry over."""
        old = getattr(self, "framer", None)
        if old is not None:
            self._base_resyncs += old.resyncs
            self._base_discarded += old.bytes_discarded
            self._base_dropped += old.dropped_frames
        self.framer = ti_format.PacketFramer(self.device)

    def _stamp(self, packet, arrival_ns: int) -> int:
        """``t_sample_ns`` of a packet's frame: its arrival (a live radar)."""
        return arrival_ns

    def _ingest(self, data: bytes) -> None:
        now = self.clock()
        for packet in self.framer.feed(data):
            if not self._sdk_known:
                try:
                    self.sdk = ti_format.sdk_of_version(packet.version)
                    self._sdk_known = True
                except ti_format.TiFormatError as exc:
                    self._status.bad_frames += 1
                    self._status.last_error = str(exc)
                    continue
            if self.info is None:
                self.info = _infer_info(packet, self.device, self.sdk, self.frame_period_s)
                if self.info is None:
                    continue  # no range profile to size the frame from
                self.config = self.info.config
            t_sample = self._stamp(packet, now)
            try:
                frame = ti_signal.packet_to_frame(
                    packet,
                    self.info,
                    self.device,
                    self.sdk,
                    radar_id=self.radar_id,
                    t_sample_ns=t_sample,
                    t_publish_ns=max(now, t_sample),
                )
            except ti_format.TiFormatError as exc:  # the stream does not match the cfg
                self._status.bad_frames += 1
                self._status.last_error = str(exc)
                continue
            if frame is not None:
                self._pending.append(frame)
                if self.queue_frames is not None and len(self._pending) > self.queue_frames:
                    self._pending.popleft()  # the reader fell behind: the newest frames win
                    self._status.shed_frames += 1
                    if (
                        self._status.shed_frames in (1, 10, 100)
                        or self._status.shed_frames % 1000 == 0
                    ):
                        log.warning(
                            "%s: reader behind the radar, %d frame(s) shed so far",
                            self.kind,
                            self._status.shed_frames,
                        )
        self._counters()


class TiCaptureSource(_TiStream):
    """``ti-capture:FILE[,device=xwr16xx,sdk=2.1,cfg=FILE.cfg,speed=1,chunk=4096]``: a
    recording of a TI data port (``cat /dev/ttyACM1 > FILE``, or TI's mmWave Demo
    Visualizer "Record"), through the same parser as the live radar.

    Every complete packet of the file is a frame, in order; a cut first or last packet (a
    recording started or stopped mid-packet) is counted in ``partial_packets``, not as a loss;
    ``dropped_frames`` counts the gaps in the radar's frame numbers.

    Frames are stamped on the radar's clock: ``t_sample_ns`` is the time at ``open`` plus
    (frame number - the first's) x the cfg's frame period, or, without ``cfg``, plus the
    header's timeCpuCycles since the first packet at `ti_format.CPU_CYCLES_HZ` (32-bit
    wraps unwrapped). ``speed=1`` (the default) delivers them at the recorded rate,
    ``speed=X`` X times faster, ``speed=0`` as fast as they are read, as ``mcap:`` replays.

    Without ``cfg`` the range-bin count and antennas come from the first packet's TLVs, the
    frame period from the clock, and the chirp parameters are the defaults of `RadarConfig`
    (so the range axis is only right with the cfg the capture was made with). `SourceError`
    at ``open`` for a file with no TI packet, or with packets but no range profile (TLV 2).
    """

    kind = "ti-capture"
    queue_frames = None
    SCAN_PACKETS = 16  # packets read at open: the SDK, the frame period, a range profile

    def _open(self) -> None:
        if len(self.spec.args) != 1:
            raise SourceError("ti-capture: expected one file (ti-capture:FILE)")
        opts = take_options(
            self.spec, {**self.OPTIONS, "chunk": int, "speed": float}, {"chunk": 4096, "speed": 1.0}
        )
        if opts["speed"] < 0:
            raise SourceError(f"ti-capture: speed must be >= 0, got {opts['speed']:g}")
        lines = read_cfg_file(opts["cfg"]) if "cfg" in opts else None
        self._setup_format(opts, lines)
        path = self.spec.args[0]
        try:
            self._file = open(path, "rb")
        except OSError as exc:
            raise SourceError(f"ti-capture: {path}: {exc.strerror or exc}") from None
        self._chunk = max(64, opts["chunk"])
        self._speed = opts["speed"]
        self._scan(path)
        self._t0_ns = self.clock()
        self._first = None  # (frame number, unwrapped cycles) of the first packet
        self._cycles = None  # (last raw 32-bit value, unwrapped)
        self._leading_checked = False
        self._status.state = SourceState.NO_DATA

    def _scan(self, path: str) -> None:
        """Read the first packets (all of them if none has a range profile): the SDK of the
        header, the frame period on the radar's clock; refuse a file that cannot give a
        frame. Then back to the file's start."""
        framer = ti_format.PacketFramer(self.device)
        packets, with_profile, kinds = [], 0, set()
        n_packets = 0
        while with_profile < self.SCAN_PACKETS:
            data = self._file.read(1 << 16)
            if not data:
                break
            for packet in framer.feed(data):
                n_packets += 1
                kinds.update(packet.tlvs)
                if len(packets) < self.SCAN_PACKETS:
                    packets.append(packet)
                with_profile += ti_format.TLV_RANGE_PROFILE in packet.tlvs
        self._file.seek(0)
        if not n_packets:
            raise SourceError(
                f"ti-capture: {path}: no TI packet in the file (device={self.device}: "
                f"{ti_format.DEVICES[self.device].header_bytes}-byte headers; is device= right?)"
            )
        if not with_profile:
            tlvs = ", ".join(str(t) for t in sorted(kinds)) or "none"
            raise SourceError(
                f"ti-capture: {path}: {n_packets} packets and no range profile (TLV 2; TLVs "
                f"present: {tlvs}): the radar was configured without it; set logMagRange to 1 "
                "in the cfg's guiMonitor line (e.g. guiMonitor -1 1 1 0 0 0 1)"
            )
        if not self._sdk_known:
            try:
                self.sdk = ti_format.sdk_of_version(packets[0].version)
            except ti_format.TiFormatError as exc:
                raise SourceError(f"ti-capture: {path}: {exc}") from None
            self._sdk_known = True
        if self.cfg_period_s is None:
            self.frame_period_s = _period_from_cycles(packets)

    def _stamp(self, packet, arrival_ns: int) -> int:
        raw = int(packet.time_cpu_cycles) & 0xFFFFFFFF
        if self._cycles is None:
            unwrapped = raw
        else:
            unwrapped = self._cycles[1] + ((raw - self._cycles[0]) & 0xFFFFFFFF)
        self._cycles = (raw, unwrapped)
        if self._first is None:
            self._first = (int(packet.frame_number), unwrapped)
        if self.cfg_period_s is not None:
            dt_s = (int(packet.frame_number) - self._first[0]) * self.cfg_period_s
        else:
            dt_s = (unwrapped - self._first[1]) / ti_format.CPU_CYCLES_HZ
        return self._t0_ns + int(round(dt_s * 1e9))

    def _read(self, timeout_s: float | None) -> RadarFrame | None:
        while not self._pending:
            data = self._file.read(self._chunk)
            if not data:
                if self.framer.buffered_bytes:  # a cut last packet
                    self._status.partial_packets += 1
                    self.framer.reset()
                self.exhausted = True
                return None
            self._ingest(data)
            if not self._leading_checked and self.framer.packets:
                self._leading_checked = True
                if self.framer.resyncs and self.framer.bytes_discarded:
                    # the recording started mid-packet: a cut first packet, not a resync
                    self._status.partial_packets += 1
                    self.framer.resyncs -= 1
                    self._counters()
        frame = self._pending[0]
        if self._speed > 0:
            due_ns = self._t0_ns + (frame.t_sample_ns - self._t0_ns) / self._speed
            wait_s = (due_ns - self.clock()) / 1e9
            if timeout_s is not None and wait_s > timeout_s:
                self.sleep(max(timeout_s, 0.0))
                return None
            if wait_s > 0:
                self.sleep(wait_s)
        return self._pending.popleft()

    def _close(self) -> None:
        f = getattr(self, "_file", None)
        if f is not None:
            f.close()


def _period_from_cycles(packets) -> float | None:
    """The frame period [s] of consecutive packets: the median timeCpuCycles step per frame
    number step, at `ti_format.CPU_CYCLES_HZ` (None with fewer than two packets)."""
    steps = []
    for a, b in zip(packets, packets[1:]):
        frames = int(b.frame_number) - int(a.frame_number)
        if frames > 0:
            cycles = (int(b.time_cpu_cycles) - int(a.time_cpu_cycles)) & 0xFFFFFFFF
            steps.append(cycles / frames / ti_format.CPU_CYCLES_HZ)
    if not steps:
        return None
    steps.sort()
    period = steps[len(steps) // 2]
    return period if period > 0 else None


class TiUartSource(_TiStream):
    """``ti-uart:CLI_PORT,DATA_PORT[,device=,sdk=,cfg=,baud=921600,cli_baud=115200,...]``.

    Without ``cfg``, the configuration is generated (`radar_driver.ti_format.make_cfg`) from
    ``samples``, ``chirps``, ``rx``, ``tx`` and ``period_ms``; ``configure=0`` only listens
    (a radar configured by someone else). The first connection must succeed (`SourceError`
    otherwise, e.g. a missing or busy port or a rejected line); later losses are retried.
    """

    kind = "ti-uart"

    def _open(self) -> None:
        import serial  # pyserial

        self._serial = serial
        if len(self.spec.args) != 2:
            raise SourceError("ti-uart: expected two ports, ti-uart:CLI_PORT,DATA_PORT")
        opts = take_options(
            self.spec,
            {
                **self.OPTIONS,
                "baud": int,
                "cli_baud": int,
                "samples": int,
                "chirps": int,
                "rx": int,
                "tx": int,
                "period_ms": float,
                "retry_s": float,
                "cli_timeout_s": float,
                "configure": bool,
            },
            {
                "baud": 921600,
                "cli_baud": 115200,
                "samples": 256,
                "chirps": 32,
                "rx": 4,
                "tx": 1,
                "period_ms": 100.0,
                "retry_s": 0.5,
                "cli_timeout_s": 2.0,
                "configure": True,
            },
        )
        self._opts = opts
        if "cfg" in opts:
            lines = read_cfg_file(opts["cfg"])
        else:
            device = opts.get("device", "xwr18xx")
            if device not in ti_format.DEVICES:
                raise SourceError(
                    f"ti-uart: unknown device {device!r}; known: {', '.join(ti_format.DEVICES)}"
                )
            cfg = RadarConfig(
                n_samples=opts["samples"], n_chirps=opts["chirps"], n_rx=opts["rx"], n_tx=opts["tx"]
            )
            lines = ti_format.make_cfg(
                cfg, device, frame_period_ms=opts["period_ms"], sdk=opts.get("sdk")
            )
        self.cfg_lines = lines
        self._setup_format(opts, lines)
        self._cli = self._data = None
        self._next_retry = 0.0
        self._connect()  # the first time, failure is the user's to see

    def _connect(self) -> None:
        cli_name, data_name = self.spec.args
        try:
            if self._opts["configure"]:
                self._cli = self._serial.Serial(
                    cli_name, self._opts["cli_baud"], timeout=0.05, exclusive=True
                )
            self._data = self._serial.Serial(
                data_name, self._opts["baud"], timeout=0, exclusive=True
            )
            if self._cli is not None:
                send_config(self._cli, self.cfg_lines, self._opts["cli_timeout_s"])
        except (self._serial.SerialException, OSError) as exc:
            self._drop()
            raise SourceError(f"ti-uart: {exc}") from None
        except TiCliError:
            self._drop()
            raise
        self._new_framer()  # a new stream starts clean
        self._status.state = SourceState.NO_DATA

    def _drop(self) -> None:
        for port in (self._cli, self._data):
            if port is not None:
                try:
                    port.close()
                except (self._serial.SerialException, OSError):
                    pass
        self._cli = self._data = None
        self._status.state = SourceState.NOT_CONNECTED

    def _read(self, timeout_s: float | None) -> RadarFrame | None:
        deadline = time.monotonic() + (timeout_s if timeout_s is not None else 1.0)
        while not self._pending:
            now = time.monotonic()
            if now >= deadline:
                if self._data is not None:
                    self._status.state = SourceState.NO_DATA
                return None
            if self._data is None:
                if now >= self._next_retry:
                    self._next_retry = now + self._opts["retry_s"]
                    try:
                        self._connect()
                        self._status.reconnects += 1
                    except SourceError as exc:
                        self._status.last_error = str(exc)
                        continue
                else:
                    time.sleep(min(0.05, deadline - now))
                continue
            try:
                waiting = self._data.in_waiting
                data = self._data.read(waiting) if waiting else b""
            except (self._serial.SerialException, OSError) as exc:
                self._status.last_error = f"data port lost: {exc}"
                self._drop()
                continue
            if data:
                self._ingest(data)
            else:
                time.sleep(min(0.002, max(deadline - time.monotonic(), 0)))
        self._status.state = SourceState.OK
        return self._pending.popleft()

    def _close(self) -> None:
        if getattr(self, "_cli", None) is not None:
            try:  # stop the radar, but do not hang a shutdown on a radar that does not answer
                send_config(self._cli, ["sensorStop"], timeout_s=0.5)
            except (self._serial.SerialException, OSError, TiCliError):
                pass
        if hasattr(self, "_data"):
            self._drop()
