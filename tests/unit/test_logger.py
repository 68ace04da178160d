"""MCAP flight logger: payloads round-trip byte for byte, rotation, quota, crash recovery up
to the open chunk, idempotent and signal-safe close, clear errors."""

import errno
import io
import logging
import shutil
from dataclasses import replace

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

import replay.logger as logger_mod
from avoid import __version__, topics, wire
from avoid.errors import InputError
from avoid.frames import (
    Detection,
    Detections,
    FrameTiming,
    Labels,
    MavlinkTx,
    NlosTarget,
    NlosTargets,
    ObstacleMap,
    Status,
    VehicleState,
)
from radar_driver.sim.simulator import Simulator
from replay.logger import McapLogger

T0_NS = 1_700_000_000_000_000_000
CONFIG_TOML = b'[detector]\nspec = "safa"\n'


class FakeClock:
    """Wall clock that moves only when told to [ns]."""

    def __init__(self, t_ns=T0_NS):
        self.t_ns = t_ns

    def __call__(self):
        return self.t_ns

    def advance(self, dt_s):
        self.t_ns += int(dt_s * 1e9)


def _frame_payload():
    return wire.encode(Simulator("aisle", seed=1).frame(0)[0])


def messages(n_each):
    """[(key, message_type, payload, seq)] with n_each messages of each of our 9 types."""
    frame = Simulator("aisle", seed=1).frame(0)[0]
    out = []
    for seq in range(n_each):
        frame_type, frame_payload = wire.encode(replace(frame, seq=seq, t_sample_ns=seq))
        dets = Detections(
            "radar0",
            seq,
            10 + seq,
            11 + seq,
            "safa:train=8",
            (Detection(5, 0.37, -0.2, 0.99, 0.5), Detection(9, 0.66, float("nan"), 1.0, 1.0)),
        )
        omap = ObstacleMap(
            seq, 2, 3, np.r_[np.inf, np.nan, 1.25 + seq, np.full(69, np.inf)], 0.3, 18.0
        )
        veh = VehicleState(seq, 2, 3, 0.1, -0.2, 3.0, 1.5 if seq % 2 else None, True)
        out += [
            (topics.key("frame"), frame_type, frame_payload, seq),
            (topics.key("detections"), *wire.encode(dets), seq),
            (topics.key("obstacles"), *wire.encode(omap), seq),
            (topics.key("vehicle"), *wire.encode(veh), seq),
            (
                topics.key("mavlink_tx"),
                "MavlinkTx",
                wire.encode(MavlinkTx(seq, 0, 0, "OBSTACLE_DISTANCE", bytes([seq % 256]) * 20))[1],
                seq,
            ),
            (
                topics.key("labels"),
                *wire.encode(Labels("radar0", seq, seq, seq, (4, 9), "sim")),
                seq,
            ),
            (
                topics.key("timing"),
                "FrameTiming",
                wire.encode(FrameTiming("radar0", seq, seq, 0, seq + 5, 1_500_000))[1],
                seq,
            ),
            (
                topics.key("nlos"),
                *wire.encode(
                    NlosTargets(
                        seq, seq, seq, "mpf", (NlosTarget(7.0, 2.5, 30.0, 12.0, seq % 2 == 0),)
                    )
                ),
                seq,
            ),
            (
                topics.key("status"),
                "Status",
                wire.encode(Status(seq, 0, 0, "detector", "info", f"ok {seq}"))[1],
                seq,
            ),
        ]
    return out


def write_all(log, msgs, clock=None, dt_s=0.0):
    for i, (key, mtype, payload, seq) in enumerate(msgs):
        log.write(
            key,
            mtype,
            payload,
            log_time_ns=T0_NS + 1000 * i,
            publish_time_ns=T0_NS + 1000 * i - 7,
            sequence=seq,
        )
        if clock is not None:
            clock.advance(dt_s)


def recover(data: bytes):
    """Messages StreamReader gets out of the bytes of a file cut anywhere (kill -9)."""
    got = []
    try:
        for record in StreamReader(io.BytesIO(data)).records:
            if isinstance(record, Message):
                got.append(record)
    except (McapError, EOFError, ValueError, IndexError):  # the record cut by the crash
        pass
    return got


