"""Flight logs end to end, with real processes: `avoid run` writes a log while a MAVLink peer
listens; the log holds the very packets the peer got; `avoid replay` re-derives every
OBSTACLE_DISTANCE payload bit for bit, and reports the differences of another detector;
`avoid roc` scores the log; the log is a source for `avoid run` again; a logger killed with
SIGKILL loses at most its open chunk, and `--recover` rebuilds the rest."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from avoid import wire
from avoid.cli import main
from radar_driver.sim.simulator import Simulator
from replay.reader import LogError, open_log, recover

FRAMES = 150


def _env():
    return {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}


def _run_and_listen(args, seconds_max=60.0):
    """Run ``avoid run ARGS`` with a loopback MAVLink peer; the datagrams it got.
    ``seconds_max``: a hang guard, 10x or more what the run takes; the run ends by itself."""
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.1)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "avoid.cli",
            "run",
            *args,
            "--mavlink",
            f"udpout:127.0.0.1:{peer.getsockname()[1]}",
            "--set",
            "zenoh.enabled=false",
        ],
        env=_env(),
        stderr=subprocess.PIPE,
        text=True,
    )
    datagrams = []
    deadline = time.monotonic() + seconds_max
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                datagrams.append(peer.recv(4096))
            except TimeoutError:
                pass
        _, err = proc.communicate(timeout=20)
        while True:  # what is still queued
            try:
                datagrams.append(peer.recv(4096))
            except TimeoutError:
                break
    finally:
        if proc.poll() is None:
            proc.kill()
        peer.close()
    assert proc.returncode == 0, err
    return datagrams


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """One simulated flight: its log file and the datagrams the MAVLink peer received."""
    logs = tmp_path_factory.mktemp("flight")
    # realtime=0: the frames as fast as the simulator makes them (~7 s of CPU here for 150
    # frames with 2 TX), not paced at 30 frames/s; every OBSTACLE_DISTANCE still goes out at
    # 15 Hz of the process's clock while it runs
    datagrams = _run_and_listen(
        [
            "--source",
            f"sim:aisle,seed=4,n_tx=2,frames={FRAMES},realtime=0",
            "--set",
            f"log.dir={logs}",
        ],
        seconds_max=120.0,
    )
    (path,) = sorted(logs.glob("*.mcap"))
    return path, datagrams


def _logged_packets(path, name):
    with open_log(path) as log:
        out = []
        for m in log.messages(["avoid/mavlink/tx"]):
            pb = wire.decode("MavlinkTx", m.payload)
            if pb.msg_name == name:
                out.append(pb.packet)
        return out


def test_the_log_holds_every_channel_and_the_exact_packets_sent(flight):
    path, datagrams = flight
    with open_log(path) as log:
        for topic in (
            "avoid/radar/front/frame",
            "avoid/radar/front/detections",
            "avoid/radar/front/labels",
            "avoid/radar/front/timing",
            "avoid/obstacles",
        ):
            assert log.counts[topic] == FRAMES, topic
        assert log.topics["foxglove/obstacles/scan"] == "foxglove.LaserScan"
        assert log.topics["foxglove/radar/front/scene"] == "foxglove.SceneUpdate"
        assert log.counts["foxglove/tf"] >= 1
        assert '[detector]\nspec = "peaks:mode=mean"' in log.config_toml
        assert log.metadata["radar_avoid"]["radar_id"] == "front"
        latencies = [
            wire.decode("FrameTiming", m.payload).latency_ns
            for m in log.messages(["avoid/radar/front/timing"])
        ]
        assert all(0 < t < 1e9 for t in latencies)
    logged = _logged_packets(path, "OBSTACLE_DISTANCE")
    sent = [d for d in datagrams if d[0] == 0xFD and int.from_bytes(d[7:10], "little") == 330]
    assert len(logged) >= 10
    # the peer got exactly the bytes the log holds, header, sequence and CRC included
    assert sent == logged


def test_replay_with_the_recorded_detector_is_bit_exact(flight, capsys):
    path, _ = flight
    assert main(["replay", str(path), "--json", str(path.with_suffix(".json"))]) == 0
    out = capsys.readouterr().out
    report = json.loads(path.with_suffix(".json").read_text())
    assert report["frames"] == FRAMES
    assert report["compared"] == report["logged_obstacle_distance"] >= 10
    assert report["identical"] == report["compared"] and report["diffs"] == []
    assert f"{report['identical']} identical payloads, 0 different" in out


def test_replay_with_another_detector_reports_the_differences(flight, capsys, tmp_path):
    path, _ = flight
    out_log = tmp_path / "replayed.mcap"
    assert (
        main(
            [
                "replay",
                str(path),
                "--detector",
                "os:k=0.7,train=10,guard=5",
                "--out",
                str(out_log),
                "--json",
                str(tmp_path / "r.json"),
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["detector_replayed"].startswith("os:") and report["diffs"]
    assert all(d["sectors_changed"] >= 1 and d["max_change_cm"] >= 1 for d in report["diffs"])
    # the replayed log holds the new detector's detections and the same frames and labels
    with open_log(out_log) as log:
        assert log.counts["avoid/radar/front/frame"] == FRAMES
        assert log.counts["avoid/radar/front/labels"] == FRAMES
        dets = [m.decode() for m in log.messages(["avoid/radar/front/detections"])]
        assert {d.detector for d in dets} == {"os:k=0.7,train=10,guard=5"}
    with open_log(path) as original, open_log(out_log) as again:
        a = [m.payload for m in original.messages(["avoid/radar/front/frame"])]
        b = [m.payload for m in again.messages(["avoid/radar/front/frame"])]
        assert a == b


def test_replay_out_replaces_an_existing_log_only_with_force(flight, capsys, tmp_path):
    path, _ = flight
    out_log = tmp_path / "replayed.mcap"
    out_log.write_bytes(b"an earlier replay")
    argv = ["replay", str(path), "--out", str(out_log)]
    assert main(argv) == 2
    assert "exists (--force to overwrite)" in capsys.readouterr().err
    assert out_log.read_bytes() == b"an earlier replay"
    assert main([*argv, "--force"]) == 0
    with open_log(out_log) as log:
        assert log.counts["avoid/radar/front/frame"] == FRAMES
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replayed.mcap"]  # no .part left


def test_roc_scores_a_labelled_log(flight, tmp_path, capsys):
    path, _ = flight
    out = tmp_path / "roc.json"
    assert (
        main(
            [
                "roc",
                str(path),
                "--detector",
                "safa:D=15,train=10,guard=5",
                "--detector",
                "os:k=0.7,train=10,guard=5",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    result = json.loads(out.read_text())
    assert result["frames"] == FRAMES and result["bins"] == 256
    assert [d["spec"] for d in result["detectors"]] == [
        "safa:D=15,train=10,guard=5",
        "os:k=0.7,train=10,guard=5",
    ]
    assert all(len(d["points"]) >= 10 for d in result["detectors"])


def test_a_log_is_a_source_for_avoid_run(flight, tmp_path):
    path, _ = flight
    again = tmp_path / "again"
    datagrams = _run_and_listen(["--source", f"mcap:{path},speed=0", "--set", f"log.dir={again}"])
    (second,) = sorted(again.glob("*.mcap"))
    with open_log(path) as a, open_log(second) as b:
        stamps_a = [m.decode().t_sample_ns for m in a.messages(["avoid/radar/front/frame"])]
        stamps_b = [m.decode().t_sample_ns for m in b.messages(["avoid/radar/front/frame"])]
        assert stamps_b == stamps_a  # original stamps
        assert b.counts["avoid/radar/front/labels"] == FRAMES  # the logged labels go on
    assert any(int.from_bytes(d[7:10], "little") == 330 for d in datagrams if d[0] == 0xFD)


def test_bad_logs_fail_in_one_line(tmp_path, capsys, flight):
    path, _ = flight
    data = path.read_bytes()
    cases = {
        "empty.mcap": b"",
        "text.mcap": b"not a log at all\n" * 10,
        "cut.mcap": data[: len(data) // 2],
    }
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        for argv in (
            ["replay", str(tmp_path / name)],
            ["roc", str(tmp_path / name), "--detector", "os:k=0.7"],
        ):
            assert main(argv) == 2, (name, argv)
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and name in err[0]
            if name == "cut.mcap":
                assert "--recover" in err[0]
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err


WRITER = r"""
import sys, time
from replay.logger import McapLogger
from avoid import wire
from radar_driver.sim.simulator import Simulator
frame = Simulator("aisle", seed=1, n_tx=2).frame(0)[0]
_, payload = wire.encode(frame)
log = McapLogger(sys.argv[1], chunk_size=64 * 1024, fsync=False)
for seq in range(1, 10**9):
    log.write("avoid/radar/front/frame", "RadarFrame", payload, log_time_ns=seq,
              publish_time_ns=seq, sequence=seq)
    print(seq, flush=True)
    time.sleep(0.002)
