"""ROC scoring of range-profile detectors against labelled bins (section V-B of Safa et al. 2021).

A detection within ``tolerance`` bins (``|d - l| <= tolerance``, default 5) of a label can match
it; matching is one-to-one and of maximum cardinality (Hungarian,
`scipy.optimize.linear_sum_assignment`). A detection farther than ``tolerance`` from *every*
label is a false alarm; an unmatched detection near a label is neither a hit nor a false alarm.

- P_D = mean over the frames that have labels of (matched labels / labels). Frames without
  labels are skipped in the P_D mean (their ratio is undefined) and counted in P_FA, where every
  detection they hold is a false alarm.
- P_FA = mean over all frames of (false alarms / bins).

`roc_curve` sweeps the threshold over the scores of one detector; `evaluate` scores several
detector specs and returns the JSON document of ``avoid roc``. Arrays in, numbers out: no
file, no plot; `replay.roc` loads the logs and datasets, prints, plots (``avoid roc``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from avoid import detectors
from avoid.detectors._common import F64_ARRAY, I64, I64_ARRAY, kernel_function
from avoid.errors import InputError
from avoid.obstacles import cluster_peak_mask

__all__ = [
    "FALSE_PER_FRAME_LEVELS",
    "PFA_LEVELS",
    "check_labels",
    "choose_thresholds",
    "evaluate",
    "hit_values",
    "match_frame",
    "obstacle_roc_curve",
    "pd_at_false_per_frame",
    "pd_at_pfa",
    "roc_curve",
    "sweep_counts",
]

PFA_LEVELS = (0.0025, 0.005, 0.01)
PROGRESS_FRAMES = 512  # frames per progress report (a threshold sweep does 1000-2000 frames/s)
PFA_BAND = (1e-3, 2e-2)  # the P_FA range the sweep resolves finely
FALSE_PER_FRAME_LEVELS = (0.1, 0.5, 1.0)


def _as_bins(values, name: str) -> np.ndarray:
    a = np.asarray(values)
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D array of bin indexes, got shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if (
            not np.issubdtype(a.dtype, np.floating)
            or not np.all(np.isfinite(a))
            or np.any(a != np.round(a))
        ):
            raise InputError(f"{name} must hold integer bin indexes, got {a[:5]!r}")
    return a.astype(np.int64)


def match_frame(detected_bins, label_bins, tolerance: int = 5) -> tuple[int, int]:
    """Match the detections of one frame to its labels, as in section V-B of Safa et al. 2021.

    Parameters
    ----------
    detected_bins : array_like of int, shape (n_detections,)
        Bin indexes detected in the frame.
    label_bins : array_like of int, shape (n_labels,)
        Labelled bin indexes of the frame.
    tolerance : int, optional
        A detection ``d`` can match a label ``l`` when ``|d - l| <= tolerance`` (default 5).

    Returns
    -------
    n_matched_labels : int
        Size of a maximum one-to-one matching (Hungarian, `linear_sum_assignment` on a cost
        matrix whose forbidden pairs cost more than any full set of allowed pairs).
    n_false_alarms : int
        Detections farther than ``tolerance`` from every label. An unmatched detection that
        lies near a label is neither a hit nor a false alarm.

    Examples
    --------
    >>> match_frame([10, 12, 40], [11], tolerance=5)
    (1, 1)
    """
    d = _as_bins(detected_bins, "detected_bins")
    lab = _as_bins(label_bins, "label_bins")
    if d.size == 0:
        return 0, 0
    if lab.size == 0:
        return 0, int(d.size)
    dist = np.abs(lab[:, None] - d[None, :])
    allowed = dist <= tolerance
    n_fa = int(np.count_nonzero(~allowed.any(axis=0)))
    if not allowed.any():
        return 0, n_fa
    forbidden_cost = float(tolerance) * min(lab.size, d.size) + 1.0
    cost = np.where(allowed, dist.astype(np.float64), forbidden_cost)
    rows, cols = linear_sum_assignment(cost)
    return int(np.count_nonzero(allowed[rows, cols])), n_fa


def _cluster_matched(label_bins, det_bins, tolerance: int) -> int:
    """Maximum one-to-one matching of sorted labels and sorted detections (the size of the
    Hungarian `match_frame` result), by a greedy pass.

    Every label's window ``[l - tol, l + tol]`` has the same width, so ordering the windows by
    their left ends orders them by their right ends too, and giving each window in turn the
    leftmost free detection inside it is optimal (the exchange argument for matching points to
    intervals sorted by right end). A detection skipped for being left of a window is left of
    every later window as well, so one pointer suffices: O(labels + detections).
    """
    matched, j = 0, 0
    dets = det_bins.tolist() if isinstance(det_bins, np.ndarray) else list(det_bins)
    n_det = len(dets)
    for lab in label_bins.tolist() if isinstance(label_bins, np.ndarray) else label_bins:
        while j < n_det and dets[j] < lab - tolerance:
            j += 1
        if j < n_det and dets[j] <= lab + tolerance:
            matched += 1
            j += 1
    return matched


def _check_scores_labels(
    scores, labels, tolerance, need_label: bool = True
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Scores float64 [frames, bins] without NaN, a tolerance of whole bins and checked labels
    (`check_labels`); ``need_label``: at least one label (a part of a fleet may have none)."""
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or s.size == 0:
        raise InputError(f"scores must be a non-empty 2-D array [frames, bins], got {s.shape}")
    if np.isnan(s).any():
        f, b = np.argwhere(np.isnan(s))[0]
        raise InputError(f"scores contain NaN (first at frame {f}, bin {b})")
    n_frames, n_bins = s.shape
    if isinstance(tolerance, bool) or int(tolerance) != tolerance or tolerance < 0:
        raise InputError(f"tolerance must be a non-negative integer of bins, got {tolerance!r}")
    labs = check_labels(labels, n_frames, n_bins)
    if need_label and not any(lab.size for lab in labs):
        raise InputError("no frame has a label: P_D is undefined")
    return s, labs