def test_round_trip_schemas_channels_metadata_and_counts(tmp_path):
    msgs = messages(200)
    clock = FakeClock()
    with McapLogger(
        tmp_path,
        clock=clock,
        metadata={"git_sha": "abc123"},
        attachments=[("config.toml", "application/toml", CONFIG_TOML)],
    ) as log:
        write_all(log, msgs, clock, dt_s=0.01)  # 12 s: the flush interval ends chunks early
        path = log.path
    assert log.closed and log.path is None and log.paths == [path] and log.files_written == 1
    assert path.name.startswith("avoid-20231114T221320Z-0") and path.suffix == ".mcap"
    assert sum(log.messages_by_key.values()) == len(msgs)
    assert log.bytes_by_key[topics.key("frame")] == sum(len(m[2]) for m in msgs[::9])

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert {s.name for s in summary.schemas.values()} == {
            wire.schema_name(t)
            for t in wire.PROTO
            if t not in ("RadarConfig", "Detection", "NlosTarget")
        }
        for schema in summary.schemas.values():
            assert schema.encoding == "protobuf" and schema.data == wire.FILE_DESCRIPTOR_SET
        by_topic = {c.topic: c for c in summary.channels.values()}
        assert set(by_topic) == {topics.key(name) for name in topics.TOPICS}
        for name, topic in topics.TOPICS.items():
            channel = by_topic[topics.key(name)]
            assert channel.message_encoding == "protobuf"
            schema = summary.schemas[channel.schema_id]
            assert schema.name == wire.schema_name(topic.message_type)
            assert summary.statistics.channel_message_counts[channel.id] == 200
        assert summary.statistics.message_count == len(msgs)
        assert summary.statistics.chunk_count >= 12  # >= one early chunk end per second
        compression = logger_mod.COMPRESSION.name.lower().replace("none", "")
        assert {c.compression for c in summary.chunk_indexes} == {compression}

        (meta,) = list(reader.iter_metadata())
        assert meta.name == "radar_avoid"
        assert meta.metadata == {"version": __version__, "git_sha": "abc123"}
        (att,) = list(reader.iter_attachments())
        assert (att.name, att.media_type, att.data) == (
            "config.toml",
            "application/toml",
            CONFIG_TOML,
        )

        decoded = list(reader.iter_decoded_messages(log_time_order=False))
        assert len(decoded) == len(msgs)
        for (schema, channel, message, pb), (key, mtype, payload, seq) in zip(decoded, msgs):
            assert channel.topic == key and schema.name == wire.schema_name(mtype)
            assert message.data == payload and message.sequence == seq
            # the file's own schema decodes to the message our wire format parses
            ours = wire.PROTO[mtype].FromString(payload)
            assert pb.SerializeToString() == ours.SerializeToString() and pb.seq == seq

        raw = list(reader.iter_messages(log_time_order=True))
        for i, ((_, channel, message), (key, _, payload, _)) in enumerate(zip(raw, msgs)):
            assert channel.topic == key and message.data == payload
            assert message.log_time == T0_NS + 1000 * i
            assert message.publish_time == T0_NS + 1000 * i - 7
    frame_back = wire.decode("RadarFrame", raw[0][2].data)
    assert frame_back.seq == 0 and frame_back.profile.shape == (256,)


def test_rotation_by_size_gives_complete_files(tmp_path):
    msgs = messages(300)
    with McapLogger(
        tmp_path, chunk_size=16 * 1024, rotate_bytes=256 * 1024, clock=FakeClock(), fsync=False
    ) as log:
        write_all(log, msgs)
    assert len(log.paths) >= 5 and log.files_written == len(log.paths)
    assert sorted(tmp_path.iterdir()) == sorted(log.paths)
    total, seqs = 0, []
    for path in log.paths:
        assert path.stat().st_size < 256 * 1024 + 16 * 1024 + 20_000  # one chunk of overshoot
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            # every channel is re-registered in every file after the first
            if path != log.paths[0]:
                assert len(summary.channels) == len(topics.TOPICS)
            assert list(reader.iter_metadata())[0].metadata["version"] == __version__
            assert [a.name for a in reader.iter_attachments()] == []
            n = 0
            for _, channel, message in reader.iter_messages(log_time_order=False):
                n += 1
                if channel.topic == topics.key("frame"):
                    seqs.append(message.sequence)
            assert n == summary.statistics.message_count > 0
            total += n
    assert total == len(msgs) and seqs == list(range(300))


