"""The ``dense-aisle`` scene reproduces the detector ranking of the paper's real data.

docs/VALIDATION.md: under the paper's labelling (every significant peak of the measured
profile, whatever made it: ``label_mode="observed"``), P_D at P_FA <= 0.5 % of the four main
specs lands within the tolerances below of the real-data numbers, in the real order
peaks > safa > OS, CHA. Seeds 820-899 are held out: the search (tools/validate_sim.py) used
600-719, the report 800-819 and 1000-1199.
"""

import numpy as np
import pytest

from avoid.detectors import score
from avoid.roc import pd_at_pfa, roc_curve
from radar_driver.sim.dataset import load_dataset, run_cli
from radar_driver.sim.scenes import make_scene
from radar_driver.sim.simulator import Simulator, labeller_rng, observed_peaks

SEEDS = range(820, 900)  # 80 layouts (tools/validate_sim.py TEST_SEEDS)
FRAMES_PER_SEED = 5  # 2 s apart, the same 10 s of flight as the report's 25 frames 0.4 s apart
FRAME_PERIOD_S = 2.0

# (real P_D at P_FA <= 0.5 %, tolerance): the required +-0.07 (+-0.05 for peaks) around the
# real numbers (safa: 0.78, the paper's reference code on its data). Why these are honest for
# this test set: tools/validate_sim.py measures the spread of this design (many layouts, 5
# frames each: the frames of one layout are correlated, so layouts set the spread) on five
# more 40-layout sets (seeds 1000-1199): mean +- sd peaks 0.928 +- 0.011, safa 0.744 +- 0.012,
# OS 0.611 +- 0.024, CHA 0.636 +- 0.032. With 80 independent layouts the standard error is
# that sd / sqrt(2): 0.008, 0.008, 0.017, 0.023. The regime's mean lies inside every
# tolerance by 1.5 (CHA, upper side) to 4 (peaks, safa) of those standard errors, and this
# seeded set (peaks 0.922, safa 0.739, OS 0.577, CHA 0.611) by at least 2.6, so a failure
# means the regime moved, not that the layouts were unlucky; a tolerance of one or two
# standard errors around the real numbers would instead fail on the layouts alone (OS and
# CHA move by 0.1 between 100-profile datasets, as the real numbers themselves would).
TARGETS = {
    "peaks": (0.91, 0.05),
    "safa:D=9,train=10,guard=5": (0.78, 0.07),
    "os:k=0.7,train=10,guard=5": (0.60, 0.07),
    "cha:m=0.4": (0.60, 0.07),
}


@pytest.fixture(scope="module")
def held_out():
    profiles, labels = [], []
    for seed in SEEDS:
        sim = Simulator("dense-aisle", seed=seed, frame_period_s=FRAME_PERIOD_S)
        for frame, truth in sim.frames(FRAMES_PER_SEED):
            profiles.append(frame.profile)
            labels.append(truth.labels)
    profiles = np.stack(profiles)
    pd = {
        spec: pd_at_pfa(roc_curve(score(profiles, spec), labels), (0.005,))["0.005"]
        for spec in TARGETS
    }
    return profiles, labels, pd


@pytest.mark.slow
@pytest.mark.parametrize("spec", list(TARGETS))
def test_pd_within_tolerance_of_real(held_out, spec):
    real, tol = TARGETS[spec]
    assert abs(held_out[2][spec] - real) <= tol, held_out[2]


@pytest.mark.slow
def test_order_of_the_real_data(held_out):
    # margins on this set: peaks - safa 0.18, safa - max(OS, CHA) 0.13, against standard errors
    # of 0.01-0.02 for each P_D (see TARGETS); the paired differences vary less still
    pd = held_out[2]
    safa = pd["safa:D=9,train=10,guard=5"]
    assert pd["peaks"] > safa > max(pd["os:k=0.7,train=10,guard=5"], pd["cha:m=0.4"]), pd


@pytest.mark.slow
def test_label_count_of_the_real_data(held_out):
    # real: 1,095 labels over 100 profiles (10.95 each), every profile 10-17
    counts = np.array([lab.size for lab in held_out[1]])
    assert 9.5 <= counts.mean() <= 12.5
    assert np.mean((counts >= 8) & (counts <= 19)) >= 0.8


def test_observed_labels_ignore_what_made_a_peak():
    # the labels come from the measured profile alone: same profile, same labels
    sim = Simulator("dense-aisle", seed=820, frame_period_s=FRAME_PERIOD_S)
    frame, truth = sim.frame(3)
    again = observed_peaks(
        frame.profile,
        sim.label_prominence_db,
        sim.label_level_db,
        sim.label_jitter_db,
        labeller_rng(820, 3),
    )
    assert truth.labels.tolist() == again.tolist()


def test_observed_peaks_rule():
    x = np.full(64, 1e-3)
    x[10], x[30], x[50] = 1.0, 0.2, 0.05  # 0, -14 and -26 dB re max
    x[31] = 0.15  # a shoulder of the peak at 30: no peak of its own
    assert observed_peaks(x, 6.0, -20.0).tolist() == [10, 30]
    assert observed_peaks(x, 6.0, -30.0).tolist() == [10, 30, 50]
    with pytest.raises(Exception, match="rng"):
        observed_peaks(x, 6.0, -20.0, jitter_db=1.0)


def test_other_scenes_keep_echo_labels():
    assert Simulator("aisle", seed=1).label_mode == "echo"
    assert make_scene("dense-aisle", 1).label_mode == "observed"


def test_cli_writes_a_dense_aisle_dataset(tmp_path):
    class Args:
        out, scene, frames, seed = str(tmp_path / "d"), "dense-aisle", 3, 820
        snr_db = label_snr_db = n_tx = label_mode = label_prominence_db = None
        label_level_db = label_jitter_db = difficulty = None
        label_multipath = False
        frame_period_s = FRAME_PERIOD_S

    assert run_cli(Args) == 0
    ds = load_dataset(tmp_path / "d")
    assert ds.meta["scene"] == "dense-aisle" and ds.meta["label_mode"] == "observed"
    assert len(ds.labels) == 3 and all(lab.size for lab in ds.labels)