class CheckedLabels(list):
    """Labels `check_labels` passed: one sorted int64 array per frame, each a view of
    ``flat`` (``flat[offsets[i]:offsets[i + 1]]`` for frame i), for ``n_bins`` bins; checked
    again, they are returned as they are, and the counts read ``flat`` without joining the
    frames' arrays again."""

    def __init__(self, flat: np.ndarray, offsets: np.ndarray, n_bins: int):
        super().__init__(flat[a:b] for a, b in zip(offsets[:-1].tolist(), offsets[1:].tolist()))
        self.flat, self.offsets, self.n_bins = flat, offsets, int(n_bins)

    def sizes(self) -> np.ndarray:
        return np.diff(self.offsets)


def _flat_labels(labels) -> tuple[np.ndarray, np.ndarray]:
    """The labels of every frame joined, int64, and each one's frame index."""
    if isinstance(labels, CheckedLabels):
        return labels.flat, np.repeat(np.arange(len(labels), dtype=np.int64), labels.sizes())
    sizes = np.fromiter((np.size(x) for x in labels), dtype=np.int64, count=len(labels))
    if not sizes.sum():
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    flat = np.concatenate([np.asarray(x, dtype=np.int64).reshape(-1) for x in labels])
    return flat, np.repeat(np.arange(len(labels), dtype=np.int64), sizes)


def check_labels(labels, n_frames: int, n_bins: int) -> list[np.ndarray]:
    """Check one 1-D array of integer bin indexes per frame, each in ``[0, n_bins)``.

    Returns the labels as sorted int64 arrays (a `CheckedLabels`); raises `InputError`
    naming the first bad frame.
    """
    if isinstance(labels, CheckedLabels) and labels.n_bins == n_bins and len(labels) == n_frames:
        return labels
    try:
        n_labels = len(labels)
    except TypeError:
        raise InputError(
            "labels must be a sequence with one array of bin indexes per frame"
        ) from None
    if n_labels != n_frames:
        raise InputError(f"labels hold {n_labels} frames but the profiles hold {n_frames}")
    fast = _check_label_arrays(labels, n_bins)
    if fast is not None:
        return fast
    out = []
    for i, lab in enumerate(labels):
        try:
            a = _as_bins(lab, f"labels of frame {i}")
        except (TypeError, ValueError) as exc:
            raise InputError(f"labels of frame {i}: {exc}") from None
        if a.size and (a.min() < 0 or a.max() >= n_bins):
            bad = a[(a < 0) | (a >= n_bins)][0]
            raise InputError(f"labels of frame {i}: bin {bad} is outside 0..{n_bins - 1}")
        out.append(np.sort(a))
    sizes = np.fromiter((a.size for a in out), dtype=np.int64, count=len(out))
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    flat = np.concatenate(out) if out else np.zeros(0, dtype=np.int64)
    return CheckedLabels(flat, offsets, n_bins)


def _check_label_arrays(labels, n_bins: int) -> list[np.ndarray] | None:
    """`check_labels` of labels that are all 1-D integer numpy arrays in range, for all
    frames at once (sorted int64 views of one array); None for anything else, which the
    per-frame checks then judge and name."""
    if not all(type(x) is np.ndarray and x.ndim == 1 and x.dtype.kind in "iu" for x in labels):
        return None
    sizes = np.fromiter((x.size for x in labels), dtype=np.int64, count=len(labels))
    flat = np.concatenate(labels) if sizes.sum() else np.zeros(0, dtype=np.int64)
    return checked_flat_labels(flat, sizes, n_bins)


