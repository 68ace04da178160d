"""ROC in parts (avoid.roc_parts): scores split into parts at random, each reduced to its
histograms (refined where the order statistics need them) and its counts at the thresholds,
give exactly `roc_curve`'s points (thresholds, P_D and P_FA to the last bit), for continuous scores,
heavy ties (the filler of distinct values), negative zeros, infinities and groups of
overlapping labels."""

import numpy as np
import pytest

from avoid import roc_parts as rp
from avoid.errors import InputError
from avoid.roc import roc_curve


def parted_curve(scores, labels, cuts, tol=5, n_points=100, thresholds=None, rounds=None):
    """`roc_curve` by parts, the passes a fleet runs: the counts of every part, then rounds
    of refinement of the buckets the order statistics and the thresholds need, and the
    parts' distinct values when the filler is needed."""
    parts, lo = [], 0
    for hi in [*cuts, len(scores)]:
        parts.append(rp.roc_values(scores[lo:hi], labels[lo:hi], tol))
        lo = hi
    counts = rp.PartCounts.merge(rp.PartCounts.of(v) for v in parts)
    sketch = rp.sketches(counts)

    def fetch(requests):
        (reqs,) = requests.values()
        if rounds is not None:
            rounds.append(reqs)
        return {0: rp.merge_refined(rp.refine(v, reqs) for v in parts)}

    if thresholds is None:
        (t,) = rp.resolve(
            {0: sketch}, fetch, lambda _: rp.sweep_thresholds(counts, sketch, n_points)
        ).values()
        if t.size < n_points:
            distinct = np.unique(np.concatenate([rp.distinct_values(v) for v in parts]))
            t = rp.filler(t, distinct, n_points)
    else:
        t = np.unique(np.asarray(thresholds, dtype=float))
    counted = None
    for v in parts:
        counted = rp.add_counts(counted, rp.counts_at(v, t))
    return rp.curve_points(counts, t, counted)


def _scores(rng, kind, shape):
    if kind == "continuous":
        return rng.exponential(1.0, shape)
    if kind == "ties at zero":  # most bins score 0, as peaks and safa
        return np.where(rng.random(shape) < 0.8, 0.0, rng.exponential(1.0, shape))
    if kind == "rounded":  # few distinct values, negatives and -0.0
        return np.round(rng.normal(0.0, 1.0, shape), 1)
    s = rng.exponential(1.0, shape)  # "infinite"
    s[rng.random(shape) < 0.02] = np.inf
    s[rng.random(shape) < 0.02] = -np.inf
    return s


@pytest.mark.parametrize("kind", ["continuous", "ties at zero", "rounded", "infinite"])
def test_parts_give_roc_curves_numbers(kind):
    rng = np.random.default_rng(len(kind))
    for _ in range(15):
        n_frames, n_bins = int(rng.integers(5, 60)), int(rng.integers(20, 80))
        s = _scores(rng, kind, (n_frames, n_bins))
        labels = [
            np.sort(rng.choice(n_bins, int(rng.integers(0, 5)), replace=False))
            for _ in range(n_frames)
        ]
        labels[0] = np.array([3, 5, 9])  # a group of overlapping labels
        cuts = np.sort(rng.choice(np.arange(1, n_frames), int(rng.integers(0, 6)), replace=False))
        ref, got = roc_curve(s, labels, 5), parted_curve(s, labels, cuts)
        assert got == ref  # the very thresholds, P_D and P_FA, to the last bit
        at = [float(rng.choice(s[np.isfinite(s)]))]  # an operating point
        (r,), (g,) = (
            roc_curve(s, labels, 5, thresholds=at),
            parted_curve(s, labels, cuts, thresholds=at),
        )
        assert g == r


