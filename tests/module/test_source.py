"""The source interface: spec strings, status, pacing and timeouts (the simulator as a source),
and `avoid probe` on it."""

import json
import time

import numpy as np
import pytest

from avoid.cli import main
from radar_driver.source import (
    SourceError,
    SourceState,
    make_source,
    parse_source_spec,
    take_options,
)


class TestSpecs:
    def test_parse(self):
        s = parse_source_spec("ti-uart:/dev/ttyUSB0,/dev/ttyUSB1,baud=921600")
        assert (s.kind, s.args, s.options) == (
            "ti-uart",
            ["/dev/ttyUSB0", "/dev/ttyUSB1"],
            {"baud": "921600"},
        )
        assert parse_source_spec("dca1000").args == []

    @pytest.mark.parametrize(
        "bad, match",
        [
            ("", "non-empty"),
            ("usb:x", "unknown source 'usb'"),
            ("sim:aisle,,seed=1", "empty item"),
            ("sim:aisle,", "empty item"),
            ("mcap:,a.mcap", "empty item"),
        ],
    )
    def test_bad(self, bad, match):
        with pytest.raises(SourceError, match=match):
            parse_source_spec(bad)

    def test_options(self):
        s = parse_source_spec("sim:aisle,seed=3,realtime=no")
        assert take_options(s, {"seed": int, "realtime": bool}) == {"seed": 3, "realtime": False}
        with pytest.raises(SourceError, match="unknown option 'x'"):
            take_options(parse_source_spec("sim:a,x=1"), {"seed": int})
        with pytest.raises(SourceError, match="not a int"):
            take_options(parse_source_spec("sim:a,seed=q"), {"seed": int})
        with pytest.raises(SourceError, match="not a bool"):
            take_options(parse_source_spec("sim:a,realtime=maybe"), {"realtime": bool})
        for text, match in [
            ("frames=-5", "frames='-5' must be >= 0"),
            ("snr_db=nan", "snr_db='nan' must be finite"),
            ("snr_db=-inf", "must be finite"),
        ]:
            with pytest.raises(SourceError, match=match):
                take_options(parse_source_spec(f"sim:a,{text}"), {"frames": int, "snr_db": float})
        kept = take_options(
            parse_source_spec("sim:a,frames=0,snr_db=-3"), {"frames": int, "snr_db": float}
        )
        assert kept == {"frames": 0, "snr_db": -3.0}  # 0 frames: endless; a negative SNR is one


class TestSimSource:
    def test_paced_at_frame_period(self):
        # Given a real-time simulator at 30 frames/s
        src = make_source("sim:people,seed=2,frames=6")
        t0 = time.monotonic()
        with src:
            frames = list(src)
            st = src.status
        elapsed = time.monotonic() - t0
        # Then 6 frames take at least 5 periods, and are stamped one period apart
        assert len(frames) == 6 and elapsed >= 5 / 30 - 0.01
        assert np.all(np.abs(np.diff([f.t_sample_ns for f in frames]) - 33_333_333) <= 1)
        assert [f.seq for f in frames] == list(range(6))
        assert st.frames == 6 and st.state is SourceState.OK
        assert src.exhausted and src.read_frame(0.1) is None

    def test_timeout_reports_no_data_within_the_timeout(self):
        src = make_source("sim:people,frame_period_s=2.0").open()
        try:
            assert src.read_frame(0.5) is not None  # frame 0 is due at once
            t0 = time.monotonic()
            assert src.read_frame(0.2) is None
            assert time.monotonic() - t0 < 0.5
            assert src.status.state is SourceState.NO_DATA
        finally:
            src.close()
        assert src.status.state is SourceState.NOT_CONNECTED

    def test_as_fast_as_possible(self):
        with make_source("sim:aisle,frames=3,realtime=0") as src:
            frames = list(src)
        assert len(frames) == 3 and frames[0].config.n_rx == 4

    @pytest.mark.parametrize(
        "spec, match",
        [
            ("sim", "one scene"),
            ("sim:warehouse", "unknown scene"),
            ("sim:aisle,speed=1", "unknown option"),
        ],
    )
    def test_bad_sim_specs(self, spec, match):
        with pytest.raises(SourceError, match=match):
            make_source(spec).open()