"""


def test_kill_9_loses_at_most_the_open_chunk_and_recover_rebuilds_the_rest(tmp_path):
    # Given a logger writing 18.5 kB frames in 64 KiB chunks, killed with SIGKILL mid-run
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(tmp_path)], env=_env(), stdout=subprocess.PIPE, text=True
    )
    last = 0
    for line in proc.stdout:
        last = int(line)
        if last >= 120:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    (bad,) = sorted(tmp_path.glob("*.mcap"))
    with pytest.raises(LogError, match="--recover"):
        open_log(bad)
    # When it is recovered
    good = tmp_path / "good.mcap"
    report = recover(bad, good)
    # Then every message of every complete chunk is back, in order: all but the open chunk
    # (at most 64 KiB / 18.5 kB + 1 = 4 messages) and what was written after the last print
    frame_bytes = len(wire.encode(Simulator("aisle", seed=1, n_tx=2).frame(0)[0])[1])
    per_chunk = 64 * 1024 // frame_bytes + 1
    with open_log(good) as log:
        seqs = [m.sequence for m in log.messages()]
    assert seqs == list(range(1, len(seqs) + 1))
    assert len(seqs) >= last - per_chunk and report.messages == len(seqs)
    assert report.error  # the cut was seen, not silently ignored
    # and the CLI does the same, in one line
    assert main(["review", "--recover", str(bad), "--out", str(tmp_path / "cli.mcap")]) == 0
    with open_log(tmp_path / "cli.mcap") as log:
        assert [m.sequence for m in log.messages()] == seqs
