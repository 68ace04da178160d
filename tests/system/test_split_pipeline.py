"""The pipeline split over processes (`avoid node`, Zenoh on loopback) gives exactly the
obstacles of the in-process run on the same input: same sectors, same centimetres."""

import os
import socket
import subprocess
import sys
import time

import numpy as np

from service.bus import Bus
from service.config import load_config
from service.runner import Pipeline, make_source

N_FRAMES = 12
SOURCE = f"sim:aisle,seed=5,n_tx=2,frames={N_FRAMES},frame_period_s=0.15"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def centimetres(distances_m):
    d = np.asarray(distances_m, float)
    return np.where(np.isfinite(d), np.round(d * 100), np.where(np.isnan(d), -1, -2)).astype(int)


def in_process_maps():
    cfg = load_config(
        None, {}, [f"radar.source={SOURCE},realtime=0", "zenoh.enabled=false", "log.enabled=false"]
    )
    src = make_source(cfg).open()
    pipe = Pipeline(cfg, source=src)
    maps = []
    try:
        while not src.exhausted:
            m = pipe.step(1.0)
            if m is not None:
                maps.append(centimetres(m.distances_m))
    finally:
        src.close()
    return maps


def test_split_over_zenoh_equals_in_process(tmp_path):
    reference = in_process_maps()
    assert len(reference) == N_FRAMES and any((r > 0).any() for r in reference)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = [
        "--set",
        "zenoh.mode=client",
        "--set",
        "zenoh.listen=",
        "--set",
        f"zenoh.connect={endpoint}",
        "--set",
        f"log.dir={tmp_path}",
        "--duration",
        "60",
    ]
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    procs = []
    # Given a router on loopback (this process) and the detector and sectors nodes
    with Bus(listen=[endpoint], mode="router") as bus:
        sub = bus.subscribe("obstacles", size=256)
        try:
            for name in ("sectors", "detector", "logger"):
                procs.append(
                    subprocess.Popen(
                        [sys.executable, "-m", "avoid.cli", "node", name, *common],
                        env=env,
                        stderr=subprocess.PIPE,
                    )
                )
            # Real time on purpose: real processes on a real Zenoh session. The nodes do not
            # say when their subscriptions are up, and a frame published before is lost: a
            # wall-clock wait for both nodes to subscribe before the radar starts.
            time.sleep(2.0)
            # When the radar node plays the same simulated flight
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "avoid.cli",
                        "node",
                        "radar",
                        *common,
                        "--set",
                        f"radar.source={SOURCE}",
                    ],
                    env=env,
                    stderr=subprocess.PIPE,
                )
            )
            got = []
            deadline = time.monotonic() + 30.0
            while len(got) < N_FRAMES and time.monotonic() < deadline:
                m = sub.get(0.2)
                if m is not None:
                    got.append(centimetres(m.distances_m))
        finally:
            for p in procs:
                p.terminate()
            errors = []
            for p in procs:
                try:
                    _, err = p.communicate(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    _, err = p.communicate()
                errors.append(err.decode(errors="replace")[-2000:])
    # Then every map arrives and equals the in-process one, sector by sector, to the centimetre
    assert len(got) == N_FRAMES, f"got {len(got)} maps; node stderr: {errors}"
    for i, (a, b) in enumerate(zip(reference, got)):
        np.testing.assert_array_equal(a, b, err_msg=f"map {i}")
    assert all(p.returncode in (0, -15) for p in procs), errors
    # and the logger node wrote every map it saw, as received: the same centimetres again
    from mcap.reader import make_reader

    from avoid import wire

    logs = sorted(tmp_path.glob("*.mcap"))
    assert len(logs) == 1, logs
    with open(logs[0], "rb") as fh:
        logged = [
            centimetres(wire.decode("ObstacleMap", m.data).distances_m)
            for _, _, m in make_reader(fh).iter_messages(topics=["avoid/obstacles"])
        ]
    assert len(logged) == N_FRAMES
    for a, b in zip(reference, logged):
        np.testing.assert_array_equal(a, b)
    # with the Foxglove views derived from what it received: one LaserScan per map
    from replay.reader import open_log

    with open_log(logs[0]) as log:
        assert log.counts["foxglove/obstacles/scan"] == N_FRAMES
        assert log.topics["foxglove/obstacles/scan"] == "foxglove.LaserScan"
