"""Detector families: hand-computed cases, properties, the registry and bad input."""

import math

import numpy as np
import pytest
from scipy import stats

from avoid.detectors import DETECTORS, detect, parse_spec, score
from avoid.detectors._common import block_sums, mirror_pad, training_cells, window_sums
from avoid.detectors.cfar_os import os_rank
from avoid.detectors.cfar_trunc import truncated_ml, truncation_constants
from avoid.detectors.safa import onehot_level
from avoid.errors import InputError, SpecError
from tests.conftest import FAMILY_SPECS, rayleigh_profiles


class TestWindows:
    def test_training_cells_mirror_borders(self):
        x = np.arange(10.0)[None, :]
        left, right = training_cells(x, train=2, guard=1)
        # CUT 0: left cells are bins -3, -2 mirrored to 3, 2; right cells are bins 2, 3.
        assert left[0, 0].tolist() == [3.0, 2.0]
        assert right[0, 0].tolist() == [2.0, 3.0]
        # CUT 5: left 2, 3 and right 7, 8.
        assert left[0, 5].tolist() == [2.0, 3.0]
        assert right[0, 5].tolist() == [7.0, 8.0]

    @pytest.mark.parametrize("half", [0, 1, 2, 5, 15, 39])
    def test_mirror_pad_is_numpy_reflect(self, rng, half):
        x = rng.random((3, 40))
        expect = np.pad(x, ((0, 0), (half, half)), mode="reflect")
        np.testing.assert_array_equal(mirror_pad(x, half), expect)
        cube = rng.random((2, 3, 40))  # any leading axes: the bin axis is the last
        expect = np.pad(cube, ((0, 0), (0, 0), (half, half)), mode="reflect")
        np.testing.assert_array_equal(mirror_pad(cube, half), expect)

    def test_window_sums_match_training_cells(self, rng):
        x = rng.random((3, 40))
        for train, guard in [(1, 0), (3, 2), (10, 5), (7, 0)]:
            left, right = training_cells(x, train, guard)
            s_left, s_right = window_sums(x, train, guard)
            np.testing.assert_allclose(s_left, left.sum(-1), rtol=1e-12)
            np.testing.assert_allclose(s_right, right.sum(-1), rtol=1e-12)

    @pytest.mark.parametrize("width", [1, 2, 3, 5, 8, 10, 16, 20, 31])
    def test_block_sums(self, rng, width):
        a = rng.random((2, 3, 64))
        ref = np.lib.stride_tricks.sliding_window_view(a, width, axis=-1).sum(-1)
        np.testing.assert_allclose(block_sums(a, width)[..., : 64 - width + 1], ref, rtol=1e-12)


