"""The safety path as a real process against a UDP MAVLink peer: a side job that cannot start
(the log directory is a file) never stops OBSTACLE_DISTANCE; a send rate below nominal is
said; the send rate does not follow the radar's frame rate."""

import os
import socket
import subprocess
import sys
import time


def run_against_peer(args, keep, enough: int, guard_s: float):
    """`avoid run ARGS` sending to a UDP peer on loopback, until ``enough`` received messages
    pass ``keep(msg)`` or ``guard_s`` (a hang guard) runs out; then SIGTERM.

    Returns the kept messages, the service's stderr and its exit status.
    """
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega as mav

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.2)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AVOID_", "NOTIFY_"))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "avoid.cli", "run", "--mavlink",
         f"udpout:127.0.0.1:{peer.getsockname()[1]}", "--set", "zenoh.listen=",
         "--duration", "60", *args], env=env, stderr=subprocess.PIPE, text=True)
    parser = mav.MAVLink(None)
    kept = []
    try:
        deadline = time.monotonic() + guard_s
        while time.monotonic() < deadline and len(kept) < enough:
            try:
                kept += [m for m in parser.parse_buffer(peer.recv(4096)) or [] if keep(m)]
            except socket.timeout:
                pass
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=15)
        peer.close()
    return kept, err, proc.returncode


def is_map(msg) -> bool:
    return msg.get_type() == "OBSTACLE_DISTANCE"


def test_unwritable_log_dir_keeps_obstacle_distance_flowing(tmp_path):
    not_a_dir = tmp_path / "logs"
    not_a_dir.write_text("a file where the log directory should be\n")
    maps, err, status = run_against_peer(
        ["--source", "sim:aisle,seed=2", "--set", f"log.dir={not_a_dir}"], is_map, 30,
        guard_s=30.0)  # 30 maps take 2 s at 15 Hz
    # Then the maps came (their spacing depends on the machine's load, the paced simulator
    # slowing under it, so this counts them rather than timing them)
    assert len(maps) >= 30, err
    # and one line said why there is no log; no traceback, a clean exit
    assert err.count("log disabled: cannot write MCAP files") == 1, err
    assert "Traceback" not in err and status == 0, err


def test_a_send_rate_below_nominal_is_said_to_the_log_and_the_autopilot(tmp_path):
    # Given a send rate the loop cannot keep (50 Hz asked, the radar's frames come at 30/s)
    texts, err, _ = run_against_peer(
        ["--set", "log.enabled=false", "--set", "mavlink.rate_hz=50"],
        lambda m: m.get_type() == "STATUSTEXT" and "below" in m.text, 1,
        guard_s=40.0)  # the warning comes after 2 s
    # Then the autopilot is told, and so is the log, once
    assert texts and texts[0].text.startswith("avoid: OBSTACLE_DISTANCE at"), err
    assert err.count("below the nominal 50.0/s for 2 s") == 1, err


def test_a_10_hz_radar_still_gets_15_hz_obstacle_distance(tmp_path):
    # Given a radar at 10 frames/s and the default 15 Hz send rate
    maps, err, _ = run_against_peer(
        ["--source", "sim:aisle,frame_period_s=0.1", "--set", "log.enabled=false"], is_map, 60,
        guard_s=60.0)  # 60 maps take 4 s
    # Then each radar frame's map went out more than once on average: the send rate is the
    # link's (15 Hz), not the radar's (10 Hz); counted per frame, so a slow machine that
    # slows the simulator does not change the verdict
    n_frames = len({m.time_usec for m in maps})
    assert len(maps) >= 60 and len(maps) >= 1.3 * n_frames, (len(maps), n_frames, err)
