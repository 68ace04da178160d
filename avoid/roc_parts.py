"""ROC scoring in parts: logs scored apart (in turn, or on the workers of a cluster) and
combined into exactly the curve `avoid.roc.roc_curve` draws from all their scores at once.

`roc_curve` needs every score of a detector at once: its thresholds are order statistics of
the pooled scores (`avoid.roc.choose_thresholds`). Everything it counts at a threshold ``t`` is
a number of values above ``t`` too. So each part (one log) gives multisets of values,
`roc_values`:

- *pooled*: its finite scores (the thresholds' quantiles and ends);
- *far*: the scores of its bins farther than ``tolerance`` from every label of their frame
  (the finite ones give the band of thresholds at the P_FA levels; the false alarms at ``t``
  are the far scores above ``t``);
- *hits*: the hit values of its labels, each with the number of labels L of its frame
  (`avoid.roc.hit_values`: a frame matches, at ``t``, as many labels as it has hit values
  above ``t``).

Then P_D(t) = (1 / frames with labels) * sum_L H_L(t) / L, with H_L(t) the hit values of L
above ``t``, and P_FA(t) = F(t) / (frames * bins), F(t) the far scores above ``t``, each the
correctly rounded float of its exact ratio (`avoid.roc.exact_points`, which `roc_curve` uses
too): the same numbers to the last bit. The far scores and the hit values are counted at the
thresholds by each part, once they are known (`counts_at`, the last pass): integers, which
add across parts.

The thresholds need the order statistics of pooled and far. Each is summarised by a
`Histogram` over buckets of the order-preserving 64-bit key of float64 (its first
`KEY_BITS` bits: sign, exponent and 12 bits of mantissa, a relative width of 2^-12), which
adds across parts (`PartCounts`, pass 1); its size is bounded by the range of the values, not
by their number. An order statistic walks down from its bucket: the buckets it needs are
refined (`refine`, a pass over the parts) 12 bits at a time, or straight to the exact values
(level 64, the key is the value) once they hold at most `LEAF` values, until every lookup
ends on exact values (`Sketch`, `resolve`). What the driver holds is bounded by the buckets a
sweep needs (a few hundred) times `LEAF`, whatever the number of parts. One pass per round:
one round for a few logs, one or two more for thousands of hour-long logs.

One step of `choose_thresholds` is not a matter of order statistics: when ties leave fewer
than ``n_points`` thresholds, it adds evenly spaced *distinct* values. Those need the distinct
scores of all parts (`distinct_values`; the fleet merges them as sorted runs on disk), which
for a detector whose scores tie a lot (``peaks``, ``safa``: most bins score 0) grow with the
data, 8 bytes each.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from avoid.detectors._common import F64_ARRAY, I64, I64_ARRAY, kernel_function
from avoid.errors import InputError
from avoid.roc import (
    PFA_BAND,
    PFA_LEVELS,
    _check_scores_labels,
    _near_mask,
    _survival_counts,
    exact_points,
    hit_values,
)

KEY_BITS = 24  # a bucket: sign, 11 exponent bits and 12 mantissa bits of the float64
_SIGN = np.uint64(1 << 63)


def order_keys(values) -> np.ndarray:
    """uint64 keys in the order of the float64 ``values`` (no NaN): -0.0 keyed as 0.0."""
    v = np.asarray(values, dtype=np.float64) + 0.0  # -0.0 + 0.0 is 0.0
    flip = (v.view(np.int64) >> 63).view(np.uint64) | _SIGN  # negatives: all bits flipped
    return v.view(np.uint64) ^ flip


def prefixes(values, level: int) -> np.ndarray:
    """uint64: the first ``level`` bits of each value's order key (64: the key itself)."""
    return order_keys(values) >> np.uint64(64 - level)