class TestHandComputed:
    def test_ca_go_so(self):
        # Given a step: left training cells 1, 1 and right 3, 3 around a CUT of 6 (normalised by 6)
        p = np.array([[1.0, 1.0, 6.0, 3.0, 3.0]])
        ca = score(p, "ca:train=2,guard=0")[0, 2]
        go = score(p, "go:train=2,guard=0")[0, 2]
        so = score(p, "so:train=2,guard=0")[0, 2]
        assert ca == pytest.approx(6.0 / 2.0)
        assert go == pytest.approx(6.0 / 3.0)
        assert so == pytest.approx(6.0 / 1.0)

    def test_os_rank(self):
        assert os_rank(0.7, 20) == 13  # the 14th smallest of 20
        assert os_rank(1.0, 20) == 19
        assert os_rank(0.5, 8) == 3
        assert os_rank(1e-6, 8) == 0

    def test_os(self):
        p = np.array([[5.0, 1.0, 2.0, 10.0, 3.0, 4.0, 6.0]])
        # CUT 3, train 3 per side, no guard: cells 5, 1, 2, 3, 4, 6 -> sorted 1 2 3 4 5 6;
        # k = 0.5 -> 3rd smallest = 3.
        assert score(p, "os:train=3,guard=0,k=0.5")[0, 3] == pytest.approx(10.0 / 3.0)

    def test_cha(self):
        p = np.array([[2.0, 1.0, 4.0, 8.0, 4.0, 1.0, 2.0]])
        # cells 2, 1, 4, 4, 1, 2; censor floor(0.5 * 6) = 3 smallest (1, 1, 2) -> keep 2, 4, 4;
        # harmonic mean 3 / (1/2 + 1/4 + 1/4) = 3.
        assert score(p, "cha:train=3,guard=0,m=0.5")[0, 3] == pytest.approx(8.0 / 3.0)
        # m = 0: the plain harmonic mean of the six cells, 6 / (1/2+1+1/4+1/4+1+1/2) = 1.714...
        assert score(p, "cha:train=3,guard=0,m=0")[0, 3] == pytest.approx(8.0 / (6 / 3.5))

    def test_truncation_constants(self):
        alpha, beta, chi = truncation_constants(1.3)
        phi = stats.norm.pdf(1.3) / stats.norm.cdf(1.3)
        assert alpha == pytest.approx(phi)
        assert beta == pytest.approx(1 - 1.3 * phi)
        # chi * truncated variance = 1 for a unit normal truncated above at gamma
        assert 1.0 / chi == pytest.approx(stats.truncnorm(-np.inf, 1.3).var(), rel=1e-9)

    def test_truncated_ml_recovers_gaussian_parameters(self, rng):
        # Given 200 windows of 2000 Gaussian cells N(5, 2^2), the truncated ML estimates recover
        # mu and sigma: the mean over windows has a standard error below 0.05 / sqrt(200).
        cells = rng.normal(5.0, 2.0, size=(200, 2000))
        mu_hat, sigma_hat = truncated_ml(cells, gamma=2.0)
        assert np.mean(mu_hat) == pytest.approx(5.0, abs=0.02)
        assert np.mean(sigma_hat) == pytest.approx(2.0, abs=0.02)

    def test_truncation_rejects_outliers(self, rng):
        # With 2 % outliers 50 above the clutter, the plain moments are off by 1 (mean) and 5
        # (sd); one truncation pass brings both within 0.15 of the clutter's own.
        cells = rng.normal(5.0, 2.0, size=(200, 2000))
        cells[:, :40] += 50.0
        mu_hat, sigma_hat = truncated_ml(cells, gamma=2.0)
        assert abs(np.mean(mu_hat) - 5.0) < 0.15 < abs(cells.mean() - 5.0)
        assert abs(np.mean(sigma_hat) - 2.0) < 0.15 < abs(cells.std(axis=1).mean() - 2.0)

    def test_or_tsln_scores(self):
        p = np.array([[1.0, 2.0, 1.0, 2.0, 9.0, 2.0, 1.0, 2.0, 1.0]])
        s_or = score(p, "or:train=4,guard=0,gamma=3")[0, 4]
        # gamma = 3 keeps all cells (1, 2, 1, 2, 2, 1, 2, 1: mean 1.5, sd 0.5)
        alpha, _, chi = truncation_constants(3.0)
        sigma = math.sqrt(chi * 0.25)
        mu = 1.5 + alpha * sigma
        assert s_or == pytest.approx((9.0 - mu) / sigma, rel=1e-9)
        s_ln = score(p, "tsln:train=4,guard=0,gamma=3")[0, 4]
        logs = np.log(np.array([1, 2, 1, 2, 2, 1, 2, 1]) / 9.0)
        sigma_ln = math.sqrt(chi * logs.var())
        mu_ln = logs.mean() + alpha * sigma_ln
        assert s_ln == pytest.approx((np.log(1.0) - mu_ln) / sigma_ln, rel=1e-9)

    def test_onehot_levels(self):
        xi = np.array([1.0, 0.9, 0.75, 0.5, 0.26, 0.25, 0.0])
        assert onehot_level(xi, 4).tolist() == [0, 0, 1, 2, 2, 3, 3]

    def test_safa_hand_case(self):
        # D = 4: levels of 1.0 -> 0; 0.6 -> 1; 0.1 -> 3 (zero code). CUT 3 with train 2, guard 0.
        p = np.array([[0.1, 0.6, 0.1, 1.0, 0.6, 0.6, 0.1]])
        s = score(p, "safa:D=4,train=2,guard=0,quant=slots")
        # CUT 3 (level 0): cells 0.6, 0.1 | 0.6, 0.6; weights 1 - xi = .4, .9, .4, .4; Gamma 2.1;
        # N_0 = 0 -> score 1 - 0 = 1.
        assert s[0, 3] == pytest.approx(1.0)
        # CUT 4 (level 1, xi 0.6): cells 0.1, 1.0 | 0.6, 0.1; weights .9, 0, .4, .9 (Gamma 2.2);
        # N_1 = 0.4 / 2.2 -> score 1 - 0.4/2.2.
        assert s[0, 4] == pytest.approx(1 - 0.4 / 2.2, abs=1e-6)
        # CUT 2 (zero code): cells 0.1, 0.6 | 1.0, 0.6, weights .9, .4, 0, .4 (Gamma 1.7):
        # N_1 = .8 / 1.7, N_0 = 0 -> max = .8 / 1.7
        assert s[0, 2] == pytest.approx(0.8 / 1.7, abs=1e-6)
        # uniform weights (eq. 14 ablation): CUT 4 -> 1 - 1/4
        su = score(p, "safa:D=4,train=2,guard=0,weights=uniform,quant=slots")
        assert su[0, 4] == pytest.approx(0.75, abs=1e-6)
        # L2 norm: CUT 4: N = (0, .4/2.2, 0) -> ||(0,1,0) - N||_2 = 1 - .4/2.2
        sl2 = score(p, "safa:D=4,train=2,guard=0,norm=l2,quant=slots")
        assert sl2[0, 4] == pytest.approx(1 - 0.4 / 2.2, abs=1e-6)
        # CUT 2 (zero code): N = (0, .8/1.7, 0) -> L2 = .8/1.7, same as L-inf here
        assert sl2[0, 2] == pytest.approx(0.8 / 1.7, abs=1e-6)

    def test_safa_linf_bounded_by_one(self, rng):
        s = score(rayleigh_profiles(rng), "safa:D=15,train=10,guard=5")
        assert s.min() >= 0.0 and s.max() <= 1.0 + 1e-6  # eq. (22)


