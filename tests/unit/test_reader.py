"""The log reader's checks: every kind of bad file is a LogError naming it, in one line; a
schema of an incompatible version is refused, one that only adds fields is read; a log is a
source that hands out frames, vehicle states and labels in the order they were logged."""

import pytest
from google.protobuf import descriptor_pb2
from mcap.writer import Writer

from avoid import wire
from avoid.frames import Labels, VehicleState
from radar_driver.sim.simulator import Simulator
from radar_driver.source import SourceError, SourceSpec
from replay.logger import McapLogger
from replay.reader import LogError, open_log, recover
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
