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

import time
from collections import deque
from pathlib import Path

from avoid.frames import RadarConfig, RadarFrame
from radar_driver import ti_format
from radar_driver.source import RadarSource, SourceError, SourceState, take_options

PROMPT = b"mmwDemo:/>"


class TiCliError(SourceError):
    """The demo rejected a configuration line, or did not answer it in time."""


def read_cfg_file(path) -> list[str]:
    """The command lines of a ``.cfg`` file: ``%`` comments and blank lines dropped."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError as exc:
        raise SourceError(f"{path}: cannot read the configuration ({exc.strerror or exc})") from None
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
            answer = answer[len(line):].strip()
        if "Error" in answer or "not recognized" in answer:
            raise TiCliError(f"the radar rejected {line!r}: {answer}")
        if "Done" not in answer:
            raise TiCliError(f"unexpected answer to {line!r}: {answer or 'nothing'}")
        answers.append(answer)
    return answers


def _infer_info(packet, device: str, sdk: int):
    """A `CfgInfo` from the TLV sizes of a packet, when no cfg file was given: range bins from
    the range profile, azimuth antennas from the heatmap; chirp timing from `RadarConfig`."""
    profile = packet.tlv(ti_format.TLV_RANGE_PROFILE)
    if not profile:
        return None
    n_bins = len(profile) // 2
    heat = packet.tlv(ti_format.TLV_AZIMUTH_STATIC_HEATMAP)
    n_virtual = len(heat) // (4 * n_bins) if heat else 4
    n_rx = min(4, max(n_virtual, 1))
    config = RadarConfig(n_samples=n_bins, n_rx=n_rx, n_tx=max(n_virtual // n_rx, 1))
    tlvs = frozenset(t for t in (ti_format.TLV_RANGE_PROFILE, ti_format.TLV_AZIMUTH_STATIC_HEATMAP)
                     if packet.tlv(t))
    return ti_format.CfgInfo(config=config, n_adc_samples=n_bins, n_range_bins=n_bins,
                             n_doppler_bins=config.n_chirps, n_virtual_azimuth=n_virtual,
                             n_tx_elevation=0, tlvs=tlvs, frame_period_ms=100.0,
                             sdk3=sdk >= 3)


class _TiStream(RadarSource):
    """Shared part of the two TI sources: the framer and the packet -> frame conversion."""

    OPTIONS = {"device": str, "sdk": int, "cfg": str, "radar_id": str}
    MAX_PENDING = 4  # frames kept when the reader falls behind (older ones are dropped)

    def _setup_format(self, opts: dict, lines: list[str] | None) -> None:
        device = opts.get("device", "xwr18xx")
        if device not in ti_format.DEVICES:
            raise SourceError(f"{self.kind}: unknown device {device!r}; known: "
                              f"{', '.join(ti_format.DEVICES)}")
        self.device = device
        self.sdk = opts.get("sdk") or ti_format.DEVICES[device].default_sdk
        self.info = ti_format.parse_cfg(lines, device=device) if lines else None
        if self.info is not None:
            self.config = self.info.config
            self.frame_period_s = self.info.frame_period_ms / 1000.0
        self.radar_id = opts.get("radar_id", "radar0")
        self._base_resyncs = self._base_discarded = self._base_dropped = self._mismatches = 0
        self._flooded = 0
        self.framer = None
        self._new_framer()
        self._pending: deque[RadarFrame] = deque()

    def _counters(self) -> None:
        st = self._status
        st.resyncs = self._base_resyncs + self.framer.resyncs
        st.bytes_discarded = self._base_discarded + self.framer.bytes_discarded
        st.dropped_frames = (self._base_dropped + self.framer.dropped_frames + self._mismatches
                             + self._flooded)

    def _new_framer(self) -> None:
        """A fresh framer for a new stream (after a reconnect); its counts carry over."""
        old = getattr(self, "framer", None)
        if old is not None:
            self._base_resyncs += old.resyncs
            self._base_discarded += old.bytes_discarded
            self._base_dropped += old.dropped_frames
        self.framer = ti_format.PacketFramer(self.device)

    def _ingest(self, data: bytes) -> None:
        now = self.clock()
        for packet in self.framer.feed(data):
            if self.info is None:
                self.info = _infer_info(packet, self.device, self.sdk)
                if self.info is None:
                    continue  # no range profile to size the frame from
                self.config = self.info.config
            try:
                frame = ti_format.packet_to_frame(packet, self.info, self.device, self.sdk,
                                                  radar_id=self.radar_id, t_sample_ns=now,
                                                  t_publish_ns=now)
            except ti_format.TiFormatError as exc:  # the stream does not match the cfg
                self._status.dropped_frames += 1
                self._mismatches += 1
                self._status.last_error = str(exc)
                continue
            if frame is not None:
                self._pending.append(frame)
                if len(self._pending) > self.MAX_PENDING:  # a flood: the newest frames win
                    self._pending.popleft()
                    self._flooded += 1
        self._counters()


class TiCaptureSource(_TiStream):
    """``ti-capture:FILE[,device=xwr14xx,sdk=2,cfg=FILE.cfg,chunk=4096]``: a data-port capture.

    Without ``cfg`` the range-bin count and antennas come from the first packet's TLVs and the
    chirp parameters are the defaults of `RadarConfig` (so the range axis is only right with
    the cfg the capture was made with).
    """

    kind = "ti-capture"

    def _open(self) -> None:
        if len(self.spec.args) != 1:
            raise SourceError("ti-capture: expected one file (ti-capture:FILE)")
        opts = take_options(self.spec, {**self.OPTIONS, "chunk": int}, {"chunk": 4096})
        lines = read_cfg_file(opts["cfg"]) if "cfg" in opts else None
        self._setup_format(opts, lines)
        path = self.spec.args[0]
        try:
            self._file = open(path, "rb")
        except OSError as exc:
            raise SourceError(f"ti-capture: {path}: {exc.strerror or exc}") from None
        self._chunk = max(64, opts["chunk"])
        self._status.state = SourceState.NO_DATA

    def _read(self, timeout_s: float | None) -> RadarFrame | None:
        while not self._pending:
            data = self._file.read(self._chunk)
            if not data:
                self.exhausted = True
                return None
            self._ingest(data)
        return self._pending.popleft()

    def _close(self) -> None:
        f = getattr(self, "_file", None)
        if f is not None:
            f.close()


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
            {**self.OPTIONS, "baud": int, "cli_baud": int, "samples": int, "chirps": int,
             "rx": int, "tx": int, "period_ms": float, "retry_s": float, "cli_timeout_s": float,
             "configure": bool},
            {"baud": 921600, "cli_baud": 115200, "samples": 256, "chirps": 32, "rx": 4, "tx": 1,
             "period_ms": 100.0, "retry_s": 0.5, "cli_timeout_s": 2.0, "configure": True},
        )
        self._opts = opts
        if "cfg" in opts:
            lines = read_cfg_file(opts["cfg"])
        else:
            device = opts.get("device", "xwr18xx")
            if device not in ti_format.DEVICES:
                raise SourceError(f"ti-uart: unknown device {device!r}; known: "
                                  f"{', '.join(ti_format.DEVICES)}")
            cfg = RadarConfig(n_samples=opts["samples"], n_chirps=opts["chirps"],
                              n_rx=opts["rx"], n_tx=opts["tx"])
            lines = ti_format.make_cfg(cfg, device, frame_period_ms=opts["period_ms"],
                                       sdk=opts.get("sdk"))
        self.cfg_lines = lines
        self._setup_format(opts, lines)
        self._cli = self._data = None
        self._next_retry = 0.0
        self._connect()  # the first time, failure is the user's to see

    def _connect(self) -> None:
        cli_name, data_name = self.spec.args
        try:
            if self._opts["configure"]:
                self._cli = self._serial.Serial(cli_name, self._opts["cli_baud"], timeout=0.05,
                                                exclusive=True)
            self._data = self._serial.Serial(data_name, self._opts["baud"], timeout=0,
                                             exclusive=True)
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