#: the bucket range and counts of the compiled kernels (``roc_bucket_range``,
#: ``roc_bucket_counts``), the same histogram as the numpy path; None when not built
_U64_ARRAY = np.ctypeslib.ndpointer(np.uint64, flags="C_CONTIGUOUS")
BUCKET_KERNELS = (
    kernel_function("roc_bucket_range", [F64_ARRAY, I64, I64, _U64_ARRAY]),
    kernel_function("roc_bucket_counts", [F64_ARRAY, I64, I64, ctypes.c_uint64, I64, I64_ARRAY]),
)
BUCKET_KERNELS = None if None in BUCKET_KERNELS else BUCKET_KERNELS

#: the bucket selection of the compiled kernels (``roc_in_buckets``), the same values as the
#: numpy path of `_in_buckets`; None when the optional extension was not built
IN_BUCKETS_KERNEL = kernel_function(
    "roc_in_buckets",
    [F64_ARRAY, I64, I64, ctypes.c_uint64, np.ctypeslib.ndpointer(np.uint8), I64, F64_ARRAY],
)
if IN_BUCKETS_KERNEL is not None:
    IN_BUCKETS_KERNEL.restype = ctypes.c_int64


@dataclass(frozen=True)
class Histogram:
    """Counts of finite values per bucket: ``keys`` uint64 ascending, unique; ``counts``
    int64."""

    keys: np.ndarray
    counts: np.ndarray

    @staticmethod
    def of_values(values, level: int = KEY_BITS) -> Histogram:
        """The histogram of finite ``values`` (any order) over their buckets at ``level``
        (`prefixes`): a `numpy.bincount` over the span of their buckets when it is small (it
        is for scores of a few decades), else by sorting the buckets."""
        v = np.ascontiguousarray(values, dtype=np.float64)
        if v.size == 0:
            return Histogram(np.zeros(0, np.uint64), np.zeros(0, np.int64))
        if BUCKET_KERNELS is not None:  # the range and the counts in a pass each
            find_range, count = BUCKET_KERNELS
            low_high = np.zeros(2, dtype=np.uint64)
            find_range(v, v.size, 64 - level, low_high)
            lo, span = int(low_high[0]), int(low_high[1] - low_high[0]) + 1
            if span < max(1 << 20, 4 * v.size):
                counts = np.zeros(span, dtype=np.int64)
                if count(v, v.size, 64 - level, lo, span, counts) == 0:
                    held = np.flatnonzero(counts)
                    return Histogram(held.astype(np.uint64) + np.uint64(lo), counts[held])
        b = prefixes(v, level)
        lo, hi = int(b.min()), int(b.max())
        if hi - lo < max(1 << 20, 4 * b.size):
            counts = np.bincount((b - np.uint64(lo)).astype(np.int64), minlength=hi - lo + 1)
            held = np.flatnonzero(counts)
            return Histogram(held.astype(np.uint64) + np.uint64(lo), counts[held].astype(np.int64))
        keys, counts = np.unique(b, return_counts=True)
        return Histogram(keys, counts.astype(np.int64))

    @staticmethod
    def merge(hists) -> Histogram:
        """The histograms added: into counts over the span of their keys when it is small,
        else by a stable sort of their keys (ascending runs, merged) and sums of equal keys."""
        hists = [h for h in hists if h.keys.size]
        if not hists:
            return Histogram(np.zeros(0, np.uint64), np.zeros(0, np.int64))
        if len(hists) == 1:
            return hists[0]
        lo = min(int(h.keys[0]) for h in hists)
        span = max(int(h.keys[-1]) for h in hists) - lo + 1
        if span <= max(1 << 22, 4 * sum(h.keys.size for h in hists)):
            sums = np.zeros(span, dtype=np.int64)
            for h in hists:  # each histogram's keys are unique: one add per key
                sums[(h.keys - np.uint64(lo)).astype(np.int64)] += h.counts
            held = np.flatnonzero(sums)
            return Histogram(held.astype(np.uint64) + np.uint64(lo), sums[held])
        keys = np.concatenate([h.keys for h in hists])
        counts = np.concatenate([h.counts for h in hists])
        order = np.argsort(keys, kind="stable")
        keys, counts = keys[order], counts[order]
        first = np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))
        return Histogram(keys[first], np.add.reduceat(counts, first))

    @property
    def total(self) -> int:
        return int(self.counts.sum())


