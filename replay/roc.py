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
detector specs and returns the JSON document of ``avoid roc``; `run_cli` is the CLI glue.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.optimize import linear_sum_assignment

from avoid.errors import DatasetError, InputError
from replay.progress import tty_progress

PFA_LEVELS = (0.0025, 0.005, 0.01)
PFA_BAND = (1e-3, 2e-2)  # the P_FA range the sweep resolves finely


# --------------------------------------------------------------------------- one frame


def _as_bins(values, name: str) -> np.ndarray:
    a = np.asarray(values)
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D array of bin indexes, got shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if not np.issubdtype(a.dtype, np.floating) or not np.all(np.isfinite(a)) or np.any(
            a != np.round(a)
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
    for lab in (label_bins.tolist() if isinstance(label_bins, np.ndarray) else label_bins):
        while j < n_det and dets[j] < lab - tolerance:
            j += 1
        if j < n_det and dets[j] <= lab + tolerance:
            matched += 1
            j += 1
    return matched


# --------------------------------------------------------------------------- sweep


def _check_scores_labels(scores, labels, tolerance) -> tuple[np.ndarray, list[np.ndarray]]:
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
    if not any(lab.size for lab in labs):
        raise InputError("no frame has a label: P_D is undefined")
    return s, labs


def check_labels(labels, n_frames: int, n_bins: int) -> list[np.ndarray]:
    """Check one 1-D array of integer bin indexes per frame, each in ``[0, n_bins)``.

    Returns the labels as sorted int64 arrays; raises `InputError` naming the first bad frame.
    """
    try:
        n_labels = len(labels)
    except TypeError:
        raise InputError("labels must be a sequence with one array of bin indexes per frame")
    if n_labels != n_frames:
        raise InputError(f"labels hold {n_labels} frames but the profiles hold {n_frames}")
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
    return out


def _near_mask(labels: list[np.ndarray], n_bins: int, tolerance: int) -> np.ndarray:
    """Boolean [frames, bins]: the bin lies within ``tolerance`` of some label of its frame."""
    near = np.zeros((len(labels), n_bins + 1), dtype=np.int32)
    for f, lab in enumerate(labels):
        if lab.size:
            np.add.at(near[f], np.clip(lab - tolerance, 0, n_bins), 1)
            np.add.at(near[f], np.clip(lab + tolerance + 1, 0, n_bins), -1)
    return np.cumsum(near, axis=1)[:, :n_bins] > 0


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


def roc_curve(scores, labels, tolerance: int = 5, n_points: int = 100, thresholds=None):
    """ROC points of one detector: P_D and P_FA of section V-B of Safa et al. 2021 per threshold.

    A bin is detected where ``score > threshold``. P_D is the mean over the frames that have
    labels of matched labels / labels (frames without labels are skipped in that mean); P_FA is
    the mean over all frames of false alarms / bins. Results equal a per-frame Hungarian
    `match_frame` at every threshold, computed without it where it cannot matter: false alarms
    are a survival count of the scores of the bins far from every label; an isolated label (no
    other label within 2 * tolerance) is hit iff the highest score in its window exceeds the
    threshold; only groups of labels with overlapping windows are matched explicitly, once per
    distinct detection set, by a greedy pass that is exact for equal-width windows
    (`_cluster_matched`; the tests check it against the Hungarian assignment).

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

    Returns
    -------
    list of tuple (threshold, pd, pfa)
        One point per distinct threshold, ascending threshold (so descending P_FA).

    Raises
    ------
    InputError
        Bad shapes, NaN scores, labels out of range or not integer, or no label at all.
    """
    s, labs = _check_scores_labels(scores, labels, tolerance)
    near = _near_mask(labs, s.shape[1], int(tolerance))
    if thresholds is None:
        t = choose_thresholds(s, ~near, n_points)
    else:
        t = np.unique(np.asarray(thresholds, dtype=np.float64))
    hits, false_alarms = sweep_counts(s, labs, t, int(tolerance), near)
    n_labels = np.array([lab.size for lab in labs])
    labelled = n_labels > 0
    pd = np.mean(hits[labelled] / n_labels[labelled, None], axis=0)
    pfa = np.mean(false_alarms / s.shape[1], axis=0)
    return [(float(a), float(b), float(c)) for a, b, c in zip(t, pd, pfa)]


def sweep_counts(scores, labels, thresholds, tolerance: int, near=None):
    """Matched labels and false alarms of every frame at every threshold, each int [frames, T].

    Equal to `match_frame` on ``np.flatnonzero(scores[f] > t)`` for every frame ``f`` and
    threshold ``t``, without the Hungarian step where it cannot matter (see `roc_curve`).
    ``scores`` float [frames, bins]; ``labels`` sorted int arrays (`check_labels`);
    ``thresholds`` ascending.
    """
    s = np.asarray(scores, dtype=np.float64)
    t = np.asarray(thresholds, dtype=np.float64)
    tol = int(tolerance)
    n_frames, n_bins = s.shape
    if near is None:
        near = _near_mask(labels, n_bins, tol)
    padded = np.pad(s, ((0, 0), (tol, tol)), constant_values=-np.inf)
    window_max = sliding_window_view(padded, 2 * tol + 1, axis=1).max(axis=-1)
    # false alarms: every far bin counts at the thresholds below its score, all frames at once
    frames_far, bins_far = np.nonzero(~near)
    false_alarms = _survival_counts(frames_far, s[frames_far, bins_far], t, n_frames)
    # isolated labels: hit while the best score of their window is above the threshold
    lone_frames, lone_bins, groups = [], [], []
    for f, lab in enumerate(labels):
        for group in _clusters(lab, tol):
            if group.size == 1:
                lone_frames.append(f)
                lone_bins.append(int(group[0]))
            else:
                groups.append((f, group))
    lone_frames = np.asarray(lone_frames, dtype=np.int64)
    hits = _survival_counts(lone_frames, window_max[lone_frames, np.asarray(lone_bins, np.int64)],
                            t, n_frames)
    for f, group in groups:  # overlapping labels: matched explicitly
        hits[f] += _group_hits(s[f], group, t, tol)
    return hits, false_alarms


def _survival_counts(frames: np.ndarray, values: np.ndarray, thresholds: np.ndarray,
                     n_frames: int) -> np.ndarray:
    """int [n_frames, T]: per frame, how many ``values`` exceed each ascending threshold."""
    below = np.searchsorted(thresholds, values, side="left")  # thresholds < value
    width = thresholds.size + 1
    counts = np.bincount(frames * width + below, minlength=n_frames * width).reshape(
        n_frames, width)
    # a value counts at thresholds 0 .. below-1: reverse cumulative sum over the threshold axis
    return np.cumsum(counts[:, ::-1], axis=1)[:, ::-1][:, 1:]


def _group_hits(frame_scores, group, thresholds, tol) -> np.ndarray:
    """Matched labels of one group of overlapping labels at every threshold (ascending).

    At a threshold t the detections in the group's windows are the bins scoring above t,
    i.e. the k(t) best of them; the matching is computed once per distinct k, on small Python
    lists (a group spans a few tens of bins), and stops growing once every label is matched.
    """
    n_bins = frame_scores.size
    labels = group.tolist()
    lo, hi = max(labels[0] - tol, 0), min(labels[-1] + tol, n_bins - 1)
    # consecutive labels of a group are at most 2 tol apart (`_clusters`): their windows
    # touch or overlap, so together they cover lo..hi without a hole
    bins = list(range(lo, hi + 1))
    vals = frame_scores[lo:hi + 1].tolist()
    order = sorted(range(len(bins)), key=vals.__getitem__, reverse=True)  # stable on ties
    ascending = np.sort(np.asarray(vals))
    k = len(bins) - np.searchsorted(ascending, thresholds, side="right")
    hits = np.zeros(thresholds.size, dtype=np.int64)
    for kk in np.unique(k).tolist():
        m = _cluster_matched(labels, sorted(bins[i] for i in order[:kk]), tol) if kk else 0
        if m == len(labels):  # every label matched: so at every larger k
            hits[k >= kk] = m
            break
        hits[k == kk] = m
    return hits


FALSE_PER_FRAME_LEVELS = (0.1, 0.5, 1.0)


def obstacle_roc_curve(scores, profiles, labels, tolerance: int = 5, n_points: int = 100,
                       thresholds=None):
    """ROC points at the level of obstacles, what the avoidance sees.

    At each threshold the detected bins of a frame (score > threshold) become obstacles as
    `avoid.obstacles` makes them: one per local maximum of the profile inside each run of
    detected bins (`avoid.obstacles.cluster_peak_mask`; the beamformer's split of one range
    into several azimuths is left out, as labels are range bins). Obstacles are matched one to
    one to the labels within ``tolerance`` bins (`_cluster_matched`, exact); P_D is the mean
    over labelled frames of matched labels / labels, and every unmatched obstacle is a false
    obstacle, near a label or not.

    Returns
    -------
    list of tuple (threshold, pd, false_per_frame)
        Ascending threshold; ``false_per_frame`` is the mean number of false obstacles per frame.
    """
    from avoid.obstacles import cluster_peak_mask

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
    n_labels = np.array([lab.size for lab in labs])
    labelled = n_labels > 0
    label_lists = [lab.tolist() for lab in labs]
    out = []
    for threshold in t.tolist():
        peaks = cluster_peak_mask(p, s > threshold)
        rows, cols = np.nonzero(peaks)
        per_frame = np.split(cols, np.searchsorted(rows, np.arange(1, s.shape[0])))
        hits = np.zeros(s.shape[0])
        false = 0
        for f, (lab, obs) in enumerate(zip(label_lists, per_frame)):
            m = _cluster_matched(lab, obs, tol) if lab and obs.size else 0
            hits[f] = m
            false += obs.size - m
        pd = float(np.mean(hits[labelled] / n_labels[labelled]))
        out.append((float(threshold), pd, false / s.shape[0]))
    return out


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


def evaluate(profiles, labels, specs, tolerance: int = 5, n_points: int = 100,
             level: str = "bin") -> dict:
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

    Returns
    -------
    dict
        ``{"frames", "bins", "tolerance", "detectors": [{"spec", "name", "points":
        [{"threshold", "pd", "pfa"}, ...], "pd_at_pfa": {"0.0025", "0.005", "0.01"}}]}``.
    """
    from avoid import detectors

    if level not in ("bin", "obstacle"):
        raise InputError(f"level must be 'bin' or 'obstacle', got {level!r}")
    p = np.asarray(profiles)
    if p.ndim != 2:
        raise InputError(f"profiles must be a 2-D array [frames, bins], got shape {p.shape}")
    check_labels(labels, p.shape[0], p.shape[1])
    parsed = [detectors.parse_spec(spec) for spec in specs]
    out = []
    for spec in parsed:
        scores = detectors.score(p, spec)
        if level == "bin":
            points = roc_curve(scores, labels, tolerance, n_points)
            entry = {"points": [{"threshold": t, "pd": d, "pfa": f} for t, d, f in points],
                     "pd_at_pfa": pd_at_pfa(points)}
        else:
            obstacle_points = obstacle_roc_curve(scores, p, labels, tolerance, n_points)
            points = [(t, d, fpf / p.shape[1]) for t, d, fpf in obstacle_points]
            entry = {"points": [{"threshold": t, "pd": d, "pfa": fpf / p.shape[1],
                                 "false_per_frame": fpf} for t, d, fpf in obstacle_points],
                     "pd_at_pfa": pd_at_pfa(points),
                     "pd_at_false_per_frame": pd_at_false_per_frame(obstacle_points)}
        out.append({"spec": spec.text, "name": spec.name, **entry})
    result = {"frames": int(p.shape[0]), "bins": int(p.shape[1]), "tolerance": int(tolerance),
              "detectors": out}
    if level == "obstacle":  # the bin-level document stays exactly DESIGN.md's
        result["level"] = level
    return result


# --------------------------------------------------------------------------- plot and CLI


def plot_roc(result: dict, path, log_x: bool = False, title: str | None = None) -> None:
    """Draw the ROC curves of an `evaluate` result to a PNG, as the figures of Safa et al. 2021.

    P_D against P_FA, one line with markers per detector, legend with the spec, grid. The P_FA
    axis spans 0..0.02 (linear) or 1e-4..1 (``log_x``). matplotlib is imported lazily with the
    Agg backend; `InputError` when it is missing.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("--plot needs matplotlib: pip install 'radar-avoid[plot]'") from None
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    try:
        markers = "osD^v<>px*h"
        for i, det in enumerate(result["detectors"]):
            pts = sorted(det["points"], key=lambda p: -p["threshold"])
            ax.plot([p["pfa"] for p in pts], [p["pd"] for p in pts], marker=markers[i % 11],
                    markersize=3, linewidth=1.2, label=det["spec"])
        if log_x:
            ax.set_xscale("log")
            ax.set_xlim(1e-4, 1.0)
        else:
            ax.set_xlim(0.0, 0.02)
        ax.set_ylim(0.0, 1.02)
        ax.set_xlabel("$P_{FA}$")
        ax.set_ylabel("$P_D$")
        ax.set_title(title or f"ROC, {result['frames']} frames x {result['bins']} bins, "
                     f"tolerance {result['tolerance']} bins")
        ax.grid(True, which="both", alpha=0.4)
        ax.legend(loc="lower right", fontsize="small")
        fig.tight_layout()
        fig.savefig(os.fspath(path), format="png")
    finally:
        plt.close(fig)


def _load_npy(path: Path, what: str, allow_pickle: bool) -> np.ndarray:
    if not path.is_file():
        raise DatasetError(f"{what} file {path} does not exist")
    try:
        return np.load(path, allow_pickle=allow_pickle)
    except (OSError, ValueError, EOFError) as exc:
        raise DatasetError(f"{what} file {path} is not a readable .npy array: {exc}") from None


def load_log_inputs(paths, progress=None) -> tuple[np.ndarray, list[np.ndarray], dict]:
    """Profiles and labels of every labelled frame of flight logs, for `evaluate`.

    A frame is scored when its log has a Labels message for it (same radar, ``seq`` and
    ``t_sample_ns``, so that flights whose sequence numbers overlap stay apart):
    the simulator's truth or a reviewer's; frames without one are left out (unlabelled is not
    "no obstacle"). Only the profile of each RadarFrame is decoded.

    Parameters
    ----------
    paths : list of path
        MCAP logs (directories: their ``*.mcap`` files), any number of flights.
    progress : callable(done_files, total_files), optional

    Returns
    -------
    profiles : numpy.ndarray
        float32 [frames, bins].
    labels : list of numpy.ndarray
        Checked bin indexes per frame (`check_labels`).
    info : dict
        ``logs``, ``frames_read``, ``frames_labelled``.

    Raises
    ------
    replay.reader.LogError
        An unreadable log, a log without frames or without any labels, or logs whose frames
        have different numbers of bins.
    """
    from replay.reader import LogError, expand_paths, open_log, require_topics
    from avoid import wire

    files = expand_paths(paths)
    frame_type = wire.PROTO["RadarFrame"]
    rows: list[np.ndarray] = []
    labs: list[np.ndarray] = []
    frames_read = 0
    profiles_by_key: dict[tuple[str, int, int], np.ndarray] = {}  # (radar, seq, stamp)
    found: list[tuple[tuple[str, int, int], np.ndarray]] = []
    for i, path in enumerate(files):
        with open_log(path) as log:
            frame_topics = require_topics(log, "RadarFrame", "avoid roc")
            labels_topics = {t.rsplit("/", 1)[0] + "/labels" for t in frame_topics}
            if not labels_topics & set(log.topics):
                raise LogError(f"{path}: no labels channel (avoid/radar/<id>/labels); add "
                               "labels with: avoid review LOG --label LABELS --out LABELED.mcap")
            for m in log.messages(frame_topics + sorted(labels_topics & set(log.topics))):
                radar = m.topic.rsplit("/", 2)[-2]
                if m.message_type == "RadarFrame":
                    try:
                        pb = frame_type.FromString(m.payload)
                    except Exception:  # protobuf's DecodeError
                        raise LogError(f"{path}: {m.topic}: a frame does not parse") from None
                    key = (radar, pb.seq, pb.t_sample_ns)
                    profiles_by_key[key] = np.array(pb.profile, np.float32)
                    frames_read += 1
                else:
                    lab = wire.decode("Labels", m.payload)
                    key = (radar, lab.seq, lab.t_sample_ns)
                    found.append((key, np.asarray(lab.bins, np.int64)))
        if progress is not None:
            progress(i + 1, len(files))
    for k, lab in found:  # over all files: a rotation may fall between a frame and its labels
        profile = profiles_by_key.get(k)
        if profile is not None:
            rows.append(profile)
            labs.append(lab)
    if not rows:
        raise LogError(f"no labelled frames in {len(files)} log(s) ({frames_read} frames read)")
    sizes = {r.size for r in rows}
    if len(sizes) > 1:
        raise LogError(f"frames of different sizes ({sorted(sizes)} bins) cannot be scored "
                       "together; give logs of one radar configuration")
    profiles = np.stack(rows)
    return profiles, check_labels(labs, *profiles.shape), {
        "logs": len(files), "frames_read": frames_read, "frames_labelled": len(rows)}


def load_roc_inputs(args) -> tuple[np.ndarray, list[np.ndarray]]:
    """Profiles and checked labels from logs, ``--profiles/--labels`` or ``--dataset``.

    ``--dataset DIR`` goes through `radar_driver.sim.dataset.load_dataset` (its checks and
    messages); the pair is loaded here with the same checks; logs by `load_log_inputs`.
    """
    pair = (args.profiles is not None, args.labels is not None)
    logs = getattr(args, "logs", None) or []
    if logs:
        if any(pair) or args.dataset is not None:
            raise InputError("give log files, or --dataset DIR, or --profiles P --labels L")

        progress = tty_progress("roc: reading logs")
        profiles, labels, info = load_log_inputs(logs, progress)
        if progress is not None:
            progress.finish()
        print(f"{info['frames_labelled']} labelled frames of {info['frames_read']} in "
              f"{info['logs']} log(s)", file=sys.stderr)
        return profiles, labels
    if args.dataset is not None:
        if any(pair):
            raise InputError("give either --dataset DIR or --profiles P --labels L, not both")
        from radar_driver.sim.dataset import load_dataset

        dataset = load_dataset(args.dataset)
        return dataset.profiles, check_labels(dataset.labels, *dataset.profiles.shape)
    if not all(pair):
        raise InputError("give log files, --profiles P and --labels L together, or --dataset DIR")
    profiles_path, labels_path = Path(args.profiles), Path(args.labels)
    profiles = _load_npy(profiles_path, "profiles", allow_pickle=False)
    labels = _load_npy(labels_path, "labels", allow_pickle=True)
    if profiles.ndim != 2 or profiles.size == 0:
        raise DatasetError(
            f"{profiles_path}: profiles must be a non-empty [frames, bins] array, "
            f"got shape {profiles.shape}"
        )
    if not np.issubdtype(profiles.dtype, np.number) or np.iscomplexobj(profiles):
        raise DatasetError(f"{profiles_path}: profiles must be real numbers, got {profiles.dtype}")
    if labels.ndim == 0:
        raise DatasetError(f"{labels_path}: labels must hold one array per frame")
    try:
        labs = check_labels(labels, *profiles.shape)
    except InputError as exc:
        raise DatasetError(f"{labels_path}: {exc}") from None
    return profiles, labs


def format_table(result: dict) -> str:
    """The human table of ``avoid roc``: one row per spec, P_D at each P_FA level."""
    levels = list(result["detectors"][0]["pd_at_pfa"]) if result["detectors"] else []
    width = max([len("detector")] + [len(d["spec"]) for d in result["detectors"]])
    head = f"{'detector':<{width}}  " + "  ".join(f"PD@PFA<={lv:<7}" for lv in levels)
    rows = [head, "-" * len(head)]
    obstacle = result.get("level") == "obstacle"
    if obstacle:
        fpf = list(result["detectors"][0]["pd_at_false_per_frame"]) if result["detectors"] else []
        rows[0] += "  " + "  ".join(f"PD@false/frame<={lv:<4}" for lv in fpf)
        rows[1] = "-" * len(rows[0])
    for det in result["detectors"]:
        cells = [("-" if v is None else f"{v:.3f}") for v in det["pd_at_pfa"].values()]
        if obstacle:
            cells += [("-" if v is None else f"{v:.3f}")
                      for v in det["pd_at_false_per_frame"].values()]
        widths = [15] * len(det["pd_at_pfa"]) + [20] * (len(cells) - len(det["pd_at_pfa"]))
        rows.append(f"{det['spec']:<{width}}  " + "  ".join(f"{c:<{w}}"
                                                            for c, w in zip(cells, widths)))
    what = "obstacles (runs of detected bins -> one per local maximum)" if obstacle else "bins"
    rows.append(f"{result['frames']} frames x {result['bins']} bins, tolerance "
                f"{result['tolerance']} bins, scored on {what}; '-' = no threshold reaches "
                "that level")
    return "\n".join(r.rstrip() for r in rows)


def run_cli(args) -> int:
    """``avoid roc``: load, evaluate, print the table, write the JSON and the PNG when asked."""
    if args.tolerance < 0:
        raise InputError(f"--tolerance must be >= 0 bins, got {args.tolerance}")
    from avoid import detectors

    for spec in args.detector:
        detectors.parse_spec(spec)  # an unknown detector fails before any file is read
    profiles, labels = load_roc_inputs(args)
    result = evaluate(profiles, labels, args.detector, args.tolerance,
                      level=getattr(args, "level", "bin"))
    print(format_table(result))
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
        except OSError as exc:
            raise InputError(f"cannot write --json {args.json}: {exc.strerror}") from None
    if args.plot:
        try:
            plot_roc(result, args.plot)
        except OSError as exc:
            raise InputError(f"cannot write --plot {args.plot}: {exc.strerror}") from None
    return 0


__all__ = [
    "PFA_LEVELS", "check_labels", "choose_thresholds", "evaluate", "format_table",
    "load_roc_inputs", "match_frame", "pd_at_pfa", "plot_roc", "roc_curve", "run_cli",
    "sweep_counts",
]