def test_the_filler_is_needed_for_tied_scores_and_not_for_continuous_ones():
    rng = np.random.default_rng(1)
    for kind, needed in (("ties at zero", True), ("continuous", False)):
        s = _scores(rng, kind, (300, 64))
        v = rp.roc_values(s, [np.array([10, 40])] * 300)
        counts = rp.PartCounts.of(v)
        sketch = rp.sketches(counts)
        (t,) = rp.resolve(
            {0: sketch},
            lambda r, v=v: {0: rp.merge_refined([rp.refine(v, r[0])])},
            lambda _, c=counts, sk=sketch: rp.sweep_thresholds(c, sk),
        ).values()
        assert (t.size < 100) == needed


def test_dense_buckets_are_refined_in_steps_down_to_the_values(monkeypatch):
    # Given buckets that may hold at most 2 values before they go to the values (so that a
    # bucket of a dense region is refined 12 bits at a time), the same curve in a few rounds
    monkeypatch.setattr(rp, "LEAF", 2)
    rng = np.random.default_rng(7)
    s = 1.0 + rng.random((200, 64)) * 1e-3  # 12,800 scores in 2 buckets of level 24
    labels = [np.array([5, 30])] * 200
    rounds = []
    got = parted_curve(s, labels, [50, 120], rounds=rounds)
    ref = roc_curve(s, labels, 5)
    assert got == ref
    levels = {cl for r in rounds for _, cl, _ in r}
    assert 36 in levels and 64 in levels  # refined in steps, then to the values
    assert len(rounds) <= 4  # 24 -> 36 -> 48 -> 60 -> 64


def test_order_keys_sort_as_the_floats_and_zero_has_one_key():
    rng = np.random.default_rng(2)
    v = np.concatenate([rng.normal(0, 1e3, 500), [-np.inf, np.inf, 0.0, -0.0, 5e-324, -5e-324]])
    k = rp.order_keys(v)
    order = np.argsort(v, kind="stable")
    assert np.all(np.diff(k[order].astype(object)) >= 0)
    assert rp.order_keys([0.0])[0] == rp.order_keys([-0.0])[0]
    # a bucket spans a relative width of 2^-12 at most
    b = rp.prefixes([1.0, 1.0 + 2.0**-12, 1.0 + 2.0**-13], rp.LEVEL0)
    assert b[0] != b[1] and b[0] == b[2]


def test_histograms_add_across_parts_and_the_keys_give_back_the_values():
    rng = np.random.default_rng(3)
    a, b = rng.exponential(1, 1000), rng.exponential(3, 700)
    merged = rp.Histogram.merge([rp.Histogram.of_values(a), rp.Histogram.of_values(b)])
    whole = rp.Histogram.of_values(np.concatenate([a, b]))
    assert merged.total == 1700
    assert np.array_equal(merged.keys, whole.keys) and np.array_equal(merged.counts, whole.counts)
    v = np.concatenate([a, -b, [0.0, np.inf, -np.inf]])
    assert np.array_equal(rp.key_values(rp.order_keys(v)), v)


def test_quantile_ranks_reproduce_numpy_quantile_bit_for_bit():
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 10, 999, 4096):
        x = np.sort(rng.standard_cauchy(n))
        q = np.linspace(0.0, 1.0, 40)
        lower, upper, gamma = rp._quantile_ranks(n, q)
        assert np.array_equal(rp._lerp(x[lower], x[upper], gamma), np.quantile(x, q))


def test_a_part_without_labels_counts_in_pfa_only_and_no_label_at_all_is_refused():
    s = np.random.default_rng(5).exponential(1, (20, 32))
    labelled = rp.roc_values(s[:10], [np.array([4])] * 10)
    bare = rp.roc_values(s[10:], [np.array([], int)] * 10)
    assert bare.n_labelled == 0 and bare.far.size == 320
    counts = rp.PartCounts.merge([rp.PartCounts.of(labelled), rp.PartCounts.of(bare)])
    assert counts.n_frames == 20 and counts.n_labelled == 10
    with pytest.raises(InputError, match="no frame has a label"):
        only = rp.PartCounts.of(bare)
        rp.curve_points(only, [1.0], rp.counts_at(bare, [1.0]))


