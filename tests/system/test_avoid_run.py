"""`avoid run` as a real process: the simulated radar, MAVLink to a loopback peer, sd_notify to
a fake NOTIFY_SOCKET, SIGTERM; and its bad-input behaviour (other signals and faults:
tests/faults/)."""

import os
import signal
import socket
import subprocess
import sys
import time

import pytest


def _env(tmp_path, notify):
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    env["NOTIFY_SOCKET"] = notify
    env["WATCHDOG_USEC"] = "1000000"
    env["WATCHDOG_PID"] = ""  # the child's pid is unknown in advance: accept for any process
    return env


def test_run_sends_obstacles_notifies_and_stops_on_sigterm(tmp_path, stop_signal=signal.SIGTERM):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega as mav

    # Given a MAVLink peer (a UDP socket) and a fake systemd notify socket
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.2)
    notify_path = str(tmp_path / "notify")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(notify_path)
    notify.settimeout(0.05)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "avoid.cli",
            "run",
            "--source",
            "sim:aisle,seed=2,n_tx=2",
            "--mavlink",
            f"udpout:127.0.0.1:{peer.getsockname()[1]}",
            "--set",
            "zenoh.listen=",
            "--set",
            f"log.dir={tmp_path / 'logs'}",
        ],
        env=_env(tmp_path, notify_path),
        stderr=subprocess.PIPE,
        text=True,
    )
    parser = mav.MAVLink(None)
    got, states = {}, []
    try:
        # Real time on purpose: a real process, whose OBSTACLE_DISTANCE goes out at 15 Hz and
        # sd_notify watchdog pings every 0.5 s of its own clock whatever the source's pacing
        # (realtime=0 would not make them come sooner); the wait ends at the 10th message
        # (about a second after start-up), the deadline is a hang guard.
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and got.get("OBSTACLE_DISTANCE", 0) < 10:
            try:
                data = peer.recv(4096)
                for msg in parser.parse_buffer(data) or []:
                    got[msg.get_type()] = got.get(msg.get_type(), 0) + 1
                    if msg.get_type() == "OBSTACLE_DISTANCE":
                        last = msg
            except TimeoutError:
                pass
            try:
                while True:
                    states.append(notify.recv(4096).decode())
            except (TimeoutError, BlockingIOError):
                pass
        # When systemd stops it (or a hang-up)
        proc.send_signal(stop_signal)
        _, err = proc.communicate(timeout=15)
        try:
            while True:
                states.append(notify.recv(4096).decode())
        except (TimeoutError, BlockingIOError):
            pass
    finally:
        if proc.poll() is None:
            proc.kill()
        peer.close()
        notify.close()
    # Then OBSTACLE_DISTANCE and HEARTBEAT came, the last map says something about the scene,
    assert got.get("OBSTACLE_DISTANCE", 0) >= 10 and got.get("HEARTBEAT", 0) >= 1, (got, err)
    assert last.increment_f == 5.0 and len(last.distances) == 72
    assert any(d < last.max_distance for d in last.distances), "no obstacle in front of shelves"
    # systemd was told READY once, pinged, and told STOPPING; the process exited cleanly
    text = "\n".join(states)
    assert text.count("READY=1") == 1 and "WATCHDOG=1" in text and "STOPPING=1" in text, text
    assert proc.returncode == 0, err
    # and the flight is in an MCAP log that reads back, with the config attached
    from mcap.reader import make_reader

    logs = sorted((tmp_path / "logs").glob("*.mcap"))
    assert len(logs) == 1
    with open(logs[0], "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert {
            "avoid/radar/front/frame",
            "avoid/radar/front/detections",
            "avoid/obstacles",
            "avoid/status",
        } <= topics
        assert summary.statistics.message_count >= 30
        assert [a.name for a in reader.iter_attachments()] == ["config.toml"]
        from avoid import wire

        texts = [
            wire.decode("Status", m.data).text
            for _, _, m in reader.iter_messages(topics=["avoid/status"])
        ]
        assert texts and texts[-1].startswith("stopped: frames ")  # the summary, logged last


