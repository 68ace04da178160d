"""The paper's detector as its reference code computes it (``safa``, ``quant=paper``)."""

import numpy as np
import pytest

from avoid.detectors import parse_spec, safa, score
from avoid.detectors._common import as_profiles
from avoid.detectors.safa import onehot_period
from avoid.errors import SpecError
from tests.conftest import rayleigh_profiles


def reference_loop(x: np.ndarray, train: int, guard: int, D: int) -> np.ndarray:
    """One CUT at a time, as the reference script walks it: the window clipped at the borders,
    weights 1 - x / max(window), the block [start + train - s, start + train + guard] of the
    window zeroed (s = max(train - i, 0)), normalised to sum 1, then max_n (Phi_n - N_n)."""
    n_bins = x.size
    half = train + guard
    phi = np.zeros((n_bins, D))
    period = np.round((1 - x) * D).astype(int) + 1
    for i in range(n_bins):
        if period[i] < D:
            phi[i, period[i]] = 1.0
    out = np.zeros(n_bins)
    for i in range(n_bins):
        lo, hi = max(i - half, 0), min(i + half + 1, n_bins)
        w = 1.0 - x[lo:hi] / x[lo:hi].max()
        s = max(train - i, 0)
        w[train - s : train + guard + 1 - s] = 0.0
        if w.sum() <= 0:
            continue
        n_phi = (w / w.sum()) @ phi[lo:hi]
        out[i] = np.max(phi[i] - n_phi)
    return out


class TestQuantiser:
    def test_periods(self):
        # round((1 - x) D) + 1 with D = 4: x = 1 -> 1; 0.6 -> round(1.6) + 1 = 3; 0.1 -> 5;
        # x = 0.625 -> round(1.5) = 2 (half to even) + 1 = 3; x = 0.875 -> round(0.5) = 0 -> 1.
        x = np.array([1.0, 0.6, 0.1, 0.625, 0.875, 0.0])
        assert onehot_period(x, 4).tolist() == [1, 3, 5, 3, 1, 5]

    def test_zero_code_is_never_detected(self):
        # D = 9: period >= 9 for x < 1.5 / 9, so weak bins score exactly 0 whatever is around
        p = np.full((1, 40), 0.1)
        p[0, 20] = 1.0
        s = score(p, "safa:D=9,train=5,guard=2")
        assert s[0, 20] == 1.0
        assert np.all(s[0, np.arange(40) != 20] == 0.0)


class TestHandCases:
    P = np.array([[0.1, 0.6, 0.1, 1.0, 0.6, 0.6, 0.1]])  # D = 4: slots 3, zero, 1

    def test_no_guard(self):
        s = score(self.P, "safa:D=4,train=2,guard=0")[0]
        # CUT 3 (slot 1): window 1..5, max 1, CUT zeroed: weights .4 .9 | .4 .4, no slot 1.
        assert s[3] == pytest.approx(1.0)
        # CUT 4 (slot 3): window 2..6: .9 (zero), 0 (bin 3 is the max) | .4 (slot 3), .9.
        assert s[4] == pytest.approx(1 - 0.4 / 2.2)
        # CUT 1 (left border, i < train): window 0..3, zeroed block [1, 1]: .9, .9, 0.
        assert s[1] == pytest.approx(1.0)
        # CUT 5: window 3..6: 0 (slot 1), .4 (slot 3) | .9 -> 1 - .4 / 1.3
        assert s[5] == pytest.approx(1 - 0.4 / 1.3)
        assert s[2] == 0.0 and s[0] == 0.0 and s[6] == 0.0  # zero codes

    def test_guard_after_the_cut_keeps_its_weight(self):
        s = score(self.P, "safa:D=4,train=2,guard=1")[0]
        # CUT 4: window 1..6, zeroed [3, 4]: bin 5 (a guard cell after the CUT, slot 3) keeps
        # weight .4, bin 1 (slot 3) .4; Gamma = .4 + .9 + .4 + .9 = 2.6.
        assert s[4] == pytest.approx(1 - 0.8 / 2.6)
        # CUT 1 (i < train): window 0..4, zeroed [1, 2]: .9, 0, .4 (slot 3) -> 1 - .4 / 1.3
        assert s[1] == pytest.approx(1 - 0.4 / 1.3)
        # CUT 3: window 0..6, zeroed [2, 3]: no slot-1 cell left -> 1
        assert s[3] == pytest.approx(1.0)

    def test_uniform_weights(self):
        # CUT 4, guard 0: kept cells 2, 3, 5, 6, one of them (bin 5) in slot 3 -> 1 - 1/4
        s = score(self.P, "safa:D=4,train=2,guard=0,weights=uniform")[0]
        assert s[4] == pytest.approx(0.75)

    def test_flat_window_scores_zero(self):
        # every kept cell at the window maximum: no weight left (the reference divides by 0)
        s = score(np.ones((1, 12)), "safa:D=4,train=2,guard=1")
        assert np.all(s == 0.0)


@pytest.mark.parametrize(
    "train, guard, D", [(10, 5, 9), (10, 5, 7), (20, 10, 15), (2, 0, 2), (3, 7, 5), (1, 1, 256)]
)
def test_matches_the_reference_loop(rng, train, guard, D):
    x = as_profiles(rayleigh_profiles(rng, frames=6, bins=120) ** 2)
    x[:, ::13] = rng.random((6, 10))
    x[:, 5] = 1.0  # a tie at the maximum
    expect = np.stack([reference_loop(row, train, guard, D) for row in x])
    np.testing.assert_allclose(
        safa._score_paper_numpy(x, train, guard, D, "centroid"), expect, atol=1e-12
    )
    if safa.PAPER_KERNEL is not None:
        np.testing.assert_allclose(
            safa._score_paper_kernel(x, train, guard, D, "centroid"), expect, atol=1e-12
        )


@pytest.mark.skipif(
    safa.PAPER_KERNEL is None,
    reason="the optional C kernel was not built (no C compiler at install time)",
)
def test_kernel_equals_numpy_uniform(rng):
    x = as_profiles(rayleigh_profiles(rng, frames=30, bins=254))
    np.testing.assert_allclose(
        safa._score_paper_kernel(x, 10, 5, 9, "uniform"),
        safa._score_paper_numpy(x, 10, 5, 9, "uniform"),
        atol=1e-12,
    )


def test_spec():
    spec = parse_spec("safa")
    assert spec.params["quant"] == "paper" and spec.params["D"] == 9
    assert parse_spec("safa:quant=slots,norm=l2").params["norm"] == "l2"
    with pytest.raises(SpecError, match="norm=l2 needs quant=slots"):
        parse_spec("safa:norm=l2")
    with pytest.raises(SpecError, match="not one of paper, slots"):
        parse_spec("safa:quant=exact")
