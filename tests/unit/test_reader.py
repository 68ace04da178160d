"""The log reader's checks: every kind of bad file is a LogError naming it, in one line; a
schema of an incompatible version is refused, one that only adds fields is read; a log is a
source that hands out frames, vehicle states and labels in the order they were logged."""

from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2
from mcap.writer import Writer

from avoid import wire
from avoid.frames import Labels, VehicleState
from radar_driver.sim.simulator import Simulator
from radar_driver.source import SourceError, SourceSpec
from replay.logger import McapLogger
from replay.reader import LogError, open_log, recover, reference_paths
from replay.source import McapSource

FRAME_TOPIC = "avoid/radar/front/frame"


def _write_log(directory, n=10, t0_ns=None, label_offset=0):
    sim = Simulator("aisle", seed=1) if t0_ns is None else Simulator("aisle", seed=1, t0_ns=t0_ns)
    frames = [sim.frame(i)[0] for i in range(n)]
    with McapLogger(directory, fsync=False) as log:
        for i, f in enumerate(frames):
            t = f.t_sample_ns
            log.write(
                "avoid/vehicle/state",
                *wire.encode(VehicleState(i, t, t, 0.0, 0.01 * i, 0.0)),
                log_time_ns=t,
                publish_time_ns=t,
                sequence=i,
            )
            log.write(
                FRAME_TOPIC, *wire.encode(f), log_time_ns=t + 1, publish_time_ns=t, sequence=f.seq
            )
            log.write(
                "avoid/radar/front/labels",
                *wire.encode(
                    Labels("front", f.seq, t, t, (i + label_offset, i + 1 + label_offset), "sim")
                ),
                log_time_ns=t + 2,
                publish_time_ns=t,
                sequence=f.seq,
            )
    return log.paths[0], frames


def test_bad_files_are_one_line_log_errors(tmp_path):
    path, _ = _write_log(tmp_path)
    data = path.read_bytes()
    cases = {
        "missing.mcap": None,
        "empty.mcap": b"",
        "junk.mcap": b"\x00" * 100,
        "head.mcap": data[:7],
        "cut.mcap": data[:-100],
    }
    for name, content in cases.items():
        p = tmp_path / name
        if content is not None:
            p.write_bytes(content)
        with pytest.raises(LogError) as err:
            open_log(p)
        assert name in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(LogError, match="--recover"):
        open_log(tmp_path / "cut.mcap")


def test_a_corrupt_chunk_is_a_log_error(tmp_path):
    path, _ = _write_log(tmp_path)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF  # a byte inside a compressed chunk
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match="flipped.mcap"):
        with open_log(bad) as log:
            list(log.messages())


def _log_with_schema(path, fields):
    fd = descriptor_pb2.FileDescriptorProto(name="x.proto", package="radar_avoid", syntax="proto3")
    msg = fd.message_type.add(name="RadarFrame")
    for number, (name, ftype) in enumerate(fields, start=1):
        msg.field.add(
            name=name,
            number=number,
            type=ftype,
            label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
        )
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(
            "radar_avoid.RadarFrame",
            "protobuf",
            descriptor_pb2.FileDescriptorSet(file=[fd]).SerializeToString(),
        )
        cid = w.register_channel(FRAME_TOPIC, "protobuf", sid)
        w.add_message(cid, log_time=1, data=b"", publish_time=1)
        w.finish()


def test_schema_of_an_incompatible_version_is_refused_an_extended_one_read(tmp_path):
    F = descriptor_pb2.FieldDescriptorProto
    ours = [(f.name, f.type) for f in wire.PROTO["RadarFrame"].DESCRIPTOR.fields]
    _log_with_schema(tmp_path / "extended.mcap", ours + [("new_field", F.TYPE_STRING)])
    with open_log(tmp_path / "extended.mcap") as log:
        assert log.topics[FRAME_TOPIC] == "RadarFrame"
    renumbered = [ours[1], ours[0]] + ours[2:]  # radar_id and seq swapped
    _log_with_schema(tmp_path / "old.mcap", renumbered)
    with pytest.raises(LogError, match="incompatible version"):
        open_log(tmp_path / "old.mcap")


