"""The log is a side job: whatever happens to it (a directory that is a file, a card remounted
read-only, a full disk, rotation, a quota), OBSTACLE_DISTANCE keeps its rate, one line says
what happened, and what was already logged stays readable.

Each test flies the service for a few seconds of simulated time (`tests.faults.flight`) and
measures the OBSTACLE_DISTANCE stream its MAVLink peer received: at the default 15 Hz the
largest gap may be 1.25 periods (the loop serves the link four times per period), and the
criterion is 1.5 / rate.
"""

import errno

import pytest

from tests.faults.flight import (
    FailingFiles,
    SimulatedTime,
    fly,
    largest_gap_s,
    mcap_files,
    read_back,
)

RATE_HZ = 15.0
MAX_GAP_S = 1.5 / RATE_HZ
SOURCE = "sim:aisle,seed=2,frame_period_s=0.1"  # a 10 Hz radar: cheap, and not the send rate


def obstacle_distance_kept_flowing(flight, start_s=0.5):
    """The largest OBSTACLE_DISTANCE gap after the first map and the number sent."""
    times = flight.peer.times_s("OBSTACLE_DISTANCE")
    end = flight.clock.elapsed_s
    assert len(times) >= 0.9 * RATE_HZ * (end - start_s), (len(times), end)
    gap = largest_gap_s(times, start_s)
    assert gap <= MAX_GAP_S, gap
    return gap


def no_traceback(flight):
    assert not any(r.exc_info for r in flight.records), [
        r.getMessage() for r in flight.records if r.exc_info
    ]


def test_a_log_directory_that_is_a_file_disables_the_log_not_avoidance(tmp_path):
    not_a_dir = tmp_path / "logs"
    not_a_dir.write_text("a file where the log directory should be\n")
    flight = fly([f"log.dir={not_a_dir}"], 4.0, source=SOURCE)
    obstacle_distance_kept_flowing(flight)
    errors = flight.lines("ERROR")
    assert len(errors) == 1 and "log disabled: cannot write MCAP files" in errors[0], errors
    no_traceback(flight)


def test_a_read_only_log_directory_at_start(tmp_path, monkeypatch):
    files = FailingFiles(monkeypatch)
    files.fail(errno.EROFS)()
    flight = fly([f"log.dir={tmp_path}"], 4.0, source=SOURCE)
    obstacle_distance_kept_flowing(flight)
    errors = flight.lines("ERROR")
    assert len(errors) == 1 and "Read-only file system" in errors[0], errors
    assert mcap_files(tmp_path) == []  # no empty file left behind
    no_traceback(flight)


def test_a_card_remounted_read_only_mid_flight_keeps_what_was_logged(tmp_path, monkeypatch):
    # Given files rotating at 1 MB (every ~3 s of a 30 Hz radar), the card going read-only
    # at 5 s
    files = FailingFiles(monkeypatch)
    clock = SimulatedTime()
    clock.at(5.0, files.fail(errno.EROFS))
    flight = fly(
        [f"log.dir={tmp_path}", "log.rotate_mb=1"], 7.0, clock=clock, source="sim:aisle,seed=2"
    )
    # Then OBSTACLE_DISTANCE went on through it
    obstacle_distance_kept_flowing(flight)
    # and the log said so once (not at every message), without a traceback
    errors = flight.lines("ERROR")
    assert len(errors) == 1 and "Read-only file system" in errors[0], errors
    no_traceback(flight)
    # and the files closed before the fault read back complete
    logs = mcap_files(tmp_path)
    assert len(logs) >= 2
    assert all(read_back(p) > 0 for p in logs[:-1])


def review_directory(directory, capsys) -> str:
    """`avoid review DIR` in this process: exit 0, and what it said on stderr."""
    from avoid.cli import main

    capsys.readouterr()
    status = main(["review", str(directory), "--out", str(directory / "review")])
    captured = capsys.readouterr()
    assert status == 0 and "Traceback" not in captured.err, captured.err
    return captured.err