def checked_flat_labels(flat, sizes, n_bins: int) -> CheckedLabels | None:
    """`check_labels` of the labels of frames given joined: ``flat`` integer bin indexes,
    frame i holding ``sizes[i]`` of them; None when one is out of range (the per-frame
    checks of `check_labels` then name it)."""
    sizes = np.asarray(sizes, dtype=np.int64)
    bounds = np.zeros(sizes.size + 1, dtype=np.int64)
    np.cumsum(sizes, out=bounds[1:])
    if not bounds[-1]:
        return CheckedLabels(np.zeros(0, dtype=np.int64), bounds, n_bins)
    flat = np.asarray(flat).astype(np.int64, copy=False)
    if flat.min() < 0 or flat.max() >= n_bins:
        return None
    frame_of = np.repeat(np.arange(sizes.size), sizes)
    down = np.diff(flat) < 0
    if (down & (frame_of[1:] == frame_of[:-1])).any():  # some frame is not sorted
        flat = flat[np.lexsort((flat, frame_of))]
    return CheckedLabels(flat, bounds, n_bins)


def _near_mask(labels: list[np.ndarray], n_bins: int, tolerance: int) -> np.ndarray:
    """Boolean [frames, bins]: the bin lies within ``tolerance`` of some label of its frame."""
    near = np.zeros((len(labels), n_bins), dtype=bool)
    lab, frames = _flat_labels(labels)
    if not lab.size:
        return near
    width = n_bins + 1
    step = PROGRESS_FRAMES  # blocks of frames: the counts of one block at a time
    for first in range(0, len(labels), step):
        a, b = np.searchsorted(frames, [first, first + step])
        rows = min(step, len(labels) - first)
        base = (frames[a:b] - first) * width
        # +1 where a label's window opens, -1 past its end; open where the running sum is > 0
        opens = np.bincount(base + np.clip(lab[a:b] - tolerance, 0, n_bins), minlength=rows * width)
        opens -= np.bincount(
            base + np.clip(lab[a:b] + tolerance + 1, 0, n_bins), minlength=rows * width
        )
        near[first : first + rows] = np.cumsum(opens.reshape(rows, width), axis=1)[:, :n_bins] > 0
    return near


def _clusters(lab: np.ndarray, tolerance: int) -> list[np.ndarray]:
    """Split sorted labels into groups whose windows overlap (gap <= 2 * tolerance)."""
    if lab.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(lab) > 2 * tolerance) + 1
    return np.split(lab, cuts)


def choose_thresholds(scores, far_mask, n_points: int = 100) -> np.ndarray:
    """Thresholds of the sweep, ascending and deduplicated, taken from the score distribution.

    Three sets are pooled: (1) order statistics of the scores of the bins that can be false
    alarms (``far_mask``), picked so that P_FA = (far scores > t) / scores.size takes values
    log-spaced over 1e-3..2e-2 plus exactly the levels 0.0025, 0.005, 0.01 (max(50, 60% of
    ``n_points``) targets, fewer where ties or too few far bins leave P_FA unreachable);
    (2) quantiles of all pooled scores evenly over 0..1 (the rest of ``n_points``), so the curve
    reaches P_D = 1 and P_FA = 0; (3) a threshold just below the lowest score (everything
    detected) and the highest score (nothing detected). When ties leave fewer than ``n_points``
    distinct thresholds, evenly spaced distinct score values are added until there are
    ``n_points`` or no more distinct values.
    """
    s = np.asarray(scores, dtype=np.float64)
    pooled = np.sort(s[np.isfinite(s)].ravel())
    if pooled.size == 0:
        raise InputError("scores hold no finite value: no threshold to sweep")
    far = np.sort(s[far_mask & np.isfinite(s)])[::-1]
    n_band = max(int(round(0.6 * n_points)), 50)
    targets = np.concatenate(
        [np.geomspace(PFA_BAND[0], PFA_BAND[1], n_band - len(PFA_LEVELS)), PFA_LEVELS]
    )
    n_fa = np.floor(targets * s.size + 1e-9).astype(np.int64)
    band = far[n_fa[n_fa < far.size]]
    spread = np.quantile(pooled, np.linspace(0.0, 1.0, max(n_points - n_band, 2)))
    ends = [np.nextafter(pooled[0], -np.inf), pooled[-1]]
    t = np.unique(np.concatenate([band, spread, ends]))
    if t.size < n_points:
        distinct = np.unique(np.concatenate([pooled, ends]))
        if distinct.size > t.size:
            pick = np.linspace(0, distinct.size - 1, min(n_points, distinct.size)).round()
            t = np.unique(np.concatenate([t, distinct[pick.astype(np.int64)]]))
    return t