def test_a_rotation_opens_the_new_file_with_a_frame(tmp_path):
    """By size and by age, each new file starts with a RadarFrame: a frame and the messages
    that follow it (its detections, labels) share a file, so a log's files are scored apart
    (avoid roc); with no frame the rotation waits at most a sixteenth of the size."""
    clock = FakeClock()
    with McapLogger(
        tmp_path, chunk_size=16 * 1024, rotate_bytes=64 * 1024, clock=clock, fsync=False
    ) as log:
        write_all(log, messages(120), clock, dt_s=0.01)
    assert len(log.paths) >= 4
    for path in log.paths[1:]:
        with open(path, "rb") as f:
            _, channel, _ = next(make_reader(f).iter_messages(log_time_order=False))
        assert channel.topic == topics.key("frame")
    no_frames = [m for m in messages(120) if m[0] != topics.key("frame")]
    with McapLogger(
        tmp_path / "no-frames", chunk_size=4096, rotate_bytes=16 * 1024, fsync=False
    ) as log:
        write_all(log, no_frames)
    assert len(log.paths) >= 2  # at 16 KiB + a chunk, and a chunk of overshoot
    assert all(p.stat().st_size < 16 * 1024 + 2 * 4096 + 20_000 for p in log.paths)


def test_rotation_by_time(tmp_path):
    clock = FakeClock()
    with McapLogger(tmp_path, rotate_s=10.0, clock=clock, fsync=False) as log:
        write_all(log, messages(66), clock, dt_s=0.05)  # 594 messages over 29.7 s
    assert len(log.paths) == 3
    names = [p.name for p in log.paths]
    assert names[0].endswith("Z-0.mcap") and names[2].endswith("Z-2.mcap")
    assert names[1].startswith("avoid-20231114T221330Z")  # opened 10 s after the first


def test_quota_deletes_oldest_of_our_files_only(tmp_path):
    foreign = [tmp_path / "notes.mcap", tmp_path / "avoid-latest.mcap"]
    for p in foreign:
        p.write_bytes(b"x" * 500_000)
    quota = 600 * 1024
    with McapLogger(
        tmp_path,
        chunk_size=16 * 1024,
        rotate_bytes=200 * 1024,
        fsync=False,
        max_total_bytes=quota,
        clock=FakeClock(),
    ) as log:
        write_all(log, messages(300))
        current = log.path
        assert current.exists()
    left = sorted(p for p in tmp_path.iterdir() if p not in foreign)
    assert all(p.exists() for p in foreign)
    assert len(log.paths) >= 8 and current in left
    assert left == sorted(log.paths[-len(left) :])  # the newest survive, the oldest went
    # before the last file opened, the older ones were under the quota
    assert sum(p.stat().st_size for p in left if p != current) < quota


def test_truncated_file_is_readable_up_to_the_last_complete_chunk(tmp_path):
    """A kill -9 leaves what the process had handed to the OS: every complete chunk.

    At most the open chunk is lost: it holds under ``chunk_size`` bytes of message records
    (a record is the payload plus 31 bytes), so at most ``chunk_size // 10_395`` = 6 of these
    10 kB RadarFrames here (with the defaults, 128 KiB: ~35 messages of the 30 FPS mix).
    """
    frame_type, frame = _frame_payload()
    chunk_size = 64 * 1024
    record_size = len(frame) + 31
    max_lost = chunk_size // record_size
    clock = FakeClock()  # never advances: no flush by interval
    log = McapLogger(tmp_path, chunk_size=chunk_size, clock=clock)
    key = topics.key("frame")
    for seq in range(100):
        log.write(
            key, frame_type, frame, log_time_ns=T0_NS + seq, publish_time_ns=T0_NS, sequence=seq
        )
    cut = log.path.read_bytes()  # what kill -9 would leave on disk
    with pytest.raises(Exception):  # noqa: B017 (no summary, no footer: the seeking reader gives up, with one of several errors)
        list(make_reader(io.BytesIO(cut)).iter_messages())
    got = recover(cut)
    lost = 100 - len(got)
    assert 0 < lost <= max_lost
    assert [m.sequence for m in got] == list(range(len(got)))
    assert all(m.data == frame for m in got)

    log.flush()  # ends the open chunk early: now nothing is lost
    assert [m.sequence for m in recover(log.path.read_bytes())] == list(range(100))

    log.write(key, frame_type, frame, log_time_ns=T0_NS, publish_time_ns=T0_NS, sequence=100)
    assert len(recover(log.path.read_bytes())) == 100  # in the open chunk again
    clock.advance(1.0)  # the flush interval elapses: the next write ends the chunk
    log.write(key, frame_type, frame, log_time_ns=T0_NS, publish_time_ns=T0_NS, sequence=101)
    assert len(recover(log.path.read_bytes())) == 102
    log.close()


