"""TI DCA1000EVM raw-ADC capture over UDP: commands, data packets, frame assembly, DSP.

The DCA1000EVM takes the LVDS ADC stream of an mmWave sensor and sends it over Ethernet
(the TI DCA1000EVM user guide, spruij4a, section 5, as read through RadarML/xwr ``src/xwr/capture/types.py`` and
PreSenseRadar/OpenRadar ``mmwave/dataloader/adc.py``):

- config: UDP port 4096, host -> FPGA ``u16 0xA55A, u16 cmd, u16 len, payload, u16 0xEEAA``,
  FPGA -> host an 8-byte response ``u16 0xA55A, u16 cmd, u16 status (0 = ok), u16 0xEEAA``;
- data: UDP port 4098, ``u32 sequence number (from 1), 48-bit byte count (payload bytes sent
  before this packet), int16 LE ADC words``, all little-endian.

Frame assembly (`FrameAssembler`) places each payload at its byte count, so frames need not
align to packets (the paper's 524,288-byte frame is 360.09 packets of 1456 B). Lost packets are
found from the sequence numbers (gaps) and the byte counts (bytes of a frame never written);
their bytes stay zero and the frame is delivered flagged incomplete (`RadarFrame.complete`
False; the source's ``assembler.last_missing`` says how many bytes).

Sample orders (`radar_driver.dca1000_signal.deinterleave`): 2-lane parts (xWR16xx/18xx/68xx) send ``I0 I1 Q0 Q1 ...``
("IIQQ"), Q first with ``iq_swap``; 4-lane parts (xWR14xx) send per sample
``I_rx0..I_rx3 Q_rx0..Q_rx3``; real-only capture has one word per sample and lane.

`Dca1000Source` is the ``dca1000[:key=value,...]`` source: it binds the two UDP ports, sends the
start-record sequence (``start=1``), receives in a background thread and turns each assembled
frame into a `RadarFrame` (range FFT, zero-Doppler bins, profile) in `read_frame`.
"""

from __future__ import annotations

import collections
import errno
import math
import socket
import struct
import sys
import threading
import time

import numpy as np

from avoid.errors import InputError
from avoid.frames import RadarConfig, RadarFrame
from radar_driver.dca1000_signal import (
    check_layout,
    clutter_filter,
    frame_bytes,
    frame_from_words,
    lvds_lanes,
)
from radar_driver.source import RadarSource, SourceError, SourceSpec, SourceState, take_options

__all__ = [
    "CMD_RESET_FPGA",
    "CMD_RESET_RADAR",
    "CMD_CONFIG_FPGA",
    "CMD_START_RECORD",
    "CMD_STOP_RECORD",
    "CMD_SYSTEM_ALIVENESS",
    "CMD_CONFIG_RECORD",
    "CMD_READ_FPGA_VERSION",
    "DATA_HEADER_BYTES",
    "DEFAULT_PAYLOAD_BYTES",
    "Dca1000ProtocolError",
    "FrameAssembler",
    "Dca1000Source",
    "encode_command",
    "decode_command",
    "decode_response",
    "encode_response",
    "encode_data_packet",
    "parse_data_packet",
    "encode_frame_packets",
    "config_fpga_payload",
    "config_record_payload",
]

# -- commands (reference section 4, xwr types.py / defines.py, TI spruij4a section 5) ------------
HEADER = 0xA55A
FOOTER = 0xEEAA
CMD_RESET_FPGA = 0x01
CMD_RESET_RADAR = 0x02
CMD_CONFIG_FPGA = 0x03
CMD_CONFIG_EEPROM = 0x04
CMD_START_RECORD = 0x05
CMD_STOP_RECORD = 0x06
CMD_SYSTEM_ALIVENESS = 0x09
CMD_ASYNC_STATUS = 0x0A
CMD_CONFIG_RECORD = 0x0B
CMD_READ_FPGA_VERSION = 0x0E
MAX_PAYLOAD_BYTES = 504  # payload_len < 504
RESPONSE_BYTES = 8

DATA_HEADER_BYTES = 10  # u32 sequence + 48-bit byte count
DEFAULT_PAYLOAD_BYTES = 1456  # OpenRadar BYTES_IN_PACKET; xwr allows up to 1470
MAX_DATAGRAM_BYTES = 65536
_DATA_HEADER = struct.Struct("<IIH")  # u32 seq, 48-bit byte count as u32 + u16