@dataclass(frozen=True)
class RocValues:
    """One part's multisets (module docstring), in no order: ``pooled`` its finite scores,
    ``far`` the scores of its far bins (any float); ``hits`` the hit values of its labels
    (any float, -inf for a label never hit) and ``hit_labels`` the number of labels of each
    one's frame (int32); its frames, bins and frames with a label."""

    n_frames: int
    n_bins: int
    n_labelled: int
    pooled: np.ndarray
    far: np.ndarray
    hits: np.ndarray
    hit_labels: np.ndarray

    @property
    def nbytes(self) -> int:
        return self.pooled.nbytes + self.far.nbytes + self.hits.nbytes + self.hit_labels.nbytes


def _check(scores, labels, tolerance):
    s, labs = _check_scores_labels(scores, labels, tolerance, need_label=False)
    return s, labs, int(tolerance)


def roc_values(scores, labels, tolerance: int = 5) -> RocValues:
    """The multisets of one part's ``scores`` float [frames, bins] and ``labels`` (one array
    of bin indexes per frame), checked as `avoid.roc.roc_curve` checks them (a part may have
    no label: its frames count in P_FA only)."""
    s, labs, tol = _check(scores, labels, tolerance)
    near = _near_mask(labs, s.shape[1], tol)
    finite = np.isfinite(s)
    frames, values = hit_values(s, labs, tol)
    sizes = np.fromiter((lab.size for lab in labs), dtype=np.int64, count=len(labs))
    return RocValues(
        s.shape[0],
        s.shape[1],
        int(np.count_nonzero(sizes)),
        s.reshape(-1) if finite.all() else s[finite],
        s[~near],
        values,
        sizes[frames].astype(np.int32),
    )


def _finite(values: np.ndarray) -> np.ndarray:
    return values if np.isfinite(values).all() else values[np.isfinite(values)]


def _in_buckets(values: np.ndarray, level: int, buckets: np.ndarray) -> np.ndarray:
    """The ``values`` (finite) whose bucket at ``level`` is one of ``buckets`` (uint64): by
    a table over the span of the buckets when it is small (in one pass, `IN_BUCKETS_KERNEL`,
    where the extension is built), else a sorted lookup."""
    u = np.unique(np.asarray(buckets, dtype=np.uint64))
    if values.size == 0 or u.size == 0:
        return values[:0]
    lo, span = u[0], int(u[-1] - u[0]) + 1
    if span <= 1 << 22:
        table = np.zeros(span, dtype=np.uint8)
        table[(u - lo).astype(np.int64)] = 1
        if IN_BUCKETS_KERNEL is not None:
            v = np.ascontiguousarray(values, dtype=np.float64)
            out = np.empty_like(v)
            k = IN_BUCKETS_KERNEL(v, v.size, 64 - level, int(lo), table, span, out)
            return out[:k]
        at = prefixes(values, level) - lo  # wraps round below lo: past the span
        inside = at < np.uint64(span)
        inside[inside] = table[at[inside].astype(np.int64)] == 1
        return values[inside]
    b = prefixes(values, level)
    at = np.minimum(np.searchsorted(u, b), u.size - 1)
    return values[u[at] == b]


def counts_at(values: RocValues, thresholds) -> dict:
    """A part's counts at ``thresholds`` (ascending): ``"far"`` its false alarms, int64 [T],
    and for each L its matched labels summed over its frames with L labels, int64 [T]: its
    far scores and its hit values of L above each threshold."""
    t = np.asarray(thresholds, dtype=np.float64)
    out = {"far": _survival_counts(np.zeros(values.far.size, np.int64), values.far, t, 1)[0]}
    sizes = values.hit_labels
    if sizes.size:
        present = np.bincount(sizes) > 0  # the numbers of labels, as group indexes
        ls = np.flatnonzero(present)
        group = (np.cumsum(present) - 1)[sizes]
        for n, row in zip(ls.tolist(), _survival_counts(group, values.hits, t, ls.size)):
            out[n] = row.astype(np.int64)
    return out