@pytest.mark.parametrize("spec", FAMILY_SPECS)
class TestProperties:
    def test_shape_and_finite(self, spec, rng):
        s = score(rayleigh_profiles(rng, frames=7, bins=64), spec)
        assert s.shape == (7, 64)
        assert np.all(np.isfinite(s))

    def test_higher_threshold_never_adds_detections(self, spec, rng):
        s = score(rayleigh_profiles(rng), spec)
        thresholds = np.quantile(s, [0.1, 0.5, 0.9, 0.99])
        masks = [s > t for t in thresholds]
        for low, high in zip(masks, masks[1:]):
            assert not np.any(high & ~low)

    def test_scale_invariance(self, spec, rng):
        # Every family normalises each frame to max 1, so scaling a profile changes no score.
        p = rayleigh_profiles(rng, frames=5)
        np.testing.assert_allclose(score(p * 1e3, spec), score(p, spec), rtol=1e-5, atol=1e-6)

    def test_lone_peak_in_flat_noise_is_found(self, spec, rng):
        # Given Rayleigh noise and one peak 40 dB above its mean at bin 60 (strong enough that
        # no noise bin reaches the lowest one-hot level of safa, 1/D of the peak)
        p = rayleigh_profiles(rng, frames=20, bins=128)
        p[:, 60] = 100.0
        s = score(p, spec)
        # Then that bin has the highest score of every frame (ties allowed)
        assert np.all(s[:, 60] >= s.max(axis=1) - 1e-9)
        # and its score is above every score farther than the window from it
        far = np.r_[0:40, 81:128]
        assert np.all(s[:, 60] > s[:, far].max(axis=1))

    def test_readonly_and_noncontiguous(self, spec, rng):
        p = rayleigh_profiles(rng, frames=6, bins=128)
        ref = score(p, spec)
        ro = p.copy()
        ro.setflags(write=False)
        np.testing.assert_allclose(score(ro, spec), ref)
        wide = np.repeat(p, 2, axis=1)[:, ::2]
        np.testing.assert_allclose(score(wide, spec), ref)

    def test_detect_is_score_above_threshold(self, spec, rng):
        p = rayleigh_profiles(rng, frames=4)
        s = score(p, spec)
        t = float(np.median(s))
        assert np.array_equal(detect(p, spec, t), s > t)


