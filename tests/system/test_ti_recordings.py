"""Recordings of TI boards as the radar made them, rebuilt with the facts measured on public
captures (AWR1642/IWR1642 out-of-box demo, SDK 2.1-3.6): many packets under 1 kB per read, an
SDK 2.1 header with its scaling, the radar's own clock (2.0e7 timeCpuCycles per 100 ms frame),
recordings cut mid-packet at both ends, and a capture without a range profile."""

import json

import numpy as np
import pytest

from avoid.cli import main
from radar_driver import ti_format
from radar_driver.source import SourceError, make_source
from tests.faults.flight import SimulatedTime

CYCLES_PER_FRAME = 20_000_000  # 100 ms at 200 MHz, as measured on SDK 2.1 xWR16xx captures


def small_packets(
    n, *, device="xwr16xx", version=0x03050004, n_bins=64, first=0, gap_at=None, cycles0=0, raw=None
):
    """``n`` packets of a 64-bin profile (~190 B each) with a point cloud, frame numbers from
    ``first`` (one frame skipped after ``gap_at``), timeCpuCycles stepping 100 ms."""
    rng = np.random.default_rng(3)
    out, fn = [], first
    for k in range(n):
        profile = raw if raw is not None else rng.integers(20_000, 30_000, n_bins).astype(np.uint16)
        out.append(
            ti_format.encode_packet(
                device,
                fn,
                profile_raw=profile,
                points=np.zeros((2, 4), np.float32),
                sdk3=True,
                version=version,
                time_cpu_cycles=(cycles0 + (fn - first) * CYCLES_PER_FRAME) & 0xFFFFFFFF,
            )
        )
        fn += 2 if gap_at is not None and k == gap_at else 1
    return out


def read_all(spec, clock=None, sleep=None):
    with make_source(spec, clock=clock, sleep=sleep) as src:
        frames = list(src)
        return frames, src.status, src


def test_a_100_packet_capture_gives_100_frames_and_no_drop(tmp_path):
    # Given 100 packets of ~190 B (about 20 per 4,096-byte read)
    packets = small_packets(100)
    assert max(map(len, packets)) < 1000
    path = tmp_path / "small.bin"
    path.write_bytes(b"".join(packets))
    frames, st, _ = read_all(f"ti-capture:{path},device=xwr16xx,speed=0")
    assert [f.seq for f in frames] == list(range(100))
    assert (st.dropped_frames, st.shed_frames, st.partial_packets, st.resyncs) == (0, 0, 0, 0)


def test_dropped_frames_are_the_gaps_in_the_radars_frame_numbers(tmp_path):
    path = tmp_path / "gap.bin"
    path.write_bytes(b"".join(small_packets(30, gap_at=9)))  # frame 10 never came
    frames, st, _ = read_all(f"ti-capture:{path},device=xwr16xx,speed=0")
    assert len(frames) == 30 and st.dropped_frames == 1 and 10 not in [f.seq for f in frames]


