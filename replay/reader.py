"""Flight logs: open, check and read the MCAP files of `replay.logger`, and recover broken ones.

A log is one or more MCAP files (a logger rotates; ``avoid roc logs/*.mcap`` reads many). Each
file is checked when opened, so a bad one fails with one clear line instead of halfway through
a long job:

- missing, empty, not MCAP (bad magic), or truncated (a writer killed before its summary and
  footer: `recover` rebuilds it, ``avoid review --recover BAD --out GOOD``);
- a channel whose ``radar_avoid.*`` schema conflicts with ours (a field number with another
  name or type: a log of an incompatible version). Fields added by other versions are fine,
  as protobuf intends;
- a corrupt chunk (CRC mismatch, garbage) while reading: `LogError` naming the file.

Messages are read in file order, the order the logger wrote them: the replay relies on it
(a vehicle state logged after frame k was applied to frame k + 1), and log times may tie.

A reader of many messages of a few channels (``avoid roc``) takes `FlightLog.spans`: the
summary read with struct and numpy, the chunks read at once, decompressed (lz4, zstd) into one
reused buffer (`ReadBuffers`) and their records walked in C (`avoid.wire_kernel`); where a
chunk or the summary is not plain, the mcap library and the Python walk read it, which give
the same results and raise the same errors (`reference_paths` turns the fast paths off).
"""

from __future__ import annotations

import functools
import io
import os
import struct
import sys
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import numpy as np
import zstandard
from google.protobuf import descriptor_pb2
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader, make_reader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from mcap.summary import Summary
from mcap.writer import Writer

from avoid import wire, wire_kernel
from avoid.errors import InputError

try:  # zlib's CRC-32 (MCAP's), several times faster than zlib's own
    from fastcrc.crc32 import iso_hdlc as crc32
except ImportError:  # pragma: no cover - a declared dependency, zlib's the same numbers
    from zlib import crc32

MCAP_MAGIC = b"\x89MCAP0\r\n"
OUR_PREFIX = wire.PACKAGE + "."

__all__ = [
    "FlightLog",
    "LogError",
    "LogMessage",
    "PayloadSpans",
    "ReadBuffers",
    "RecoverReport",
    "UnfinishedLogError",
    "expand_paths",
    "open_log",
    "recover",
]


class LogError(InputError):
    """A flight log that cannot be read as asked: what is wrong, in one line."""


class UnfinishedLogError(LogError):
    """A log its writer did not finish (no footer or no summary: a power cut, a full disk,
    kill -9): readable up to its last complete chunk with ``avoid review --recover``."""


def parse_frame(payload: bytes, where: str):
    """The protobuf RadarFrame of a logged payload, for readers that take a few fields of
    many frames (`avoid.wire.parse`); `LogError` naming ``where`` (file and topic) when it
    does not parse."""
    try:
        return wire.parse("RadarFrame", payload)
    except InputError:
        raise LogError(f"{where}: a RadarFrame payload does not parse") from None


@dataclass(frozen=True)
class PayloadSpans:
    """The payloads of some channels of a log (`FlightLog.spans`), in file order, in place:
    message i's payload is ``data[start[i]:stop[i]]``, of the channel ``channel[i]``.

    Attributes
    ----------
    data : numpy.ndarray or bytes
        The decompressed chunks that hold the channels, one after the other (uint8).
    topic_of : dict of int to str
        Channel id -> topic of the channels asked for.
    channel, start, stop : numpy.ndarray
        int64 [messages].
    """

    data: np.ndarray | bytes
    topic_of: dict
    channel: np.ndarray
    start: np.ndarray
    stop: np.ndarray


class ReadBuffers:
    """The buffers `FlightLog.spans` reads chunks and decompresses them into, kept for the
    next log by a reader of many (``avoid roc``): each grows to the largest asked for."""

    def __init__(self) -> None:
        self.compressed = np.empty(0, dtype=np.uint8)
        self.decompressed = np.empty(0, dtype=np.uint8)

    def take(self, name: str, size: int) -> np.ndarray:
        """The buffer ``name``, at least ``size`` bytes (a new one if it was smaller; an
        empty one for a size no memory holds, from a damaged index: it then grows as read)."""
        buf = getattr(self, name)
        if buf.size < size:
            try:
                buf = np.empty(size, dtype=np.uint8)
            except (MemoryError, ValueError):
                buf = np.empty(0, dtype=np.uint8)
            setattr(self, name, buf)
        return buf

    @property
    def nbytes(self) -> int:
        return self.compressed.size + self.decompressed.size


#: a chunk record's body up to its compression's name: start and end times, size, CRC, the
#: length of the name; then the name, the data's length and the data
_CHUNK_HEAD = struct.Struct("<QQQII")
_DATA_LENGTH = struct.Struct("<Q")


