"""Flight logger: Zenoh payloads -> rotating, crash-tolerant MCAP files.

The payload bytes of every message are written untouched (they already are the protobuf of
`avoid.wire`), one MCAP channel per Zenoh key and one schema per message type. Files are
``<directory>/<prefix>-<UTC %Y%m%dT%H%M%SZ>-<n>.mcap``; ``n`` counts the files of one logger
(and is bumped past any existing file, which is never overwritten).

Crash behaviour (reference ``mcap-zenoh-systemd.md`` 1.6): a killed writer leaves no summary,
so `mcap.reader.make_reader` fails on such a file, while `mcap.stream_reader.StreamReader`
recovers every complete chunk. Small chunks, an early end of the open chunk at every flush and
an ``fsync`` bound what is lost; see `McapLogger`.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import time
from collections import defaultdict, deque
from collections.abc import Callable
from pathlib import Path

from mcap.writer import CompressionType, Writer

import avoid
from avoid import wire
from avoid.errors import InputError, RadarAvoidError
from avoid.frames import Detections, ObstacleMap, RadarFrame
from avoid.nodes import Node
from replay import foxglove

#: the chunk compressions a log may have (``log.compression``): lz4 decompresses about 4x
#: faster than zstd (reading a log for ``avoid roc`` is mostly that) and compresses about 8x
#: faster on the companion computer, for about 7 % more bytes (docs/BENCHMARKS.md)
COMPRESSIONS = {
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
    "none": CompressionType.NONE,
}
#: the default: lz4 (the mcap library installs both lz4 and zstandard)
COMPRESSION = CompressionType.LZ4

log = logging.getLogger("radar_avoid.logger")

#: how long a due rotation waits for the next RadarFrame at most [s]
ROTATE_WAIT_S = 1.0

METADATA_NAME = "radar_avoid"
_STAMP = "%Y%m%dT%H%M%SZ"

__all__ = [
    "COMPRESSION",
    "COMPRESSIONS",
    "FoxgloveViews",
    "LogNode",
    "McapLogHandler",
    "McapLogger",
    "METADATA_NAME",
    "schema",
]


def schema(message_type: str) -> tuple[str, bytes]:
    """(schema name, serialized ``FileDescriptorSet``) of the channels of ``message_type``:
    a message of `avoid.wire` (``"radar_avoid.RadarFrame"`` and the codec's descriptor set) or
    a Foxglove view (``"foxglove.LaserScan"`` and its official schema); encoding ``"protobuf"``.
    The log and the live view (`replay.live`) describe a channel with it.

    >>> schema("ObstacleMap")[0], schema("foxglove.LaserScan")[0]
    ('radar_avoid.ObstacleMap', 'foxglove.LaserScan')
    """
    if message_type in foxglove.SCHEMAS:  # a Foxglove view: its own official schema
        return message_type, foxglove.SCHEMAS[message_type]
    if message_type in wire.PROTO:
        return wire.schema_name(message_type), wire.FILE_DESCRIPTOR_SET
    raise InputError(f"unknown message type {message_type!r}")


class McapLogger:
    """Write Zenoh messages to rotating MCAP files that survive a crash up to one chunk.

    Parameters
    ----------
    directory : str or Path
        Output directory, created if missing.
    prefix : str
        File name prefix; the quota only ever deletes ``<prefix>-*-<n>.mcap`` files.
    chunk_size : int
        Uncompressed bytes after which the open chunk is compressed and written [B]. A chunk
        is at most ``chunk_size`` plus one message.
    flush_interval_s : float
        At the first `write` at least this long after the last flush, the open chunk is ended
        early, the file flushed and (``fsync=True``) synced to the storage [s].
    rotate_bytes : int
        A new file starts at the first RadarFrame once the current one reaches this size [B]
        (so that a frame and its labels share a file); at any message a sixteenth (at least a
        chunk) past it.
    rotate_s : float
        A new file starts at the first RadarFrame once the current one is this old [s]; at
        any message `ROTATE_WAIT_S` past it.
    metadata : dict of str to str, optional
        Added to the ``"radar_avoid"`` metadata record (with ``version``) of every file.
    attachments : list of (name, media_type, data), optional
        Written into every file, e.g. ``("config.toml", "application/toml", toml_bytes)``.
    clock : callable returning int
        Wall clock [ns since the Unix epoch]: file names, rotation, flushing, attachment times.
    max_total_bytes : int, optional
        Disk quota [B]. Before a new file opens, the oldest of our files in ``directory`` are
        deleted until their total is under it (never the file being written). None: no quota.
    fsync : bool
        ``os.fsync`` the file at every flush, so that a power cut (not only a kill) loses at
        most what came after the last flush.
    retry_s : float
        After a write error, a new file is tried at the next rotation time of the failed file
        or after this long, whichever comes first [s].
    file_name : str, optional
        The exact name of the first file (``avoid replay --out LOG2.mcap``) instead of
        ``<prefix>-<stamp>-<n>.mcap``; it must not exist. Later files are named as usual.
    compression : str, optional
        The chunks' compression, one of `COMPRESSIONS` (``log.compression``; default lz4).

    Attributes
    ----------
    path : Path or None
        The file being written (None after `close` or while a write error keeps it closed).
    paths : list of Path
        Every file this logger created, oldest first.
    messages_by_key, bytes_by_key : dict of str to int
        Messages and payload bytes written per channel (Zenoh key), over all files.
    files_written : int
        Files finished with a summary and footer.
    write_errors : int
        Failed writes (each logged as one line); ``dropped_messages`` counts what was lost
        while no file was open.

    Notes
    -----
    What one chunk costs at worst with the defaults, at 30 FPS with the default topics
    (RadarFrame of 256 bins and 8 antennas ~18 kB, Detections ~0.2 kB, ObstacleMap ~0.7 kB at
    30 Hz each, VehicleState ~0.03 kB at 50 Hz, MavlinkTx at 16 Hz, Status at 1 Hz;
    ~0.59 MB/s and ~157 messages/s in all): a 128 KiB chunk fills in ~0.22 s and holds ~35
    messages (~7 RadarFrames); at its largest it is 128 KiB plus one RadarFrame, ~150 kB
    uncompressed (zstd barely shrinks the noisy bins).

    - ``kill -9`` (the OS survives): only the open chunk is lost, at most ~150 kB, ~0.25 s,
      ~35 messages. Every complete chunk is read back by `mcap.stream_reader.StreamReader`.
    - Power cut: what came after the last ``fsync`` (one per ``flush_interval_s``, done at
      the first write after the interval), i.e. at most ~1 s plus one message period:
      ~0.6 MB, ~160 messages. With ``fsync=False`` it is what the kernel had not yet written
      back (Linux: up to ~30 s).

    The logger is single-threaded (no locks). `close` may be called from a signal handler:
    when it interrupts a `write`, the file is finished as soon as that write returns.
    """

    def __init__(
        self,
        directory,
        *,
        prefix: str = "avoid",
        chunk_size: int = 128 * 1024,
        flush_interval_s: float = 1.0,
        rotate_bytes: int = 256 << 20,
        rotate_s: float = 3600.0,
        metadata: dict[str, str] | None = None,
        attachments: list[tuple[str, str, bytes]] | None = None,
        clock: Callable[[], int] = time.time_ns,
        max_total_bytes: int | None = None,
        fsync: bool = True,
        retry_s: float = 10.0,
        file_name: str | None = None,
        compression: str | None = None,
    ):
        if not re.fullmatch(r"[A-Za-z0-9_.]+", prefix):
            raise InputError(f"MCAP file prefix must be letters, digits, '_' or '.': {prefix!r}")
        for name, value in (
            ("chunk_size", chunk_size),
            ("rotate_bytes", rotate_bytes),
            ("flush_interval_s", flush_interval_s),
            ("rotate_s", rotate_s),
            ("retry_s", retry_s),
        ):
            if not value > 0:
                raise InputError(f"{name} must be > 0, got {value}")
        if compression is not None and compression not in COMPRESSIONS:
            raise InputError(
                f"unknown MCAP compression {compression!r}; known: {', '.join(COMPRESSIONS)}"
            )
        self.compression = COMPRESSION if compression is None else COMPRESSIONS[compression]
        if max_total_bytes is not None and not max_total_bytes > 0:
            raise InputError(f"max_total_bytes must be > 0 or None, got {max_total_bytes}")
        self.directory = Path(directory)
        self.prefix = prefix
        self.chunk_size = int(chunk_size)
        self.flush_interval_ns = int(flush_interval_s * 1e9)
        self.rotate_bytes = int(rotate_bytes)
        self.rotate_ns = int(rotate_s * 1e9)
        self.retry_ns = int(retry_s * 1e9)
        self.max_total_bytes = max_total_bytes
        self.fsync = bool(fsync)
        self.metadata = {
            "version": avoid.__version__,
            **{str(k): str(v) for k, v in (metadata or {}).items()},
        }
        self.attachments = [(str(n), str(m), bytes(d)) for n, m, d in (attachments or [])]
        self.clock = clock
        self._name_re = re.compile(re.escape(prefix) + r"-\d{8}T\d{6}Z-(\d+)\.mcap")
        self._first_name = file_name

        self.path: Path | None = None
        self.paths: list[Path] = []
        self.messages_by_key: dict[str, int] = defaultdict(int)
        self.bytes_by_key: dict[str, int] = defaultdict(int)
        self.files_written = 0
        self.write_errors = 0
        self.dropped_messages = 0

        self._types: dict[str, str] = {}  # key -> message type, over all files
        self._channels: dict[str, int] = {}  # key -> channel id in the current file
        self._schemas: dict[str, int] = {}  # message type -> schema id in the current file
        self._file = None
        self._writer: Writer | None = None
        self._n = 0
        self._opened_ns = 0
        self._last_flush_ns = 0
        self._quota_checked_at = 0
        self._next_open_ns = 0
        self._busy = False
        self._close_requested = False
        self._closed = False
        self._drop_empty = False

        if file_name is not None and (self.directory / file_name).exists():
            raise InputError(f"{self.directory / file_name}: exists; give a new file name")
        if self.directory.exists() and not self.directory.is_dir():
            raise InputError(f"cannot write MCAP files in {self.directory}: not a directory")
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._open()
        except OSError as exc:
            self._abandon()
            raise InputError(
                f"cannot write MCAP files in {self.directory}: {exc.strerror or exc}"
            ) from None

    # ------------------------------------------------------------------ public API

    def write(
        self,
        key: str,
        message_type: str,
        payload: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int = 0,
    ) -> None:
        """Log one message; its payload bytes go into the file untouched.

        Parameters
        ----------
        key : str
            Zenoh key: the MCAP topic; its channel is created on first use.
        message_type : str
            A message type of `avoid.wire` (e.g. ``"RadarFrame"``) or a Foxglove schema of
            `replay.foxglove` (``"foxglove.LaserScan"``), the same for every message of one
            key.
        payload : bytes
            The protobuf payload as received.
        log_time_ns, publish_time_ns : int
            Receive and publish times [ns since the Unix epoch].
        sequence : int
            Publisher sequence number (stored modulo 2**32, as MCAP's uint32).

        Raises
        ------
        InputError
            Unknown message type, or a key already logged with another type. Write errors
            (disk full) are not raised: they are logged once, counted in ``write_errors``
            and a new file is tried later (see ``retry_s``).
        """
        if self._types.get(key, message_type) != message_type:
            raise InputError(f"key {key!r} is logged as {self._types[key]}, not {message_type}")
        if message_type not in wire.PROTO and message_type not in foxglove.SCHEMAS:
            raise InputError(f"unknown message type {message_type!r}")
        if self._closed:
            self.dropped_messages += 1
            return
        self._busy = True
        try:
            self._types[key] = message_type
            now_ns = self.clock()
            if self._writer is None:
                if now_ns < self._next_open_ns or not self._try_open():
                    self.dropped_messages += 1
                    return
            elif self._rotation_due(now_ns, message_type):
                self._rotate()
                if self._writer is None:
                    self.dropped_messages += 1
                    return
            try:
                channel_id = self._channels.get(key)
                if channel_id is None:
                    channel_id = self._register(key, message_type)
                self._writer.add_message(
                    channel_id,
                    log_time=int(log_time_ns),
                    data=payload,
                    publish_time=int(publish_time_ns),
                    sequence=int(sequence) & 0xFFFFFFFF,
                )
                if now_ns - self._last_flush_ns >= self.flush_interval_ns:
                    self._flush(now_ns)
                if (
                    self.max_total_bytes is not None
                    and self._file.tell() - self._quota_checked_at >= self.chunk_size
                ):
                    # the quota holds within one chunk: counted with the growing file
                    self._quota_checked_at = self._file.tell()
                    self._enforce_quota(self._quota_checked_at)
            except OSError as exc:
                self._failed(exc)
                self.dropped_messages += 1
                return
            self.messages_by_key[key] += 1
            self.bytes_by_key[key] += len(payload)
        finally:
            self._busy = False
            if self._close_requested:
                self.close()

    def _rotation_due(self, now_ns: int, message_type: str) -> bool:
        """Whether this message opens a new file: once the file is old or large enough, at
        the next RadarFrame, so that a frame and what follows it (its detections, labels,
        timing) share a file and are scored together (`replay.roc`); at any message once it
        is `ROTATE_WAIT_S` older or a sixteenth larger than that (no frames), or near the
        quota."""
        age_ns, size = now_ns - self._opened_ns, self._file.tell()
        if self.max_total_bytes is not None and size >= self.max_total_bytes - self.chunk_size:
            return True
        if age_ns >= self.rotate_ns + ROTATE_WAIT_S * 1e9:
            return True
        if size >= self.rotate_bytes + max(self.chunk_size, self.rotate_bytes // 16):
            return True
        due = age_ns >= self.rotate_ns or size >= self.rotate_bytes
        return due and message_type == "RadarFrame"

    def wants(self, key: str, message_type: str) -> bool:
        """True: the log takes every message (the live view's `replay.live.LiveView.wants`
        says whether a client subscribed; `FoxgloveViews` asks before drawing a view)."""
        return True

    def flush(self) -> None:
        """End the open chunk, flush the file and (``fsync=True``) sync it to the storage.

        `write` does this by itself every ``flush_interval_s``; call it from an idle loop so
        that a pause in the messages does not leave the last ones in the open chunk.
        """
        if self._writer is None or self._busy:
            return
        self._busy = True
        try:
            self._flush(self.clock())
        except OSError as exc:
            self._failed(exc)
        finally:
            self._busy = False
            if self._close_requested:
                self.close()

    def close(self, *, drop_empty: bool = False) -> None:
        """Finish the current file (summary, footer) and close it. Idempotent.

        ``drop_empty``: when no message was written at all (a start that failed after the
        logger opened), the files are deleted instead of kept, and ``paths`` is emptied.

        Safe from a signal handler: no locks; when the handler interrupts a `write`, the
        file is finished when that write returns.
        """
        if self._closed:
            return
        self._drop_empty = self._drop_empty or drop_empty
        if self._busy:
            self._close_requested = True
            return
        self._closed = True
        self._close_requested = False
        self._finish()
        if self._drop_empty and not any(self.messages_by_key.values()):
            for path in self.paths:
                try:
                    path.unlink()
                    log.info("removed %s: it holds no message", path)
                except OSError:
                    pass
            self.paths.clear()

    @property
    def closed(self) -> bool:
        """True once `close` has finished the last file."""
        return self._closed

    def counters(self) -> dict:
        """The counters as a plain dict (for status messages and tests)."""
        return dict(
            path=str(self.path) if self.path else None,
            files_written=self.files_written,
            write_errors=self.write_errors,
            dropped_messages=self.dropped_messages,
            messages_by_key=dict(self.messages_by_key),
            bytes_by_key=dict(self.bytes_by_key),
        )

    def __enter__(self) -> McapLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ files

    def _open(self) -> None:
        """Open the next file (quota first); OSError propagates."""
        now_ns = self.clock()
        stamp = time.strftime(_STAMP, time.gmtime(now_ns // 1_000_000_000))
        self._enforce_quota()
        while True:
            if self._first_name is not None:
                path = self.directory / self._first_name
                self._first_name = None
            else:
                path = self.directory / f"{self.prefix}-{stamp}-{self._n}.mcap"
            self._n += 1
            try:
                self._file = open(path, "xb")
                break
            except FileExistsError:
                continue
        self.path = path
        self.paths.append(path)
        self._writer = Writer(self._file, chunk_size=self.chunk_size, compression=self.compression)
        self._channels.clear()
        self._schemas.clear()
        self._opened_ns = self._last_flush_ns = now_ns
        self._quota_checked_at = 0
        self._writer.start(profile="", library=f"radar_avoid/{avoid.__version__}")
        self._writer.add_metadata(METADATA_NAME, dict(self.metadata))
        for name, media_type, data in self.attachments:
            self._writer.add_attachment(
                create_time=now_ns, log_time=now_ns, name=name, media_type=media_type, data=data
            )
        for key, message_type in self._types.items():  # every known channel, in each file
            self._register(key, message_type)
        self._file.flush()

    def _try_open(self) -> bool:
        try:
            self._open()
            return True
        except OSError as exc:
            started = self.path  # a file created by this attempt holds no message yet
            self._failed(exc)
            if started is not None:
                try:
                    started.unlink()  # never leave an empty or unfinished file behind
                except OSError:
                    pass
                if self.paths and self.paths[-1] == started:
                    self.paths.pop()
            return False

    def _rotate(self) -> None:
        self._finish()
        self._try_open()

    def _register(self, key: str, message_type: str) -> int:
        schema_id = self._schemas.get(message_type)
        if schema_id is None:
            name, data = schema(message_type)
            schema_id = self._writer.register_schema(name, foxglove.ENCODING, data)
            self._schemas[message_type] = schema_id
        channel_id = self._writer.register_channel(key, foxglove.ENCODING, schema_id)
        self._channels[key] = channel_id
        return channel_id

    def _flush(self, now_ns: int) -> None:
        # mcap 1.6's Writer.flush() ends the open chunk (a chunk with no messages is not
        # written); a Writer without it only ever writes full chunks.
        if hasattr(self._writer, "flush"):
            self._writer.flush()
        else:  # pragma: no cover - old mcap
            self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._last_flush_ns = now_ns

    def _finish(self) -> None:
        """Finish and close the current file, if any; a write error is logged and counted."""
        if self._writer is None:
            return
        try:
            self._writer.finish()
            self._file.flush()
            if self.fsync:
                os.fsync(self._file.fileno())
            self._file.close()
            self.files_written += 1
            log.info("closed %s", self.path)
        except OSError as exc:
            self._failed(exc)
            return
        self._file = self._writer = self.path = None

    def _failed(self, exc: OSError) -> None:
        """One log line and one count per failure; the file (if any) is kept as it is."""
        self.write_errors += 1
        now_ns = self.clock()
        self._next_open_ns = now_ns + self.retry_ns
        if self._writer is not None:  # the rotation time of the failing file, if sooner
            self._next_open_ns = min(
                self._next_open_ns, max(self._opened_ns + self.rotate_ns, now_ns)
            )
        where = self.path or self.directory
        log.error(
            "MCAP write to %s failed (%s); messages are dropped until a new file opens in %.0f s",
            where,
            os.strerror(exc.errno) if exc.errno else exc,
            (self._next_open_ns - now_ns) / 1e9,
        )
        self._abandon()

    def _abandon(self) -> None:
        """Close the file without finishing it (it stays readable by StreamReader)."""
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass  # the buffered tail is lost; the fd is closed anyway
        self._file = self._writer = self.path = None

    def _our_files(self) -> list[tuple[int, str, int, Path]]:
        """(mtime_ns, name, size, path) of our files in the directory, oldest first."""
        found = []
        for entry in os.scandir(self.directory):
            if entry.is_file() and self._name_re.fullmatch(entry.name):
                try:
                    st = entry.stat()
                except FileNotFoundError:
                    continue
                found.append((st.st_mtime_ns, entry.name, st.st_size, Path(entry.path)))
        return sorted(found)

    def _enforce_quota(self, current_bytes: int = 0) -> None:
        """Delete our oldest finished files until they and ``current_bytes`` (the open
        file's size) are under the quota."""
        if self.max_total_bytes is None:
            return
        files = [f for f in self._our_files() if f[3] != self.path]
        total = sum(f[2] for f in files) + current_bytes
        for _, _, size, path in files:
            if total < self.max_total_bytes:
                break
            try:
                path.unlink()
                log.info("quota %d B: deleted %s (%d B)", self.max_total_bytes, path, size)
            except FileNotFoundError:
                pass
            except OSError as exc:
                if exc.errno not in (errno.EACCES, errno.EPERM):
                    raise
                log.warning("quota: cannot delete %s (%s)", path, exc.strerror)
                continue
            total -= size


class FoxgloveViews:
    """Writes the Foxglove view channels of `replay.foxglove`, derived from the pipeline's
    messages, into a logger: the sector map as a LaserScan (every map), each radar's
    detections as a SceneUpdate (at most ``scene_hz``, by sample time; each lives 0.2 s), the
    frame transforms (at the first frame of a radar and every ``tf_period_s``
    of log time after, so a viewer that seeks finds one) and nothing else.

    ``logger`` is an `McapLogger` or a `replay.live.LiveView`: a view is drawn only when its
    ``wants(topic, message type)`` (always, for a log; for a subscriber, live).

    The native channels stay the source of truth (replay and scoring read them); these are
    for the eye.
    """

    def __init__(self, logger, tf_period_s: float = 1.0, scene_hz: float = 10.0):
        self.logger = logger
        self.tf_period_ns = int(tf_period_s * 1e9)
        self.scene_period_ns = int(1e9 / scene_hz)  # a SceneUpdate costs ~1 ms: 10 Hz is smooth
        self._next_scene_ns: dict[str, int] = {}
        self.configs: dict = {}
        self._next_tf_ns: int | None = None
        self._seq = 0

    def _write(self, topic: str, message_type: str, payload: bytes, t_ns: int) -> None:
        self._seq += 1
        self.logger.write(
            topic, message_type, payload, log_time_ns=t_ns, publish_time_ns=t_ns, sequence=self._seq
        )

    def on_message(self, message, log_time_ns: int) -> None:
        """Take one pipeline message (RadarFrame, Detections, ObstacleMap; others ignored)."""

        wants = self.logger.wants
        if isinstance(message, RadarFrame):
            new = self.configs.get(message.radar_id) != message.config
            self.configs[message.radar_id] = message.config
            due = new or self._next_tf_ns is None or log_time_ns >= self._next_tf_ns
            if due and wants(foxglove.TOPIC_TF, "foxglove.FrameTransform"):
                for payload in foxglove.frame_transforms(self.configs, message.t_sample_ns):
                    self._write(foxglove.TOPIC_TF, "foxglove.FrameTransform", payload, log_time_ns)
                self._next_tf_ns = log_time_ns + self.tf_period_ns
        elif isinstance(message, Detections):
            config = self.configs.get(message.radar_id)
            due = self._next_scene_ns.get(message.radar_id, 0)
            topic = foxglove.scene_topic(message.radar_id)
            if (
                config is not None
                and message.t_sample_ns >= due
                and wants(topic, "foxglove.SceneUpdate")
            ):
                self._next_scene_ns[message.radar_id] = message.t_sample_ns + self.scene_period_ns
                self._write(
                    topic,
                    "foxglove.SceneUpdate",
                    foxglove.scene_update(message, config),
                    log_time_ns,
                )
        elif isinstance(message, ObstacleMap) and wants(foxglove.TOPIC_SCAN, "foxglove.LaserScan"):
            self._write(
                foxglove.TOPIC_SCAN, "foxglove.LaserScan", foxglove.laser_scan(message), log_time_ns
            )


class LogNode(Node):
    """The logger as a node (`avoid node logger`): each (key, message type, payload) received
    on the bus written as received, untouched, stamped with the message's own ``seq`` and
    ``t_publish_ns`` when its payload parses (else 0 and the receipt time: it is still logged).

    Messages of types that are not ours have no schema to log them with: they are counted, not
    written. Sequence gaps are counted per key; both counts are said at `close`. With ``views``
    (`FoxgloveViews`) the Foxglove view channels are written too.
    """

    def __init__(self, logger: McapLogger, views: FoxgloveViews | None = None):
        self.logger, self.views = logger, views
        self.last_seq: dict[str, int] = {}
        self.gaps: dict[str, int] = {}
        self.unknown = 0
        self.undrawn = 0  # messages logged that the views could not draw

    def update(self, received: tuple[str, str, bytes], now_ns: int) -> None:
        k, message_type, payload = received
        if message_type not in wire.PROTO:
            self.unknown += 1
            return None
        seq, t_publish = 0, now_ns
        try:
            message = wire.decode(message_type, payload)
            seq, t_publish = int(message.seq), int(message.t_publish_ns) or now_ns
        except InputError:  # a payload that does not parse: logged as received
            message = None
        if k in self.last_seq and seq > self.last_seq[k] + 1:
            self.gaps[k] = self.gaps.get(k, 0) + seq - self.last_seq[k] - 1
        self.last_seq[k] = seq
        self.logger.write(
            k,
            message_type,
            payload,
            log_time_ns=now_ns,
            publish_time_ns=t_publish,
            sequence=seq & 0xFFFFFFFF,
        )
        if self.views is not None and message is not None:
            try:
                self.views.on_message(message, now_ns)
            except RadarAvoidError:
                self.undrawn += 1  # logged as received; no view of a message it cannot draw
        return None

    def close(self) -> None:
        self.logger.close()
        if self.gaps or self.unknown or self.undrawn:
            log.warning(
                "sequence gaps per key: %s; %d samples of unknown types; %d not drawn in the views",
                self.gaps,
                self.unknown,
                self.undrawn,
            )


class McapLogHandler(logging.Handler):
    """Python log records -> ``foxglove/log`` (`foxglove.Log`) in an MCAP logger (or a
    `replay.live.LiveView`, for its subscribers).

    Records emitted while the logger is inside a write (its own lines: a rotation's
    "closed ...", a disk error) are queued (at most `MAX_PENDING`) and written after it, never
    into a file that is closing and never by recursion into the write under way.
    """

    MAX_PENDING = 64

    def __init__(self, logger: McapLogger, level: int = logging.INFO):
        super().__init__(level)
        self.logger = logger
        self._inside = False
        self._seq = 0
        # records emitted while the logger is inside a write (a rotation logs "closed ..."
        # while its file closes): written with the next record, never into the closing file
        self._pending: deque[logging.LogRecord] = deque(maxlen=self.MAX_PENDING)
        self.errors = 0  # records that could not be written (counted, no traceback)

    def emit(self, record: logging.LogRecord) -> None:
        if self.logger.closed:
            return
        if self._inside or self.logger._busy:
            self._pending.append(record)  # written once the write under way has returned
            return
        self._inside = True
        try:
            while self._pending:
                self._write(self._pending.popleft())
            self._write(record)
        finally:
            self._inside = False

    def _write(self, record: logging.LogRecord) -> None:
        try:
            if not self.logger.wants(foxglove.TOPIC_LOG, "foxglove.Log"):
                return  # (a live view without a subscriber to the log lines)
            t_ns = int(record.created * 1e9)
            self._seq += 1
            payload = foxglove.log_record(
                t_ns,
                record.levelno,
                record.getMessage(),
                record.name,
                record.pathname,
                record.lineno,
            )
            self.logger.write(
                foxglove.TOPIC_LOG,
                "foxglove.Log",
                payload,
                log_time_ns=t_ns,
                publish_time_ns=t_ns,
                sequence=self._seq,
            )
        except Exception:  # noqa: BLE001 (a log line must never break the service)
            self.errors += 1