def roc_curve(
    scores, labels, tolerance: int = 5, n_points: int = 100, thresholds=None, progress=None
):
    """ROC points of one detector: P_D and P_FA of section V-B of Safa et al. 2021 per threshold.

    A bin is detected where ``score > threshold``. P_D is the mean over the frames that have
    labels of matched labels / labels (frames without labels are skipped in that mean); P_FA is
    the mean over all frames of false alarms / bins. Results equal a per-frame Hungarian
    `match_frame` at every threshold, computed without matching at any: false alarms are a
    survival count of the scores of the bins far from every label, and matched labels one of
    the labels' hit values (`hit_values`: an isolated label's is the highest score of its
    window; a group of labels with overlapping windows is matched once per distinct score of
    its bins, by a greedy pass that is exact for equal-width windows, `_cluster_matched`; the
    tests check both against the Hungarian assignment).

    Parameters
    ----------
    scores : array_like of float, shape (frames, bins)
        Detector scores (no NaN).
    labels : sequence of array_like of int
        One 1-D array of labelled bin indexes per frame. At least one frame must have a label.
    tolerance : int, optional
        Match tolerance in bins (default 5).
    n_points : int, optional
        Target number of thresholds for `choose_thresholds` (default 100).
    thresholds : array_like of float, optional
        Explicit thresholds instead of `choose_thresholds`.
    progress : callable(done_frames, total_frames), optional
        Called after each block of frames of the sweep (`sweep_counts`).

    Returns
    -------
    list of tuple (threshold, pd, pfa)
        One point per distinct threshold, ascending threshold (so descending P_FA).

    Raises
    ------
    InputError
        Bad shapes, NaN scores, labels out of range or not integer, or no label at all.
    """
    if progress is not None:  # the checks and the choice of thresholds: a few s per 100k frames
        progress(0, len(scores))
    s, labs = _check_scores_labels(scores, labels, tolerance)
    near = _near_mask(labs, s.shape[1], int(tolerance))
    if thresholds is None:
        t = choose_thresholds(s, ~near, n_points)
    else:
        t = np.unique(np.asarray(thresholds, dtype=np.float64))
    hits, false_alarms = sweep_counts(s, labs, t, int(tolerance), near, progress)
    return _points(t, hits, false_alarms, labs, s.shape[1])


def _by_labels(hits: np.ndarray, labs) -> dict:
    """Per-frame counts [frames, T] summed over the frames with L labels, ``{L: [T]}`` (the
    integers `exact_points` takes)."""
    sizes = np.array([lab.size for lab in labs], dtype=np.int64)
    return {int(n): hits[sizes == n].sum(axis=0) for n in np.unique(sizes[sizes > 0])}


def _points(t, hits, false_alarms, labs, n_bins: int) -> list[tuple[float, float, float]]:
    """(threshold, P_D, P_FA) per column of the [frames, T] counts of `sweep_counts`."""
    n_labelled = sum(1 for lab in labs if lab.size)
    by_labels = _by_labels(hits, labs)
    return exact_points(t, false_alarms.sum(axis=0), by_labels, n_labelled, hits.shape[0], n_bins)