def add_counts(a, b):
    """Two parts' `counts_at` added (None: nothing yet)."""
    if a is None:
        return b
    out = dict(a)
    for name, c in b.items():
        out[name] = out[name] + c if name in out else c
    return out


@dataclass(frozen=True)
class PartCounts:
    """Pass 1 of a part, or of several merged (`merge`): its sizes and the histograms of its
    finite pooled and far scores (the order statistics)."""

    n_frames: int
    n_bins: int
    n_labelled: int
    pooled: Histogram
    far: Histogram

    @staticmethod
    def of(values: RocValues) -> PartCounts:
        return PartCounts(
            values.n_frames,
            values.n_bins,
            values.n_labelled,
            Histogram.of_values(values.pooled),
            Histogram.of_values(_finite(values.far)),
        )

    @staticmethod
    def merge(parts) -> PartCounts:
        parts = list(parts)
        if not parts:
            raise InputError("no part to merge")
        sizes = {p.n_bins for p in parts}
        if len(sizes) > 1:
            raise InputError(
                f"parts of different sizes ({sorted(sizes)} bins) cannot be scored together"
            )
        return PartCounts(
            sum(p.n_frames for p in parts),
            parts[0].n_bins,
            sum(p.n_labelled for p in parts),
            Histogram.merge(p.pooled for p in parts),
            Histogram.merge(p.far for p in parts),
        )


#: Levels of the histograms: the bits of the order key a bucket keeps. Pass 1 is at
#: `LEVEL0`; a bucket is refined `STEP` bits at a time, or straight to 64 (exact values) once
#: it holds at most `LEAF` values (an hour of flight's order statistics in one round; the
#: driver holds at most the few hundred buckets a sweep asks for times `LEAF` values).
LEVEL0 = KEY_BITS
STEP = 12
LEAF = 16384

_EMPTY = Histogram(np.zeros(0, np.uint64), np.zeros(0, np.int64))


def key_values(keys) -> np.ndarray:
    """float64: the values of full (64-bit) order keys, the inverse of `order_keys`."""
    k = np.asarray(keys, dtype=np.uint64)
    return np.where(k & _SIGN, k ^ _SIGN, ~k).view(np.float64)


def _multisets(values: RocValues) -> dict:
    return {"pooled": values.pooled, "far": _finite(values.far)}


def refine(values: RocValues, requests) -> dict:
    """Pass 2 and on, of a part: for each request ``(level, child_level, parents)`` (bucket
    keys at ``level``, uint64), the histogram at ``child_level`` of its values in those
    buckets, for each multiset: ``{multiset: {(level, child_level): Histogram}}``."""
    out: dict = {}
    for name, v in _multisets(values).items():
        got = {}
        for level, child_level, parents in requests:
            inside = _in_buckets(v, level, np.asarray(parents, dtype=np.uint64))
            got[(level, child_level)] = Histogram.of_values(inside, child_level)
        out[name] = got
    return out


def merge_refined(results) -> dict:
    """`refine` results of several parts (or running totals) added up."""
    merged: dict = {}
    for result in results:
        for name, layers in result.items():
            mine = merged.setdefault(name, {})
            for key, hist in layers.items():
                mine[key] = hist if key not in mine else Histogram.merge([mine[key], hist])
    return merged


def child_level_of(level: int, count: int) -> int:
    """The level a bucket holding ``count`` values at ``level`` is refined to."""
    return 64 if count <= LEAF or level + STEP >= 64 else level + STEP