def test_a_full_disk_mid_flight_then_space_again(tmp_path, monkeypatch, capsys):
    # Given a disk that fills at 3 s and has space again at 6 s (the logger retries every 10 s)
    files = FailingFiles(monkeypatch)
    clock = SimulatedTime()
    clock.at(3.0, files.fail(errno.ENOSPC))
    clock.at(6.0, files.heal())
    flight = fly([f"log.dir={tmp_path}"], 16.0, clock=clock, source=SOURCE)
    obstacle_distance_kept_flowing(flight)
    errors = flight.lines("ERROR")
    assert len(errors) == 1 and "No space left on device" in errors[0], errors
    no_traceback(flight)
    # Then no empty file: the file cut by the full disk, and one opened after the retry
    logs = mcap_files(tmp_path)
    assert len(logs) == 2 and all(p.stat().st_size > 0 for p in logs), logs
    # the first is readable up to its last complete chunk (what `avoid review --recover`
    # gives back), the second is complete
    assert read_back(logs[1]) > 0
    # and `avoid review DIR` reviews the complete one, naming the one to recover
    said = review_directory(tmp_path, capsys)
    assert f"skipped {logs[0]}: truncated" in said and "--recover" in said, said


def test_rotation_leaves_only_complete_files_and_no_traceback(tmp_path, capsys):
    # Given rotation at 1 MB (every ~3 s of a 30 Hz radar), with the service's log lines in
    # the files (log.foxglove)
    flight = fly([f"log.dir={tmp_path}", "log.rotate_mb=1"], 6.0, source="sim:aisle,seed=2")
    obstacle_distance_kept_flowing(flight)
    no_traceback(flight)
    assert "Traceback" not in capsys.readouterr().err
    logs = mcap_files(tmp_path)
    assert len(logs) >= 2  # rotated at least once
    assert all(read_back(p) > 0 for p in logs)


def test_a_quota_holds_at_every_moment_and_leaves_readable_files(tmp_path, capsys):
    # Given a 1 MB quota with the default rotation (far larger), sampled at every sleep
    quota_b, chunk_b = 1_000_000, 256 * 1024
    clock = SimulatedTime()
    worst = [0]

    def on_disk(_now_ns):
        worst[0] = max(worst[0], sum(p.stat().st_size for p in mcap_files(tmp_path)))

    clock.every_sleep(on_disk)
    flight = fly(
        [f"log.dir={tmp_path}", "log.quota_mb=1", "log.chunk_kib=256"],
        8.0,
        clock=clock,
        source="sim:aisle,seed=2",
    )
    obstacle_distance_kept_flowing(flight)
    no_traceback(flight)
    # Then the directory never held more than the quota and one chunk
    assert worst[0] <= quota_b + chunk_b, worst[0]
    # and the oldest files were deleted, and every file left is complete (none unfinished)
    deleted = [line for line in flight.lines("INFO") if "quota 1000000 B: deleted" in line]
    logs = mcap_files(tmp_path)
    assert len(deleted) >= 2 and logs and all(read_back(p) > 0 for p in logs), deleted
    assert "skipped" not in review_directory(tmp_path, capsys)


@pytest.mark.parametrize(
    "job, target", [("log", "McapLogger.write"), ("foxglove views", "FoxgloveViews.on_message")]
)
def test_a_bug_in_a_side_job_is_said_and_counted_never_a_stop(tmp_path, monkeypatch, job, target):
    import replay.logger as logger_module

    # Given a side job that raises an unexpected exception from 1 s on (a bug, not an I/O
    # error the logger handles itself)
    clock = SimulatedTime()
    cls_name, method = target.split(".")
    cls = getattr(logger_module, cls_name)
    real = getattr(cls, method)

    def broken(self, *args, **kwargs):
        if clock.elapsed_s >= 1.0:
            raise ZeroDivisionError("a bug")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(cls, method, broken)
    flight = fly([f"log.dir={tmp_path}"], 4.0, clock=clock, source=SOURCE)
    # Then OBSTACLE_DISTANCE went on, and it was said once: the log, the autopilot, the
    # status line with the count
    obstacle_distance_kept_flowing(flight)
    # (the views write through the logger: a broken logger breaks them too, said apart)
    errors = [e for e in flight.lines("ERROR") if e.startswith(f"{job} failed")]
    assert len(errors) == 1 and errors[0].startswith(
        f"{job} failed (1 so far): ZeroDivisionError: a bug"
    ), errors
    texts = [m.text for _, m in flight.peer.received if m.get_type() == "STATUSTEXT"]
    assert f"avoid: {job} failed" in texts, texts
    assert f"; {job} errors " in flight.out.splitlines()[-1]
