"""Simulator -> detector -> obstacles: targets come back where they are (within half a range bin
and two degrees)."""

import numpy as np
import pytest

from avoid.detectors import score
from avoid.frames import RadarConfig
from avoid.obstacles import frame_obstacles
from radar_driver.sim.scenes import RadarPose, Scatterers, Scene
from radar_driver.sim.simulator import Simulator

HEIGHT_M = -1.0  # world z is down: radar and targets 1 m above the floor, same height
CFG = RadarConfig(n_tx=2)  # 2 TX x 4 RX = 8 virtual antennas at lambda/2
DR = CFG.range_resolution_m


def point_scene(targets_r_az_deg, rcs_m2=1.0):
    """Free space (no walls, no floor): point targets at (range m, azimuth deg) from the radar."""
    pos = [
        (r * np.cos(np.deg2rad(az)), r * np.sin(np.deg2rad(az)), HEIGHT_M)
        for r, az in targets_r_az_deg
    ]
    scat = Scatterers.make(pos, rcs_m2, target=True, multipath=False)
    return Scene(
        name="points",
        params={},
        walls=(),
        radar_pose=lambda t: RadarPose((0.0, 0.0, HEIGHT_M)),
        scatterers=lambda t: scat,
    )


def detect_frame(scene, spec, threshold, seed=3):
    sim = Simulator(scene, seed=seed, config=CFG, snr_db=70.0)
    frame, truth = sim.frame(0)
    s = score(frame.profile[None, :], spec)[0]
    return frame_obstacles(frame, s > threshold, s, spec), truth


@pytest.mark.parametrize(
    "spec, threshold",
    [("safa:D=15,train=10,guard=5,quant=slots", 0.95), ("os:k=0.7,train=10,guard=5", 8.0)],
)
def test_targets_within_half_bin_and_two_degrees(spec, threshold):
    # Given three targets at different ranges and azimuths, at high SNR
    truth_r_az = [(3.03, -25.0), (6.2, 10.0), (9.71, 40.0)]
    det, truth = detect_frame(point_scene(truth_r_az), spec, threshold)
    # Then each comes back within half a range bin and 2 degrees (Bartlett, 8 antennas)
    for r, az in truth_r_az:
        err = [
            (abs(d.range_m - r) / DR, abs(np.rad2deg(d.azimuth_rad) - az)) for d in det.detections
        ]
        best = min(err, key=lambda e: e[0] + e[1] / 4)
        assert best[0] <= 0.5, f"target at {r} m: nearest detection {best[0]:.2f} bins away"
        assert best[1] <= 2.0, f"target at {az} deg: azimuth off by {best[1]:.2f} deg"
    # and the labels of the truth are the bins of the targets
    assert sorted(truth.labels.tolist()) == [round(r / DR) for r, _ in truth_r_az]


def test_two_targets_30_degrees_apart_in_one_range_bin():
    # Given two equal targets at the same range, 30 degrees apart
    det, _ = detect_frame(
        point_scene([(5.0, -15.0), (5.0, 15.0)]), "os:k=0.7,train=10,guard=5", 8.0
    )
    # Then the range peak at 5 m gives two obstacles, one at each azimuth
    near = [d for d in det.detections if abs(d.range_m - 5.0) < DR]
    azimuths = sorted(np.rad2deg(d.azimuth_rad) for d in near)
    assert len(azimuths) == 2
    assert azimuths == pytest.approx([-15.0, 15.0], abs=2.0)
