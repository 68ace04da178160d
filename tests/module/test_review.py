"""`avoid review`: the summary of a flight log checked against what was written into it, the
plots, recovery of a truncated log, reviewer labels (round trip, byte-identical copy) and one
line on stderr for every bad input.

The logs are real MCAP files written with `replay.logger.McapLogger` (small, deterministic);
one test also reviews the log of a real ``avoid run`` of the simulator.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from avoid import topics, wire
from avoid.cli import main
from avoid.errors import InputError
from avoid.frames import (
    Detection,
    Detections,
    FrameTiming,
    Labels,
    MavlinkTx,
    ObstacleMap,
    RadarConfig,
    RadarFrame,
    Status,
)
from mavlink.bridge import FRESH_TEXT, STALE_TEXT
from replay.flight import read_flight
from replay.logger import McapLogger
from replay.reader import open_log
from replay.review_plots import parse_at, plot_review
from replay.summary import BASELINE_SPEC, format_summary, roc_of, summarize, to_json

T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 33_333_333  # 30 frames/s
RID = "front"
N_BINS = 64
SEQS = [s for s in range(62) if s not in (20, 21)]  # 60 frames, 2 dropped in one gap
STALE_AT, FRESH_AT = 30, 45  # frame indexes of the STATUSTEXT pair; no OBSTACLE_DISTANCE between
NEAREST_AT = 40  # frame index of the nearest obstacle (1.0 m)
STATUS_SEQS = [1, 2, 5]  # an MCAP sequence gap of 2 on avoid/status
DETECTOR = "safa:D=9,train=8,guard=2"
LABEL_BIN = 12
CONFIG = RadarConfig(radar_id=RID, n_samples=N_BINS)


class FakeClock:
    def __init__(self):
        self.t_ns = T0_NS

    def __call__(self):
        return self.t_ns


def _mav():
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega, ardupilotmega.MAVLink(None, srcSystem=1, srcComponent=196)


def _packets():
    m, mav = _mav()
    od = m.MAVLink_obstacle_distance_message(
        time_usec=1,
        sensor_type=3,
        distances=[2000] * 72,
        increment=5,
        min_distance=20,
        max_distance=1800,
    ).pack(mav)
    hb = m.MAVLink_heartbeat_message(
        type=18, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
    ).pack(mav)
    stale = m.MAVLink_statustext_message(severity=4, text=STALE_TEXT[:50].encode()).pack(mav)
    fresh = m.MAVLink_statustext_message(severity=6, text=FRESH_TEXT[:50].encode()).pack(mav)
    return bytes(od), bytes(hb), bytes(stale), bytes(fresh)


def _profile(i):
    rng = np.random.default_rng(i)
    p = (0.05 + 0.02 * rng.random(N_BINS)).astype(np.float32)
    p[LABEL_BIN] = 1.0
    return p


def latency_ns(i):
    return (i + 1) * 100_000  # 0.1 ms, 0.2 ms, ... 6.0 ms


def n_detections(i):
    return i % 4


def nearest_m(i):
    return 1.0 + abs(i - NEAREST_AT) * 0.1


def write_flight(directory, *, rotate_s=3600.0, with_labels=True, with_frames=True):
    """The test flight; returns (paths, expected)."""
    clock = FakeClock()
    lg = McapLogger(
        directory,
        clock=clock,
        rotate_s=rotate_s,
        fsync=False,
        metadata={"software_version": "9.9.9", "radar_id": RID, "radar_source": "test"},
        attachments=[("config.toml", "application/toml", b"[radar]\n")],
    )
    od, hb, stale, fresh = _packets()
    tx_seq = 0
    expected = {"od": 0, "hb": 0, "st": 0, "frame_t": [], "map_t": [], "last_t": 0}

    def put(topic, mtype, payload, t_ns, seq):
        expected["last_t"] = max(expected["last_t"], t_ns)
        lg.write(topic, mtype, payload, log_time_ns=t_ns, publish_time_ns=t_ns, sequence=seq)

    status_t = []
    for i, seq in enumerate(SEQS if with_frames else []):
        clock.t_ns = T0_NS + seq * PERIOD_NS
        t = clock.t_ns
        expected["frame_t"].append(t)
        frame = RadarFrame(RID, seq, t, t, _profile(i), CONFIG)
        put(topics.key("frame", RID), *wire.encode(frame), t, seq)
        dets = tuple(
            Detection(LABEL_BIN + k, (LABEL_BIN + k) * CONFIG.range_resolution_m, 0.0, 1.0, 1.0)
            for k in range(n_detections(i))
        )
        put(
            topics.key("detections", RID),
            *wire.encode(Detections(RID, seq, t, t + 1, DETECTOR, dets)),
            t + 1,
            seq,
        )
        if with_labels:
            put(
                topics.key("labels", RID),
                *wire.encode(Labels(RID, seq, t, t, (LABEL_BIN,), "sim")),
                t + 2,
                seq,
            )
        put(
            topics.key("timing", RID),
            *wire.encode(FrameTiming(RID, seq, t, t + 3, t, latency_ns(i))),
            t + 3,
            seq,
        )
        d = np.full(72, np.inf)
        d[36:] = np.nan
        d[2] = nearest_m(i)
        d[5] = 7.5
        put(
            topics.key("obstacles"),
            *wire.encode(ObstacleMap(seq, t, t + 4, d, 0.3, 18.0)),
            t + 4,
            seq,
        )
        expected["map_t"].append(t + 4)
        sends = []
        if i == STALE_AT:
            sends.append(("STATUSTEXT", stale))
        if i == FRESH_AT:
            sends.append(("STATUSTEXT", fresh))
        if i % 2 == 0 and not STALE_AT <= i < FRESH_AT:
            sends.append(("OBSTACLE_DISTANCE", od))
        if i % 30 == 0:
            sends.append(("HEARTBEAT", hb))
        for name, pkt in sends:
            tx_seq += 1
            expected[{"OBSTACLE_DISTANCE": "od", "HEARTBEAT": "hb", "STATUSTEXT": "st"}[name]] += 1
            if name == "STATUSTEXT":
                expected["stale_t" if pkt == stale else "fresh_t"] = t + 5
            put(
                topics.key("mavlink_tx"),
                *wire.encode(MavlinkTx(tx_seq, t, t, name, pkt)),
                t + 5,
                tx_seq,
            )
        if i in (10, 25, 50):
            status_t.append(t + 6)
    for seq, t in zip(STATUS_SEQS, status_t or [T0_NS, T0_NS + 1, T0_NS + 2]):
        put(
            topics.key("status"),
            *wire.encode(Status(seq, t, t, "runner", "info", f"status {seq}")),
            t,
            seq,
        )
    lg.close()
    return list(lg.paths), expected


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("flight")
    return write_flight(d, rotate_s=1.0)  # rotates every ~30 frames: 3 files


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    d = tmp_path_factory.mktemp("single")
    paths, expected = write_flight(d)
    assert len(paths) == 1
    return paths[0], expected


def _no_nan(text):
    def bad(c):
        raise AssertionError(f"non-standard JSON constant {c}")

    return json.loads(text, parse_constant=bad)


# --------------------------------------------------------------------------- summary


def test_summary_matches_what_was_written(flight):
    paths, exp = flight
    assert len(paths) >= 2  # the flight spans rotated files
    s = summarize(paths)
    t_s = lambda ns: (ns - T0_NS) / 1e9  # noqa: E731
    assert s["frames"] == len(SEQS) == 60
    assert s["radar_ids"] == [RID] and s["metadata_radar_id"] == RID
    assert s["software_version"] == "9.9.9"
    assert s["radar_source"] == "test"
    r = s["radars"][RID]
    assert r["dropped_frames"] == 2 and r["frame_seq_gaps"] == 1 and s["dropped_frames"] == 2
    assert r["frame_rate_hz"] == pytest.approx(59 / (61 * PERIOD_NS / 1e9))
    assert r["logged_rate_hz"] == pytest.approx(r["frame_rate_hz"])  # logged at their stamps
    assert r["bins"] == N_BINS
    # MCAP sequence gaps: the frame topics share the frame seq gap; status 1, 2, 5
    assert s["sequence_gaps"][topics.key("frame", RID)] == {
        "messages": 60,
        "gaps": 1,
        "missing": 2,
        "backwards": 0,
    }
    assert s["sequence_gaps"][topics.key("status")]["gaps"] == 1
    assert s["sequence_gaps"][topics.key("status")]["missing"] == 2
    assert s["sequence_gaps"][topics.key("mavlink_tx")]["gaps"] == 0
    lat = np.array([latency_ns(i) for i in range(60)]) / 1e6
    assert s["latency_ms"]["p50"] == pytest.approx(np.percentile(lat, 50))
    assert s["latency_ms"]["p90"] == pytest.approx(np.percentile(lat, 90))
    assert s["latency_ms"]["p99"] == pytest.approx(np.percentile(lat, 99))
    assert s["latency_ms"]["max"] == pytest.approx(6.0)
    assert s["latency_ms"]["p50"] == pytest.approx(3.05)
    counts = [n_detections(i) for i in range(60)]
    assert s["detections_per_frame"] == {"mean": pytest.approx(np.mean(counts)), "max": 3}
    assert s["detectors"] == [DETECTOR]
    assert s["nearest_obstacle"]["min_m"] == pytest.approx(1.0)
    assert s["nearest_obstacle"]["t_s"] == pytest.approx(t_s(exp["map_t"][NEAREST_AT]))
    assert s["nearest_obstacle"]["maps"] == 60
    assert s["mavlink_sent"] == {
        "OBSTACLE_DISTANCE": exp["od"],
        "HEARTBEAT": exp["hb"],
        "STATUSTEXT": 2,
    }
    (period,) = s["stale"]["periods"]
    assert period["start_s"] == pytest.approx(t_s(exp["stale_t"]))
    assert period["end_s"] == pytest.approx(t_s(exp["fresh_t"]))
    assert [x["text"] for x in s["statustext"]] == [STALE_TEXT, FRESH_TEXT]
    (gap,) = s["stale"]["obstacle_distance_gaps"]  # the cross-check sees the same hole
    assert gap["start_s"] < period["start_s"] and gap["end_s"] > period["end_s"] - 1e-9
    assert s["labels"] == {"frames_labelled": 60, "frames": 60, "sources": {"sim": 60}}
    assert s["roc"]["frames"] == 60 and s["roc"]["radar_id"] == RID
    specs = [d["spec"] for d in s["roc"]["detectors"]]
    assert specs[0].startswith("safa") and specs[-1] == BASELINE_SPEC
    assert s["duration_s"] == pytest.approx(t_s(exp["last_t"]))
    doc = _no_nan(to_json(s))
    assert doc["frames"] == 60
    text = format_summary(s)
    assert "60 frames" in text and "2 dropped" in text and "1.00 m" in text
    assert "STATUSTEXT" in text and DETECTOR in text


def test_the_radar_line_says_the_logged_rate_and_the_stamps_when_they_differ(single):
    path, _ = single
    s = summarize([path])
    r = s["radars"][RID]
    # Given frames logged at their stamps' rate, Then the line gives the one rate
    stamped = f"{r['frame_rate_hz']:.1f}"
    assert f"frames at {stamped} Hz, " in format_summary(s)
    # Given frames that came at a tenth of it (a source slower than its own clock), and then
    # at 1.04 times it (within 5 %), Then the logged rate comes first, the stamps' beside it
    r["logged_rate_hz"] = r["frame_rate_hz"] / 10
    logged = f"{r['logged_rate_hz']:.1f}"
    assert f"frames at {logged} Hz as logged ({stamped} Hz on the radar's stamps), " in (
        format_summary(s)
    )
    r["logged_rate_hz"] = r["frame_rate_hz"] * 1.04
    assert f"frames at {r['logged_rate_hz']:.1f} Hz, " in format_summary(s)


def test_summary_of_one_file_equals_rotated(flight, single):
    a = summarize(flight[0])
    b = summarize([single[0]])
    for key in (
        "frames",
        "dropped_frames",
        "latency_ms",
        "nearest_obstacle",
        "mavlink_sent",
        "detections_per_frame",
        "labels",
        "sequence_gaps",
    ):
        assert a[key] == b[key], key


# --------------------------------------------------------------------------- CLI + plots


def _png_ok(p: Path):
    assert p.is_file(), p
    data = p.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", p
    assert len(data) > 8000, (p, len(data))


def test_review_cli_writes_plots_and_json(flight, tmp_path, capsys):
    paths, _ = flight
    out = tmp_path / "plots"
    js = tmp_path / "s.json"
    rc = main(
        ["review", *map(str, paths), "--out", str(out), "--json", str(js), "--at", "0.2,1.0,1.9"]
    )
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert cap.err == ""  # no progress line: stderr is not a terminal
    for name in ("waterfall.png", "nearest.png", "sectors.png", "latency.png", "roc.png"):
        _png_ok(out / name)
    assert f"plots in {out}" in cap.out
    doc = _no_nan(js.read_text())
    assert doc["frames"] == 60 and doc["stale"]["periods"][0]["end_s"] is not None


def test_review_default_out_dir_next_to_log(single, capsys):
    path, _ = single
    assert main(["review", str(path)]) == 0
    out = path.parent / f"{path.stem}-review"
    _png_ok(out / "sectors.png")
    assert str(out) in capsys.readouterr().out


def test_review_without_labels_has_no_roc(tmp_path, capsys):
    (path,), _ = write_flight(tmp_path / "nolab", with_labels=False)
    s = summarize([path])
    assert s["roc"] is None and s["labels"]["frames_labelled"] == 0
    assert main(["review", str(path), "--out", str(tmp_path / "o")]) == 0
    assert not (tmp_path / "o" / "roc.png").exists()
    assert (tmp_path / "o" / "waterfall.png").exists()
    assert "labels   none" in capsys.readouterr().out


# --------------------------------------------------------------------------- --label


def _records(path):
    """[(topic, schema name, log_time, publish_time, sequence, data)] in file order."""
    with open(path, "rb") as fh:
        r = make_reader(fh)
        return [
            (c.topic, s.name if s else "", m.log_time, m.publish_time, m.sequence, bytes(m.data))
            for s, c, m in r.iter_messages(log_time_order=False)
        ]


def test_label_npy_round_trip_copies_everything_else(single, tmp_path, capsys):
    path, _ = single
    rng = np.random.default_rng(3)
    given = np.empty(len(SEQS), dtype=object)
    for i in range(len(SEQS)):
        given[i] = np.sort(rng.choice(N_BINS, size=i % 5, replace=False)).astype(np.int64)
    lab = tmp_path / "labels.npy"
    np.save(lab, given, allow_pickle=True)
    out = tmp_path / "labeled.mcap"
    assert main(["review", str(path), "--label", str(lab), "--out", str(out)]) == 0
    assert "60 of 60 frames labelled" in capsys.readouterr().out
    before, after = _records(path), _records(out)
    labels_key = topics.key("labels", RID)
    # every other message byte-identical, same times and sequence, same order
    assert [r for r in after if r[0] != labels_key] == [r for r in before if r[0] != labels_key]
    # one reviewer Labels right after each frame, equal to the input
    frame_key = topics.key("frame", RID)
    got = []
    for k, r in enumerate(after):
        if r[0] == frame_key:
            nxt = after[k + 1]
            assert nxt[0] == labels_key and nxt[1] == "radar_avoid.Labels"
            frame = wire.decode("RadarFrame", r[5])
            labels = wire.decode("Labels", nxt[5])
            assert (labels.seq, labels.t_sample_ns, labels.radar_id, labels.source) == (
                frame.seq,
                frame.t_sample_ns,
                RID,
                "reviewer",
            )
            assert (nxt[2], nxt[4]) == (r[2], r[4])
            got.append(labels.bins)
    assert [tuple(g) for g in got] == [tuple(int(b) for b in g) for g in given]
    with open_log(path) as a, open_log(out) as b:
        assert a.metadata == b.metadata and a.attachments == b.attachments
        assert b.counts[labels_key] == 60
    s = summarize([out])
    assert s["labels"]["sources"] == {"reviewer": 60}


def test_label_json_labels_the_named_frames(single, tmp_path, capsys):
    path, _ = single
    lab = tmp_path / "labels.json"
    lab.write_text(json.dumps({"3": [5, 6], "40": [], "61": [63]}))
    out = tmp_path / "labeled.mcap"
    assert main(["review", str(path), "--label", str(lab), "--out", str(out)]) == 0
    assert "3 of 60 frames labelled" in capsys.readouterr().out
    with open_log(out) as lg:
        got = {m.decode().seq: m.decode().bins for m in lg.messages([topics.key("labels", RID)])}
    assert got == {3: (5, 6), 40: (), 61: (63,)}


# --------------------------------------------------------------------------- --recover


def test_recover_truncated_log_via_cli(single, tmp_path, capsys):
    path, _ = single
    data = path.read_bytes()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(data[: int(len(data) * 0.3)])  # inside the data section, before the summary
    good = tmp_path / "good.mcap"
    assert main(["review", "--recover", str(bad), "--out", str(good)]) == 0
    out = capsys.readouterr().out.strip()
    assert "\n" not in out
    assert "messages kept" in out and "bytes of damaged tail" in out and "reading stopped" in out
    with open_log(good) as lg:
        n = sum(lg.counts.values())
    assert 0 < n < len(_records(path))
    assert main(["review", str(good), "--out", str(tmp_path / "plots")]) == 0


# --------------------------------------------------------------------------- bad input


def _bad_inputs(tmp_path, single):
    path, _ = single
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    text = tmp_path / "notes.mcap"
    text.write_text("not a log\n")
    trunc = tmp_path / "trunc.mcap"
    trunc.write_bytes(path.read_bytes()[:5000])
    (noframes,), _ = write_flight(tmp_path / "noframes", with_frames=False)
    npy_short = tmp_path / "short.npy"
    np.save(
        npy_short,
        np.array([np.array([1])] * 3 + [np.array([], np.int64)], dtype=object),
        allow_pickle=True,
    )
    npy_range = tmp_path / "range.npy"
    arr = np.empty(len(SEQS), dtype=object)
    for i in range(len(SEQS)):
        arr[i] = np.array([N_BINS if i == 7 else 1])
    np.save(npy_range, arr, allow_pickle=True)
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{3: [1]")
    npy_text = tmp_path / "text.npy"
    npy_text.write_text("1 2 3\n")
    out = str(tmp_path / "o.mcap")
    p = str(path)
    return {
        "empty file": (["review", str(empty)], "empty"),
        "not mcap": (["review", str(text)], "not an MCAP"),
        "truncated": (["review", str(trunc)], "--recover"),
        "no frames": (["review", str(noframes)], "RadarFrame"),
        "bad --at word": (["review", p, "--at", "soon"], "--at"),
        "bad --at negative": (["review", p, "--at", "1,-2"], "--at"),
        "bad --at after end": (["review", p, "--at", "99"], "after the end"),
        "no logs": (["review"], "no log files"),
        "missing file": (["review", str(tmp_path / "nope.mcap")], "no such file"),
        "recover without --out": (["review", "--recover", str(trunc)], "--out"),
        "label without --out": (["review", p, "--label", str(npy_short)], "--out"),
        "label count mismatch": (
            ["review", p, "--label", str(npy_short), "--out", out],
            "4 label arrays for the 60 frames",
        ),
        "label bin out of range": (
            ["review", p, "--label", str(npy_range), "--out", out],
            f"outside 0..{N_BINS - 1}",
        ),
        "label bad json": (["review", p, "--label", str(bad_json), "--out", out], "bad JSON"),
        "label npy of text": (
            ["review", p, "--label", str(npy_text), "--out", out],
            f"--label {npy_text}: not a .npy file",
        ),
    }


def test_bad_input_is_one_line_and_status_2(single, tmp_path, capsys):
    cases = _bad_inputs(tmp_path, single)
    for name, (argv, needle) in cases.items():
        rc = main(argv)
        cap = capsys.readouterr()
        err = cap.err.strip()
        assert rc == 2, (name, cap.out, cap.err)
        assert "\n" not in err and err.startswith("avoid review: error:"), (name, cap.err)
        assert needle in err, (name, err)
    assert not (tmp_path / "o.mcap").exists()  # a failed --label leaves no output


def test_parse_at():
    assert parse_at(None) is None
    assert parse_at("0, 1.5,3") == [0.0, 1.5, 3.0]
    for bad in ("", "x", "1,,2", "nan", "-1"):
        with pytest.raises(InputError):
            parse_at(bad)


# --------------------------------------------------------------------------- a real run


@pytest.mark.slow
def test_review_of_a_real_avoid_run(tmp_path):
    logs = tmp_path / "logs"
    cmd = [
        sys.executable,
        "-m",
        "avoid.cli",
        "run",
        "--source",
        "sim:aisle,realtime=0,frames=45",
        "--duration",
        "20",
        "--set",
        f"log.dir={logs}",
        "--set",
        "zenoh.enabled=false",
        "--mavlink",
        "udpout:127.0.0.1:14598",
    ]
    root = Path(__file__).resolve().parents[2]
    run = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr[-2000:]
    paths = sorted(logs.glob("*.mcap"))
    assert paths
    s = summarize(paths)
    assert s["frames"] == 45 and s["dropped_frames"] == 0
    assert s["latency_ms"] is not None and s["latency_ms"]["frames"] == 45
    assert s["mavlink_sent"].get("OBSTACLE_DISTANCE", 0) > 0
    assert s["nearest_obstacle"]["min_m"] is not None
    assert math.isfinite(s["nearest_obstacle"]["min_m"])
    if s["labels"]["frames_labelled"]:  # the simulator's truth is logged
        assert s["roc"] is not None and s["roc"]["frames"] == s["labels"]["frames_labelled"]
    flight = read_flight(paths)
    written = plot_review(flight, s, tmp_path / "plots", roc=roc_of(flight))
    for p in written:
        _png_ok(p)


def test_the_review_roc_marks_the_threshold_the_service_flew_with():
    from pathlib import Path

    from replay.flight import read_flight
    from replay.summary import flown_threshold, format_summary, roc_of, summary_of

    flight = read_flight([Path(__file__).parents[1] / "data" / "aisle-flight-8s.mcap"])
    # Given a recorded flight, whose config.toml holds the threshold resolved at start
    spec, threshold = flown_threshold(flight)
    roc = roc_of(flight)
    (flown,) = [d for d in roc["detectors"] if d["spec"] == spec]
    # Then the flown detector's curve carries its operating point at exactly that threshold,
    # the baseline none, and the summary says it
    assert flown["operating_point"]["threshold"] == threshold
    assert 0.0 <= flown["operating_point"]["pd"] <= 1.0
    assert all("operating_point" not in d for d in roc["detectors"] if d["spec"] != spec)
    assert f"as flown (threshold {threshold:.4g})" in format_summary(summary_of(flight, roc))


def test_no_legend_of_the_review_plots_covers_a_plot(tmp_path, monkeypatch):
    from pathlib import Path

    from replay.flight import read_flight
    from replay.plotting import pyplot
    from replay.review_plots import plot_review
    from replay.summary import roc_of, summary_of

    flight = read_flight([Path(__file__).parents[1] / "data" / "aisle-flight-8s.mcap"])
    roc = roc_of(flight)
    figure = pyplot().Figure
    real_savefig = figure.savefig
    checked = []

    def spy(fig, *args, **kwargs):  # each figure as saved: every legend against every axes
        fig.canvas.draw()
        boxes = [ax.get_window_extent() for ax in fig.axes if ax.axison]
        for ax in fig.axes:
            legend = ax.get_legend()
            if legend is not None:
                box = legend.get_window_extent()
                assert not any(box.overlaps(b) for b in boxes), args[0]
                checked.append(args[0])
        return real_savefig(fig, *args, **kwargs)

    monkeypatch.setattr(figure, "savefig", spy)
    written = plot_review(flight, summary_of(flight, roc), tmp_path, roc=roc)
    # Then every PNG was drawn, and the plots with a legend were checked
    assert {p.name for p in written} >= {"waterfall.png", "nearest.png", "latency.png", "roc.png"}
    assert len(checked) >= 4
