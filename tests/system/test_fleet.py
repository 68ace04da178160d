"""Fleet jobs (replay/fleet.py): a folder of flights scored each log apart, in this process and
on a real Dask cluster of loopback worker processes, gives the very document one run over all
the logs gives; avoid review --each and avoid replay --each give one row per flight, the same
on Dask; bad fleet arguments are one line and exit status 2."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from avoid.cli import main
from avoid.errors import InputError
from avoid.roc import evaluate
from replay.fleet import DaskEngine, SerialEngine
from replay.replay import replay_table
from replay.review import review_table
from replay.roc import evaluate_logs, load_log_inputs, service_thresholds
from tests.system.test_roc_identity import _log, _synthetic

SPECS = ["os:k=0.7", "peaks:mode=mean", "ca:train=8,guard=2"]
N_LOGS = 30


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """30 labelled logs in 10 flight folders, 8 to 40 frames each; one flight rotated
    between a frame and its labels (two files of one flight)."""
    from radar_driver.sim.simulator import Simulator

    root = tmp_path_factory.mktemp("fleet")
    config = Simulator("aisle", seed=1).config
    rng = np.random.default_rng(5)
    for i in range(N_LOGS - 2):
        frames, labels = _synthetic(config, rng, 0, int(rng.integers(8, 41)), 10**18 + i * 10**12)
        _log(root / f"flight{i % 10}" / f"log{i}", [m for p in zip(frames, labels) for m in p if m])
    frames, labels = _synthetic(config, rng, 0, 20, 2 * 10**18)
    pairs = [m for p in zip(frames, labels) for m in p if m]
    _log(root / "rotated" / "a", pairs[:19])  # frame 9 here, its labels in the next file
    _log(root / "rotated" / "b", pairs[19:])
    return root


@pytest.fixture(scope="module")
def cluster():
    """A real Dask cluster: a LocalCluster of 2 single-threaded worker processes on
    127.0.0.1 (its dashboard on a free loopback port); its scheduler's address."""
    distributed = pytest.importorskip("distributed")  # in the test extra: never skipped in CI
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",  # its HTTP server on a free loopback port
        silence_logs=40,
    ) as c:
        yield c.scheduler_address