class TestRegistry:
    def test_families(self):
        assert list(DETECTORS) == [
            "ca",
            "go",
            "so",
            "os",
            "or",
            "tsln",
            "cha",
            "safa",
            "peaks",
            "fused",
        ]

    def test_parse_defaults_and_overrides(self):
        spec = parse_spec("safa:D=9,train=10,guard=5")
        assert spec.name == "safa"
        assert spec.params == {
            "train": 10,
            "guard": 5,
            "D": 9,
            "weights": "centroid",
            "norm": "linf",
            "quant": "paper",
            "peak": 0,
        }
        assert str(spec) == "safa:D=9,train=10,guard=5"
        assert parse_spec("os").params["k"] == 0.7
        assert parse_spec(" cha:m=0.4 , train=16,guard=4 ").params == {
            "train": 16,
            "guard": 4,
            "m": 0.4,
            "peak": 0,
        }

    @pytest.mark.parametrize(
        "bad, match",
        [
            ("nope", "unknown detector 'nope'"),
            ("", "non-empty"),
            ("os:q=1", "unknown parameter 'q'"),
            ("os:k", "KEY=VALUE"),
            ("os:k=abc", "not a number"),
            ("os:k=0", "below its minimum"),
            ("os:k=1.5", "above its maximum"),
            ("safa:D=1", "below its minimum"),
            ("safa:D=2.5", "not an integer"),
            ("safa:weights=mean", "not one of centroid, uniform"),
            ("ca:train=0", "below its minimum"),
            ("ca:guard=-1", "below its minimum"),
            ("or:gamma=nan", "finite"),
            ("safa:", "nothing after ':'"),
            ("safa: ,", "nothing after ':'"),
            ("safa:D=15,,train=5", "empty parameter in 'safa:D=15,,train=5'"),
            ("safa:D=15,", "empty parameter"),
        ],
    )
    def test_bad_specs(self, bad, match):
        with pytest.raises(SpecError, match=match):
            parse_spec(bad)


class TestBadInput:
    @pytest.mark.parametrize(
        "profiles, match",
        [
            (np.ones(64), "2-D"),
            (np.ones((2, 3, 64)), "2-D"),
            (np.ones((0, 64)), "empty"),
            (np.ones((1, 0)), "empty"),
            (np.array([[1.0, np.nan, 1.0] * 20]), "NaN or inf"),
            (np.array([[1.0, np.inf, 1.0] * 20]), "NaN or inf"),
            (np.array([[1.0, -1.0, 1.0] * 20]), ">= 0"),
            (np.zeros((2, 64)), "all zeros"),
            ([["a", "b"]], "numeric"),
        ],
    )
    @pytest.mark.parametrize("spec", ["ca", "os", "safa", "tsln"])
    def test_raises(self, profiles, match, spec):
        with pytest.raises(InputError, match=match):
            score(profiles, spec)

    @pytest.mark.parametrize("spec", [s for s in FAMILY_SPECS if "train" in s])
    def test_window_longer_than_profile(self, spec):
        with pytest.raises(InputError, match="longer than the profile"):
            score(np.ones((1, 10)), spec)

    def test_errors_are_value_errors(self):
        # Library users catching ValueError keep working.
        with pytest.raises(ValueError):
            score(np.ones(5), "ca")


