"""The pipeline split over processes (`avoid node`, Zenoh on loopback) gives exactly the
obstacles of the in-process run on the same input: same sectors, same centimetres."""

import os
import shlex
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


def stop_all(procs) -> list[str]:
    """SIGTERM each process, then the tail of each one's stderr (a kill after 10 s)."""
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
    return errors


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
            errors = stop_all(procs)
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


def readme_recipe() -> list[list[str]]:
    """The commands of README's split recipe (the block after ``<!-- split recipe -->``)."""
    from pathlib import Path

    text = (Path(__file__).parents[2] / "README.md").read_text()
    block = text.split("<!-- split recipe -->", 1)[1].split("```", 2)[1]
    return [shlex.split(line) for line in block.splitlines() if line.startswith("avoid ")]


def test_the_readme_recipe_gets_obstacle_distance_to_the_autopilot(tmp_path):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    # Given README's recipe: a router, then the radar, detector, sectors and bridge nodes
    recipe = readme_recipe()
    assert [argv[:3] for argv in recipe] == [
        ["avoid", "node", name] for name in ("router", "radar", "detector", "sectors", "bridge")
    ]
    bus_port, mav_port = free_port(), free_port()
    # (its port 7447 made a free one, and the bridge's link a pymavlink peer's)
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{mav_port}")
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    env["AVOID_ZENOH_LISTEN"] = f"tcp/127.0.0.1:{bus_port}"  # the router's (its default: 7447)
    env["AVOID_MAVLINK_URL"] = f"udpout:127.0.0.1:{mav_port}"
    procs, errors, got = [], [], []
    try:
        for argv in recipe:
            argv = [a.replace("127.0.0.1:7447", f"127.0.0.1:{bus_port}") for a in argv]
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "avoid.cli", *argv[1:], "--duration", "90"],
                    env=env,
                    stderr=subprocess.PIPE,
                )
            )
            if argv[2] == "router":  # the router first: the nodes connect to it once
                wait_listening(bus_port, procs[0])
        # When the radar plays the simulated flight toward the shelves, Then OBSTACLE_DISTANCE
        # reaches the peer, with obstacles nearer than its max_distance
        deadline = time.monotonic() + 60.0  # (a hang guard: the first comes within seconds)
        while len(got) < 5 and time.monotonic() < deadline:
            m = peer.recv_match(type="OBSTACLE_DISTANCE", blocking=True, timeout=0.5)
            if m is not None:
                got.append(m)
    finally:
        errors = stop_all(procs)
        peer.close()
    assert len(got) == 5, f"{len(got)} OBSTACLE_DISTANCE; node stderr: {errors}"
    assert any(min(m.distances) < m.max_distance for m in got), [m.distances for m in got]
    assert all(p.returncode in (0, -15) for p in procs), errors


def wait_listening(port: int, proc, timeout_s: float = 30.0) -> None:
    """Until something accepts TCP connections on loopback ``port`` (a hang guard)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode(errors="replace")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")