def _cli(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_logs_apart_give_the_document_of_the_logs_together(fleet):
    op = service_thresholds(SPECS)
    profiles, labels, info = load_log_inputs([p for p in sorted(fleet.rglob("*.mcap"))])
    together = evaluate(profiles, labels, SPECS, 5, operating=op)
    apart, got_info = evaluate_logs([fleet], SPECS, 5, operating=op, engine=SerialEngine())
    assert apart == together  # thresholds, P_D and P_FA to the last bit, operating points
    assert got_info["logs"] == N_LOGS and got_info["parts"] == N_LOGS - 1  # the rotation joined
    assert got_info["frames_labelled"] == info["frames_labelled"] == together["frames"]


def test_after_a_rotation_only_the_joined_files_are_read_again(fleet, monkeypatch):
    """The two files of the rotated flight are joined and read again; the other logs, read
    once, are not."""
    from replay import roc as replay_roc

    reads = []
    read = replay_roc._read_part
    monkeypatch.setattr(replay_roc, "_read_part", lambda part: (reads.append(part), read(part))[1])
    _, info = evaluate_logs([fleet], SPECS, 5, operating=service_thresholds(SPECS))
    assert info["parts"] == N_LOGS - 1
    joined = [p for p in reads if len(p) == 2]
    assert len(joined) == 1 and len(reads) == N_LOGS + 1


def test_parts_that_fall_out_of_memory_come_back_from_the_disk(fleet, monkeypatch):
    """With room in memory for one part's multisets, every other goes to the run's disk
    cache as it falls out and comes back from it in the later passes: the same document,
    and no cache left behind."""
    import tempfile

    from replay import roc as replay_roc

    op = service_thresholds(SPECS)
    whole, _ = evaluate_logs([fleet], SPECS, 5, operating=op)
    monkeypatch.setattr(replay_roc, "MEMO_BYTES", 1)
    saved, loaded = [], []
    save, load = replay_roc._save, replay_roc._load
    monkeypatch.setattr(replay_roc, "_save", lambda p, v: (saved.append(p), save(p, v)))
    monkeypatch.setattr(replay_roc, "_load", lambda p: (loaded.append(p), load(p))[1])
    spilled, _ = evaluate_logs([fleet], SPECS, 5, operating=op)
    assert spilled == whole
    assert len(set(saved)) >= (N_LOGS - 2) * len(SPECS) and len(loaded) >= len(set(saved))
    assert not list(Path(tempfile.gettempdir()).glob(f"{saved[0].parent.name}/*"))


def test_obstacles_scored_apart_give_the_document_of_the_logs_together(fleet, cluster):
    """At the level of obstacles too, in this process and on Dask: the same document (two
    flights, one of them rotated: the obstacles' sweep is a pass over the frames a
    threshold)."""
    dirs = [fleet / "flight0", fleet / "rotated"]
    profiles, labels, _ = load_log_inputs(sorted(p for d in dirs for p in d.rglob("*.mcap")))
    together = evaluate(profiles, labels, SPECS[:2], 5, level="obstacle")
    apart, info = evaluate_logs(dirs, SPECS[:2], 5, level="obstacle")
    assert apart == together and together["level"] == "obstacle" and info["parts"] == 4
    with DaskEngine(cluster) as engine:
        assert evaluate_logs(dirs, SPECS[:2], 5, level="obstacle", engine=engine)[0] == apart


def test_a_dask_cluster_gives_the_serial_document(fleet, cluster):
    op = service_thresholds(SPECS)
    serial, _ = evaluate_logs([fleet], SPECS, 5, operating=op)
    with DaskEngine(cluster) as engine:
        assert engine.workers == 2
        seen = []
        on_dask, info = evaluate_logs(
            [fleet], SPECS, 5, operating=op, engine=engine, progress=lambda d, t, w: seen.append(w)
        )
    assert on_dask == serial
    assert info["parts"] == N_LOGS - 1
    assert seen[0] == "reading and scoring" and "counting" in seen


def _worker_address(item):
    import time

    from distributed import get_worker

    time.sleep(0.005)  # a task long enough that both workers take some
    return get_worker().address


def test_a_dask_item_goes_back_to_the_worker_that_ran_it(cluster):
    """The next pass of an item runs where the last did, where its log's scores are still in
    memory. Dask may still give a task to another worker when its own lags behind (the
    restriction is loose, so that a lost worker loses no task): nearly all, not all."""
    items = [(f"log{i}.mcap",) for i in range(30)]
    with DaskEngine(cluster) as engine:
        first, second = {}, {}
        engine.each(_worker_address, items, on_result=first.__setitem__)
        engine.each(_worker_address, items, on_result=second.__setitem__)
    assert len(set(first.values())) == 2  # both workers took some
    assert sum(first[i] == second[i] for i in range(30)) >= 27


def test_avoid_roc_dask_writes_the_serial_json(fleet, cluster, tmp_path, capsys):
    argv = ["roc", fleet, *sum((["--detector", s] for s in SPECS), [])]
    assert _cli(capsys, *argv, "--json", tmp_path / "serial.json")[0] == 0
    status, out, err = _cli(capsys, *argv, "--json", tmp_path / "dask.json", "--dask", cluster)
    assert status == 0
    assert (tmp_path / "dask.json").read_bytes() == (tmp_path / "serial.json").read_bytes()
    assert "on 2 Dask workers" in err and "PD@PFA" in out


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """Three short flights of the service (avoid run of the simulator, unpaced)."""
    root = tmp_path_factory.mktemp("flights")
    for seed in (1, 2, 3):
        argv = ["run", "--source", f"sim:aisle,seed={seed},frames=30,realtime=0"]
        argv += ["--duration", "120", "--mavlink", "udpout:127.0.0.1:9"]
        argv += ["--set", "zenoh.listen=", "--set", f"log.dir={root / f'f{seed}'}"]
        assert main(argv) == 0
    return root


def test_review_each_gives_one_row_per_flight_the_same_on_dask(flights, cluster, capsys):
    rows = review_table([flights])
    assert [r["frames"] for r in rows] == [30, 30, 30]
    assert all(r["nearest_obstacle"]["min_m"] > 0 for r in rows)
    with DaskEngine(cluster) as engine:
        assert review_table([flights], engine) == rows
    status, out, _ = _cli(capsys, "review", flights, "--each")
    lines = out.splitlines()
    assert status == 0 and len(lines) == 5 and lines[0].startswith("log ")
    assert lines[1].startswith("f1/") and lines[-1].startswith("3 flights, ")


def test_replay_each_finds_no_regression_the_same_on_dask(flights, cluster, tmp_path, capsys):
    rows = replay_table([flights])
    assert all(r["frames"] == 30 and r["compared"] > 0 and r["diffs"] == [] for r in rows)
    with DaskEngine(cluster) as engine:
        assert replay_table([flights], engine=engine) == rows
    out_json = tmp_path / "replays.json"
    status, out, _ = _cli(capsys, "replay", flights, "--each", "--json", out_json)
    assert status == 0 and out.splitlines()[-1].endswith("0 different payloads in 0 flights")
    assert json.loads(out_json.read_text()) == rows


@pytest.mark.parametrize(
    "argv, says",
    [
        (["roc", "--dataset", "{d}", "--detector", "os", "--dask"], "--dask scores flight logs"),
        (["review", "{d}", "--dask"], "give it with --each"),
        (["review", "{d}", "--each", "--at", "1"], "--out and --at are for one flight"),
        (["replay", "{d}", "--each", "--out", "{d}/x.mcap"], "--out is for one"),
    ],
)
def test_bad_fleet_arguments_are_one_line_and_status_2(flights, argv, says, capsys):
    status, _, err = _cli(capsys, *[a.format(d=flights) for a in argv])
    assert status == 2 and says in err and len(err.strip().splitlines()) == 1, err


def test_a_log_whose_frames_differ_in_size_is_refused_not_skipped(tmp_path, capsys):
    from radar_driver.sim.simulator import Simulator

    frames, labels = _synthetic(
        Simulator("aisle", seed=1).config, np.random.default_rng(2), 0, 6, 10**18
    )
    frames[3] = dataclasses.replace(frames[3], profile=frames[3].profile[:128])
    _log(tmp_path / "mixed", [m for p in zip(frames, labels) for m in p if m])
    status, _, err = _cli(capsys, "roc", tmp_path / "mixed", "--detector", "os")
    assert status == 2 and "frames of different sizes" in err, err


def test_an_unreachable_scheduler_is_a_typed_error_with_one_line():
    # nothing listens on port 9 of loopback: Dask retries until the connect timeout (avoid roc
    # --dask gives it 5 s; here 0.5 s), then the one line of avoid's errors
    with pytest.raises(InputError, match=r"^--dask tcp://127.0.0.1:9: cannot reach the scheduler"):
        DaskEngine("tcp://127.0.0.1:9", timeout_s=0.5)