def test_close_is_idempotent_and_signal_safe(tmp_path):
    frame_type, frame = _frame_payload()
    key = topics.key("frame")
    log = McapLogger(tmp_path, clock=FakeClock())
    log.write(key, frame_type, frame, log_time_ns=T0_NS, publish_time_ns=T0_NS)
    path = log.path
    log.close()
    log.close()
    log.write(key, frame_type, frame, log_time_ns=T0_NS, publish_time_ns=T0_NS)  # dropped
    assert log.files_written == 1 and log.dropped_messages == 1
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 1

    # A "signal handler" calling close() in the middle of write(): the file is finished as
    # soon as that write returns, with the interrupted message in it.
    class InterruptingClock(FakeClock):
        log = None

        def __call__(self):
            if self.log is not None and self.log.messages_by_key:
                self.log.close()
            return super().__call__()

    clock = InterruptingClock()
    log = InterruptingClock.log = clock.log = McapLogger(tmp_path / "sig", clock=clock)
    log.write(key, frame_type, frame, log_time_ns=T0_NS, publish_time_ns=T0_NS)
    path = log.path
    log.write(key, frame_type, frame, log_time_ns=T0_NS + 1, publish_time_ns=T0_NS)
    assert log.closed and log.files_written == 1
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 2


def test_unwritable_directory_is_an_input_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(InputError, match="cannot write MCAP files in .*file/logs"):
        McapLogger(blocker / "logs")
    with pytest.raises(InputError, match="not a directory"):
        McapLogger(blocker)
    with pytest.raises(InputError, match="key 'k' is logged as Status"):
        with McapLogger(tmp_path / "ok") as log:
            log.write("k", "Status", b"", log_time_ns=0, publish_time_ns=0)
            log.write("k", "RadarFrame", b"", log_time_ns=0, publish_time_ns=0)


def test_disk_full_is_logged_once_counted_and_retried(tmp_path, monkeypatch, caplog):
    from tests.faults.flight import FailingFiles

    disk = FailingFiles(monkeypatch)
    msgs = messages(40)
    clock = FakeClock()
    caplog.set_level(logging.ERROR, logger="radar_avoid.logger")
    log = McapLogger(
        tmp_path,
        chunk_size=16 * 1024,
        rotate_bytes=50 * 1024,
        clock=clock,
        fsync=False,
        retry_s=5.0,
    )
    write_all(log, msgs[:160])  # a few finished files
    closed = list(log.paths[:-1])
    assert len(closed) >= 2
    closed_bytes = [p.read_bytes() for p in closed]
    disk.fail(errno.ENOSPC)()
    write_all(log, msgs[160:])
    assert log.write_errors == 1 and log.path is None and log.dropped_messages > 0
    assert len(caplog.records) == 1 and "No space left on device" in caplog.records[0].message
    assert [p.read_bytes() for p in closed] == closed_bytes  # closed files are untouched

    disk.heal()()
    clock.advance(5.0)  # retry_s: the next write opens a new file
    write_all(log, msgs[:12])
    assert log.path is not None and log.path not in closed
    log.close()
    with open(log.paths[-1], "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 12
    for p in closed:
        with open(p, "rb") as f:
            assert make_reader(f).get_summary().statistics.message_count > 0
    shutil.rmtree(tmp_path)


def test_log_lines_across_rotations_never_touch_a_closing_file(tmp_path, capsys):
    import logging

    from mcap.reader import make_reader

    from avoid import wire as _wire
    from replay.logger import McapLogger, McapLogHandler

    # Given a logger rotating every few kB, with the service's log lines written into it
    lg = McapLogger(tmp_path, chunk_size=4096, rotate_bytes=20_000, fsync=False)
    handler = McapLogHandler(lg)
    root = logging.getLogger("radar_avoid")
    root.addHandler(handler)
    old_level = root.level
    root.setLevel(logging.INFO)
    try:
        rng = np.random.default_rng(0)
        for k in range(200):
            text = rng.bytes(500).hex()  # incompressible, so the files grow and rotate
            payload = _wire.encode(Status(1, 1, 1, "n", "info", text))[1]
            lg.write("avoid/status", "Status", payload, log_time_ns=k, publish_time_ns=k)
            logging.getLogger("radar_avoid.test").info("line %d", k)
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
        lg.close()
    # Then no write error and no traceback, several complete files, each readable to its end
    assert handler.errors == 0 and "Traceback" not in capsys.readouterr().err
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) >= 5
    closed_lines = 0
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            assert reader.get_summary() is not None  # finished: summary and footer
            for _, channel, msg in reader.iter_messages():
                if channel.topic == "foxglove/log":
                    closed_lines += b"closed " in msg.data
    # and the rotation's own "closed ..." lines were kept, in a later file
    assert closed_lines >= len(files) - 1