def test_a_schema_with_a_name_that_is_not_utf8_is_a_log_error(tmp_path):
    # Given a schema whose message name has a byte flipped out of UTF-8 (protobuf then gives
    # the name as bytes: the check once failed on it with a TypeError)
    fds = descriptor_pb2.FileDescriptorSet()
    fds.ParseFromString(wire.FILE_DESCRIPTOR_SET)
    data = fds.SerializeToString().replace(b"RadarFrame", b"Radar\xfframe", 1)
    path = tmp_path / "name.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        cid = w.register_channel(
            FRAME_TOPIC, "protobuf", w.register_schema("radar_avoid.RadarFrame", "protobuf", data)
        )
        w.add_message(cid, log_time=1, data=b"", publish_time=1)
        w.finish()
    # Then it is one line naming the file
    with pytest.raises(LogError, match="name.mcap: .*a name that is not UTF-8"):
        open_log(path)


def test_recover_refuses_non_mcap_and_existing_outputs(tmp_path):
    path, _ = _write_log(tmp_path)
    (tmp_path / "junk").write_bytes(b"hello")
    with pytest.raises(LogError, match="not an MCAP"):
        recover(tmp_path / "junk", tmp_path / "out.mcap")
    with pytest.raises(LogError, match="exists"):
        recover(path, path)
    report = recover(path, tmp_path / "copy.mcap")  # a complete file: all of it, no error
    assert report.messages == 30 and not report.error and report.dropped_tail_bytes == 0


def test_log_source_hands_out_frames_states_and_labels_in_logged_order(tmp_path):
    path, frames = _write_log(tmp_path)
    src = McapSource(SourceSpec("mcap", [str(path)], {"speed": "0"})).open()
    got = []
    while (f := src.read_frame(0.1)) is not None:
        states = src.take_vehicle_states()
        got.append((f.seq, f.t_sample_ns, [s.seq for s in states], src.labels(f).bins))
    src.close()
    # the state logged just before frame i is handed out with frame i; labels follow frames
    assert got == [(f.seq, f.t_sample_ns, [i], (i, i + 1)) for i, f in enumerate(frames)]
    assert src.exhausted


def test_log_source_paces_at_the_requested_speed(tmp_path):
    import time

    path, frames = _write_log(tmp_path, n=7)  # 6 frame periods of 1/30 s: 0.2 s recorded
    src = McapSource(SourceSpec("mcap", [str(path)], {"speed": "2"})).open()
    t0 = time.monotonic()
    n = 0
    while src.read_frame(1.0) is not None:
        n += 1
    elapsed = time.monotonic() - t0
    src.close()
    assert n == 7 and 0.09 <= elapsed < 0.3  # 0.1 s at twice the recorded speed


def test_log_source_bad_specs(tmp_path):
    path, _ = _write_log(tmp_path)
    for spec, match in (
        (SourceSpec("mcap", [], {}), "expected one or more"),
        (SourceSpec("mcap", [str(path)], {"speed": "-1"}), "speed"),
        (SourceSpec("mcap", [str(path)], {"radar": "rear"}), "rear"),
        (SourceSpec("mcap", [str(tmp_path / "none.mcap")], {}), "no such file"),
    ):
        with pytest.raises(SourceError, match=match):
            McapSource(spec).open()


def test_roc_inputs_of_two_flights_with_the_same_sequence_numbers_stay_apart(tmp_path):
    from replay.roc import load_log_inputs

    a, frames_a = _write_log(tmp_path / "a")
    b, frames_b = _write_log(
        tmp_path / "b", t0_ns=frames_a[-1].t_sample_ns + 10**9, label_offset=100
    )
    assert [f.seq for f in frames_a] == [f.seq for f in frames_b]
    profiles, labels, info = load_log_inputs([a, b])
    assert info == {"logs": 2, "frames_read": 20, "frames_labelled": 20}
    assert [lab.tolist() for lab in labels] == (
        [[i, i + 1] for i in range(10)] + [[i + 100, i + 101] for i in range(10)]
    )