class Dca1000ProtocolError(InputError):
    """A config or data packet that does not follow the DCA1000 format."""


def encode_command(cmd: int, payload: bytes = b"") -> bytes:
    """One host -> FPGA config packet.

    Parameters
    ----------
    cmd : int
        Command code, e.g. `CMD_START_RECORD` (0x05).
    payload : bytes, optional
        Command body, fewer than 504 bytes.

    Returns
    -------
    bytes
        ``u16 0xA55A, u16 cmd, u16 len(payload), payload, u16 0xEEAA``, little-endian
        (reference section 4: xwr ``types.py Request``, TI DCA1000EVM UG spruij4a section 5).

    Examples
    --------
    >>> encode_command(CMD_START_RECORD).hex()
    '5aa505000000aaee'
    """
    payload = bytes(payload)
    if not 0 <= int(cmd) <= 0xFFFF:
        raise Dca1000ProtocolError(f"command code must fit in 16 bits, got {cmd}")
    if len(payload) >= MAX_PAYLOAD_BYTES:
        raise Dca1000ProtocolError(
            f"command payload must be < {MAX_PAYLOAD_BYTES} B, got {len(payload)}"
        )
    return struct.pack("<HHH", HEADER, int(cmd), len(payload)) + payload + struct.pack("<H", FOOTER)


def decode_command(data: bytes) -> tuple[int, bytes]:
    """``(cmd, payload)`` of a config packet made by `encode_command` (what the FPGA parses).

    Raises `Dca1000ProtocolError` for a wrong header, footer or length.
    """
    data = bytes(data)
    if len(data) < 8:
        raise Dca1000ProtocolError(f"config packet of {len(data)} B is shorter than 8 B")
    header, cmd, n = struct.unpack_from("<HHH", data)
    if header != HEADER:
        raise Dca1000ProtocolError(f"config packet header 0x{header:04X}, expected 0xA55A")
    if len(data) != 8 + n:
        raise Dca1000ProtocolError(
            f"config packet of {len(data)} B, its length field says {8 + n} B"
        )
    (footer,) = struct.unpack_from("<H", data, 6 + n)
    if footer != FOOTER:
        raise Dca1000ProtocolError(f"config packet footer 0x{footer:04X}, expected 0xEEAA")
    return cmd, data[6 : 6 + n]


def encode_response(cmd: int, status: int = 0) -> bytes:
    """The FPGA's 8-byte response ``u16 0xA55A, u16 cmd, u16 status, u16 0xEEAA``."""
    return struct.pack("<HHHH", HEADER, int(cmd), int(status), FOOTER)


def decode_response(data: bytes) -> tuple[int, int]:
    """``(cmd, status)`` of an 8-byte FPGA response; status 0 means success.

    Parameters
    ----------
    data : bytes
        The datagram received on the config port.

    Returns
    -------
    cmd, status : int
        (reference section 4: xwr ``types.py Response``, TI spruij4a section 5).

    Raises
    ------
    Dca1000ProtocolError
        When the datagram is not 8 bytes or its header or footer is wrong.

    Examples
    --------
    >>> decode_response(bytes.fromhex('5aa505000000aaee'))
    (5, 0)
    """
    data = bytes(data)
    if len(data) != RESPONSE_BYTES:
        raise Dca1000ProtocolError(f"FPGA response of {len(data)} B, expected 8 B")
    header, cmd, status, footer = struct.unpack("<HHHH", data)
    if header != HEADER or footer != FOOTER:
        raise Dca1000ProtocolError(
            f"FPGA response framed 0x{header:04X}...0x{footer:04X}, expected 0xA55A...0xEEAA"
        )
    return cmd, status


def config_fpga_payload(device: str) -> bytes:
    """CONFIG_FPGA body: raw log mode, lanes, capture, Ethernet, 16-bit, timer 30 s.

    ``[logMode 1=raw, lvds 1=4-lane|2=2-lane, transfer 1=capture, capture 2=ethernet,
    format 3=16-bit, timer 30]`` (reference section 4, xwr ``api.py configure_fpga``; OpenRadar
    sends the packet-config body here by mistake).
    """
    lanes = lvds_lanes(device)
    return bytes([1, 1 if lanes == 4 else 2, 1, 2, 3, 30])