def test_a_recording_cut_mid_packet_at_both_ends(tmp_path):
    data = b"".join(small_packets(20))
    size = len(small_packets(1)[0])
    path = tmp_path / "cut.bin"
    path.write_bytes(data[size // 2 : len(data) - size // 3])  # starts and ends mid-packet
    frames, st, _ = read_all(f"ti-capture:{path},device=xwr16xx,speed=0")
    # Then the 18 whole packets are frames; the two cut ones are said as such, not as losses
    assert [f.seq for f in frames] == list(range(1, 19))
    assert (st.partial_packets, st.dropped_frames, st.resyncs) == (2, 0, 0)


def sdk21_capture(tmp_path):
    # An SDK 2.1 xWR16xx capture (header 0x02010004), 4 RX x 2 TX, TLV 2 of 31,000-35,000
    from avoid.frames import RadarConfig

    lines = ti_format.make_cfg(
        RadarConfig(n_samples=256, n_chirps=32, n_rx=4, n_tx=2),
        "xwr16xx",
        frame_period_ms=100.0,
        sdk=2,
    )
    cfg = tmp_path / "sdk21.cfg"
    cfg.write_text("\n".join(lines) + "\n")
    raw = np.linspace(31_000, 35_000, 256).astype(np.uint16)
    path = tmp_path / "sdk21.bin"
    path.write_bytes(b"".join(small_packets(5, version=0x02010004, n_bins=256, raw=raw)))
    return path, cfg


def test_an_sdk_2_1_profile_is_scaled_by_the_sdk_2_formula_from_the_header(tmp_path):
    path, cfg = sdk21_capture(tmp_path)
    frames, _, src = read_all(f"ti-capture:{path},device=xwr16xx,cfg={cfg},speed=0")
    db = 20 * np.log10(frames[0].profile)
    # Then the header said SDK 2.1, and the profile lies in the dB range of SDK 3.x captures
    # (43-120 dB), not at the 373-1,012 dB of the SDK 3 formula
    assert src.sdk == pytest.approx(2.1)
    assert 43.0 <= db.min() and db.max() <= 120.0, (db.min(), db.max())
    # and the formula is TI's 2.x Visualizer's: log2lin = 1 / (256 x 4 RX x 2 TX)
    step = db[-1] - db[0]
    assert step == pytest.approx((35_000 - 31_000) / 2048 * 20 * np.log10(2), abs=0.1)
    # sdk= overrides the header (here with the SDK 3 formula the profile clips far above)
    frames3, _, _ = read_all(f"ti-capture:{path},device=xwr16xx,cfg={cfg},speed=0,sdk=3")
    assert 20 * np.log10(frames3[0].profile).max() > 300


def test_an_unknown_sdk_version_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "future.bin"
    path.write_bytes(b"".join(small_packets(3, version=0x09000000)))
    with pytest.raises(SourceError, match="0x09000000 is not a known mmWave SDK"):
        read_all(f"ti-capture:{path},device=xwr16xx")
    assert main(["probe", f"ti-capture:{path},device=xwr16xx"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_frames_are_stamped_on_the_radars_clock_and_probe_reports_its_rate(tmp_path, capsys):
    # Given 40 frames 100 ms apart on the radar's clock, whose 32-bit counter wraps mid-file
    path = tmp_path / "clock.bin"
    path.write_bytes(b"".join(small_packets(40, cycles0=(1 << 32) - 5 * CYCLES_PER_FRAME)))
    frames, _, src = read_all(f"ti-capture:{path},device=xwr16xx,speed=0")
    steps_ms = np.diff([f.t_sample_ns for f in frames]) / 1e6
    assert src.frame_period_s == pytest.approx(0.1)
    np.testing.assert_allclose(steps_ms, 100.0, atol=1e-3)
    # And `avoid probe` reports the radar's 10 Hz within 5 %, without a divide-by-zero
    assert main(["probe", f"ti-capture:{path},device=xwr16xx,speed=0", "--frames", "20"]) == 0
    out = capsys.readouterr()
    assert "frame rate  10.00 Hz" in out.out and "RuntimeWarning" not in out.err, out


def test_with_a_cfg_frames_are_stamped_by_frame_number_times_its_period(tmp_path):
    path, cfg = sdk21_capture(tmp_path)
    frames, _, _ = read_all(f"ti-capture:{path},device=xwr16xx,cfg={cfg},speed=0")
    np.testing.assert_allclose(np.diff([f.t_sample_ns for f in frames]), 100e6)


@pytest.mark.parametrize("speed, expected_s", [(1.0, 3.9), (2.0, 1.95), (0.0, 0.0)])
def test_replay_speed_paces_on_the_radars_clock(tmp_path, speed, expected_s):
    path = tmp_path / "paced.bin"
    path.write_bytes(b"".join(small_packets(40)))
    clock = SimulatedTime()
    frames, _, _ = read_all(
        f"ti-capture:{path},device=xwr16xx,speed={speed:g}", clock=clock.now_ns, sleep=clock.sleep
    )
    # 40 frames 100 ms apart take 3.9 s at the recorded rate (in simulated time)
    assert len(frames) == 40 and clock.elapsed_s == pytest.approx(expected_s, abs=0.01)


def test_a_capture_without_a_range_profile_says_so_and_how_to_turn_it_on(tmp_path, capsys):
    # Given a points-only capture (guiMonitor logMagRange 0: TLVs 1 and 7 only)
    packets = [
        ti_format.encode_packet(
            "xwr16xx", k, points=np.zeros((3, 4), np.float32), side_info=np.zeros((3, 2)), sdk3=True
        )
        for k in range(25)
    ]
    path = tmp_path / "points.bin"
    path.write_bytes(b"".join(packets))
    out = tmp_path / "probe.json"
    assert main(["probe", f"ti-capture:{path},device=xwr16xx", "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "25 packets and no range profile" in err[0], err
    assert "TLVs present: 1, 7" in err[0] and "guiMonitor" in err[0]
    # and the JSON asked for says the same, with the status
    doc = json.loads(out.read_text())
    assert doc["error"] == err[0].split("error: ", 1)[1] and doc["frames"] == []
