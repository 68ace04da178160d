"""Rate honesty: OBSTACLE_DISTANCE goes out at mavlink.rate_hz whatever the radar's frame rate,
and a stream that runs more than 20 % below its nominal rate for 2 s is said on the status
line, in the log and to the autopilot (STATUSTEXT)."""

from tests.faults.flight import SimulatedTime, fly, largest_gap_s

RATE_HZ = 15.0


def statustexts(flight) -> list[str]:
    return [m.text for _, m in flight.peer.received if m.get_type() == "STATUSTEXT"]


def test_a_10_hz_radar_gets_15_hz_obstacle_distance_without_a_gap():
    flight = fly(["log.enabled=false"], 4.0, source="sim:aisle,seed=2,frame_period_s=0.1")
    times = flight.peer.times_s("OBSTACLE_DISTANCE")
    # every period has its message (the latest map again between frames): no gap above
    # 1.25 periods, the link's rate and not the radar's
    assert largest_gap_s(times, 0.2) <= 1.25 / RATE_HZ
    assert abs(len([t for t in times if 1.0 <= t < 4.0]) - 3.0 * RATE_HZ) <= 1
    assert not [line for line in flight.lines() if "LOW" in line or "below" in line]


def test_a_radar_losing_four_frames_in_five_is_said_and_obstacle_distance_keeps_its_rate(
    monkeypatch,
):
    from radar_driver.source import SimSource

    # Given a 30 Hz radar of which only every fifth frame arrives (6 frames/s)
    read = SimSource._read

    def lossy(self, timeout_s):
        frame = read(self, timeout_s)
        return frame if frame is None or frame.seq % 5 == 0 else None

    monkeypatch.setattr(SimSource, "_read", lossy)
    flight = fly(["log.enabled=false"], 5.0)
    # Then OBSTACLE_DISTANCE kept 15 Hz (each map sent until the next comes)
    assert largest_gap_s(flight.peer.times_s("OBSTACLE_DISTANCE"), 0.2) <= 1.5 / RATE_HZ
    # and the low frame rate was said once to the log, the autopilot and the status line
    said = [line for line in flight.lines() if "radar frames at" in line]
    assert len(said) == 1 and "below the nominal 30.0/s for 2 s" in said[0], flight.lines()
    assert any(t.startswith("avoid: radar frames at") for t in statustexts(flight))
    assert "radar frames LOW" in flight.out.splitlines()[-1]


def test_a_starved_cpu_slowing_the_loop_is_said_for_both_streams(monkeypatch):
    from radar_driver.sim.simulator import Simulator

    # Given a simulator that takes 160 ms of the loop's time per frame (a loaded machine):
    # nothing can be sent while the one thread computes, so both rates fall
    clock = SimulatedTime()
    frame = Simulator.frame

    def slow(self, seq):
        clock.sleep(0.16)
        return frame(self, seq)

    monkeypatch.setattr(Simulator, "frame", slow)
    flight = fly(["log.enabled=false"], 5.0, clock=clock)
    # Then both are said, with their rates, to the log and the autopilot
    lines = flight.lines()
    assert any("radar frames at" in line and "below the nominal 30.0/s" in line for line in lines)
    assert any(
        "OBSTACLE_DISTANCE at" in line and "below the nominal 15.0/s" in line for line in lines
    ), lines
    texts = statustexts(flight)
    assert any("OBSTACLE_DISTANCE at" in t for t in texts), texts