def config_record_payload(payload_bytes: int = 1470, delay_us: float = 25.0) -> bytes:
    """CONFIG_RECORD body ``u16 maxBytesPerPacket, u16 delay (us * 1000 / 8 ns), u16 0``."""
    ticks = int(round(delay_us * 1000.0 / 8.0))
    if not (0 < payload_bytes <= 1470 and 0 <= ticks <= 0xFFFF):
        raise Dca1000ProtocolError(f"record config out of range: {payload_bytes} B, {delay_us} us")
    return struct.pack("<HHH", payload_bytes, ticks, 0)


# -- data packets -----------------------------------------------------------------------------
def encode_data_packet(seq: int, byte_count: int, payload) -> bytes:
    """One FPGA -> host data packet: ``u32 seq, 48-bit byte count, payload`` (little-endian)."""
    return (
        struct.pack("<I", seq & 0xFFFFFFFF) + int(byte_count).to_bytes(6, "little") + bytes(payload)
    )


def parse_data_packet(data, n_bytes: int | None = None) -> tuple[int, int, memoryview]:
    """``(seq, byte_count, payload)`` of a data packet, without copying the payload.

    Parameters
    ----------
    data : bytes-like
        The datagram (or a receive buffer holding it).
    n_bytes : int, optional
        Datagram length when ``data`` is a larger buffer.

    Returns
    -------
    seq : int
        u32 sequence number (bytes 0-3; from 1).
    byte_count : int
        48-bit count of payload bytes sent before this packet (bytes 4-9).
    payload : memoryview
        The int16 LE ADC words, an even number of bytes (reference section 4: OpenRadar
        ``adc.py _read_data_packet``, xwr ``types.py DataPacket.from_bytes``).
    """
    mv = memoryview(data).cast("B")
    if n_bytes is not None:
        mv = mv[:n_bytes]
    if len(mv) < DATA_HEADER_BYTES:
        raise Dca1000ProtocolError(f"data packet of {len(mv)} B is shorter than its 10 B header")
    if (len(mv) - DATA_HEADER_BYTES) % 2:
        raise Dca1000ProtocolError(
            f"data packet payload of {len(mv) - DATA_HEADER_BYTES} B is not whole int16 words"
        )
    seq, lo, hi = _DATA_HEADER.unpack_from(mv)
    return seq, lo | (hi << 32), mv[DATA_HEADER_BYTES:]


def encode_frame_packets(
    words, start_seq: int = 1, start_byte_count: int = 0, payload_bytes: int = DEFAULT_PAYLOAD_BYTES
) -> list[bytes]:
    """The data packets an FPGA would send for ``words`` (int16), for tests and benchmarks.

    Packets carry ``payload_bytes`` each (the last one less), so a frame whose size is not a
    multiple of the payload ends mid-packet here, where the real FPGA would carry on with the
    next frame in the same packet: stream several frames with `radar_driver.dca1000_signal.interleave` + concatenation to
    reproduce that. Sequence numbers start at ``start_seq`` and byte counts at
    ``start_byte_count``.
    """
    raw = np.ascontiguousarray(words, dtype="<i2").tobytes()
    if payload_bytes <= 0 or payload_bytes % 2:
        raise Dca1000ProtocolError(
            f"payload_bytes must be a positive even number, got {payload_bytes}"
        )
    out = []
    for i, off in enumerate(range(0, len(raw), payload_bytes)):
        out.append(
            encode_data_packet(
                start_seq + i, start_byte_count + off, raw[off : off + payload_bytes]
            )
        )
    return out


# -- frame assembly ---------------------------------------------------------------------------
class _Pending:
    __slots__ = ("index", "buf", "mv", "filled", "offsets")

    def __init__(self, index: int, n_bytes: int):
        self.index = index
        self.buf = np.zeros(n_bytes, dtype=np.uint8)
        self.mv = memoryview(self.buf)
        self.filled = 0
        self.offsets: set[int] = set()