class TestProbe:
    def test_probe_json(self, tmp_path, capsys):
        out = tmp_path / "p.json"
        rc = main(["probe", "sim:aisle,seed=1,n_tx=2", "--frames", "3", "--json", str(out)])
        assert rc == 0
        text = capsys.readouterr().out
        assert "frame rate  30.00 Hz" in text and "per-antenna bins 8 x 256" in text
        doc = json.loads(out.read_text())
        assert doc["status"]["frames"] == 3 and doc["status"]["state"] == "ok"
        f0 = doc["frames"][0]
        assert set(f0) == {"seq", "t_sample_ns", "profile", "bins_re", "bins_im"}
        assert len(f0["profile"]) == 256 and np.array(f0["bins_re"]).shape == (8, 256)

    def test_probe_reports_the_rate_the_frames_were_delivered_at(self):
        from radar_driver.probe import probe, summary

        # Given 4 frames of the simulator, stamped 30 Hz apart on its clock
        spec = "sim:aisle,seed=1,frames=4,realtime=0"
        _, frames, status, arrivals = probe(spec, 4)
        assert len(arrivals) == 4 and all(a >= 0 for a in arrivals)

        def delivered(arrivals_s):
            (line,) = [
                x
                for x in summary(spec, frames, status, arrivals_s).splitlines()
                if x.startswith("delivered")
            ]
            return line

        # When they arrived over 1.2 s of the probe's wall time (0.3 s apart, from its start)
        # Then the rate delivered is frames over that time, and says how it compares
        assert delivered([0.3, 0.6, 0.9, 1.2]) == (
            "delivered   3.33 Hz as read here: 4 frames in 1.20 s, 0.11 x the rate on the "
            "radar's clock"
        )
        # and, at the stamps' rate (within 5 %), it is the rate alone
        assert delivered([1 / 30, 2 / 30, 3 / 30, 4 / 30]) == (
            "delivered   30.00 Hz as read here: 4 frames in 0.13 s"
        )

    @pytest.mark.parametrize(
        "argv",
        [
            ["probe", "nope:x"],
            ["probe", "sim:aisle", "--frames", "0"],
            ["probe", "sim:aisle,seed=x"],
        ],
    )
    def test_bad_input_exits_2(self, argv, capsys):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("avoid probe: error:")


class TestFollow:
    def test_radar_rides_on_the_vehicle(self):
        # Given a follow-mode simulator of the aisle (shelves 9.5-12.5 m ahead of the start)
        from avoid.frames import VehicleState

        src = make_source("sim:aisle,seed=1,realtime=0,follow=1").open()
        try:
            src.read_frame(1.0)
            start = src.last_truth.radar_pose
            # When the vehicle has not moved, the radar stays at the start
            src.read_frame(1.0)
            assert src.last_truth.radar_pose.position_m == start.position_m
            far = min(src.last_truth.path_bin[src.last_truth.path_target])
            # When the vehicle reports 4 m north, 0.5 m east, 1.1 m up, yawed 0.2 rad
            src.on_vehicle(VehicleState(1, 0, 0, 0.0, 0.05, 0.2, None, True, (4.0, 0.5, -1.1)))
            src.read_frame(1.0)
            pose = src.last_truth.radar_pose
        finally:
            src.close()
        # Then the radar is there (home on the scene's ground: at the vehicle's height), with
        # the vehicle's yaw and pitch added to the scene's pitch
        x0, y0, _ = start.position_m
        assert pose.position_m == pytest.approx((x0 + 4.0, y0 + 0.5, -1.1))
        assert pose.yaw_rad == pytest.approx(0.2)
        assert pose.pitch_rad == pytest.approx(start.pitch_rad + 0.05)
        # and the nearest target echo is nearer by about the distance flown toward it
        near = min(src.last_truth.path_bin[src.last_truth.path_target])
        assert near < far


def test_a_simulated_radar_that_fails_stays_open_and_sends_nothing():
    from tests.faults.flight import SimulatedTime

    clock = SimulatedTime()
    src = make_source(
        "sim:aisle,seed=1,fail_after_s=0.5", clock=clock.now_ns, sleep=clock.sleep
    ).open()
    try:
        frames = [src.read_frame(0.1) for _ in range(40)]
        st = src.status
    finally:
        src.close()
    got = [f for f in frames if f is not None]
    # 15 frames at 30/s before 0.5 s, then nothing, the source not exhausted, and said
    assert len(got) == 15 and frames[-1] is None and not src.exhausted
    assert st.state.value == "no data" and "fail_after_s" in st.last_error