@pytest.mark.parametrize(
    "argv, match",
    [
        (["run", "--set", "sectors.confirm_m=two"], "sectors.confirm_m"),
        (["run", "--set", "nope.key=1"], "nope"),
        (["run", "--source", "sim:warehouse", "--duration", "1"], "warehouse"),
        (["node", "planner", "--set", "zenoh.listen="], "planner"),
        (["node", "nlos", "--set", "zenoh.listen="], "off in this config"),
    ],
)
def test_bad_input_one_line_exit_2(argv, match):
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    proc = subprocess.run(
        [sys.executable, "-m", "avoid.cli", *argv],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in proc.stderr


def test_run_ends_with_a_summary_of_what_it_sent(tmp_path, capsys):
    from avoid.cli import main

    # Given a MAVLink peer's port on loopback (nobody answers: no autopilot)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", 0))
        port = peer.getsockname()[1]
        # When a simulated flight of 40 frames runs unpaced (--duration: a hang guard)
        argv = ["run", "--source", "sim:aisle,seed=1,frames=40,realtime=0"]
        argv += ["--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "60"]
        argv += ["--set", "zenoh.listen=", "--set", f"log.dir={tmp_path}"]
        assert main(argv) == 0
    # Then its last lines say what it sent, the frames, the autopilot, stale time and the log
    lines = capsys.readouterr().err.strip().splitlines()[-5:]
    done, sent, autopilot, stale, log = lines
    assert done.startswith("done: after ") and "frames 40 (" in done
    assert "the source's nominal rate 30.0/s" in done
    n_sent = int(sent.split("OBSTACLE_DISTANCE ")[1].split()[0])
    assert sent.startswith(f"sent to udpout:127.0.0.1:{port}: OBSTACLE_DISTANCE ")
    assert n_sent > 0 and "asked 15 Hz" in sent and "HEARTBEAT " in sent
    assert autopilot == "autopilot: no autopilot heartbeat seen"
    assert stale.startswith("radar stale: ")
    (path,) = tmp_path.glob("*.mcap")
    assert log == f"log: {path}"


def test_a_start_that_fails_leaves_no_empty_log(tmp_path, capsys):
    from avoid.cli import main

    # Given a config the pipeline refuses once the log is open (an NLOS plan that is missing)
    argv = ["run", "--source", "sim:aisle,frames=5,realtime=0", "--duration", "60"]
    argv += ["--mavlink", "udpout:127.0.0.1:9", "--set", "zenoh.listen="]
    argv += ["--set", f"log.dir={tmp_path}", "--set", f"nlos.plan={tmp_path / 'no-plan.toml'}"]
    # When it starts, Then it says why in one line, exit status 2, and no log file is left
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("avoid run: error: ") and "no-plan.toml" in err[-1]
    assert list(tmp_path.glob("*.mcap")) == []


def test_a_busy_zenoh_port_is_one_line_without_rust_paths(tmp_path):
    from service.bus import Bus

    # Given a Zenoh session already listening on a loopback port
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    with Bus(listen=[endpoint]):
        # When `avoid node` and `avoid run` are told to listen there too
        node = subprocess.run(
            [sys.executable, "-m", "avoid.cli", "node", "detector"]
            + ["--set", f"zenoh.listen={endpoint}", "--duration", "60"],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        run = subprocess.run(
            [sys.executable, "-m", "avoid.cli", "run", "--source", "sim:aisle,frames=5"]
            + ["--mavlink", "udpout:127.0.0.1:9", "--duration", "60"]
            + ["--set", f"zenoh.listen={endpoint}", "--set", f"log.dir={tmp_path}"],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
    # Then the node refuses to start with one line naming the endpoint, no Rust source path
    error = node.stderr.strip().splitlines()[-1]
    assert node.returncode == 2 and "Traceback" not in node.stderr, node.stderr
    assert error.startswith("avoid node: error: zenoh: cannot open a peer session")
    assert f"127.0.0.1:{port}: Address already in use" in error
    assert ".rs:" not in node.stderr
    # and the service flies without Zenoh: one ERROR line, same words, and a log of the flight
    assert run.returncode == 0, run.stderr
    (line,) = [x for x in run.stderr.splitlines() if "zenoh disabled" in x]
    assert "Address already in use" in line and ".rs:" not in line
    (path,) = tmp_path.glob("*.mcap")
    assert path.stat().st_size > 10_000


def test_output_to_a_pipe_whose_reader_has_gone_ends_quietly():
    # Given a pipe whose read end is already closed (`avoid ... | head`, head gone)
    read_end, write_end = os.pipe()
    os.close(read_end)
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "avoid.cli", "probe", "sim:aisle,realtime=0", "--frames", "3"],
            env=env,
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
        )
    finally:
        os.close(write_end)
    # Then no traceback, and the shell's status of a writer killed by SIGPIPE
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 141


def test_a_node_that_does_not_detect_says_nothing_of_the_detector_threshold():
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVOID_")}
    argv = [sys.executable, "-m", "avoid.cli", "node"]
    tail = ["--set", "zenoh.listen=", "--duration", "0.2"]
    # Given the sector node and the detector node, each started alone for a moment
    sectors = subprocess.run(
        argv + ["sectors", *tail], env=env, capture_output=True, text=True, timeout=60
    )
    detector = subprocess.run(
        argv + ["detector", *tail], env=env, capture_output=True, text=True, timeout=60
    )
    # Then only the node that scores profiles resolves and says its threshold
    assert sectors.returncode == 0 and detector.returncode == 0, sectors.stderr + detector.stderr
    assert "threshold" not in sectors.stderr
    assert "threshold" in detector.stderr