class Sketch:
    """One multiset of all the parts: its pass-1 histogram and the finer histograms of the
    buckets refined so far (`add`). `at_rank` walks them down to the exact value (level 64);
    where a bucket on the way is not refined yet it returns None and notes it in
    ``missing`` ((level, bucket) -> its count), for the next round of `resolve`."""

    def __init__(self, root: Histogram):
        self.root = root
        self.root_cum = np.cumsum(root.counts)  # the root's lookups, once
        self.layers: dict = {}  # (level, child_level) -> Histogram
        self.child_level: dict = {}  # (level, bucket) -> child_level
        self.missing: dict = {}

    def add(self, level: int, child_level: int, hist: Histogram, parents) -> None:
        key = (level, child_level)
        old = self.layers.get(key)
        self.layers[key] = hist if old is None else Histogram.merge([old, hist])
        for p in np.asarray(parents, dtype=np.uint64).tolist():
            self.child_level[(level, p)] = child_level

    def _down(self, level: int, hist: Histogram, i: int):
        """The finer histogram of bucket ``i`` of ``hist`` (at ``level``), or None."""
        b = int(hist.keys[i])
        child_level = self.child_level.get((level, b))
        if child_level is None:
            self.missing[(level, b)] = int(hist.counts[i])
            return None, None
        h = self.layers[(level, child_level)]
        shift = np.uint64(child_level - level)
        edges = np.array([b, b + 1], dtype=np.uint64) << shift
        lo, hi = np.searchsorted(h.keys, edges, side="left")
        return child_level, Histogram(h.keys[lo:hi], h.counts[lo:hi])

    def at_rank(self, rank: int):
        """The value of ascending rank ``rank`` (0-based), or None (not refined yet)."""
        level, hist, r = LEVEL0, self.root, int(rank)
        cum = self.root_cum
        while True:
            i = int(np.searchsorted(cum, r, side="right"))
            r -= int(cum[i - 1]) if i else 0
            if level == 64:
                return float(key_values(hist.keys[i : i + 1])[0])
            level, hist = self._down(level, hist, i)
            if hist is None:
                return None
            cum = np.cumsum(hist.counts)


def sketches(counts: PartCounts) -> dict:
    """The `Sketch` of every multiset of merged pass-1 counts."""
    return {"pooled": Sketch(counts.pooled), "far": Sketch(counts.far)}


def attempt(sketch: dict, want):
    """One try of ``want()`` (lookups on ``sketch``, a spec's `sketches`): (True, its result)
    when no lookup found a bucket missing, else (False, the requests that refine them, for
    the parts' `refine`)."""
    for sk in sketch.values():
        sk.missing = {}
    result = want()
    needed: dict = {}
    for sk in sketch.values():
        for key, count in sk.missing.items():
            needed[key] = max(count, needed.get(key, 0))
    if not needed:
        return True, result
    groups: dict = {}
    for (level, bucket), count in needed.items():
        groups.setdefault((level, child_level_of(level, count)), []).append(bucket)
    return False, [(lv, cl, np.array(sorted(b), dtype=np.uint64)) for (lv, cl), b in groups.items()]


def add_refined(sketch: dict, requests, got: dict) -> None:
    """Put the merged `refine` results ``got`` of ``requests`` into ``sketch``."""
    for name, sk in sketch.items():
        for lv, cl, parents in requests:
            sk.add(lv, cl, got.get(name, {}).get((lv, cl), _EMPTY), parents)


def resolve(sketches: dict, fetch, want) -> dict:
    """``want(key)`` for every key of ``sketches`` (each a spec's `sketches`), once every
    bucket its lookups reach is refined: each round refines, through ``fetch({key:
    requests})`` (the parts' `refine`, merged, ``{key: got}``: one pass over the parts for
    all the keys), every bucket the round's lookups found missing. Returns ``{key: result}``."""
    results: dict = {}
    while len(results) < len(sketches):
        requests = {}
        for key, sketch in sketches.items():
            if key not in results:
                done, got = attempt(sketch, lambda k=key: want(k))
                if done:
                    results[key] = got
                else:
                    requests[key] = got
        if requests:
            fetched = fetch(requests)
            for key, reqs in requests.items():
                add_refined(sketches[key], reqs, fetched.get(key, {}))
    return results


def _quantile_ranks(n: int, q: np.ndarray):
    """numpy's default ("linear") quantile of ``n`` sorted values at ``q``, as ranks: the
    lower and upper ranks and the weight, computed as `numpy.quantile` computes them."""
    virtual = (n - 1) * q  # numpy's virtual index of the "linear" method
    lower = np.floor(virtual).astype(np.int64)
    upper = lower + 1
    gamma = virtual - lower
    above, below = virtual >= n - 1, virtual < 0
    lower[above], upper[above] = n - 1, n - 1
    lower[below], upper[below] = 0, 0
    return lower, np.minimum(upper, n - 1), gamma


