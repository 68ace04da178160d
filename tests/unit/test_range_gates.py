"""Range gates: the detector never looks at the near (coupling) and far (TI rise) bins."""

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.frames import RadarConfig, RadarFrame
from avoid.nodes import DetectorNode
from radar_driver.source import DEFAULT_RANGE_GATES, SOURCE_KINDS, range_gates
from service.config import load_config
from service.runner import make_detector

CFG = RadarConfig()


def ti_like_profile(rng, n_bins=256):
    """Noise at 1, a coupling peak at bin 1 100x above the scene, a rise over the last 16
    bins to 30x the floor, and two echoes at bins 60 and 140 (40 and 25 x the floor)."""
    p = rng.rayleigh(1.0, n_bins)
    p[0:3] += [300.0, 4000.0, 300.0]
    p[-16:] *= np.geomspace(1.0, 30.0, 16)
    p[60] += 40.0
    p[140] += 25.0
    return p


def frame(profile):
    return RadarFrame("r0", 1, 0, 0, profile.astype(np.float32), CFG)


def test_nothing_is_detected_in_the_gates_and_the_scene_is_not_masked(rng):
    p = ti_like_profile(rng)
    gated = DetectorNode("peaks", 0.2, near_bins=4, far_bins=16).update(frame(p), 0)
    bins = sorted(d.bin for d in gated.detections)
    # the two echoes, found because the coupling peak no longer sets the normalisation
    assert bins == [60, 140]
    # without the gates the same threshold sees only the coupling peak
    open_ = DetectorNode("peaks", 0.2).update(frame(p), 0)
    assert [d.bin for d in open_.detections] == [1]


def test_the_end_of_range_rise_makes_no_phantom(rng):
    hits = 0
    for _ in range(50):
        p = ti_like_profile(rng)
        det = DetectorNode("ca:peak=1", 8.0, near_bins=4, far_bins=16).update(frame(p), 0)
        assert all(4 <= d.bin < 240 for d in det.detections)
        hits += {60, 140} <= {d.bin for d in det.detections}
    assert hits == 50


def test_gates_that_leave_nothing_are_refused():
    with pytest.raises(InputError, match="leave nothing"):
        DetectorNode("peaks", 0.1, near_bins=200, far_bins=60).update(frame(np.ones(256)), 0)
    with pytest.raises(InputError, match=">= 0 bins"):
        DetectorNode("peaks", 0.1, near_bins=-2)


def test_every_source_kind_has_documented_defaults():
    assert set(DEFAULT_RANGE_GATES) == set(SOURCE_KINDS)
    assert range_gates("ti-uart:/dev/a,/dev/b,device=xwr16xx") == DEFAULT_RANGE_GATES["ti-uart"]
    g = range_gates("ti-capture:f.bin", far_bins=8)
    assert (g.near_bins, g.far_bins) == (4, 8)


def test_config_keys_reach_the_detector():
    det = make_detector(load_config(None, {}, ["radar.source=ti-capture:x.bin"]))
    assert (det.near_bins, det.far_bins) == (4, 16)
    det = make_detector(
        load_config(None, {}, ["radar.source=ti-capture:x.bin", "radar.gate_far_bins=0"])
    )
    assert (det.near_bins, det.far_bins) == (4, 0)
    det = make_detector(load_config(None, {}, []))  # the simulator
    assert (det.near_bins, det.far_bins) == (0, 0)
