"""A side job that cannot start (the log directory is a file) never stops the safety path:
OBSTACLE_DISTANCE flows, and the service says once why it runs without a log."""

import os
import socket
import subprocess
import sys
import time


def test_unwritable_log_dir_keeps_obstacle_distance_flowing(tmp_path):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega as mav

    not_a_dir = tmp_path / "logs"
    not_a_dir.write_text("a file where the log directory should be\n")
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.2)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AVOID_", "NOTIFY_"))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "avoid.cli", "run", "--source", "sim:aisle,seed=2",
         "--mavlink", f"udpout:127.0.0.1:{peer.getsockname()[1]}", "--set", "zenoh.listen=",
         "--set", f"log.dir={not_a_dir}", "--duration", "60"],
        env=env, stderr=subprocess.PIPE, text=True)
    parser = mav.MAVLink(None)
    stamps = []
    try:
        deadline = time.monotonic() + 30.0  # a hang guard: 30 maps take 2 s at 15 Hz
        while time.monotonic() < deadline and len(stamps) < 30:
            try:
                for msg in parser.parse_buffer(peer.recv(4096)) or []:
                    if msg.get_type() == "OBSTACLE_DISTANCE":
                        stamps.append(msg.time_usec)
            except socket.timeout:
                pass
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=15)
        peer.close()
    # Then the maps came (their spacing depends on the machine's load, the paced simulator
    # slowing under it, so this counts them rather than timing them)
    assert len(stamps) >= 30, err
    # and one line said why there is no log; no traceback, a clean exit
    assert err.count("log disabled: cannot write MCAP files") == 1, err
    assert "Traceback" not in err and proc.returncode == 0, err


def test_a_send_rate_below_nominal_is_said_to_the_log_and_the_autopilot(tmp_path):
    # Given a send rate the loop cannot keep (50 Hz asked, the radar's frames come at 30/s)
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega as mav

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.2)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AVOID_", "NOTIFY_"))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "avoid.cli", "run", "--mavlink",
         f"udpout:127.0.0.1:{peer.getsockname()[1]}", "--set", "zenoh.listen=",
         "--set", "log.enabled=false", "--set", "mavlink.rate_hz=50", "--duration", "60"],
        env=env, stderr=subprocess.PIPE, text=True)
    parser = mav.MAVLink(None)
    texts = []
    try:
        deadline = time.monotonic() + 40.0  # a hang guard: the warning comes after 2 s
        while time.monotonic() < deadline and not texts:
            try:
                for msg in parser.parse_buffer(peer.recv(4096)) or []:
                    if msg.get_type() == "STATUSTEXT" and "below" in msg.text:
                        texts.append(msg.text)
            except socket.timeout:
                pass
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=15)
        peer.close()
    # Then the autopilot is told, and so is the log, once
    assert texts and texts[0].startswith("avoid: OBSTACLE_DISTANCE at"), (texts, err)
    assert err.count("below the nominal 50.0/s for 2 s") == 1, err


def test_a_10_hz_radar_still_gets_15_hz_obstacle_distance(tmp_path):
    # Given a radar at 10 frames/s and the default 15 Hz send rate
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega as mav

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.2)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AVOID_", "NOTIFY_"))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "avoid.cli", "run", "--source", "sim:aisle,frame_period_s=0.1",
         "--mavlink", f"udpout:127.0.0.1:{peer.getsockname()[1]}", "--set", "zenoh.listen=",
         "--set", "log.enabled=false", "--duration", "60"],
        env=env, stderr=subprocess.PIPE, text=True)
    parser = mav.MAVLink(None)
    stamps = []
    try:
        deadline = time.monotonic() + 60.0  # a hang guard: 60 maps take 4 s
        while time.monotonic() < deadline and len(stamps) < 60:
            try:
                for msg in parser.parse_buffer(peer.recv(4096)) or []:
                    if msg.get_type() == "OBSTACLE_DISTANCE":
                        stamps.append(msg.time_usec)
            except socket.timeout:
                pass
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=15)
        peer.close()
    # Then each radar frame's map went out more than once on average: the send rate is the
    # link's (15 Hz), not the radar's (10 Hz); counted per frame, so a slow machine that
    # slows the simulator does not change the verdict
    n_frames = len(set(stamps))
    assert len(stamps) >= 60 and len(stamps) >= 1.3 * n_frames, (len(stamps), n_frames, err)