def exact_points(t, false_alarms, hits_by_labels, n_labelled, n_frames, n_bins) -> list[tuple]:
    """(threshold, P_D, P_FA) at each threshold of ``t`` from integer counts: the false
    alarms of all frames, int [T], and ``hits_by_labels`` {L: int [T]}, the matched labels
    of the frames with L labels. P_D = mean over the ``n_labelled`` frames of matched / labels
    = (sum_L H_L / L) / n_labelled, and P_FA = false alarms / (frames * bins), each the
    correctly rounded float of its exact ratio (integer arithmetic): the same numbers
    whatever the order of the frames, or the parts they were counted in (`avoid.roc_parts`).
    """
    ls = sorted(int(n) for n in hits_by_labels)
    common = math.lcm(*ls) if ls else 1
    den_pd, den_pfa = common * int(n_labelled), int(n_frames) * int(n_bins)
    cols = {n: [int(v) for v in hits_by_labels[n]] for n in ls}
    out = []
    for i, (thr, fa) in enumerate(zip(np.asarray(t, dtype=np.float64).tolist(), false_alarms)):
        num = sum(cols[n][i] * (common // n) for n in ls)
        out.append((float(thr), num / den_pd if den_pd else float("nan"), int(fa) / den_pfa))
    return out


def _curve_and_point(scores, labels, tolerance, n_points, at, progress, progress_at):
    """`roc_curve` and, at threshold ``at``, its one point, in one sweep: the counts at every
    threshold of the curve and at ``at`` together, each set of columns reduced as the two
    calls reduce theirs (the same numbers)."""
    if progress is not None:
        progress(0, len(scores))
    s, labs = _check_scores_labels(scores, labels, tolerance)
    tol = int(tolerance)
    near = _near_mask(labs, s.shape[1], tol)
    t = choose_thresholds(s, ~near, n_points)
    at_t = np.unique(np.asarray([float(at)], dtype=np.float64))
    both = np.unique(np.concatenate([t, at_t]))
    hits, false_alarms = sweep_counts(s, labs, both, tol, near, progress)
    cols, col = np.searchsorted(both, t), np.searchsorted(both, at_t)
    points = _points(t, hits[:, cols], false_alarms[:, cols], labs, s.shape[1])
    (point,) = _points(at_t, hits[:, col], false_alarms[:, col], labs, s.shape[1])
    if progress_at is not None:
        progress_at(s.shape[0], s.shape[0])
    return points, point


def sweep_counts(scores, labels, thresholds, tolerance: int, near=None, progress=None):
    """Matched labels and false alarms of every frame at every threshold, each int [frames, T].

    Equal to `match_frame` on ``np.flatnonzero(scores[f] > t)`` for every frame ``f`` and
    threshold ``t``, without the Hungarian step where it cannot matter (see `roc_curve`).
    ``scores`` float [frames, bins]; ``labels`` sorted int arrays (`check_labels`);
    ``thresholds`` ascending. The frames are counted in blocks of `PROGRESS_FRAMES`;
    ``progress(done_frames, total_frames)``, optional, is called after each block.
    """
    s = np.asarray(scores, dtype=np.float64)
    t = np.asarray(thresholds, dtype=np.float64)
    tol = int(tolerance)
    n_frames, n_bins = s.shape
    if near is None:
        near = _near_mask(labels, n_bins, tol)
    hits = np.zeros((n_frames, t.size), dtype=np.int64)
    false_alarms = np.zeros((n_frames, t.size), dtype=np.int64)
    step = PROGRESS_FRAMES  # every count is of one frame: blocks of frames, one at a time
    for start in range(0, n_frames, step):
        block = slice(start, min(start + step, n_frames))
        _sweep_block(s[block], labels[block], t, tol, near[block], hits[block], false_alarms[block])
        if progress is not None:
            progress(block.stop, n_frames)
    return hits, false_alarms


def _sweep_block(s, labels, t, tol, near, hits, false_alarms) -> None:
    """`sweep_counts` of a block of frames, into its rows of ``hits`` and ``false_alarms``."""
    n_frames = s.shape[0]
    # false alarms: every far bin counts at the thresholds below its score
    frames_far, bins_far = np.nonzero(~near)
    false_alarms += _survival_counts(frames_far, s[frames_far, bins_far], t, n_frames)
    # matched labels: every hit value counts at the thresholds below it
    frames, values = hit_values(s, labels, tol)
    hits += _survival_counts(frames, values, t, n_frames)


def hit_values(scores, labels, tolerance: int) -> tuple[np.ndarray, np.ndarray]:
    """The hit values of every label: frame ``f`` matches, at any threshold ``t``, as many
    labels as it has hit values above ``t`` (the size of `match_frame` on the bins scoring
    above ``t``).

    An isolated label (no other label within 2 * tolerance) is hit while the highest score
    of its window exceeds the threshold: its value is that score. A group of labels with
    overlapping windows matches, at ``t``, a maximum matching of its labels to the bins
    scoring above ``t``; as ``t`` falls the detected bins only grow, so the matching does:
    its k-th value is the highest score ``v`` such that the bins scoring at least ``v``
    match k labels, -inf when none does (`_group_hit_values`). So the counts at every
    threshold are survival counts of these values, as the false alarms are of the far
    scores; every threshold is counted without matching at it.

    Parameters
    ----------
    scores : numpy.ndarray
        float64 [frames, bins], no NaN.
    labels : list of numpy.ndarray
        Sorted int64 bin indexes per frame (`check_labels`).
    tolerance : int

    Returns
    -------
    frames, values : numpy.ndarray
        int64 and float64, one per label, in the order of the concatenated labels.

    Examples
    --------
    >>> import numpy as np
    >>> s = np.array([[0.0, 5.0, 0.0, 0.0, 3.0, 0.0]])
    >>> hit_values(s, [np.array([1, 3])], 1)[1].tolist()  # one hit below 5, both below 3
    [5.0, 3.0]
    """
    s = np.asarray(scores, dtype=np.float64)
    tol = int(tolerance)
    frames, lab, start, stop = _label_groups(labels, tol)
    values = np.empty(lab.size, dtype=np.float64)
    frame_of = np.repeat(frames, stop - start)
    lone = stop - start == 1
    lone_at, lone_bins = start[lone], lab[start[lone]]
    window = np.clip(lone_bins[:, None] + np.arange(-tol, tol + 1), 0, s.shape[1] - 1)
    values[lone_at] = s[frames[lone][:, None], window].max(axis=1, initial=-np.inf)
    multi = np.flatnonzero(~lone)
    if multi.size == 0:
        return frame_of, values
    if HIT_VALUES_KERNEL is not None and s.flags.c_contiguous:
        status = HIT_VALUES_KERNEL(
            s, s.shape[0], s.shape[1], frames[multi], start[multi], stop[multi], lab,
            multi.size, tol, values,
        )  # fmt: skip
        if status == 0:
            return frame_of, values
    for g in multi.tolist():
        values[start[g] : stop[g]] = _group_hit_values(s[frames[g]], lab[start[g] : stop[g]], tol)
    return frame_of, values


def _label_groups(labels, tol: int):
    """The groups of overlapping labels (`_clusters`) of a block of frames, all at once:
    ``frames`` [groups], the concatenated sorted labels ``lab``, and each group's
    ``lab[start:stop]``."""
    lab, frame_of = _flat_labels(labels)
    if not lab.size:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty, empty
    new = np.ones(lab.size, dtype=bool)  # a group opens at a frame's first label or a gap
    new[1:] = (frame_of[1:] != frame_of[:-1]) | (np.diff(lab) > 2 * tol)
    start = np.flatnonzero(new)
    stop = np.append(start[1:], lab.size)
    return frame_of[start], lab, start, stop


#: the group hit values of the compiled kernels (``roc_group_hit_values``), the same values
#: as `_group_hit_values`; None when the optional extension was not built
HIT_VALUES_KERNEL = kernel_function(
    "roc_group_hit_values",
    [F64_ARRAY, I64, I64, I64_ARRAY, I64_ARRAY, I64_ARRAY, I64_ARRAY, I64, I64, F64_ARRAY],
)


#: the survival counts of the compiled kernels (``roc_survival_counts``), the same counts as
#: numpy's searchsorted and bincount; None when the optional extension was not built
SURVIVAL_KERNEL = kernel_function(
    "roc_survival_counts", [F64_ARRAY, I64_ARRAY, I64, I64, F64_ARRAY, I64, I64_ARRAY]
)


def _survival_counts(
    frames: np.ndarray, values: np.ndarray, thresholds: np.ndarray, n_frames: int
) -> np.ndarray:
    """int [n_frames, T]: per frame, how many ``values`` (no NaN) exceed each ascending
    threshold."""
    width = thresholds.size + 1
    counts = np.zeros(n_frames * width, dtype=np.int64)
    if SURVIVAL_KERNEL is None or SURVIVAL_KERNEL(
        np.ascontiguousarray(values, dtype=np.float64),
        np.ascontiguousarray(frames, dtype=np.int64),
        values.size,
        n_frames,
        np.ascontiguousarray(thresholds, dtype=np.float64),
        thresholds.size,
        counts,
    ):
        below = np.searchsorted(thresholds, values, side="left")  # thresholds < value
        counts = np.bincount(frames * width + below, minlength=n_frames * width)
    counts = counts.reshape(n_frames, width)
    # a value counts at thresholds 0 .. below-1: reverse cumulative sum over the threshold axis
    return np.cumsum(counts[:, ::-1], axis=1)[:, ::-1][:, 1:]


def _group_hit_values(frame_scores, group, tol) -> np.ndarray:
    """The hit values of one group of overlapping labels (`hit_values`), descending.

    The group's bins are taken in descending score, the ties of a score together, and the
    labels matched (`_cluster_matched`) after each distinct score until all are.
    """
    n_bins = frame_scores.size
    labels = group.tolist()
    lo, hi = max(labels[0] - tol, 0), min(labels[-1] + tol, n_bins - 1)
    # consecutive labels of a group are at most 2 tol apart (`_clusters`): their windows
    # touch or overlap, so together they cover lo..hi without a hole
    vals = frame_scores[lo : hi + 1]
    out: list[float] = []
    for v in np.unique(vals)[::-1].tolist():
        m = _cluster_matched(labels, (lo + np.flatnonzero(vals >= v)).tolist(), tol)
        out += [v] * (m - len(out))
        if len(out) == len(labels):
            break
    return np.array(out + [-np.inf] * (len(labels) - len(out)), dtype=np.float64)


def obstacle_roc_curve(
    scores,
    profiles,
    labels,
    tolerance: int = 5,
    n_points: int = 100,
    thresholds=None,
    progress=None,
):
    """ROC points at the level of obstacles, what the avoidance sees.

    At each threshold the detected bins of a frame (score > threshold) become obstacles as
    `avoid.obstacles` makes them: one per local maximum of the profile inside each run of
    detected bins (`avoid.obstacles.cluster_peak_mask`; the beamformer's split of one range
    into several azimuths is left out, as labels are range bins). Obstacles are matched one to
    one to the labels within ``tolerance`` bins (`_cluster_matched`, exact); P_D is the mean
    over labelled frames of matched labels / labels (the correctly rounded float of its exact
    ratio, as `exact_points` gives it: the same whatever the order of the frames, or the parts
    they were counted in), and every unmatched obstacle is a false obstacle, near a label or
    not.

    ``progress(done_frames, total_frames)``, optional, is called after each threshold, with
    the frames of the whole sweep done so far (each threshold passes over every frame).

    Returns
    -------
    list of tuple (threshold, pd, false_per_frame)
        Ascending threshold; ``false_per_frame`` is the mean number of false obstacles per frame.
    """

    s, labs = _check_scores_labels(scores, labels, tolerance)
    p = np.asarray(profiles, dtype=np.float64)
    if p.shape != s.shape:
        raise InputError(f"profiles {p.shape} and scores {s.shape} must have one shape")
    tol = int(tolerance)
    if thresholds is None:
        near = _near_mask(labs, s.shape[1], tol)
        t = choose_thresholds(s, ~near, n_points)
    else:
        t = np.unique(np.asarray(thresholds, dtype=np.float64))
    hits, false = obstacle_counts(s, p, labs, t, tol, progress)
    n_labelled = sum(1 for lab in labs if lab.size)
    return obstacle_points(t, hits, false, n_labelled, s.shape[0])


def obstacle_counts(scores, profiles, labels, thresholds, tolerance: int, progress=None):
    """The counts of `obstacle_roc_curve` at ``thresholds`` (ascending), integers that add
    over frames: the matched labels summed over the frames with L labels, ``{L: int64 [T]}``,
    and the false obstacles of all frames, int64 [T]. ``scores`` and ``profiles`` float64
    [frames, bins], ``labels`` checked (`check_labels`)."""
    s, p = scores, profiles
    t = np.asarray(thresholds, dtype=np.float64)
    tol = int(tolerance)
    label_lists = [lab.tolist() for lab in labels]
    hits = np.zeros((s.shape[0], t.size), dtype=np.int64)
    false = np.zeros(t.size, dtype=np.int64)
    for i, threshold in enumerate(t.tolist()):
        if progress is not None and i:
            progress(s.shape[0] * i // t.size, s.shape[0])
        peaks = cluster_peak_mask(p, s > threshold)
        rows, cols = np.nonzero(peaks)
        per_frame = np.split(cols, np.searchsorted(rows, np.arange(1, s.shape[0])))
        for f, (lab, obs) in enumerate(zip(label_lists, per_frame)):
            m = _cluster_matched(lab, obs, tol) if lab and obs.size else 0
            hits[f, i] = m
            false[i] += obs.size - m
    if progress is not None:
        progress(s.shape[0], s.shape[0])
    return _by_labels(hits, labels), false


def obstacle_points(t, hits_by_labels, false, n_labelled: int, n_frames: int) -> list[tuple]:
    """(threshold, P_D, false obstacles per frame) from `obstacle_counts` (of all frames, or
    added over parts): `exact_points` with one bin a frame."""
    return exact_points(t, false, hits_by_labels, n_labelled, n_frames, 1)


def pd_at_false_per_frame(points, levels=FALSE_PER_FRAME_LEVELS) -> dict[str, float | None]:
    """Highest P_D among the obstacle-level points with at most each level of false obstacles
    per frame (None where no point qualifies)."""
    out = {}
    for level in levels:
        ok = [pd for _, pd, fpf in points if fpf <= level]
        out[str(level)] = max(ok) if ok else None
    return out


def pd_at_pfa(points, levels=PFA_LEVELS) -> dict[str, float | None]:
    """Highest P_D among the ROC points with P_FA <= each level (section V-B, Safa et al. 2021).

    Parameters
    ----------
    points : sequence of (threshold, pd, pfa) or of dicts with keys ``pd`` and ``pfa``
    levels : sequence of float, optional
        P_FA levels (default 0.0025, 0.005, 0.01).

    Returns
    -------
    dict
        ``{str(level): pd}``, keys like ``"0.0025"``; the value is None (JSON null) when no
        point has P_FA <= level.
    """
    pairs = [(p["pd"], p["pfa"]) if isinstance(p, dict) else (p[1], p[2]) for p in points]
    out: dict[str, float | None] = {}
    for level in levels:
        ok = [pd for pd, pfa in pairs if pfa <= level]
        out[str(float(level))] = max(ok) if ok else None
    return out


def _score_by_blocks(profiles: np.ndarray, spec, progress) -> np.ndarray:
    """`avoid.detectors.score` of ``profiles``, `PROGRESS_FRAMES` frames at a time when
    ``progress(done_frames)`` is given (every detector scores each frame on its own)."""
    n = profiles.shape[0]
    step = PROGRESS_FRAMES
    if progress is None or n <= step:
        out = detectors.score(profiles, spec)
    else:
        first = detectors.score(profiles[:step], spec)
        out = np.empty((n, first.shape[1]), dtype=first.dtype)
        out[:step] = first
        for start in range(step, n, step):
            progress(start)
            out[start : start + step] = detectors.score(profiles[start : start + step], spec)
    if progress is not None:
        progress(n)
    return out


def evaluate(
    profiles,
    labels,
    specs,
    tolerance: int = 5,
    n_points: int = 100,
    level: str = "bin",
    operating=None,
    progress=None,
    scores=None,
) -> dict:
    """Score ``profiles`` with every detector spec and return the ROC document of ``avoid roc``.

    Implements section V-B of Safa et al. 2021 via `roc_curve` and `pd_at_pfa`
    (``level="bin"``), or scores obstacles with `obstacle_roc_curve` (``level="obstacle"``:
    points carry ``false_per_frame`` and ``pfa`` = false obstacles / bins, and the detector
    gets ``pd_at_false_per_frame`` besides ``pd_at_pfa``).

    Parameters
    ----------
    profiles : array_like of float, shape (frames, bins)
        Linear-magnitude range profiles.
    labels : sequence of array_like of int
        One 1-D array of labelled bin indexes per frame.
    specs : sequence of str
        Detector specs of `avoid.detectors`, e.g. ``"safa:D=9,train=10,guard=5"``.
    tolerance : int, optional
        Match tolerance in bins (default 5).
    operating : sequence of (float or None), optional
        One threshold per spec (None: none), the one a service flies with: that detector's
        entry gets ``"operating_point": {"threshold", "pd", "pfa"}``, the P_D and P_FA at
        exactly that threshold (bin level only). Without it the document is unchanged.
    progress : callable(done, total, what), optional
        Called per block of `PROGRESS_FRAMES` frames. Each detector passes over the frames
        twice, scoring them then sweeping the threshold (``what`` names the detector and the
        pass); its operating point, when it has one, is counted in the same sweep and
        reported done with it (``what``: the operating point), as a third pass of the frames
        in ``total``, the frames of all the passes.
    scores : sequence of array_like, optional
        One [frames, bins] array per spec, its scores of ``profiles`` when already computed
        (`replay.roc.join_contributions`, logs scored apart); the document is the same.

    Returns
    -------
    dict
        ``{"frames", "bins", "tolerance", "detectors": [{"spec", "name", "points":
        [{"threshold", "pd", "pfa"}, ...], "pd_at_pfa": {"0.0025", "0.005", "0.01"}}]}``.
    """

    if level not in ("bin", "obstacle"):
        raise InputError(f"level must be 'bin' or 'obstacle', got {level!r}")
    p = np.asarray(profiles)
    if p.ndim != 2:
        raise InputError(f"profiles must be a 2-D array [frames, bins], got shape {p.shape}")
    check_labels(labels, p.shape[0], p.shape[1])
    parsed = [detectors.parse_spec(spec) for spec in specs]
    operating = list(operating) if operating is not None else [None] * len(parsed)
    if len(operating) != len(parsed):
        raise InputError(f"{len(operating)} operating thresholds for {len(parsed)} specs")
    if scores is not None and len(scores) != len(parsed):
        raise InputError(f"{len(scores)} score arrays for {len(parsed)} specs")
    out = []
    n_frames = p.shape[0]
    passes = [2 + (level == "bin" and at is not None) for at in operating]
    total = sum(passes) * n_frames
    for k, (spec, at) in enumerate(zip(parsed, operating)):
        scored, swept, operated = _pass_progress(
            progress, sum(passes[:k]) * n_frames, total, spec.text
        )
        given = None if scores is None else np.asarray(scores[k])
        if given is not None and given.shape != p.shape:
            raise InputError(f"scores of {spec.text}: shape {given.shape}, profiles {p.shape}")
        s = _score_by_blocks(p, spec, scored) if given is None else given
        if level == "bin":
            if at is not None and np.isfinite(float(at)):
                points, (t, d, f) = _curve_and_point(
                    s, labels, tolerance, n_points, at, swept, operated
                )
            else:
                points = roc_curve(s, labels, tolerance, n_points, progress=swept)
                if at is not None:
                    ((t, d, f),) = roc_curve(
                        s, labels, tolerance, thresholds=[float(at)], progress=operated
                    )
            entry = {
                "points": [{"threshold": t, "pd": d, "pfa": f} for t, d, f in points],
                "pd_at_pfa": pd_at_pfa(points),
            }
            if at is not None:
                entry["operating_point"] = {"threshold": t, "pd": d, "pfa": f}
        else:
            obstacle_points = obstacle_roc_curve(s, p, labels, tolerance, n_points, progress=swept)
            points = [(t, d, fpf / p.shape[1]) for t, d, fpf in obstacle_points]
            entry = {
                "points": [
                    {"threshold": t, "pd": d, "pfa": fpf / p.shape[1], "false_per_frame": fpf}
                    for t, d, fpf in obstacle_points
                ],
                "pd_at_pfa": pd_at_pfa(points),
                "pd_at_false_per_frame": pd_at_false_per_frame(obstacle_points),
            }
        out.append({"spec": spec.text, "name": spec.name, **entry})
    result = {
        "frames": int(p.shape[0]),
        "bins": int(p.shape[1]),
        "tolerance": int(tolerance),
        "detectors": out,
    }
    if level == "obstacle":  # the bin-level document stays exactly DESIGN.md's
        result["level"] = level
    return result


def _pass_progress(progress, done_before: int, total: int, spec: str):
    """The callbacks of one detector's passes over the frames for `evaluate`'s ``progress``:
    the scoring ``(done_frames)``, the sweep and the operating point ``(done_frames,
    frames)``; all None without one."""
    if progress is None:
        return None, None, None

    def scored(done: int) -> None:
        progress(done_before + done, total, f"{spec}: scoring")

    def swept(done: int, frames: int) -> None:
        progress(done_before + frames + done, total, f"{spec}: threshold sweep")

    def operated(done: int, frames: int) -> None:
        progress(done_before + 2 * frames + done, total, f"{spec}: operating point")

    return scored, swept, operated
