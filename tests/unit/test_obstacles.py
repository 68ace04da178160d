"""Detected bins -> obstacles, on hand-made frames (the simulator's end-to-end test is in
tests/system)."""

import numpy as np
import pytest

from avoid.beamform import steering_matrix
from avoid.errors import InputError
from avoid.frames import RadarConfig, RadarFrame
from avoid.obstacles import ObstacleParams, cluster_peaks, frame_obstacles, refine_range_bin

CFG = RadarConfig(n_tx=2)


def hann_peak_profile(n_bins, centre_bin):
    """|FFT| of a Hann-windowed tone at a fractional bin: the shape the simulator produces."""
    n = 256
    t = np.arange(n)
    tone = np.hanning(n) * np.exp(2j * np.pi * centre_bin * t / n)
    return np.abs(np.fft.fft(tone))[:n_bins]


def frame_with(profile, bins=None):
    return RadarFrame("r0", 3, 1000, 2000, profile.astype(np.float32), CFG, bins)


class TestClusterPeaks:
    def test_runs_and_plateaus(self):
        p = np.array([0, 2, 2, 1, 0, 1, 2, 3, 0.0])
        m = np.array([1, 1, 1, 1, 0, 1, 1, 1, 0], bool)
        assert cluster_peaks(p, m).tolist() == [1, 7]

    def test_empty(self):
        assert cluster_peaks(np.ones(5), np.zeros(5, bool)).size == 0

    def test_shape_mismatch(self):
        with pytest.raises(InputError, match="equal 1-D"):
            cluster_peaks(np.ones(5), np.ones(4, bool))


class TestRefine:
    @pytest.mark.parametrize("true_bin", [40.0, 40.2, 40.45, 40.5, 40.8])
    def test_parabolic_within_tenth_of_bin(self, true_bin):
        p = hann_peak_profile(256, true_bin)
        k = int(np.argmax(p))
        assert refine_range_bin(p, k) == pytest.approx(true_bin, abs=0.1)

    def test_edges_not_refined(self):
        assert refine_range_bin(np.array([3.0, 1.0, 0.5]), 0) == 0.0


class TestFrameObstacles:
    def test_range_and_azimuth(self):
        # Given two echoes at bins 30.3 (azimuth -20 deg) and 80.0 (azimuth +35 deg)
        p30, p80 = hann_peak_profile(256, 30.3), 0.5 * hann_peak_profile(256, 80.0)
        a = steering_matrix(CFG.n_virtual, np.deg2rad([-20.0, 35.0]))
        bins = (np.outer(a[:, 0], p30) + np.outer(a[:, 1], p80)).astype(np.complex64)
        profile = p30 + p80
        mask = np.zeros(256, bool)
        mask[28:33] = mask[79:82] = True
        det = frame_obstacles(frame_with(profile, bins), mask, profile * 2, "test:x=1")
        # Then one obstacle per peak, range within a tenth of a bin, azimuth within 1 degree
        assert [d.bin for d in det.detections] == [30, 80]
        dr = CFG.range_resolution_m
        assert det.detections[0].range_m == pytest.approx(30.3 * dr, abs=0.1 * dr)
        assert det.detections[1].range_m == pytest.approx(80.0 * dr, abs=0.1 * dr)
        assert np.rad2deg(det.detections[0].azimuth_rad) == pytest.approx(-20.0, abs=1.0)
        assert np.rad2deg(det.detections[1].azimuth_rad) == pytest.approx(35.0, abs=1.0)
        assert det.detections[0].power == pytest.approx(1.0, abs=1e-3)
        assert det.detections[0].score == pytest.approx(2 * profile[30], rel=1e-6)
        assert (det.radar_id, det.seq, det.t_sample_ns, det.t_publish_ns) == ("r0", 3, 1000, 2000)
        assert det.detector == "test:x=1"

    def test_two_azimuths_in_one_range_bin(self):
        p = hann_peak_profile(256, 50.0)
        a = steering_matrix(CFG.n_virtual, np.deg2rad([-15.0, 15.0]))
        bins = (np.outer(a[:, 0] + 0.9 * np.exp(0.7j) * a[:, 1], p)).astype(np.complex64)
        mask = np.zeros(256, bool)
        mask[49:52] = True
        det = frame_obstacles(frame_with(p, bins), mask, p, "x")
        az = sorted(np.rad2deg(d.azimuth_rad) for d in det.detections)
        assert az == pytest.approx([-15.0, 15.0], abs=2.0)
        assert {d.bin for d in det.detections} == {50}

    def test_capon(self):
        p = hann_peak_profile(256, 50.0)
        a = steering_matrix(CFG.n_virtual, np.deg2rad([12.0]))
        bins = np.outer(a[:, 0], p).astype(np.complex64)
        mask = np.zeros(256, bool)
        mask[50] = True
        det = frame_obstacles(
            frame_with(p, bins), mask, p, "x", params=ObstacleParams(beamformer="capon")
        )
        assert np.rad2deg(det.detections[0].azimuth_rad) == pytest.approx(12.0, abs=0.5)

    def test_no_bins_gives_nan_azimuth(self):
        p = hann_peak_profile(256, 70.0)
        mask = p > 0.5 * p.max()
        det = frame_obstacles(frame_with(p), mask, p, "x")
        assert len(det.detections) == 1 and np.isnan(det.detections[0].azimuth_rad)

    def test_no_detections(self):
        p = hann_peak_profile(256, 70.0)
        assert frame_obstacles(frame_with(p), np.zeros(256, bool), p, "x").detections == ()

    def test_bad_input(self):
        p = hann_peak_profile(256, 70.0)
        with pytest.raises(InputError, match="must match"):
            frame_obstacles(frame_with(p), np.zeros(255, bool), p, "x")
        with pytest.raises(InputError, match="unknown beamformer"):
            ObstacleParams(beamformer="music")