@pytest.mark.parametrize(
    "scores, match",
    [(np.zeros((0, 4)), "non-empty 2-D"), (np.full((2, 4), np.nan), "NaN"), (np.zeros(4), "2-D")],
)
def test_bad_scores_are_an_input_error(scores, match):
    with pytest.raises(InputError, match=match):
        rp.roc_values(scores, [np.array([], int)] * len(np.atleast_2d(scores)))


def test_parts_of_different_sizes_are_refused():
    a = rp.PartCounts.of(rp.roc_values(np.ones((2, 8)), [np.array([1])] * 2))
    b = rp.PartCounts.of(rp.roc_values(np.ones((2, 9)), [np.array([1])] * 2))
    with pytest.raises(InputError, match="different sizes"):
        rp.PartCounts.merge([a, b])


@pytest.mark.parametrize("kind", ["continuous", "rounded", "signed zeros and huge"])
def test_bucket_selection_kernel_and_numpy_path_take_the_values_of_the_buckets(monkeypatch, kind):
    """`_in_buckets` (the compiled kernel and the numpy path) takes exactly the values whose
    bucket is one of those asked for, in their order, at every level."""
    assert rp.IN_BUCKETS_KERNEL is not None  # built by make's install
    rng = np.random.default_rng(len(kind))
    v = (
        rng.exponential(1.0, 20000)
        if kind == "continuous"
        else np.round(rng.normal(0, 1, 20000), 1)
    )
    if kind == "signed zeros and huge":
        v[:4] = [0.0, -0.0, 1e300, -1e300]
    for level in (24, 36, 48, 64):
        buckets = rp.prefixes(rng.choice(v, 50), level)
        want = v[np.isin(rp.prefixes(v, level), buckets)]
        assert np.array_equal(rp._in_buckets(v, level, buckets), want)
        with monkeypatch.context() as m:
            m.setattr(rp, "IN_BUCKETS_KERNEL", None)
            assert np.array_equal(rp._in_buckets(v, level, buckets), want)


@pytest.mark.parametrize("kind", ["continuous", "rounded", "signed zeros and huge"])
def test_histogram_kernels_and_numpy_path_give_one_histogram(monkeypatch, kind):
    assert rp.BUCKET_KERNELS is not None  # built by make's install
    rng = np.random.default_rng(len(kind) + 1)
    v = (
        rng.exponential(1.0, 20000)
        if kind == "continuous"
        else np.round(rng.normal(0, 1, 20000), 1)
    )
    if kind == "signed zeros and huge":
        v[:4] = [0.0, -0.0, 1e300, -1e300]  # a span past the table: the sorted path
    for level in (24, 36, 64):
        got = rp.Histogram.of_values(v, level)
        keys, counts = np.unique(rp.prefixes(v, level), return_counts=True)
        assert np.array_equal(got.keys, keys) and np.array_equal(got.counts, counts)
        with monkeypatch.context() as m:
            m.setattr(rp, "BUCKET_KERNELS", None)
            plain = rp.Histogram.of_values(v, level)
        assert np.array_equal(plain.keys, keys) and np.array_equal(plain.counts, counts)


@pytest.mark.parametrize("span", [1000, 1 << 40])
def test_histograms_merge_to_the_histogram_of_all_their_values(span):
    """By the bincount over a small span of keys, or the sort over a wide one."""
    rng = np.random.default_rng(span % 97)
    parts = [np.unique(rng.integers(0, span, int(rng.integers(0, 300)))) for _ in range(7)]
    hists = [rp.Histogram(p.astype(np.uint64), rng.integers(1, 5, p.size)) for p in parts]
    merged = rp.Histogram.merge(hists)
    keys = np.concatenate([h.keys for h in hists])
    counts = np.concatenate([h.counts for h in hists])
    want = np.unique(keys)
    assert np.array_equal(merged.keys, want)
    assert np.array_equal(merged.counts, [counts[keys == k].sum() for k in want])
    assert merged.counts.dtype == np.int64 and merged.keys.dtype == np.uint64
