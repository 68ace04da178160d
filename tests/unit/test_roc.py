"""ROC protocol of section V-B of Safa et al. 2021 (avoid/roc.py) and ``avoid roc``
(replay/roc.py)."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from avoid.cli import main
from avoid.detectors import score
from avoid.errors import InputError
from avoid.roc import (
    PFA_LEVELS,
    _cluster_matched,
    check_labels,
    evaluate,
    hit_values,
    match_frame,
    pd_at_pfa,
    roc_curve,
    sweep_counts,
)
from replay.roc import plot_roc

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- match_frame


def test_no_detections():
    assert match_frame([], [10, 40], 5) == (0, 0)


def test_no_labels_every_detection_is_a_false_alarm():
    assert match_frame([3, 4, 50], [], 5) == (0, 3)


def test_adjacent_detections_one_hit_the_other_neither():
    assert match_frame([9, 11], [10], 5) == (1, 0)


def test_detection_at_tolerance_hits_and_one_beyond_is_a_false_alarm():
    assert match_frame([15], [10], 5) == (1, 0)
    assert match_frame([5], [10], 5) == (1, 0)
    assert match_frame([16], [10], 5) == (0, 1)
    assert match_frame([4], [10], 5) == (0, 1)


def test_two_close_labels_one_detection_between():
    # one label matched, the other missed, and the detection is no false alarm
    assert match_frame([12], [10, 13], 5) == (1, 0)


def test_two_close_labels_two_detections():
    assert match_frame([11, 12], [10, 13], 5) == (2, 0)


def test_matching_is_maximum_not_nearest_first():
    # nearest-first would give 15 to label 14 and leave label 10 unmatched
    assert match_frame([15, 19], [10, 14], 5) == (2, 0)


def test_mixed_frame():
    # label 100: hit by 98; 103 near it but unmatched; 120 a false alarm; label 200 missed
    assert match_frame([98, 103, 120], [100, 200], 5) == (1, 1)


def test_zero_tolerance():
    assert match_frame([10, 11], [10, 12], 0) == (1, 1)


def test_non_integer_bins_rejected():
    with pytest.raises(InputError, match="integer"):
        match_frame([1.5], [1], 5)


# --------------------------------------------------------------------------- sweep


def test_roc_curve_known_values_and_frames_without_labels():
    scores = np.zeros((3, 40))
    scores[0, [10, 12, 30]] = [3.0, 2.0, 1.0]  # label 11: 10 hits, 12 neither, 30 false alarm
    scores[1, [5, 25]] = [2.0, 2.0]  # labels 5 and 20: both hit (25 is at the tolerance)
    scores[2, [7]] = [3.0]  # no label: a false alarm, not in the P_D mean
    labels = [[11], [5, 20], []]
    points = roc_curve(scores, labels, tolerance=5, thresholds=[0.5, 1.5, 2.5, 3.5])
    by_t = {t: (pd, pfa) for t, pd, pfa in points}
    assert by_t[0.5] == pytest.approx((1.0, (1 + 0 + 1) / 3 / 40))
    assert by_t[1.5] == pytest.approx((1.0, (0 + 0 + 1) / 3 / 40))
    assert by_t[2.5] == pytest.approx(((1.0 + 0.0) / 2, (0 + 0 + 1) / 3 / 40))
    assert by_t[3.5] == pytest.approx((0.0, 0.0))


def test_no_label_at_all_is_an_error():
    with pytest.raises(InputError, match="no frame has a label"):
        roc_curve(np.ones((2, 10)), [[], []])


def _random_case(rng):
    n_frames, n_bins = int(rng.integers(1, 6)), int(rng.integers(5, 70))
    tol = int(rng.integers(0, 7))
    scores = rng.random((n_frames, n_bins)).round(int(rng.integers(1, 4)))  # many ties
    labels = [rng.integers(0, n_bins, int(rng.integers(0, 9))) for _ in range(n_frames)]
    return scores, check_labels(labels, n_frames, n_bins), tol


@pytest.mark.slow
def test_fast_sweep_equals_hungarian_on_random_cases():
    rng = np.random.default_rng(20210)
    for _ in range(300):
        scores, labels, tol = _random_case(rng)
        thresholds = np.unique(np.concatenate([scores.ravel(), [-1.0, 2.0]]))
        hits, fas = sweep_counts(scores, labels, thresholds, tol)
        for f in range(scores.shape[0]):
            for j, t in enumerate(thresholds):
                want = match_frame(np.flatnonzero(scores[f] > t), labels[f], tol)
                assert (hits[f, j], fas[f, j]) == want


def _dense_case(rng):
    """Frames crowded with labels (groups of tens, as the aisle's shelves give), duplicate
    labels, ties, and infinite scores."""
    n_frames, n_bins = int(rng.integers(1, 4)), int(rng.integers(20, 120))
    tol = int(rng.integers(0, 6))
    scores = rng.integers(0, int(rng.integers(2, 30)), (n_frames, n_bins)).astype(np.float64)
    scores[rng.random(scores.shape) < 0.05] = np.inf
    scores[rng.random(scores.shape) < 0.05] = -np.inf
    labels = [rng.integers(0, n_bins, int(rng.integers(0, n_bins // 2))) for _ in range(n_frames)]
    return scores, check_labels(labels, n_frames, n_bins), tol


def test_hit_values_count_the_hungarian_matching_at_every_threshold():
    """Frame f matches #(hit values of f > t) labels at t: `match_frame` on the bins above t,
    for thresholds at, between and beyond every score, -inf and +inf among them."""
    rng = np.random.default_rng(11)
    for _ in range(150):
        scores, labels, tol = _dense_case(rng)
        frames, values = hit_values(scores, labels, tol)
        finite = np.unique(scores[np.isfinite(scores)])
        between = (finite[:-1] + finite[1:]) / 2
        for t in np.concatenate([finite, between, [-np.inf, np.inf, -1.0, 1e9]]).tolist():
            for f in range(scores.shape[0]):
                want = match_frame(np.flatnonzero(scores[f] > t), labels[f], tol)[0]
                assert np.count_nonzero(values[frames == f] > t) == want


def test_hit_values_kernel_equals_the_python_path(monkeypatch):
    """The compiled group kernel and `_group_hit_values` give the same values, bit for bit,
    in the same order."""
    from avoid import roc

    assert roc.HIT_VALUES_KERNEL is not None  # built by make's install
    rng = np.random.default_rng(12)
    cases = [_dense_case(rng) for _ in range(300)] + [_random_case(rng) for _ in range(300)]
    got = [hit_values(s, labs, tol) for s, labs, tol in cases]
    monkeypatch.setattr(roc, "HIT_VALUES_KERNEL", None)
    for (s, labs, tol), (frames, values) in zip(cases, got):
        want_frames, want_values = hit_values(s, labs, tol)
        assert np.array_equal(frames, want_frames)
        assert np.array_equal(values, want_values)


@pytest.mark.parametrize("n_thresholds", [0, 1, 2, 3, 101, 150])
def test_survival_kernel_counts_as_numpy(monkeypatch, n_thresholds):
    """The compiled survival counts equal searchsorted + bincount: continuous and rounded
    values, +-inf, +-0.0, tied thresholds, thresholds spanning 600 decades (the kernel's
    binary search) or a few (its table of buckets)."""
    from avoid import roc

    assert roc.SURVIVAL_KERNEL is not None  # built by make's install
    rng = np.random.default_rng(n_thresholds)
    cases = []
    for kind in ("continuous", "rounded", "wide"):
        if kind == "rounded":
            values = np.round(rng.normal(0.0, 1.0, 4001), 1)
            t = np.sort(rng.choice(values, n_thresholds))
        else:
            values = rng.exponential(1.0, 4001)
            t = np.sort(rng.exponential(1.0, n_thresholds))
        values[:5] = [np.inf, -np.inf, 0.0, -0.0, 1.0]
        if kind == "wide" and n_thresholds:
            t[0], t[-1] = -1e300, 1e300
        if n_thresholds > 4:
            t[3] = t[4]
        cases.append((rng.integers(0, 7, values.size), values, np.sort(t)))
    got = [roc._survival_counts(g, v, t, 7) for g, v, t in cases]
    monkeypatch.setattr(roc, "SURVIVAL_KERNEL", None)
    for (g, v, t), counts in zip(cases, got):
        assert np.array_equal(counts, roc._survival_counts(g, v, t, 7))


def test_cluster_matching_equals_hungarian_on_random_sets():
    rng = np.random.default_rng(7)
    for _ in range(2000):
        tol = int(rng.integers(0, 6))
        lab = np.sort(rng.integers(0, 30, int(rng.integers(1, 7))))
        det = np.unique(rng.integers(0, 30, int(rng.integers(0, 12))))
        assert _cluster_matched(lab, det, tol) == match_frame(det, lab, tol)[0]


def _simulated(n_frames=60, n_bins=200, seed=3):
    rng = np.random.default_rng(seed)
    scores = rng.exponential(1.0, (n_frames, n_bins))
    labels = []
    for f in range(n_frames):
        lab = np.sort(rng.choice(n_bins, 8, replace=False))
        scores[f, lab] += rng.uniform(0.0, 8.0, lab.size)
        labels.append(lab)
    return scores, labels


def test_at_least_50_points_spanning_the_band_and_monotonic():
    scores, labels = _simulated()
    points = roc_curve(scores, labels)
    t, pd, pfa = (np.array(c) for c in zip(*points))
    assert len(points) >= 50
    assert np.all(np.diff(t) > 0)  # deduplicated, ascending
    assert np.count_nonzero((pfa >= 1e-3) & (pfa <= 2e-2)) >= 50
    assert np.all(np.diff(pfa) <= 0)  # a higher threshold never raises P_FA
    assert np.all(np.diff(pd) <= 0)
    assert pd[0] == 1.0 and pd[-1] == 0.0 and pfa[-1] == 0.0
    for level in PFA_LEVELS:  # each level reached exactly when ties allow
        assert np.isclose(pfa, level).any()


def test_tied_scores_still_give_distinct_points():
    scores, labels = _simulated()
    points = roc_curve(scores.round(1), labels)
    assert len(points) == len({p[0] for p in points}) >= 50


# --------------------------------------------------------------------------- pd_at_pfa


def test_pd_at_pfa_semantics():
    points = [(3.0, 0.2, 0.0), (2.0, 0.5, 0.0025), (1.5, 0.6, 0.004), (1.0, 0.9, 0.02)]
    assert pd_at_pfa(points) == {"0.0025": 0.5, "0.005": 0.6, "0.01": 0.6}
    dicts = [{"threshold": t, "pd": d, "pfa": f} for t, d, f in points]
    assert pd_at_pfa(dicts, levels=(0.05,)) == {"0.05": 0.9}


def test_pd_at_pfa_is_none_when_no_point_qualifies():
    assert pd_at_pfa([(1.0, 0.9, 0.03)]) == {"0.0025": None, "0.005": None, "0.01": None}


# --------------------------------------------------------------------------- evaluate, CLI


def _tiny_dataset(n_frames=12, n_bins=96, seed=5):
    rng = np.random.default_rng(seed)
    profiles = rng.rayleigh(0.05, (n_frames, n_bins))
    labels = np.empty(n_frames, dtype=object)
    for f in range(n_frames):
        labels[f] = np.sort(rng.choice(np.arange(8, n_bins - 8), 4, replace=False))
        profiles[f, labels[f]] += rng.uniform(0.2, 1.0, 4)
    labels[-1] = np.array([], dtype=np.int64)  # a frame without labels
    return profiles, labels


def _check_shape(doc, n_frames, n_bins, specs, profiles=None):
    assert set(doc) == {"frames", "bins", "tolerance", "detectors"}
    assert (doc["frames"], doc["bins"], doc["tolerance"]) == (n_frames, n_bins, 5)
    assert [d["spec"] for d in doc["detectors"]] == specs
    for det in doc["detectors"]:
        assert set(det) == {"spec", "name", "points", "pd_at_pfa"}
        assert det["name"] == det["spec"].partition(":")[0]
        # 50 points, or every distinct score (+ one below all) when the scores have fewer
        n_distinct = (
            np.unique(score(profiles, det["spec"])).size + 1 if profiles is not None else 50
        )
        assert len(det["points"]) >= min(50, n_distinct)
        for p in det["points"]:
            assert set(p) == {"threshold", "pd", "pfa"}
            assert all(isinstance(v, float) for v in p.values())
        assert list(det["pd_at_pfa"]) == ["0.0025", "0.005", "0.01"]


def test_evaluate_json_shape():
    profiles, labels = _tiny_dataset()
    specs = ["os:k=0.7,train=10,guard=5", "ca"]
    doc = evaluate(profiles, labels, specs)
    _check_shape(json.loads(json.dumps(doc, allow_nan=False)), 12, 96, specs)


def _write(tmp_path, profiles, labels):
    np.save(tmp_path / "profiles.npy", profiles)
    np.save(tmp_path / "labels.npy", labels, allow_pickle=True)
    return tmp_path


def test_cli_dataset_json_and_plot(tmp_path, capsys):
    _write(tmp_path, *_tiny_dataset())
    out_json, out_png = tmp_path / "roc.json", tmp_path / "roc.png"
    specs = ["os:k=0.7,train=10,guard=5", "safa:D=9,train=10,guard=5"]
    argv = ["roc", "--dataset", str(tmp_path), "--json", str(out_json), "--plot", str(out_png)]
    for spec in specs:
        argv += ["--detector", spec]
    assert main(argv) == 0
    stdout = capsys.readouterr().out
    assert all(spec in stdout for spec in specs)
    _check_shape(json.loads(out_json.read_text()), 12, 96, specs, _tiny_dataset()[0])
    assert out_png.read_bytes()[:8] == PNG_MAGIC


def test_cli_profiles_and_labels_pair(tmp_path, capsys):
    _write(tmp_path, *_tiny_dataset())
    argv = [
        "roc",
        "--profiles",
        str(tmp_path / "profiles.npy"),
        "--labels",
        str(tmp_path / "labels.npy"),
        "--detector",
        "ca",
        "--tolerance",
        "3",
    ]
    assert main(argv) == 0
    assert "tolerance 3 bins" in capsys.readouterr().out


def _bad_labels(kind):
    profiles, labels = _tiny_dataset()
    if kind == "short":
        labels = labels[:-2]
    elif kind == "range":
        labels[0] = np.array([5, 96])
    elif kind == "float":
        labels[1] = np.array([5.5])
    return profiles, labels


def _one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("avoid roc: error: ")
    assert "Traceback" not in captured.err
    return lines[0]


# (case, message of the --profiles/--labels path, message of --dataset via load_dataset)
BAD = [
    ("missing", "no such file", "not found"),
    ("short", "labels hold 10 frames but the profiles hold 12", "10 label arrays for 12"),
    ("range", "bin 96 is outside 0..95", "out of range"),
    ("float", "integer", "integer"),
    ("corrupt", "not a .npy file", "not a .npy file"),
]


@pytest.mark.parametrize("form", ["pair", "dataset"])
@pytest.mark.parametrize("case, pair_message, dataset_message", BAD)
def test_cli_bad_inputs(tmp_path, capsys, form, case, pair_message, dataset_message):
    root = tmp_path / "ds"
    root.mkdir()
    if case != "missing":
        _write(root, *_bad_labels(case))
    if case == "corrupt":
        (root / "profiles.npy").write_bytes(b"not numpy")
    if form == "pair":
        argv = [
            "roc",
            "--profiles",
            str(root / "profiles.npy"),
            "--labels",
            str(root / "labels.npy"),
        ]
    else:
        argv = ["roc", "--dataset", str(tmp_path / "nowhere" if case == "missing" else root)]
    assert main(argv + ["--detector", "ca"]) == 2
    message = pair_message if form == "pair" else dataset_message
    assert message in _one_error_line(capsys)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--dataset", "DS", "--detector", "nope"], "unknown detector 'nope'"),
        (["--dataset", "DS", "--detector", "ca:train=0"], "below its minimum"),
        (["--dataset", "DS", "--profiles", "DS/profiles.npy", "--detector", "ca"], "not both"),
        (["--labels", "DS/labels.npy", "--detector", "ca"], "together"),
        (["--detector", "ca"], "together"),
    ],
)
def test_cli_bad_arguments(tmp_path, capsys, argv, message):
    _write(tmp_path, *_tiny_dataset())
    argv = [a.replace("DS", str(tmp_path)) for a in argv]
    assert main(["roc", *argv]) == 2
    assert message in _one_error_line(capsys)


class _RunsCode:
    """A pickled object whose loading would call a function: a .npy must never run it."""

    def __reduce__(self):
        return (exec, ("raise SystemExit('the pickle ran code')",))


@pytest.mark.parametrize(
    "case, message",
    [
        ("text", "not a .npy file (no NPY header)"),
        ("code", "refused pickled object builtins.exec"),
        ("dict", "its data is no object"),
        ("truncated", "not a readable .npy file"),
        ("directory", "is a directory"),
    ],
)
def test_cli_labels_npy_is_read_without_trusting_it(tmp_path, capsys, case, message):
    profiles, labels = _tiny_dataset()
    _write(tmp_path, profiles, labels)
    bad = tmp_path / "bad.npy"
    if case == "text":
        bad.write_text("0 1 2\n3 4 5\n")
    elif case == "code":
        arr = np.empty(1, dtype=object)
        arr[0] = _RunsCode()
        np.save(bad, arr, allow_pickle=True)
    elif case == "dict":  # an NPY header over a pickle of something else than its array
        arr = np.empty(2, dtype=object)
        np.save(bad, arr, allow_pickle=True)
        head = bad.read_bytes()[:128]
        bad.write_bytes(head + pickle.dumps({"labels": [1, 2]}))
    elif case == "truncated":
        np.save(bad, labels, allow_pickle=True)
        bad.write_bytes(bad.read_bytes()[:-7])
    else:
        bad.mkdir()
    argv = ["roc", "--profiles", str(tmp_path / "profiles.npy"), "--labels", str(bad)]
    assert main(argv + ["--detector", "ca"]) == 2
    line = _one_error_line(capsys)
    assert f"--labels {bad}" in line and message in line


def test_cli_labels_npy_of_the_dataset_format_still_loads(tmp_path, capsys):
    profiles, labels = _tiny_dataset()
    labels[0] = [int(x) for x in labels[0]]  # a plain list among the arrays
    _write(tmp_path, profiles, labels)
    argv = ["roc", "--profiles", str(tmp_path / "profiles.npy")]
    assert main(argv + ["--labels", str(tmp_path / "labels.npy"), "--detector", "ca"]) == 0
    assert "12 frames x 96 bins" in capsys.readouterr().out


def test_cli_missing_labels_file(tmp_path, capsys):
    profiles, _ = _tiny_dataset()
    np.save(tmp_path / "profiles.npy", profiles)
    argv = [
        "roc",
        "--profiles",
        str(tmp_path / "profiles.npy"),
        "--labels",
        str(tmp_path / "labels.npy"),
        "--detector",
        "ca",
    ]
    assert main(argv) == 2
    line = _one_error_line(capsys)
    assert "--labels" in line and "no such file" in line


def test_plot_log_scale(tmp_path):
    profiles, labels = _tiny_dataset()
    path = tmp_path / "log.png"
    plot_roc(evaluate(profiles, labels, ["ca"]), path, log_x=True)
    assert path.read_bytes()[:8] == PNG_MAGIC


def test_obstacle_level_counts_runs_as_obstacles_matched_one_to_one():
    from avoid.roc import evaluate, obstacle_roc_curve

    # one frame: a run 10..14 with peaks at 11 and 13 (two obstacles), a lone bin at 40, a
    # label at 12 and one at 60 that nothing detects
    profile = np.full(64, 0.01)
    profile[10:15] = [0.5, 0.9, 0.6, 0.8, 0.4]
    profile[40] = 0.7
    scores = np.where(profile > 0.1, 2.0, 0.0)[None, :]
    (point,) = obstacle_roc_curve(
        scores, profile[None, :], [np.array([12, 60])], 5, thresholds=[1.0]
    )
    assert point == (1.0, 0.5, 2.0)  # one of two labels hit; 13 (near) and 40 (far) are false
    result = evaluate(
        profile[None, :], [np.array([12, 60])], ["ca:train=4,guard=1"], level="obstacle"
    )
    det = result["detectors"][0]
    assert result["level"] == "obstacle" and set(det["pd_at_false_per_frame"]) == {
        "0.1",
        "0.5",
        "1.0",
    }
    assert all("false_per_frame" in p for p in det["points"])
    with pytest.raises(InputError, match="level"):
        evaluate(profile[None, :], [np.array([12])], ["ca"], level="frame")


# --------------------------------------------------------------------------- operating point


def test_the_operating_point_is_pd_and_pfa_at_exactly_that_threshold():
    profiles, labels = _tiny_dataset()
    specs = ["os:k=0.7,train=10,guard=5", "ca"]
    threshold = 4.0
    doc = evaluate(profiles, labels, specs, operating=[threshold, None])
    op = doc["detectors"][0]["operating_point"]
    # Then it is the Hungarian matching of section V-B on the bins over that threshold
    s = score(profiles, specs[0])
    hits = falses = 0
    pd_terms = []
    for f in range(len(labels)):
        h, fa = match_frame(np.flatnonzero(s[f] > threshold), labels[f], 5)
        hits, falses = hits + h, falses + fa
        if len(labels[f]):
            pd_terms.append(h / len(labels[f]))
    assert op["threshold"] == threshold
    assert op["pd"] == pytest.approx(np.mean(pd_terms), abs=1e-12)
    assert op["pfa"] == pytest.approx(falses / s.size, abs=1e-12)
    # and a detector without one has none
    assert "operating_point" not in doc["detectors"][1]
    with pytest.raises(InputError):
        evaluate(profiles, labels, specs, operating=[1.0])


def test_the_roc_plot_legend_never_covers_the_axes_and_the_point_is_drawn(tmp_path):
    from replay.plotting import pyplot

    profiles, labels = _tiny_dataset()
    doc = evaluate(profiles, labels, ["os:k=0.7,train=10,guard=5", "ca"], operating=[4.0, None])
    plt = pyplot()
    drawn = {}
    real_savefig = plt.Figure.savefig

    def spy(fig, *a, **k):  # the figure as saved: its legend and axes in pixels
        fig.canvas.draw()
        (ax,) = fig.axes
        drawn["axes"] = ax.get_window_extent()
        drawn["legend"] = ax.get_legend().get_window_extent()
        drawn["labels"] = [t.get_text() for t in ax.get_legend().get_texts()]
        return real_savefig(fig, *a, **k)

    plt.Figure.savefig = spy
    try:
        plot_roc(doc, tmp_path / "roc.png")
    finally:
        plt.Figure.savefig = real_savefig
    assert not drawn["axes"].overlaps(drawn["legend"])
    assert any("as the service flies it" in t for t in drawn["labels"])
    assert (tmp_path / "roc.png").read_bytes()[:8] == PNG_MAGIC


def test_avoid_roc_prints_the_service_operating_point_and_keeps_the_json_format(tmp_path, capsys):
    _write(tmp_path, *_tiny_dataset())
    out_json = tmp_path / "roc.json"
    argv = ["roc", "--dataset", str(tmp_path), "--json", str(out_json)]
    argv += ["--detector", "peaks:mode=mean", "--detector", "safa:D=9,train=10,guard=5"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "as the service flies them (the calibrated threshold for pfa 0.001)" in out
    assert "peaks:mode=mean" in out and "threshold " in out.split("as the service")[1]
    assert "no calibrated threshold" in out  # the paper's detector
    specs = ["peaks:mode=mean", "safa:D=9,train=10,guard=5"]
    _check_shape(json.loads(out_json.read_text()), 12, 96, specs, _tiny_dataset()[0])


def test_the_service_pfa_of_the_operating_point_is_the_config_default():
    from replay.roc import SERVICE_PFA
    from service.config import Config

    assert SERVICE_PFA == Config().detector.pfa