class FrameAssembler:
    """Frames of a DCA1000 stream from its data packets, placed by byte count (pure, no I/O).

    Frame ``i`` holds stream bytes ``[i * frame_bytes, (i + 1) * frame_bytes)``; a packet
    straddling two frames is split (``frame_start = byte_count - byte_count % frame_bytes``,
    reference section 4, as in xwr ``stream()``). Frames are delivered in order:

    - a frame is delivered complete when all its bytes arrived;
    - when a frame completes, older frames still in flight are delivered first, flagged
      incomplete, their missing bytes zero (a packet cannot be that late on a LAN);
    - at most ``max_in_flight`` frames are buffered: a packet of a newer frame pushes the oldest
      out, incomplete (bounded memory);
    - a stream restart (the sequence number falling back to 1 or far behind, the FPGA was
      reset) delivers what is in flight, incomplete, and starts over (``restarts``).

    Joining a running stream (first packet not at a frame boundary and not sequence 1) skips
    the partial first frame (``skipped_partial``), which is not a loss.

    Counters: ``packets``, ``lost_packets`` (sequence numbers not seen, net of late fills),
    ``out_of_order`` (a packet older than the newest one seen, still in time), ``duplicates``,
    ``late_packets`` (for a frame already delivered: dropped), ``incomplete_frames``
    (delivered with missing bytes), ``missing_bytes`` (zero-filled bytes of those),
    ``missing_frames`` (frames without a single packet: not delivered), ``byte_count_errors``
    (consecutive sequence numbers whose byte counts do not follow), ``restarts``.
    """

    REORDER_WINDOW = 8  # a sequence number 1 this far into a stream is a restart
    COUNTERS = (
        "packets",
        "lost_packets",
        "out_of_order",
        "duplicates",
        "late_packets",
        "incomplete_frames",
        "missing_bytes",
        "missing_frames",
        "byte_count_errors",
        "restarts",
        "skipped_partial",
    )

    def __init__(self, frame_bytes: int, max_in_flight: int = 3):
        if frame_bytes <= 0 or frame_bytes % 2:
            raise InputError(f"frame_bytes must be a positive even number, got {frame_bytes}")
        if max_in_flight < 1:
            raise InputError(f"max_in_flight must be >= 1, got {max_in_flight}")
        self.frame_bytes = int(frame_bytes)
        self.max_in_flight = int(max_in_flight)
        for name in self.COUNTERS:
            setattr(self, name, 0)
        self.last_missing: dict[int, int] = {}  # missing bytes of the last delivered frames
        self._reset_stream()

    def _reset_stream(self) -> None:
        self._pending: dict[int, _Pending] = {}
        self._next_index: int | None = None  # the first frame not delivered yet
        self._first_index = 0  # frames before it belong to a partial first frame: ignored
        self._max_seq: int | None = None
        self._last = None  # (seq, byte_count, n) of the newest packet

    @property
    def counters(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.COUNTERS}

    def reset(self) -> list[tuple[int, np.ndarray, bool]]:
        """Deliver the frames in flight (incomplete) and forget the stream."""
        out = self._deliver_until(None)
        self._reset_stream()
        return out

    def add(self, seq: int, byte_count: int, payload) -> list[tuple[int, np.ndarray, bool]]:
        """Add one packet; return the frames it completed or pushed out, oldest first.

        Parameters
        ----------
        seq : int
            Sequence number of the packet.
        byte_count : int
            Payload bytes the FPGA sent before this packet (its stream offset).
        payload : bytes-like
            The packet's ADC bytes (copied into the frame buffer).

        Returns
        -------
        list of (frame_index, words, complete)
            ``words`` is int16[frame_bytes / 2] (owned by the caller), ``complete`` False when
            bytes are missing (zero-filled).
        """
        mv = (
            payload
            if isinstance(payload, memoryview) and payload.format == "B"
            else memoryview(payload).cast("B")
        )
        n = len(mv)
        self.packets += 1
        out: list = []
        if self._max_seq is not None and (
            (seq == 1 and self._max_seq >= self.REORDER_WINDOW)
            or seq + 64 * self.REORDER_WINDOW < self._max_seq
        ):
            self.restarts += 1
            out.extend(self.reset())
        if self._max_seq is None:
            if seq != 1 and byte_count % self.frame_bytes:
                self.skipped_partial += 1
                self._next_index = byte_count // self.frame_bytes + 1
            else:
                self._next_index = byte_count // self.frame_bytes
            self._first_index = self._next_index
            self._max_seq = seq - 1
            self._last = (seq - 1, byte_count, 0)
        # sequence-number bookkeeping
        if seq > self._max_seq:
            if seq > self._max_seq + 1:
                self.lost_packets += seq - self._max_seq - 1
            elif self._last[0] == seq - 1 and self._last[1] + self._last[2] != byte_count:
                self.byte_count_errors += 1
            self._max_seq = seq
            self._last = (seq, byte_count, n)
            newest = True
        else:
            newest = False
        # placement by byte count, split at frame boundaries
        fb = self.frame_bytes
        off, done = byte_count, 0
        placed = duplicate = late = False
        while done < n:
            index, pos = divmod(off, fb)
            take = min(n - done, fb - pos)
            if index < self._first_index:
                placed = True  # the partial first frame of a joined stream: not a loss
            elif index < self._next_index:
                late = True
            else:
                frame = self._pending.get(index)
                if frame is None:
                    out.extend(self._make_room(index))
                    frame = self._pending[index] = _Pending(index, fb)
                if pos in frame.offsets:
                    duplicate = True
                else:
                    frame.offsets.add(pos)
                    frame.mv[pos : pos + take] = mv[done : done + take]
                    frame.filled += take
                    placed = True
                    if frame.filled >= fb:
                        out.extend(self._deliver_until(index))
            off += take
            done += take
        if not newest:
            if duplicate and not placed:
                self.duplicates += 1
            elif late and not placed:
                self.late_packets += 1
            else:
                self.out_of_order += 1
                self.lost_packets = max(0, self.lost_packets - 1)
        return out

    def _make_room(self, index: int) -> list:
        out = []
        while self._pending and index - min(self._pending) >= self.max_in_flight:
            out.extend(self._deliver_until(min(self._pending)))
        return out

    def _deliver_until(self, last: int | None) -> list:
        """Deliver the pending frames up to ``last`` (all when None) in order."""
        out = []
        for index in sorted(self._pending):
            if last is not None and index > last:
                break
            frame = self._pending.pop(index)
            if self._next_index is not None and index > self._next_index:
                self.missing_frames += index - self._next_index
            complete = frame.filled >= self.frame_bytes
            if not complete:
                self.incomplete_frames += 1
                self.missing_bytes += self.frame_bytes - frame.filled
            self.last_missing[index] = self.frame_bytes - frame.filled
            while len(self.last_missing) > 16:
                del self.last_missing[next(iter(self.last_missing))]
            out.append((index, frame.buf.view("<i2"), complete))
            self._next_index = index + 1
        return out


