"""A stop by any signal a shell or systemd sends closes the log properly, and a log damaged
in the middle gives back everything intact around the damage."""

import os
import signal
import subprocess
import sys

import pytest

from tests.faults.flight import fly, mcap_files, read_back


@pytest.mark.parametrize("stop_signal", [signal.SIGHUP, signal.SIGINT])
def test_a_hang_up_or_ctrl_c_closes_the_log_complete(tmp_path, stop_signal):
    # (SIGTERM, systemd's stop, is tested with sd_notify in tests/system/test_avoid_run.py)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AVOID_", "NOTIFY_"))}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "avoid.cli",
            "run",
            "--source",
            "sim:aisle,seed=2",
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--set",
            "zenoh.listen=",
            "--set",
            f"log.dir={tmp_path}",
        ],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # Real time on purpose: a real process and a real signal; its status line comes after
        # 1 s of its own clock, whatever the source's pacing.
        # When the first status line is out (the log holds a second of flight), the signal
        for line in proc.stderr:
            if line.startswith("frames "):
                break
        proc.send_signal(stop_signal)
        _, err = proc.communicate(timeout=30)  # hang guard: a clean stop takes < 1 s
    finally:
        if proc.poll() is None:
            proc.kill()
    # Then a clean exit, and one finished log that reads back with the stop logged last
    assert proc.returncode == 0 and "Traceback" not in err, err
    logs = mcap_files(tmp_path)
    assert len(logs) == 1 and read_back(logs[0]) > 30
    from replay.reader import open_log

    with open_log(logs[0]) as log:
        texts = [m.decode().text for m in log.messages(["avoid/status"])]
    assert texts[-1].startswith("stopped: frames "), texts[-3:]


def test_recover_skips_a_damaged_chunk_of_a_flight_log_and_keeps_the_rest(tmp_path, capsys):
    from mcap.reader import make_reader

    from avoid.cli import main

    # Given a 4 s flight log in 32 KiB chunks, with bytes flipped in the middle of one chunk
    # a third of the way in
    fly([f"log.dir={tmp_path}", "log.chunk_kib=32"], 4.0)
    (path,) = mcap_files(tmp_path)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        chunks = reader.get_summary().chunk_indexes
        logged = [(c.topic, m.log_time, m.sequence) for _, c, m in reader.iter_messages()]
    victim = chunks[len(chunks) // 3]
    data = bytearray(path.read_bytes())
    mid = victim.chunk_start_offset + victim.chunk_length // 2
    data[mid : mid + 32] = bytes(b ^ 0xFF for b in data[mid : mid + 32])
    bad = tmp_path / "damaged.bin"
    bad.write_bytes(bytes(data))
    # When it is recovered
    good = tmp_path / "recovered.bin"
    assert main(["review", "--recover", str(bad), "--out", str(good)]) == 0
    said = capsys.readouterr().out
    # Then every message outside the damaged chunk's time span is back, and it is said
    with open(good, "rb") as fh:
        kept = {(c.topic, m.log_time, m.sequence) for _, c, m in make_reader(fh).iter_messages()}
    outside = [
        m for m in logged if not victim.message_start_time <= m[1] <= victim.message_end_time
    ]
    assert len(chunks) >= 6 and outside and all(m in kept for m in outside)
    assert len(kept) < len(logged) and "skipped 1 damaged record(s)" in said, said