class TestSafaImplementations:
    """The C kernel and the numpy fallback of the paper's detector give the same scores."""

    @pytest.mark.skipif(
        __import__("avoid.detectors.safa", fromlist=["KERNEL"]).KERNEL is None,
        reason="the optional C kernel was not built (no C compiler at install time)",
    )
    @pytest.mark.parametrize(
        "train, guard, D, weights, norm",
        [
            (10, 5, 15, "centroid", "linf"),
            (20, 10, 9, "centroid", "linf"),
            (16, 4, 4, "uniform", "linf"),
            (1, 0, 2, "centroid", "l2"),
            (3, 7, 5, "uniform", "l2"),
            (10, 5, 256, "centroid", "linf"),
        ],
    )
    def test_kernel_equals_numpy(self, rng, train, guard, D, weights, norm):
        from avoid.detectors import safa
        from avoid.detectors._common import as_profiles

        x = as_profiles(rayleigh_profiles(rng, frames=40, bins=200) ** 2)
        x[:, ::17] = rng.random((40, 12))  # values in every level, ties at 1.0
        np.testing.assert_allclose(
            safa._score_kernel(x, train, guard, D, weights, norm),
            safa._score_numpy(x, train, guard, D, weights, norm),
            atol=1e-5,
        )


def _os_rows(bins: int, rng: np.random.Generator) -> np.ndarray:
    """Frames that stress the order statistic: ties from a few levels, constant rows, one bin
    above the rest, zeros (and a -0.0), values over 600 decades, continuous noise."""
    levels = rng.choice([0.0, 0.25, 0.5, 1.0], size=(3, bins))
    levels[:, 0] = 1.0
    one_high = np.full(bins, 0.5)
    one_high[bins // 2] = 1.0
    zeros = np.zeros(bins)
    zeros[-1] = 1.0
    zeros[bins // 3] = -0.0
    wide = 10.0 ** rng.uniform(-300, 300, bins)
    return np.vstack([levels, np.ones(bins), one_high, zeros, wide, rng.rayleigh(1.0, bins)])


class TestOsKernel:
    """The compiled OS-CFAR (``os_cfar_score``) against its numpy path, to the bit."""

    @pytest.mark.skipif(
        __import__("avoid.detectors.cfar_os", fromlist=["KERNEL"]).KERNEL is None,
        reason="the optional C kernel is not built here",
    )
    @pytest.mark.parametrize("train", [1, 2, 10, 64])
    @pytest.mark.parametrize("guard", [0, 5])
    def test_kernel_equals_numpy_path_bit_for_bit(self, train, guard, monkeypatch):
        from avoid.detectors import cfar_os

        rng = np.random.default_rng(train * 10 + guard)
        # every k of the paper, and the edges: rank 0 and rank 2 train - 1
        ks = {0.5, 0.7, 0.9, 1e-9, 1.0}
        assert {cfar_os.os_rank(k, 2 * train) for k in (1e-9, 1.0)} == {0, 2 * train - 1}
        smallest = train + guard + 1  # mirrored borders need train + guard < bins
        for bins in sorted({smallest, smallest + 1, 256, 1024}):
            p = _os_rows(bins, rng)
            for k in ks:
                spec = f"os:train={train},guard={guard},k={k}"
                fast = score(p, spec)
                with monkeypatch.context() as m:
                    m.setattr(cfar_os, "KERNEL", None)
                    slow = score(p, spec)
                np.testing.assert_array_equal(
                    fast.view(np.uint64), slow.view(np.uint64), err_msg=f"{spec} bins={bins}"
                )

    def test_non_contiguous_input_scores_as_its_copy(self):
        p = rayleigh_profiles(np.random.default_rng(3), 4, 64)
        f = np.asfortranarray(p)
        assert np.array_equal(score(f, "os:k=0.7"), score(p, "os:k=0.7"))