def _plain_chunk_into(dctx, out: memoryview, at: int, body, indexed_size: int) -> int | None:
    """Decompress the plain chunk record ``body`` (zstd with a reused context straight into
    ``out[at:at + size]``, lz4, or none) and check its CRC; its size, or None where the chunk
    is not plain (another compression, no CRC, a size its index, its record and its data do
    not all say, a decompression error or a CRC mismatch): the mcap library then reads it
    and says what is wrong."""
    try:
        _, _, size, crc, n = _CHUNK_HEAD.unpack_from(body, 0)
        name = bytes(body[32 : 32 + n])
        (length,) = _DATA_LENGTH.unpack_from(body, 32 + n)
        begin = 40 + n
        if crc == 0 or size != indexed_size or begin + length > len(body) or at + size > len(out):
            return None
        data = memoryview(body)[begin : begin + length]
        target = out[at : at + size]
        if name == b"zstd":
            if zstandard.frame_content_size(data) != size:
                return None
            reader = dctx.stream_reader(data, read_size=length + 1)
            got = reader.readinto(target)
            while got < size:
                k = reader.readinto(target[got:])
                if not k:
                    return None
                got += k
        elif name == b"lz4":
            raw = lz4.frame.decompress(data)
            if len(raw) != size:
                return None
            target[:] = raw
        elif name == b"" and length == size:
            target[:] = data
        else:
            return None
        if crc32(target) != crc:
            return None
    except Exception:  # noqa: BLE001 (zstd's, lz4's and struct's errors): mcap judges
        return None
    return size


_SUMMARY_RECORDS = {
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.STATISTICS: Statistics,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex,
    Opcode.METADATA_INDEX: MetadataIndex,
    Opcode.SUMMARY_OFFSET: SummaryOffset,
}
#: the most bytes of chunks `FlightLog.spans` reads at once
READ_WINDOW = 32 << 20
#: the most decompressed bytes of chunks `FlightLog.span_windows` holds at once
DECOMPRESSED_WINDOW = 64 << 20
_CHUNK_INDEX_HEAD = struct.Struct("<QQQQI")  # times, offset and length, offsets' byte length
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offsets, CRC


class _SummaryReader(SeekingReader):
    """mcap's `SeekingReader` with a faster summary: its records read from one read of the
    summary section, chunk indexes (most of it) with struct; the same `Summary`. A summary
    that is not plain (a record cut short or of another kind, a footer elsewhere) is read by
    the mcap library, which says what is wrong."""

    def get_summary(self):
        if self._summary is None:
            try:
                self._summary = _plain_summary(self._stream)
            except Exception:  # noqa: BLE001 (struct's, mcap's, utf-8): the library judges
                self._summary = None
        return self._summary if self._summary is not None else super().get_summary()


def _plain_summary(fh) -> Summary | None:
    """The `Summary` of the MCAP file ``fh`` read plainly, or None (see `_SummaryReader`)."""
    end = fh.seek(0, io.SEEK_END)
    footer_at = end - len(MCAP_MAGIC) - _FOOTER.size
    fh.seek(footer_at)
    opcode, length, start, _, _ = _FOOTER.unpack(fh.read(_FOOTER.size))
    if opcode != Opcode.FOOTER or length != _FOOTER.size - 9 or not 0 < start <= footer_at:
        return None
    fh.seek(start)
    data = fh.read(footer_at - start)
    summary = _LazySummary(data)
    off, n = 0, len(data)
    unpack = struct.unpack_from
    while off < n:
        opcode, length = unpack("<BQ", data, off)
        if off + 9 + length > n:
            return None
        off += 9 + length
        if opcode == Opcode.CHUNK_INDEX:
            summary.index_records.append((off - length, length))
            continue
        body = data[off - length : off]
        kind = _SUMMARY_RECORDS.get(opcode)
        if kind is None:
            return None
        record = kind.read(ReadDataStream(io.BytesIO(body)))
        if kind is Statistics:
            summary.statistics = record
        elif kind is Schema:
            summary.schemas[record.id] = record
        elif kind is Channel:
            summary.channels[record.id] = record
        elif kind is AttachmentIndex:
            summary.attachment_indexes.append(record)
        elif kind is MetadataIndex:
            summary.metadata_indexes.append(record)
    return summary if summary.check() else None


class _LazySummary(Summary):
    """mcap's `Summary` whose chunk indexes (most of a summary) are made when first asked
    for, each by `_chunk_index`; `chunk_table` gives what `FlightLog.spans` needs of them,
    as arrays, without making them. `check` (numpy, all at once) says whether each is plain,
    as `_chunk_index` would find it, before the summary is used."""

    def __init__(self, data: bytes) -> None:
        super().__init__()
        self.data = data
        self.index_records: list[tuple[int, int]] = []  # (body offset in data, length)
        self._made: list | None = None
        self._table: tuple | None = None

    @property
    def chunk_indexes(self) -> list:
        if self._made is None:
            self._made = [_chunk_index(self.data, at, n) for at, n in self.index_records]
        return self._made

    @chunk_indexes.setter
    def chunk_indexes(self, value: list) -> None:
        self._made = value or None  # Summary() starts with an empty list: made when asked

    def check(self) -> bool:
        """Whether every chunk index is plain (and its compression's name UTF-8)."""
        try:
            self._table = _chunk_table(self.data, self.index_records)
        except (ValueError, IndexError, UnicodeDecodeError):
            return False
        return True

    def chunk_table(self, ids) -> tuple[list, list, list]:
        """(start offsets, lengths, uncompressed sizes) of the chunks that hold one of the
        channels ``ids``, in index order."""
        starts, lengths, sizes, record, channel = self._table
        holds = np.zeros(starts.size, dtype=bool)
        holds[record[np.isin(channel, list(ids))]] = True
        return starts[holds].tolist(), lengths[holds].tolist(), sizes[holds].tolist()