def test_a_full_disk_at_rotation_leaves_no_empty_file(tmp_path, monkeypatch):
    import errno

    from mcap.reader import make_reader

    import replay.logger as rl
    from avoid import wire as _wire

    t = [0]
    lg = rl.McapLogger(
        tmp_path, chunk_size=4096, rotate_s=1.0, fsync=False, retry_s=1.0, clock=lambda: t[0]
    )
    payload = _wire.encode(Status(1, 1, 1, "n", "info", "ok"))[1]
    lg.write("avoid/status", "Status", payload, log_time_ns=0, publish_time_ns=0)
    real_start = rl.Writer.start

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    # When the disk is full at every new file, for 10 retries
    monkeypatch.setattr(rl.Writer, "start", full)
    for k in range(1, 12):
        t[0] = k * 1_100_000_000
        lg.write("avoid/status", "Status", payload, log_time_ns=t[0], publish_time_ns=t[0])
    monkeypatch.setattr(rl.Writer, "start", real_start)
    t[0] += 1_100_000_000
    lg.write("avoid/status", "Status", payload, log_time_ns=t[0], publish_time_ns=t[0])
    lg.close()
    # Then only complete files remain: the first one and the one opened once space came back
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 2 and lg.write_errors >= 10
    for f in files:
        with open(f, "rb") as fh:
            assert make_reader(fh).get_summary() is not None


def test_the_quota_holds_within_one_chunk_at_every_write(tmp_path):
    # Given a quota of 600 kB and default-size rotation (far larger than the quota)
    quota, chunk = 600 * 1024, 16 * 1024
    worst = 0
    with McapLogger(
        tmp_path, chunk_size=chunk, fsync=False, max_total_bytes=quota, clock=FakeClock()
    ) as log:
        for i, (key, mtype, payload, seq) in enumerate(messages(300)):
            log.write(
                key,
                mtype,
                payload,
                log_time_ns=T0_NS + 1000 * i,
                publish_time_ns=T0_NS + 1000 * i,
                sequence=seq,
            )
            on_disk = sum(p.stat().st_size for p in tmp_path.glob("*.mcap"))
            worst = max(worst, on_disk)
    # Then the directory never held more than the quota and one chunk (and a file's summary)
    assert worst <= quota + 2 * chunk, worst
    assert len(log.paths) >= 2  # it rotated to stay under the quota


def test_drop_empty_deletes_a_file_without_messages_and_keeps_one_with(tmp_path):
    # Given a logger that never wrote a message (a start that failed after it opened)
    empty = McapLogger(tmp_path / "empty", fsync=False)
    (path,) = empty.paths
    assert path.exists()
    # When it is closed with drop_empty, Then its file is gone and no path is left
    empty.close(drop_empty=True)
    assert not path.exists() and empty.paths == [] and empty.closed
    # and a logger that wrote one keeps its file
    kept = McapLogger(tmp_path / "kept", fsync=False)
    kept.write("avoid/x", "Status", b"", log_time_ns=1, publish_time_ns=1, sequence=1)
    kept.close(drop_empty=True)
    assert [p.exists() for p in kept.paths] == [True]