def _lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """numpy.quantile's interpolation, operation for operation."""
    diff = b - a
    out = a + diff * t
    np.subtract(b, diff * (1 - t), out=out, where=t >= 0.5)
    return out


def sweep_thresholds(counts: PartCounts, sketch: dict, n_points: int = 100):
    """`choose_thresholds`' band, quantiles and ends, or None while a bucket is missing (the
    filler of distinct values is `filler`)."""
    n = counts.n_frames * counts.n_bins
    pooled, far = sketch["pooled"], sketch["far"]
    n_pooled, n_far = counts.pooled.total, counts.far.total
    if n_pooled == 0:
        raise InputError("scores hold no finite value: no threshold to sweep")
    n_band = max(int(round(0.6 * n_points)), 50)
    targets = np.concatenate(
        [np.geomspace(PFA_BAND[0], PFA_BAND[1], n_band - len(PFA_LEVELS)), PFA_LEVELS]
    )
    n_fa = np.floor(targets * n + 1e-9).astype(np.int64)
    band = [far.at_rank(n_far - 1 - k) for k in n_fa[n_fa < n_far].tolist()]
    q = np.linspace(0.0, 1.0, max(n_points - n_band, 2))
    lower, upper, gamma = _quantile_ranks(n_pooled, q)
    lo_v = [pooled.at_rank(r) for r in lower.tolist()]
    hi_v = [pooled.at_rank(r) for r in upper.tolist()]
    ends = [pooled.at_rank(0), pooled.at_rank(n_pooled - 1)]
    if any(v is None for v in (*band, *lo_v, *hi_v, *ends)):
        return None
    spread = _lerp(np.array(lo_v), np.array(hi_v), gamma)
    ends = [np.nextafter(ends[0], -np.inf), ends[1]]
    return np.unique(np.concatenate([np.array(band, dtype=np.float64), spread, ends]))


def distinct_values(values: RocValues) -> np.ndarray:
    """A part's distinct finite scores, ascending (for `filler`)."""
    return np.unique(values.pooled)


def filler_ranks(n_distinct: int, n_points: int = 100) -> np.ndarray:
    """The ranks of the distinct values `choose_thresholds`' filler takes: evenly spaced."""
    return np.linspace(0, n_distinct - 1, min(n_points, n_distinct)).round().astype(np.int64)


def add_filler(t: np.ndarray, n_distinct: int, picked: np.ndarray) -> np.ndarray:
    """`choose_thresholds`' last step, given the number of distinct values (with its ends)
    and those at `filler_ranks`: added when there are more distinct values than thresholds."""
    return np.unique(np.concatenate([t, picked])) if n_distinct > t.size else t


def filler(t: np.ndarray, distinct: np.ndarray, n_points: int = 100) -> np.ndarray:
    """`choose_thresholds`' filler from the parts' distinct scores merged in memory
    (``distinct``): the distinct values with the sweep's ends, at `filler_ranks`, added while
    ties leave fewer than ``n_points`` thresholds."""
    if t.size >= n_points:
        return t
    ends = [np.nextafter(distinct[0], -np.inf), distinct[-1]]  # choose_thresholds' ends
    distinct = np.unique(np.concatenate([distinct, ends]))
    return add_filler(t, distinct.size, distinct[filler_ranks(distinct.size, n_points)])


def curve_points(counts: PartCounts, thresholds, counted) -> list[tuple]:
    """The ROC points (threshold, P_D, P_FA) at ``thresholds`` from the merged pass 1 and
    the parts' `counts_at` added up (``counted``): `avoid.roc.exact_points`, as `roc_curve`
    gives them."""
    if counts.n_labelled == 0:
        raise InputError("no frame has a label: P_D is undefined")
    hits = {n: c for n, c in counted.items() if n != "far"}
    return exact_points(
        thresholds, counted["far"], hits, counts.n_labelled, counts.n_frames, counts.n_bins
    )