def _chunk_table(data: bytes, records: list[tuple[int, int]]) -> tuple:
    """The chunk indexes of ``records`` (body offset in ``data``, length) read with numpy,
    all at once: (start offsets, lengths, uncompressed sizes, and for each of their message
    index entries its record and channel id). ValueError where one is not plain, as
    `_chunk_index` says (a partial entry, a length that is not its layout's, a compression
    name that is not UTF-8)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    at = np.array([r[0] for r in records], dtype=np.int64)
    length = np.array([r[1] for r in records], dtype=np.int64)

    def uint(offsets: np.ndarray, width: int) -> np.ndarray:
        if offsets.size and (offsets.min() < 0 or offsets.max() + width > buf.size):
            raise ValueError("a chunk index past the summary")
        b = buf[offsets[:, None] + np.arange(width)].astype(np.uint64)
        return (b << (np.uint64(8) * np.arange(width, dtype=np.uint64))).sum(axis=1)

    if (length < 48).any():
        raise ValueError("a chunk index cut short")
    n = uint(at + 32, 4).astype(np.int64)
    if (n % 10).any() or (36 + n + 12 > length).any():
        raise ValueError("message index offsets of a partial entry")
    name_length = uint(at + 36 + n + 8, 4).astype(np.int64)
    if (36 + n + 12 + name_length + 16 != length).any():
        raise ValueError("not a plain chunk index")
    names = at + 36 + n + 12
    if at.size:  # the first name decoded once, with the names equal to it (a log has one)
        k = int(name_length[0])
        first = buf[names[0] : names[0] + k]
        same = name_length == k
        same[same] = (buf[names[same, None] + np.arange(k)] == first).all(axis=1)
        str(first.tobytes(), "utf-8")
        for a, b in zip(names[~same].tolist(), (names + name_length)[~same].tolist()):
            str(data[a:b], "utf-8")
    counts = n // 10
    record = np.repeat(np.arange(at.size), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    entry = at[record] + 36 + 10 * (np.arange(record.size) - first)
    return (
        uint(at + 16, 8),
        uint(at + 24, 8),
        uint(names + name_length + 8, 8),
        record,
        uint(entry, 2),
    )


def _chunk_index(data: bytes, at: int, length: int) -> ChunkIndex:
    """`ChunkIndex.read` of the record body ``data[at:at + length]``, with one struct of its
    layout; ValueError (or struct.error) where it is not plain."""
    (n,) = struct.unpack_from("<I", data, at + 32)
    (name_length,) = struct.unpack_from("<I", data, at + 36 + n + 8)
    if n % 10 or 36 + n + 12 + name_length + 16 != length:
        raise ValueError("not a plain chunk index")
    values = _chunk_index_layout(n // 10, name_length).unpack_from(data, at)
    start_ns, end_ns, offset, chunk_length, _ = values[:5]
    pairs = values[5 : 5 + 2 * (n // 10)]
    index_length, _, name, compressed, uncompressed = values[5 + 2 * (n // 10) :]
    return ChunkIndex(
        message_index_offsets=dict(zip(pairs[::2], pairs[1::2])),
        chunk_start_offset=offset,
        chunk_length=chunk_length,
        compression=str(name, "utf-8"),
        compressed_size=compressed,
        message_end_time=end_ns,
        message_index_length=index_length,
        message_start_time=start_ns,
        uncompressed_size=uncompressed,
    )


@functools.lru_cache(maxsize=64)
def _chunk_index_layout(channels: int, name_length: int) -> struct.Struct:
    """The struct of a chunk index of ``channels`` message index offsets and a compression
    name of ``name_length`` bytes (a log has one or two)."""
    return struct.Struct(f"<QQQQI{'HQ' * channels}QI{name_length}sQQ")


@dataclass(frozen=True)
class LogMessage:
    """One logged message: its channel's topic and type, times [ns], sequence, payload bytes.

    ``message_type`` is ours without the package (``"RadarFrame"``) or a foreign schema's
    full name (``"foxglove.LaserScan"``).
    """

    topic: str
    message_type: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    payload: bytes

    def decode(self):
        """The `avoid.frames` message (or protobuf object) of the payload (`wire.decode`)."""
        return wire.decode(self.message_type, self.payload)


def message_type_of(schema: Schema | None) -> str:
    if schema is None:
        return ""
    return schema.name[len(OUR_PREFIX) :] if schema.name.startswith(OUR_PREFIX) else schema.name


def schema_conflicts(schema: Schema) -> list[str]:
    """The field conflicts between a logged ``radar_avoid.*`` schema and ours (empty: fine)."""
    message_type = message_type_of(schema)
    if not schema.name.startswith(OUR_PREFIX) or message_type not in wire.PROTO:
        return []
    if schema.encoding != "protobuf":
        return [f"encoding {schema.encoding!r}, not protobuf"]
    fds = descriptor_pb2.FileDescriptorSet()
    try:
        fds.ParseFromString(schema.data)
    except Exception:  # noqa: BLE001 (protobuf's DecodeError, and others on garbage)
        return ["schema data do not parse"]
    theirs = None
    for fd in fds.file:
        prefix = f"{fd.package}." if fd.package else ""
        for msg in fd.message_type:
            if not isinstance(msg.name, str):  # not UTF-8: protobuf gives bytes
                return ["schema data do not parse (a name that is not UTF-8)"]
            if prefix + msg.name == schema.name:
                theirs = msg
    if theirs is None:
        return [f"no message {schema.name} in its schema"]
    ours = {f.number: f for f in wire.PROTO[message_type].DESCRIPTOR.fields}
    out = []
    for f in theirs.field:
        mine = ours.get(f.number)
        if mine is not None and (mine.name != f.name or mine.type != f.type):
            out.append(
                f"field {f.number} is {f.name!r} (type {f.type}) there, "
                f"{mine.name!r} (type {mine.type}) here"
            )
    return out


def _check_file(path: Path) -> None:
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if path.is_dir():
        raise LogError(f"{path}: is a directory (give its .mcap files)")
    size = path.stat().st_size
    if size == 0:
        raise LogError(f"{path}: empty file, not an MCAP log")
    with open(path, "rb") as fh:
        head = fh.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise LogError(f"{path}: not an MCAP file (bad magic)")
        fh.seek(max(0, size - len(MCAP_MAGIC)))
        tail = fh.read()
    if tail != MCAP_MAGIC or size < 2 * len(MCAP_MAGIC) + 9:
        raise UnfinishedLogError(
            f"{path}: truncated MCAP file (no footer: the writer did not finish); "
            f"recover it with: avoid review --recover {path} --out FIXED.mcap"
        )


class FlightLog:
    """One checked MCAP log file, open for reading. A context manager.

    Attributes
    ----------
    path : Path
    topics : dict of str to str
        Topic -> message type of every channel.
    counts : dict of str to int
        Messages per topic (from the summary).
    start_ns, end_ns : int
        First and last log time [ns] (0, 0 for a file without messages).
    metadata : dict of str to dict
        MCAP metadata records by name (``"radar_avoid"``: version, radar identity, ...).
    attachments : dict of str to bytes
        Attachments by name (``"config.toml"``: the effective config).
    """

    def __init__(self, path):
        self.path = Path(path)
        _check_file(self.path)
        self._fh = open(self.path, "rb")
        try:
            self._reader = _SummaryReader(self._fh, validate_crcs=True)
            self._dctx = zstandard.ZstdDecompressor()
            summary = self._reader.get_summary()
            if summary is None:
                raise UnfinishedLogError(
                    f"{self.path}: MCAP file without a summary; recover "
                    f"it with: avoid review --recover {self.path} --out "
                    "FIXED.mcap"
                )
            self.topics: dict[str, str] = {}
            for ch in summary.channels.values():
                schema = summary.schemas.get(ch.schema_id)
                if schema is not None:
                    bad = schema_conflicts(schema)
                    if bad:
                        raise LogError(
                            f"{self.path}: channel {ch.topic}: schema {schema.name} "
                            f"is from an incompatible version ({bad[0]})"
                        )
                self.topics[ch.topic] = message_type_of(schema)
            stats = summary.statistics
            by_channel = stats.channel_message_counts if stats else {}
            self.counts = {
                summary.channels[cid].topic: n
                for cid, n in by_channel.items()
                if cid in summary.channels
            }
            self.start_ns = stats.message_start_time if stats else 0
            self.end_ns = stats.message_end_time if stats else 0
            self.metadata = {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}
            self.attachments = {a.name: bytes(a.data) for a in self._reader.iter_attachments()}
        except LogError:
            self._fh.close()
            raise
        except (
            McapError,
            ValueError,
            KeyError,
            EOFError,
            OSError,
            struct.error,
            IndexError,
        ) as exc:
            self._fh.close()
            raise LogError(
                f"{self.path}: corrupt MCAP file ({type(exc).__name__}: {exc})"
            ) from None

    @property
    def config_toml(self) -> str | None:
        """The effective config the service ran with (the ``config.toml`` attachment)."""
        data = self.attachments.get("config.toml")
        return None if data is None else data.decode("utf-8", errors="replace")

    def topics_of(self, message_type: str) -> list[str]:
        """The topics carrying ``message_type``, sorted."""
        return sorted(t for t, m in self.topics.items() if m == message_type)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        """The messages (of ``topics``, default all) in file order.

        Raises
        ------
        LogError
            A corrupt chunk (CRC mismatch, undecodable records).
        """
        wanted = None if topics is None else list(topics)
        try:
            for schema, channel, message in self._reader.iter_messages(
                topics=wanted, log_time_order=False
            ):
                yield LogMessage(
                    channel.topic,
                    message_type_of(schema),
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    message.data,
                )
        except (McapError, ValueError, KeyError, EOFError, struct.error, IndexError) as exc:
            raise LogError(
                f"{self.path}: corrupt MCAP data ({type(exc).__name__}: {exc})"
            ) from None

    def payloads(self, topics: Iterable[str]) -> Iterator[tuple[str, bytes]]:
        """(topic, payload) of the messages of ``topics`` in file order: the payloads of
        `spans` as bytes (the chunks read, and checked, before the first is given).

        Raises
        ------
        LogError
            A corrupt chunk (CRC mismatch, undecodable records).
        """
        spans = self.spans(topics)
        view = memoryview(spans.data)
        for cid, a, b in zip(spans.channel.tolist(), spans.start.tolist(), spans.stop.tolist()):
            yield spans.topic_of[cid], bytes(view[a:b])

    def span_windows(
        self,
        topics: Iterable[str],
        buffers: ReadBuffers | None = None,
        window_bytes: int | None = None,
    ) -> Iterator[PayloadSpans]:
        """`spans` a window at a time: the chunks of ``topics`` in file order, in runs of at
        most ``window_bytes`` decompressed (`DECOMPRESSED_WINDOW` by default; a chunk larger
        than that alone), each run's `PayloadSpans` valid until the next is asked for: the
        memory of a reader of a log of any size is bounded by the window."""
        limit = DECOMPRESSED_WINDOW if window_bytes is None else int(window_bytes)
        wanted, ids, chunks = self._chunks_of(topics)
        if chunks is None:
            yield self._spans_of_messages(sorted(wanted), ids)
            return
        buffers = buffers or ReadBuffers()
        run: list = []
        for chunk in chunks:
            if run and sum(c[2] for c in run) + chunk[2] > limit:
                yield self._spans_of_chunks(run, ids, buffers)
                run = []
            run.append(chunk)
        if run or not chunks:
            yield self._spans_of_chunks(run, ids, buffers)

    def _chunks_of(self, topics: Iterable[str]):
        """(the topics, {channel id: topic} of theirs, their chunks (offset, length, size) in
        file order, or None for a file without chunk indexes that holds some of them)."""
        wanted = set(topics)
        summary = self._reader.get_summary()
        ids = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in wanted}
        if isinstance(summary, _LazySummary):
            starts, lengths, sizes = summary.chunk_table(ids)
            indexed = bool(summary.index_records)
        else:
            held = [c for c in summary.chunk_indexes if ids.keys() & c.message_index_offsets]
            starts = [c.chunk_start_offset for c in held]
            lengths = [c.chunk_length for c in held]
            sizes = [c.uncompressed_size for c in held]
            indexed = bool(summary.chunk_indexes)
        if not indexed and any(self.counts.get(t) for t in wanted):
            return wanted, ids, None
        order = sorted(range(len(starts)), key=starts.__getitem__)  # file order
        return wanted, ids, [(starts[k], lengths[k], sizes[k]) for k in order]

    def spans(self, topics: Iterable[str], buffers: ReadBuffers | None = None) -> PayloadSpans:
        """The payloads of the messages of ``topics``, in file order, in place in one buffer
        (`PayloadSpans`): for a reader of many messages of a few channels (``avoid roc``),
        without one bytes object per message.

        Only the chunks that hold one of the channels are read (the chunk index says which),
        in one read where they lie close together. Each is parsed here (struct),
        decompressed with a reused zstd context straight into the buffer, checked (CRC-32,
        fastcrc) and walked record by record in C (`avoid.wire_kernel.SpanWalker`). A chunk
        that is not plain there (a compression or a size other than its index says, a CRC
        mismatch, a record that does not walk) is read again by the mcap library and walked
        in Python, which raise what they always raised: the same `LogError`. A file without
        chunk indexes is read by `messages`.

        ``buffers`` (`ReadBuffers`) are read and decompressed into, a reader of many logs
        reusing them (a new buffer of many megabytes costs its page faults); the payloads
        are then a view of them, valid until they are used again.

        Raises
        ------
        LogError
            A corrupt chunk (CRC mismatch, undecodable records).
        """
        wanted, ids, chunks = self._chunks_of(topics)
        if chunks is None:
            return self._spans_of_messages(sorted(wanted), ids)
        return self._spans_of_chunks(chunks, ids, buffers or ReadBuffers())

    def _spans_of_chunks(self, chunks: list, ids: dict, buffers: ReadBuffers) -> PayloadSpans:
        """`spans` of ``chunks`` (offset, length, size; file order) of the channels ``ids``."""
        sizes = [size for _, _, size in chunks]
        walker = wire_kernel.SpanWalker(buffers.take("decompressed", sum(sizes)), ids)
        at, regions = 0, []
        try:
            try:
                read = self._chunk_reader(chunks, buffers)
                for offset, _, indexed_size in chunks:
                    size = self._decompress_into(walker, at, read(offset), indexed_size)
                    regions.append((at, at + size))
                    at += size
            finally:  # the records of the chunks read, walked (an error there comes first)
                walker.walk_all(regions)
        except (McapError, ValueError, KeyError, EOFError, struct.error, IndexError) as exc:
            raise LogError(
                f"{self.path}: corrupt MCAP data ({type(exc).__name__}: {exc})"
            ) from None
        except Exception as exc:  # noqa: BLE001 (zstd and lz4 errors on a damaged chunk)
            raise LogError(
                f"{self.path}: corrupt MCAP data ({type(exc).__name__}: {exc})"
            ) from None
        channel, start, stop = walker.result()
        return PayloadSpans(walker.buf, ids, channel, start, stop)

    def _chunk_reader(self, chunks: list, buffers: ReadBuffers):
        """A function of a chunk's offset to its record's body (after opcode and length),
        asked in file order; ``chunks`` (offset, length, uncompressed size) in file order.

        Chunks that lie close together (their span at most twice their lengths, as the
        chunks of a log's main channels do) are read many at once, in windows of up to
        `READ_WINDOW` bytes, into ``buffers``, and a body is a view of it (valid until the
        next call); a chunk that does not lie whole in a window (larger than one, or an
        index that says otherwise than the file), or chunks far apart, are read one by one
        (`_chunk_body`), which says what is wrong."""
        if not chunks:
            return self._chunk_body
        hi = max(offset + length for offset, length, _ in chunks)
        if hi - chunks[0][0] > 2 * sum(length for _, length, _ in chunks):
            return self._chunk_body
        raw = buffers.take("compressed", min(hi - chunks[0][0], READ_WINDOW))
        view = memoryview(raw)
        window = [0, 0]  # the file offset of raw[0], the bytes read there

        def whole(offset: int):
            off = offset - window[0]
            if off < 0 or off + 9 > window[1]:
                return None
            opcode, length = struct.unpack_from("<BQ", raw, off)
            if opcode != Opcode.CHUNK:
                raise McapError(f"no chunk at byte {offset}")
            return view[off + 9 : off + 9 + length] if off + 9 + length <= window[1] else None

        def read(offset: int):
            body = whole(offset)
            if body is None and window[0] != offset:  # a new window from this chunk on
                self._fh.seek(offset)
                window[:] = offset, self._fh.readinto(view[: max(0, min(raw.size, hi - offset))])
                body = whole(offset)
            return self._chunk_body(offset) if body is None else body

        return read

    def _chunk_body(self, offset: int) -> bytes:
        """The bytes of the chunk record at ``offset``, after its opcode and length."""
        self._fh.seek(offset)
        opcode, length = struct.unpack_from("<BQ", self._fh.read(9))
        if opcode != Opcode.CHUNK:
            raise McapError(f"no chunk at byte {offset}")
        body = self._fh.read(length)
        if len(body) != length:
            raise EOFError("a chunk runs past the end of the file")
        return body

    def _decompress_into(self, walker, at: int, body: bytes, indexed_size: int) -> int:
        """Decompress the chunk record ``body`` into ``walker.buf`` at ``at``, checked (CRC);
        its size. The plain case (zstd, the size its index and its frame say, a CRC) goes
        straight into the buffer; any other, or a CRC mismatch, is read by the mcap library
        (`Chunk.read`, `get_chunk_data_stream`), which raises what is wrong."""
        size = _plain_chunk_into(self._dctx, walker.memory, at, body, indexed_size)
        if size is None:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
            stream, n = get_chunk_data_stream(chunk, validate_crc=True)
            data = stream.read(n)
            walker.put(at, data)
            size = len(data)
        return size

    def _spans_of_messages(self, topics: list[str], ids: dict) -> PayloadSpans:
        """`spans` of a file without chunk indexes, read by `messages`."""
        channel_of = {topic: cid for cid, topic in ids.items()}
        payloads, channels = [], []
        for m in self.messages(topics):
            payloads.append(m.payload)
            channels.append(channel_of[m.topic])
        sizes = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
        stop = np.cumsum(sizes)
        return PayloadSpans(
            b"".join(payloads), ids, np.array(channels, np.int64), stop - sizes, stop
        )

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextmanager
def reference_paths():
    """Every fast path of the reader off while in it: the C walks (`avoid.wire_kernel`), the
    plain zstd chunk and the struct summary; the mcap library, Python and numpy read instead,
    with the same results. For the tests and the benchmark that compare the two (not
    thread-safe: it swaps module globals)."""
    module = sys.modules[__name__]
    kernels = ("SPANS_KERNEL", "FIELDS_KERNEL", "GATHER_KERNEL", "VARINTS_KERNEL")
    saved = [getattr(wire_kernel, k) for k in kernels]
    plain = module._plain_chunk_into, module._plain_summary
    try:
        for k in kernels:
            setattr(wire_kernel, k, None)
        module._plain_chunk_into = lambda *args: None
        module._plain_summary = lambda fh: None
        yield
    finally:
        for k, v in zip(kernels, saved):
            setattr(wire_kernel, k, v)
        module._plain_chunk_into, module._plain_summary = plain


def open_log(path) -> FlightLog:
    """`FlightLog` of ``path``; `LogError` when it is not a readable, finished MCAP log."""
    return FlightLog(path)


def expand_paths(paths: Iterable, recursive: bool = False) -> list[Path]:
    """Files as given, directories as their ``*.mcap`` files (sorted; ``recursive``: those
    of their subdirectories too, a folder of flights); `LogError` if none."""
    return [p for p, _ in _expand(paths, recursive)]


def _expand(paths: Iterable, recursive: bool = False) -> list[tuple[Path, bool]]:
    """(file, whether it came from a directory) of `expand_paths`."""
    out: list[tuple[Path, bool]] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.rglob("*.mcap") if recursive else p.glob("*.mcap"))
            if not found:
                raise LogError(f"{p}: no .mcap files in this directory")
            out.extend((f, True) for f in found)
        else:
            out.append((p, False))
    if not out:
        raise LogError("no log files given")
    return out


def open_logs(paths: Iterable, *, on_skip: Callable[[str], None] | None = None) -> list[FlightLog]:
    """Every log of ``paths`` (files, directories of ``*.mcap``), opened and checked.

    A file named on its own must be a finished log. In a directory, an unfinished file (the
    one a power cut, a full disk or kill -9 left) is skipped with one line to ``on_skip``
    (which names the ``--recover`` command), so one bad file does not hide a whole log
    directory; `LogError` if nothing readable is left.
    """
    logs: list[FlightLog] = []
    try:
        for p, in_directory in _expand(paths):
            try:
                logs.append(open_log(p))
            except UnfinishedLogError as exc:
                if not in_directory:
                    raise
                if on_skip is not None:
                    on_skip(f"skipped {exc}")
        if not logs:
            raise LogError(
                "no finished log among "
                + ", ".join(map(str, paths))
                + " (recover the unfinished ones with avoid review --recover)"
            )
    except BaseException:
        for lg in logs:
            lg.close()
        raise
    return logs


def require_topics(log: FlightLog, message_type: str, what: str) -> list[str]:
    """The topics of ``message_type`` in ``log``; `LogError` naming ``what`` needs them."""
    found = log.topics_of(message_type)
    if not found:
        have = ", ".join(f"{t} ({m})" for t, m in sorted(log.topics.items())) or "none"
        raise LogError(
            f"{log.path}: no {message_type} channel, which {what} needs (channels: {have})"
        )
    return found


# --------------------------------------------------------------------------- recovery


class RecordCopy:
    """The records of one MCAP file written again through an `mcap.writer.Writer`: every
    schema and channel registered once and renumbered, messages of declared channels,
    attachments and metadata as they are. The one copying path of `recover` and of
    ``avoid review --label`` (`replay.relabel`); chunk indexes, statistics and the footer
    are the writer's own."""

    def __init__(self, writer: Writer):
        self.writer = writer
        self.schema_ids: dict[int, int] = {}  # input id -> output id
        self.channel_ids: dict[int, int] = {}
        self.topics: dict[int, str] = {}  # input channel id -> topic
        self.schema_names: dict[str, int] = {}  # schema name -> the first output id of it

    @classmethod
    def start(cls, fh, *, profile: str = "", library: str = "", compression=None) -> RecordCopy:
        """A copy into the new MCAP file ``fh`` (128 kB chunks; ``compression`` the writer's
        default when None)."""
        options = {} if compression is None else {"compression": compression}
        writer = Writer(fh, chunk_size=128 * 1024, **options)
        writer.start(profile=profile, library=library)
        return cls(writer)

    def schema(self, rec: Schema) -> int:
        if rec.id not in self.schema_ids:
            sid = self.writer.register_schema(rec.name, rec.encoding, rec.data)
            self.schema_ids[rec.id] = sid
            self.schema_names.setdefault(rec.name, sid)
        return self.schema_ids[rec.id]

    def channel(self, rec: Channel) -> int:
        self.topics.setdefault(rec.id, rec.topic)
        if rec.id not in self.channel_ids:
            self.channel_ids[rec.id] = self.writer.register_channel(
                rec.topic,
                rec.message_encoding,
                self.schema_ids.get(rec.schema_id, 0),
                dict(rec.metadata),
            )
        return self.channel_ids[rec.id]

    def message(self, rec: Message) -> bool:
        """Write ``rec``; False (nothing written) when its channel was never declared."""
        cid = self.channel_ids.get(rec.channel_id)
        if cid is None:
            return False
        self.writer.add_message(
            cid,
            log_time=rec.log_time,
            data=rec.data,
            publish_time=rec.publish_time,
            sequence=rec.sequence,
        )
        return True

    def attachment(self, rec: Attachment) -> None:
        self.writer.add_attachment(
            create_time=rec.create_time,
            log_time=rec.log_time,
            name=rec.name,
            media_type=rec.media_type,
            data=rec.data,
        )

    def metadata(self, rec: Metadata) -> None:
        self.writer.add_metadata(rec.name, dict(rec.metadata))


@dataclass
class RecoverReport:
    """What `recover` rebuilt: messages and chunks kept, bytes of the damaged tail dropped."""

    messages: int = 0
    chunks: int = 0
    attachments: int = 0
    metadata: int = 0
    dropped_tail_bytes: int = 0
    error: str = ""  # why reading stopped ("" = the file was complete)
    skipped_records: int = 0  # damaged records (a chunk whose CRC fails) skipped, and read on
    skipped_bytes: int = 0
    first_skip: str = ""  # why the first one was skipped
    messages_by_topic: dict[str, int] = field(default_factory=dict)


def recover(
    bad_path,
    good_path,
    *,
    progress: Callable[[int, int], None] | None = None,
    overwrite: bool = False,
) -> RecoverReport:
    """Rebuild a readable, indexed MCAP file from a truncated or damaged one.

    Every record before the first one that cannot be read is kept: schemas, channels,
    attachments, metadata and the messages of every complete chunk (a killed logger leaves
    at most its open chunk unfinished). The output has a summary and an index.

    Parameters
    ----------
    bad_path, good_path : str or Path
        Input and output (must differ; an existing output is not overwritten).
    progress : callable(done_bytes, total_bytes), optional
    overwrite : bool
        Replace an existing output (``--force``): the log is rebuilt beside it and replaces it
        only when complete.

    Returns
    -------
    RecoverReport

    Raises
    ------
    LogError
        Missing, empty or non-MCAP input; an output that equals the input, or exists
        without ``overwrite``.
    """
    bad, good = Path(bad_path), Path(good_path)
    if not bad.exists():
        raise LogError(f"{bad}: no such file")
    if good.exists() and (not overwrite or good.resolve() == bad.resolve()):
        raise LogError(f"{good}: exists; give a new file for the recovered log")
    data = bad.read_bytes()
    if not data:
        raise LogError(f"{bad}: empty file, nothing to recover")
    if not data.startswith(MCAP_MAGIC):
        raise LogError(f"{bad}: not an MCAP file (bad magic), nothing to recover")
    report = RecoverReport()
    target = good.with_name(good.name + ".part") if good.exists() else good
    try:
        last_ok = _rebuild(data, target, report, progress)
        if target != good:
            os.replace(target, good)
    except BaseException:
        target.unlink(missing_ok=True)
        raise
    report.dropped_tail_bytes = max(0, len(data) - last_ok) if report.error else 0
    report.chunks = report.messages and _count_chunks(good)
    return report


def _rebuild(data: bytes, target: Path, report: RecoverReport, progress) -> int:
    """Write the readable records of ``data`` into ``target`` (a new file); the end offset of
    the last one read."""
    with open(target, "xb") as out:
        copy = RecordCopy.start(out, library="radar_avoid recover")
        last_ok = len(MCAP_MAGIC)
        try:
            for record, last_ok in _records_skipping_damage(data, report):
                if isinstance(record, Schema):
                    copy.schema(record)
                elif isinstance(record, Channel):
                    copy.channel(record)
                elif isinstance(record, Message):
                    if not copy.message(record):
                        continue  # a message of a channel never declared: not recoverable
                    report.messages += 1
                    topic = copy.topics[record.channel_id]
                    report.messages_by_topic[topic] = report.messages_by_topic.get(topic, 0) + 1
                elif isinstance(record, Attachment):
                    copy.attachment(record)
                    report.attachments += 1
                elif isinstance(record, Metadata):
                    copy.metadata(record)
                    report.metadata += 1
                if progress is not None:
                    progress(last_ok, len(data))
        except _READ_ERRORS as exc:
            report.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        copy.writer.finish()
    return last_ok


_READ_ERRORS = (McapError, ValueError, KeyError, EOFError, AssertionError, struct.error, IndexError)
_OP_FOOTER = 0x02


def _records_skipping_damage(data: bytes, report: RecoverReport):
    """(record, end offset) of every readable record, one top-level record at a time.

    Every MCAP record starts with its opcode and its length, so a record that cannot be read
    (a chunk with flipped bytes fails its CRC) is skipped by its own length and reading goes
    on with the next one; it is counted in ``report``. Reading stops where a record runs past
    the end of the file (a truncated tail), or at the footer.
    """
    off, n = len(MCAP_MAGIC), len(data)
    while off + 9 <= n:
        opcode = data[off]
        (length,) = struct.unpack_from("<Q", data, off + 1)
        end = off + 9 + length
        if end > n:
            raise EOFError(f"the record at byte {off} runs past the end of the file")
        if opcode == _OP_FOOTER:
            return
        records = []
        try:
            try:
                for record in StreamReader(
                    io.BytesIO(data[off:end]), skip_magic=True, validate_crcs=True
                ).records:
                    records.append(record)
            except EndOfFile:
                if not records:  # the record itself was short
                    raise
        except Exception as exc:  # noqa: BLE001 (CRC, decompression (zstd, lz4), parsing)
            report.skipped_records += 1
            report.skipped_bytes += end - off
            if not report.first_skip:
                report.first_skip = (
                    f"byte {off}: {type(exc).__name__}: {exc}"
                    if str(exc)
                    else f"byte {off}: {type(exc).__name__}"
                )
            off = end
            continue
        for record in records:
            yield record, end
        off = end
    raise EOFError(f"the file ends at byte {n} without its footer (the writer did not finish)")


def _count_chunks(path: Path) -> int:
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    return len(summary.chunk_indexes) if summary is not None else 0