def test_recover_skips_a_damaged_chunk_and_keeps_the_later_ones(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "log.mcap"
    with open(path, "wb") as fh:
        from mcap.writer import Writer

        w = Writer(fh, chunk_size=2000)
        w.start()
        sid = w.register_schema("s", "raw", b"")
        cid = w.register_channel("t", "raw", sid)
        for k in range(200):
            w.add_message(cid, log_time=k, publish_time=k, sequence=k, data=bytes([k % 256]) * 100)
        w.finish()
    data = bytearray(path.read_bytes())
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 8
    victim = chunks[len(chunks) // 3]
    # flip bytes inside one chunk's compressed records (its lengths stay intact)
    mid = victim.chunk_start_offset + victim.chunk_length // 2
    data[mid : mid + 16] = bytes(b ^ 0xFF for b in data[mid : mid + 16])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    report = recover(bad, tmp_path / "good.mcap")
    # Then only that chunk's messages are lost, the later ones are all back, and it is said
    assert report.skipped_records == 1 and "byte" in report.first_skip
    with open(tmp_path / "good.mcap", "rb") as fh:
        seqs = [m.sequence for _, _, m in make_reader(fh).iter_messages()]
    lost = 200 - len(seqs)
    assert 0 < lost <= 2000 // 100 + 1 and seqs[-1] == 199
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


# ------------------------------------------------------------------ the fast paths of avoid roc


def _small_log(tmp_path, monkeypatch, compression, name="log"):
    """A log of 12 frames and their labels, and other messages, in chunks of ~40 kB."""
    import replay.logger as logger

    monkeypatch.setattr(logger, "COMPRESSION", compression)
    sim = Simulator("aisle", seed=3)
    with McapLogger(tmp_path / name, fsync=False, chunk_size=40_000) as log:
        for i in range(12):
            f = sim.frame(i)[0]
            t = f.t_sample_ns
            log.write(FRAME_TOPIC, *wire.encode(f), log_time_ns=t, publish_time_ns=t, sequence=i)
            labels = Labels("front", f.seq, t, t, (i, 200 + i), "sim")
            log.write(LABELS_TOPIC, *wire.encode(labels), log_time_ns=t, publish_time_ns=t)
            state = VehicleState(i, t, t, 0.0, 0.01 * i, 0.0)
            log.write("avoid/vehicle/state", *wire.encode(state), log_time_ns=t, publish_time_ns=t)
    return log.paths[0]


LABELS_TOPIC = "avoid/radar/front/labels"


def _outcome(path):
    """read_log_frames of ``path`` as plain values, or its error."""
    from replay.roc import read_log_frames

    try:
        got = read_log_frames(path)
    except Exception as exc:  # noqa: BLE001 (the outcome compared, whatever it is)
        return type(exc).__name__, str(exc)
    return (
        got.frame_keys,
        got.profiles.dtype.str,
        got.profiles.shape,
        got.profiles.tobytes(),
        got.label_keys,
        got.label_bins.tolist(),
        got.label_offsets.tolist(),
    )


def _chunks(path):
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return make_reader(fh).get_summary().chunk_indexes


def test_a_log_read_a_window_at_a_time_gives_what_it_gives_whole(tmp_path, monkeypatch):
    """Windows of decompressed chunks (one chunk each, a few, the whole log) give the same
    frames and labels: the memory of reading a log is the window's, whatever its size."""
    from mcap.writer import CompressionType

    import replay.reader as reader

    path = _small_log(tmp_path, monkeypatch, CompressionType.LZ4)
    whole = _outcome(path)
    topics = [FRAME_TOPIC, LABELS_TOPIC]
    for window in (1, 100_000):
        monkeypatch.setattr(reader, "DECOMPRESSED_WINDOW", window)
        with reader.open_log(path) as log:
            n_windows = sum(1 for _ in log.span_windows(topics))
        n_chunks = len(_chunks(path))
        assert n_windows == n_chunks if window == 1 else 1 < n_windows < n_chunks
        assert _outcome(path) == whole


@pytest.mark.parametrize("window", [None, 30_000, 70_000])
def test_the_fast_paths_read_what_the_reference_paths_read_good_logs_and_damaged(
    tmp_path, monkeypatch, window
):
    import random
    import struct
    import zlib

    from mcap.writer import CompressionType

    import replay.reader as reader

    if window is not None:  # windows smaller than the file: some chunks larger than one
        monkeypatch.setattr(reader, "READ_WINDOW", window)

    # Given logs (lz4, zstd, uncompressed) and, seeded, damaged copies: bytes flipped in a chunk,
    # in its header, in the summary; an uncompressed chunk's records damaged, its CRC right
    rng = random.Random(11)
    files = []
    for compression in (CompressionType.LZ4, CompressionType.ZSTD, CompressionType.NONE):
        path = _small_log(tmp_path, monkeypatch, compression, name=compression.name)
        data = path.read_bytes()
        chunks = [(c.chunk_start_offset, c.chunk_length) for c in _chunks(path)]
        summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
        files.append(path)
        for k in range(45):
            d = bytearray(data)
            at, length = chunks[k % len(chunks)]
            if k % 3 == 0:
                d[at + rng.randrange(length)] ^= 1 << rng.randrange(8)
            elif k % 3 == 1:
                d[at + rng.randrange(9, 60)] = rng.randrange(256)
            else:
                d[summary_start + rng.randrange(len(d) - 37 - summary_start)] = rng.randrange(256)
            if compression == CompressionType.NONE and k % 2:  # the records, CRC made right
                name_length = struct.unpack_from("<I", data, at + 9 + 28)[0]
                records = at + 9 + 32 + name_length + 8
                n = struct.unpack_from("<Q", data, records - 8)[0]
                for _ in range(2):
                    d[records + rng.randrange(n)] = rng.randrange(256)
                struct.pack_into("<I", d, at + 9 + 24, zlib.crc32(bytes(d[records : records + n])))
            files.append(tmp_path / f"{compression.name}-{k}.mcap")
            files[-1].write_bytes(bytes(d))
    fast = [_outcome(p) for p in files]
    with reference_paths():
        reference = [_outcome(p) for p in files]
    # Then each reads the same frames and labels, or fails with the same message
    assert fast == reference
    failed = [o for o in fast if len(o) == 2]
    assert fast[0][1:3] == ("<f4", (12, 256)) and 10 < len(failed) < len(files) - 10
    # (one line each, of the reader's errors: a LogError, or the codec's for a bad Labels)
    assert {o[0] for o in failed} <= {"LogError", "InputError"}
    assert not any("\n" in o[1] for o in failed)
    assert sum("corrupt MCAP data" in o[1] for o in failed) > 10


def test_a_damaged_chunk_is_a_log_error_naming_the_file(tmp_path, monkeypatch):
    import struct
    import zlib

    from mcap.writer import CompressionType

    from replay.roc import read_log_frames

    path = _small_log(tmp_path, monkeypatch, CompressionType.NONE)
    first = _chunks(path)[0].chunk_start_offset
    name_length = struct.unpack_from("<I", path.read_bytes(), first + 9 + 28)[0]
    records = first + 9 + 32 + name_length + 8

    def damaged(name, edit):
        d = bytearray(path.read_bytes())
        edit(d)
        (tmp_path / name).write_bytes(bytes(d))
        return tmp_path / name

    def crc_right(d):
        n = struct.unpack_from("<Q", d, records - 8)[0]
        struct.pack_into("<I", d, first + 9 + 24, zlib.crc32(bytes(d[records : records + n])))

    def long_record(d):
        struct.pack_into("<Q", d, records + 1, 1 << 40)  # the first record past the chunk
        crc_right(d)

    def flipped(d):
        d[records + 40] ^= 0xFF

    cases = {
        "past.mcap": (long_record, "a record runs past the end of its chunk"),
        "crc.mcap": (flipped, "CRCValidationError: crc validation failed in Chunk"),
    }
    for name, (edit, message) in cases.items():
        bad = damaged(name, edit)
        with pytest.raises(LogError) as err:
            read_log_frames(bad)
        assert str(err.value).startswith(f"{bad}: corrupt MCAP data") and message in str(err.value)
        with reference_paths(), pytest.raises(LogError) as again:
            read_log_frames(bad)
        assert str(again.value) == str(err.value)


def test_spans_and_payloads_are_the_messages_of_the_topics_with_or_without_chunk_indexes(
    tmp_path, monkeypatch
):
    from mcap.writer import CompressionType

    path = _small_log(tmp_path, monkeypatch, CompressionType.ZSTD)
    # the same messages, written without chunks (no chunk index: read by `messages`)
    plain = tmp_path / "plain.mcap"
    with open_log(path) as log, open(plain, "wb") as fh:
        w = Writer(fh, use_chunking=False)
        w.start()
        ids = {}
        for m in log.messages():
            if m.topic not in ids:
                sid = w.register_schema(
                    wire.schema_name(m.message_type), "protobuf", wire.FILE_DESCRIPTOR_SET
                )
                ids[m.topic] = w.register_channel(m.topic, "protobuf", sid)
            w.add_message(ids[m.topic], log_time=m.log_time_ns, data=m.payload, publish_time=0)
        w.finish()
    topics = [FRAME_TOPIC, LABELS_TOPIC]
    for p in (path, plain):
        with open_log(p) as log:
            want = [(m.topic, m.payload) for m in log.messages(topics)]
            spans = log.spans(topics)
            got = list(log.payloads(topics))
        assert got == want and len(want) == 24
        view = memoryview(spans.data)
        assert [
            (spans.topic_of[c], bytes(view[a:b]))
            for c, a, b in zip(spans.channel.tolist(), spans.start.tolist(), spans.stop.tolist())
        ] == want


def test_the_summary_read_with_struct_is_the_mcap_librarys(tmp_path, monkeypatch):
    from mcap.reader import make_reader
    from mcap.writer import CompressionType

    import replay.reader as reader

    data = Path(__file__).resolve().parents[1] / "data"
    paths = [*sorted(data.glob("*.mcap")), _small_log(tmp_path, monkeypatch, CompressionType.LZ4)]
    for path in paths:
        with open(path, "rb") as fh:
            fast = reader._plain_summary(fh)
            fh.seek(0)
            slow = make_reader(fh).get_summary()
        assert fast is not None and len(fast.chunk_indexes) == len(slow.chunk_indexes) > 0
        assert all(getattr(fast, k) == getattr(slow, k) for k in vars(slow))
        ids = {cid for cid, ch in slow.channels.items() if ch.topic.endswith("/frame")}
        held = [c for c in slow.chunk_indexes if ids & c.message_index_offsets.keys()]
        assert fast.chunk_table(ids) == (
            [c.chunk_start_offset for c in held],
            [c.chunk_length for c in held],
            [c.uncompressed_size for c in held],
        )


def test_a_chunk_index_that_is_not_plain_is_read_by_the_mcap_library(tmp_path, monkeypatch):
    import struct

    from mcap.writer import CompressionType

    import replay.reader as reader

    path = _small_log(tmp_path, monkeypatch, CompressionType.ZSTD)
    data = path.read_bytes()
    at = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]  # the summary's first record
    while data[at] != 0x08:  # to the first chunk index
        at += 9 + struct.unpack_from("<Q", data, at + 1)[0]
    body = at + 9
    n = struct.unpack_from("<I", data, body + 32)[0]
    edits = {
        "name.mcap": (body + 36 + n + 12, b"\xff"),  # a compression name not UTF-8
        "entry.mcap": (body + 32, struct.pack("<I", n - 1)),  # a partial entry
    }
    for name, (where, value) in edits.items():
        bad = bytearray(data)
        bad[where : where + len(value)] = value
        (tmp_path / name).write_bytes(bytes(bad))
        with open(tmp_path / name, "rb") as fh:
            assert reader._plain_summary(fh) is None
        outcome = _outcome(tmp_path / name)
        with reference_paths():
            assert _outcome(tmp_path / name) == outcome
    assert "UnicodeDecodeError" in _outcome(tmp_path / "name.mcap")[1]