# -- the source -------------------------------------------------------------------------------
def _check_port(name: str, port: int, allow_zero: bool) -> None:
    if not ((0 if allow_zero else 1) <= port <= 65535):
        raise SourceError(
            f"dca1000: {name}={port} is not a UDP port (1..65535"
            f"{', or 0 for any' if allow_zero else ''})"
        )


class Dca1000Source(RadarSource):
    """``dca1000[:key=value,...]``: raw ADC from a TI DCA1000EVM over UDP, as `RadarFrame`.

    Options (defaults from the reference section 4, TI's fixed network setup):

    ==================  ==================  ======================================================
    ``host``            192.168.33.180      the FPGA's address (config commands go there)
    ``bind``            0.0.0.0             local address of both sockets (192.168.33.30 on the LAN)
    ``cfg_port``        4096                the FPGA's config port
    ``cfg_bind_port``   = cfg_port          local config port (the FPGA answers there; 0 = any)
    ``data_port``       4098                local data port (0 = any: read ``data_address``)
    ``device``          xwr16xx             xwr16xx, xwr18xx, xwr68xx (2-lane), xwr14xx (4-lane)
    ``samples``         256                 samples per chirp
    ``chirps``          128                 chirp loops per frame
    ``rx``, ``tx``      4, 1                antennas (TDM-MIMO chirps interleaved by TX)
    ``complex``         1                   IQ capture (0 = real-only)
    ``iq_swap``         0                   Q before I (SampleSwap = 1)
    ``clutter_tau_s``   0 (off)             static-clutter time constant, see `radar_driver.dca1000_signal.ClutterFilter`
    ``start``           1                   send the start-record sequence (0 = just listen)
    ``fpga_timeout_s``  0.5                 wait for each FPGA response
    ``frame_period_s``  1/30                frame period (read timeout, clutter filter)
    ``silence_s``       max(1, 5 periods)   UDP silence after which the link counts as lost, the
                                            start sequence is re-sent (``start=1``) and the
                                            source keeps listening
    ``rcvbuf``          8388608             SO_RCVBUF asked for [B] (what the kernel grants is
                                            reported in ``last_error`` when less)
    ``payload_bytes``   1470                max bytes per packet asked in CONFIG_RECORD
    ``radar_id``        radar0              id of the frames
    ==================  ==================  ======================================================

    Bad options or a port that cannot be bound raise `SourceError` at ``open``. An FPGA that
    does not answer is not an error: the status is "not connected" and the start sequence is
    retried every ``silence_s``. Frames are assembled by a background thread (joined at
    ``close``) and processed in ``read_frame``, which returns None within ``timeout_s``
    (default one frame period) when no frame completed. The newest frames are kept (a queue
    of 4); frames the caller did not collect in time are counted in ``dropped_frames``.
    Incomplete frames are delivered zero-filled with ``complete=False`` and counted in
    ``dropped_frames`` too; ``counters`` has the packet counters of `FrameAssembler`.
    """

    kind = "dca1000"
    OPTIONS = {
        "host": str,
        "bind": str,
        "cfg_port": int,
        "cfg_bind_port": int,
        "data_port": int,
        "device": str,
        "samples": int,
        "chirps": int,
        "rx": int,
        "tx": int,
        "complex": bool,
        "iq_swap": bool,
        "clutter_tau_s": float,
        "start": bool,
        "fpga_timeout_s": float,
        "frame_period_s": float,
        "silence_s": float,
        "rcvbuf": int,
        "payload_bytes": int,
        "radar_id": str,
    }
    DEFAULTS = {
        "host": "192.168.33.180",
        "bind": "0.0.0.0",
        "cfg_port": 4096,
        "data_port": 4098,
        "device": "xwr16xx",
        "samples": 256,
        "chirps": 128,
        "rx": 4,
        "tx": 1,
        "complex": True,
        "iq_swap": False,
        "clutter_tau_s": 0.0,
        "start": True,
        "fpga_timeout_s": 0.5,
        "frame_period_s": 1.0 / 30.0,
        "rcvbuf": 8 << 20,
        "payload_bytes": 1470,
        "radar_id": "radar0",
    }
    QUEUE_FRAMES = 4

    def __init__(self, spec: SourceSpec, clock=None, sleep=None):
        super().__init__(spec, clock, sleep)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cfg_sock = self._data_sock = None
        self.data_address = self.cfg_address = None

    # -- options ---------------------------------------------------------------------------
    def _parse(self) -> dict:
        if self.spec.args:
            raise SourceError(
                f"dca1000: expected key=value options only, got {self.spec.args[0]!r}"
                f"; known: {', '.join(self.OPTIONS)}"
            )
        o = take_options(self.spec, self.OPTIONS, self.DEFAULTS)
        o.setdefault("cfg_bind_port", o["cfg_port"])
        check_layout(
            "dca1000", o["device"], o["complex"], o["samples"], o["chirps"], o["rx"], o["tx"]
        )
        _check_port("cfg_port", o["cfg_port"], False)
        _check_port("cfg_bind_port", o["cfg_bind_port"], True)
        _check_port("data_port", o["data_port"], True)
        for key in ("fpga_timeout_s", "frame_period_s"):
            if not (o[key] > 0 and math.isfinite(o[key])):
                raise SourceError(f"dca1000: {key}={o[key]} must be a positive number")
        clutter_filter("dca1000", o["clutter_tau_s"], o["frame_period_s"])  # checks the value
        o.setdefault("silence_s", max(1.0, 5.0 * o["frame_period_s"]))
        if not o["silence_s"] > 0:
            raise SourceError(f"dca1000: silence_s={o['silence_s']} must be > 0")
        if not 0 < o["payload_bytes"] <= 1470 or o["payload_bytes"] % 2:
            raise SourceError(
                f"dca1000: payload_bytes={o['payload_bytes']} must be even, in 2..1470"
            )
        if o["rcvbuf"] < 0:
            raise SourceError(f"dca1000: rcvbuf={o['rcvbuf']} must be >= 0")
        return o

    def _bind(self, name: str, port: int) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.opts["bind"], port))
        except (OSError, OverflowError) as exc:
            sock.close()
            why = (
                "is in use"
                if getattr(exc, "errno", None) == errno.EADDRINUSE
                else f"cannot be bound ({exc})"
            )
            raise SourceError(f"dca1000: {name} {self.opts['bind']}:{port} {why}") from None
        return sock

    # -- life cycle ------------------------------------------------------------------------
    def _open(self) -> None:
        o = self.opts = self._parse()
        self.config = RadarConfig(
            radar_id=o["radar_id"],
            n_samples=o["samples"],
            n_chirps=o["chirps"],
            n_rx=o["rx"],
            n_tx=o["tx"],
        )
        self.frame_period_s = o["frame_period_s"]
        self.frame_bytes = frame_bytes(o["samples"], o["chirps"], o["rx"], o["tx"], o["complex"])
        try:
            socket.getaddrinfo(o["host"], o["cfg_port"], socket.AF_INET, socket.SOCK_DGRAM)
        except (OSError, UnicodeError) as exc:
            raise SourceError(f"dca1000: host={o['host']!r} is not an address ({exc})") from None
        self._data_sock = self._bind("data_port", o["data_port"])
        try:
            self._cfg_sock = self._bind("cfg_bind_port", o["cfg_bind_port"])
        except SourceError:
            self._data_sock.close()
            raise
        self.data_address = self._data_sock.getsockname()
        self.cfg_address = self._cfg_sock.getsockname()
        self.rcvbuf_bytes = self._set_rcvbuf(o["rcvbuf"])
        self._data_sock.settimeout(min(0.05, o["frame_period_s"]))
        self._cfg_sock.settimeout(o["fpga_timeout_s"])
        self.assembler = FrameAssembler(self.frame_bytes)
        self._clutter = clutter_filter("dca1000", o["clutter_tau_s"], o["frame_period_s"])
        self._queue: collections.deque = collections.deque()
        self._cond = threading.Condition()
        self._queue_dropped = 0
        self._missing_frames_seen = 0
        self._lock = threading.Lock()
        self.fpga_acks = 0
        self._link = "down"  # down | acked (FPGA answered) | up (data flowing)
        self._status.state = SourceState.NOT_CONNECTED
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="dca1000-rx", daemon=True)
        self._thread.start()

    def _set_rcvbuf(self, want: int) -> int:
        if want <= 0:
            return self._data_sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        try:
            self._data_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, want)
        except OSError as exc:
            self._status.last_error = f"SO_RCVBUF {want} B refused ({exc})"
        got = self._data_sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        usable = got // 2 if sys.platform.startswith("linux") else got  # Linux reports 2x
        if usable < want:
            self._status.last_error = (
                f"SO_RCVBUF: asked {want} B, the kernel granted {usable} B"
                " (raise net.core.rmem_max for bursts of big frames)"
            )
        return usable

    def _close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._cfg_sock is not None and self.opts.get("start"):
            try:
                self._cfg_sock.sendto(encode_command(CMD_STOP_RECORD), self._fpga)
            except OSError:
                pass
        for sock in (self._cfg_sock, self._data_sock):
            if sock is not None:
                sock.close()
        self._cfg_sock = self._data_sock = None

    @property
    def _fpga(self) -> tuple[str, int]:
        return (self.opts["host"], self.opts["cfg_port"])

    @property
    def counters(self) -> dict[str, int]:
        """Packet and frame counters of the assembler plus the frames the queue dropped."""
        c = self.assembler.counters
        c["queue_dropped"] = self._queue_dropped
        c["fpga_acks"] = self.fpga_acks
        return c

    # -- config handshake ------------------------------------------------------------------
    def _command(self, cmd: int, payload: bytes = b"") -> bool:
        """Send one command and wait for its response; False (and ``last_error``) otherwise."""
        sock = self._cfg_sock
        try:
            sock.sendto(encode_command(cmd, payload), self._fpga)
            deadline = time.monotonic() + self.opts["fpga_timeout_s"]
            while not self._stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                sock.settimeout(min(left, 0.1))
                try:
                    data, _ = sock.recvfrom(512)
                except TimeoutError:
                    continue
                try:
                    rcmd, status = decode_response(data)
                except Dca1000ProtocolError as exc:
                    self._status.last_error = f"dca1000: {exc}"
                    continue
                if rcmd != cmd:
                    continue  # a late answer to an earlier command
                if status != 0:
                    self._status.last_error = (
                        f"dca1000: FPGA refused command 0x{cmd:02X} (status {status})"
                    )
                    return False
                self.fpga_acks += 1
                return True
        except OSError as exc:
            self._status.last_error = f"dca1000: config port: {exc}"
            return False
        if not self._stop.is_set():
            self._status.last_error = (
                f"dca1000: no answer from the FPGA at "
                f"{self._fpga[0]}:{self._fpga[1]} to command 0x{cmd:02X}"
            )
        return False

    def _start_record(self) -> bool:
        """The start sequence: aliveness, CONFIG_FPGA, CONFIG_RECORD, START_RECORD."""
        o = self.opts
        steps = [
            (CMD_SYSTEM_ALIVENESS, b""),
            (CMD_CONFIG_FPGA, config_fpga_payload(o["device"])),
            (CMD_CONFIG_RECORD, config_record_payload(o["payload_bytes"])),
            (CMD_START_RECORD, b""),
        ]
        for cmd, payload in steps:
            if not self._command(cmd, payload):
                return False
        return True

    # -- receive thread --------------------------------------------------------------------
    def _run(self) -> None:
        o = self.opts
        buf = bytearray(MAX_DATAGRAM_BYTES)
        view = memoryview(buf)
        sock = self._data_sock
        unpack = _DATA_HEADER.unpack_from
        asm = self.assembler
        last_packet = None  # monotonic time of the newest packet
        next_start = 0.0  # when to (re)send the start sequence
        lost = False  # the link was up and went silent
        while not self._stop.is_set():
            now = time.monotonic()
            silent = last_packet is None or now - last_packet > o["silence_s"]
            if silent and o["start"] and now >= next_start:
                acked = self._start_record()
                next_start = time.monotonic() + o["silence_s"]
                if acked and self._link == "down":
                    self._link = "acked"
                    self._status.state = SourceState.NO_DATA
            if last_packet is not None and now - last_packet > o["silence_s"] and not lost:
                lost = True
                self._link = "down"
                self._status.state = SourceState.NOT_CONNECTED
                self._status.last_error = (
                    f"dca1000: no data for {o['silence_s']:.2f} s on "
                    f"{self.data_address[0]}:{self.data_address[1]}"
                )
                self._emit(self.assembler.reset())
            for _ in range(256):  # a burst of packets between housekeeping rounds
                try:
                    n = sock.recv_into(buf)
                except TimeoutError:
                    break
                except OSError as exc:
                    if not self._stop.is_set():
                        self._status.last_error = f"dca1000: data port: {exc}"
                        time.sleep(0.01)
                    break
                if n < DATA_HEADER_BYTES or n % 2:  # parse_data_packet inlined (hot path)
                    self._status.bytes_discarded += n
                    continue
                seq, lo, hi = unpack(buf)
                restarts = asm.restarts
                done = asm.add(seq, lo | (hi << 32), view[DATA_HEADER_BYTES:n])
                if lost or (asm.restarts > restarts and last_packet is not None):
                    self._status.reconnects += 1
                    self._status.resyncs += int(asm.restarts > restarts)
                    lost = False
                last_packet = time.monotonic()
                self._link = "up"
                if done:
                    self._emit(done)

    def _emit(self, done: list) -> None:
        if not done:
            return
        t_ns = self.clock()
        missing = self.assembler.missing_frames  # frames without any packet count as dropped
        self._status.dropped_frames += missing - self._missing_frames_seen
        self._missing_frames_seen = missing
        with self._cond:
            for index, words, complete in done:
                self._queue.append((index, words, complete, t_ns))
                while len(self._queue) > self.QUEUE_FRAMES:
                    self._queue.popleft()
                    self._queue_dropped += 1
                    self._status.dropped_frames += 1
            self._cond.notify()

    # -- reading ---------------------------------------------------------------------------
    def _read(self, timeout_s: float | None) -> RadarFrame | None:
        if self._thread is None:
            raise SourceError("dca1000: read_frame before open")
        wait = self.frame_period_s if timeout_s is None else max(0.0, float(timeout_s))
        with self._cond:
            if not self._queue:
                self._cond.wait(wait)
            item = self._queue.popleft() if self._queue else None
        if item is None:
            self._status.state = (
                SourceState.NOT_CONNECTED if self._link == "down" else SourceState.NO_DATA
            )
            return None
        index, words, complete, t_ns = item
        o = self.opts
        if not complete:
            self._status.dropped_frames += 1
        return frame_from_words(
            words,
            self.config,
            o["device"],
            o["complex"],
            o["iq_swap"],
            seq=index,
            t_sample_ns=t_ns,
            t_publish_ns=self.clock(),
            clutter=self._clutter,
            complete=complete,
        )
