"""The aisle scene's clutter statistics (docs/CALIBRATION.md) and its difficulty knob."""

import json

import numpy as np
import pytest
from scipy import stats

from avoid.errors import InputError
from radar_driver.sim.calibration import PAPER_KS, echo_bins, ks_distances, ks_per_profile
from radar_driver.sim.scenes import SHELF_X_M, make_scene
from radar_driver.sim.simulator import Simulator
from radar_driver.source import SourceError, make_source

HELD_OUT_SEEDS = range(300, 316)  # not calibration seeds (100-119) of tools/calibrate_aisle.py


class TestStatistic:
    def test_lognormal_data_fit_lognormal(self):
        rng = np.random.default_rng(0)
        x = rng.lognormal(0.0, 1.0, (40, 256))
        d_ln, d_ex = ks_distances(x)
        assert d_ln < 0.01 < 0.05 < d_ex
        # pooled and scale-free: the distances do not depend on the units
        assert ks_distances(3.0 * x) == pytest.approx((d_ln, d_ex))

    def test_exponential_data_fit_exponential(self):
        x = np.random.default_rng(1).exponential(2.0, (40, 256))
        d_ln, d_ex = ks_distances(x)
        assert d_ex < 0.01 < 0.05 < d_ln

    def test_bins_and_per_profile(self):
        x = np.random.default_rng(2).lognormal(0.0, 1.0, (3, 256))
        x[:, :17] = 1e-3  # a point mass outside the echo bins
        bins = echo_bins(min_range_m=1.2)
        assert (bins.start, bins.stop) == (17, 251)
        assert ks_distances(x, bins)[0] < ks_distances(x)[0] - 0.03
        assert ks_per_profile(x).shape == (3, 2)

    @pytest.mark.parametrize(
        "bad", [np.zeros((2, 256)), np.ones((2, 2, 4)), np.ones((1, 3)), np.full((2, 16), np.nan)]
    )
    def test_bad_input(self, bad):
        with pytest.raises(InputError):
            ks_distances(bad)


@pytest.mark.slow
def test_default_aisle_matches_the_paper():
    # Given the calibrated aisle on 16 held-out seeds, 9 frames spread over a 500-frame flight
    # each: the distances spread by ~0.013 between scene layouts (seeds) and much less with
    # the frames, so the calibrated quantity is the mean over seeds (standard error ~0.003)
    bins = echo_bins(min_range_m=1.2)
    dists = []
    for seed in HELD_OUT_SEEDS:
        sim = Simulator("aisle", seed=seed)
        profiles = np.array([sim.frame(q)[0].profile for q in range(0, 500, 62)])
        dists.append(ks_distances(profiles, bins))
    d_ln, d_ex = np.mean(dists, axis=0)
    # Then the pooled echo-bin data are as far from both models as the paper's indoor data
    assert d_ln == pytest.approx(PAPER_KS[0], abs=0.01)
    assert d_ex == pytest.approx(PAPER_KS[1], abs=0.01)
    # and both are beyond the 1 % critical value of a KS test on one seed's pooled values (the
    # paper rejects both models)
    n = profiles.shape[0] * (bins.stop - bins.start)
    assert min(d_ln, d_ex) > stats.kstwo.ppf(0.99, n)


def _counts(difficulty, seed=3, frames=(0, 150, 300)):
    sim = Simulator(
        "aisle",
        seed=seed,
        difficulty=difficulty,
        label_mode="peak",
        label_multipath=True,
        label_snr_db=10.0,
    )  # as docs/make_results.py
    scat = sim.scene.scatterers(0.0)
    labels = [len(sim.frame(q)[1].labels) for q in frames]
    paths = [len(sim.paths(q / 30.0)[0]) for q in frames]
    return scat, np.mean(labels), np.mean(paths)


def test_difficulty_is_monotone_and_nested():
    (s_lo, lab_lo, p_lo), (s_1, lab_1, p_1), (s_hi, lab_hi, p_hi) = (
        _counts(d) for d in (0.5, 1.0, 2.0)
    )
    # more unlabelled scatterers, more paths (denser multipath), the same obstacles and labels
    assert (~s_lo.target).sum() < (~s_1.target).sum() < (~s_hi.target).sum()
    assert s_lo.target.sum() == s_1.target.sum() == s_hi.target.sum()
    assert p_lo < p_1 < p_hi
    # (peak labels come from the noise-free profile, where a clutter echo can merge or split
    # an obstacle's peak, so their count moves a little)
    assert lab_lo == pytest.approx(lab_1, rel=0.1) and lab_hi == pytest.approx(lab_1, rel=0.1)
    # a sparser scene is a subset of a denser one: same shelves, floor, walls
    for sparse, dense in ((s_lo, s_1), (s_1, s_hi)):
        rows = {tuple(np.round(r, 9)) for r in dense.position_m}
        assert all(tuple(np.round(r, 9)) in rows for r in sparse.position_m)
    for k, x in enumerate(SHELF_X_M):  # the shelves stay where they were, at every difficulty
        for scat in (s_lo, s_1, s_hi):
            shelf = scat.object_id == k
            assert shelf.sum() == 4 and np.all(np.abs(scat.position_m[shelf, 0] - x) <= 0.2)
            assert np.all(scat.target[shelf])
        np.testing.assert_array_equal(
            s_lo.position_m[s_lo.object_id == k], s_hi.position_m[s_hi.object_id == k]
        )


def test_difficulty_leaves_the_flight_and_defaults():
    a = make_scene("aisle", 4)
    b = make_scene("aisle", 4, difficulty=1.0)
    c = make_scene("aisle", 4, difficulty=3.0)
    for t in (0.0, 7.5):
        assert a.radar_pose(t) == c.radar_pose(t)
    np.testing.assert_array_equal(a.scatterers(0).position_m, b.scatterers(0).position_m)
    assert a.params["difficulty"] == 1.0 and c.params["difficulty"] == 3.0
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="difficulty"):
            make_scene("aisle", 4, difficulty=bad)


def test_other_scenes_reject_difficulty():
    with pytest.raises(InputError, match="difficulty"):
        make_scene("people", 0, difficulty=2.0)
    with pytest.raises(InputError, match="difficulty"):
        Simulator("corridor-corner", seed=0, difficulty=0.5)
    assert make_scene("people", 0, difficulty=1.0).name == "people"
    with pytest.raises(InputError, match="by name"):
        Simulator(make_scene("aisle", 0), difficulty=2.0)


def test_difficulty_in_the_source_and_the_cli(tmp_path):
    with make_source("sim:aisle,seed=2,difficulty=2,frames=1,realtime=0") as src:
        assert len(list(src)) == 1
        assert src._sim.scene.params["difficulty"] == 2.0
    with pytest.raises(SourceError, match="difficulty"):
        make_source("sim:people,difficulty=2").open()
    from avoid.cli import main

    out = tmp_path / "ds"
    rc = main(
        [
            "sim",
            "dataset",
            "--scene",
            "aisle",
            "--frames",
            "2",
            "--seed",
            "3",
            "--out",
            str(out),
            "--difficulty",
            "0.5",
        ]
    )
    assert rc == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["scene_params"]["difficulty"] == 0.5
    assert (
        main(
            [
                "sim",
                "dataset",
                "--scene",
                "people",
                "--frames",
                "2",
                "--seed",
                "3",
                "--out",
                str(tmp_path / "p"),
                "--difficulty",
                "2",
            ]
        )
        == 2
    )
