"""The shipped fused model against the paper's detector on a calibrated aisle flight it was
not fitted on (tools/fit_fused.py fits on dense-aisle seeds 7001-7040 only)."""

import numpy as np
import pytest

from avoid.roc import evaluate
from radar_driver.sim.simulator import Simulator

SPECS = ["safa:D=15,train=10,guard=5", "fused"]


@pytest.mark.slow
def test_fused_beats_the_paper_on_held_out_aisle():
    # Given 150 frames of a held-out layout (seed 8), labelled as docs/make_results.py labels
    sim = Simulator("aisle", seed=8, label_mode="peak", label_multipath=True, label_snr_db=10.0)
    made = [sim.frame(q) for q in range(0, 300, 2)]
    profiles = np.array([f.profile for f, _ in made])
    labels = [t.labels for _, t in made]
    by_bin = {
        d["spec"]: d["pd_at_pfa"]["0.005"] or 0.0
        for d in evaluate(profiles, labels, SPECS, n_points=120)["detectors"]
    }
    by_obstacle = {
        d["spec"]: d["pd_at_false_per_frame"]["1.0"] or 0.0
        for d in evaluate(profiles, labels, SPECS, n_points=120, level="obstacle")["detectors"]
    }
    # Then fused keeps a margin of 0.10 over the paper's detector at P_FA 0.5 % (measured
    # with the model refit on dense-aisle: 0.82 against 0.53 here; layouts move both by up
    # to ~0.2, so 0.10 is the claim, not the measurement)
    assert by_bin["fused"] >= by_bin[SPECS[0]] + 0.10
    # and finds more obstacles at 1 false obstacle per frame (measured 0.56 against 0.43)
    assert by_obstacle["fused"] >= by_obstacle[SPECS[0]] + 0.10
