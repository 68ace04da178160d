"""`avoid roc` gives the numbers of the metric's plain definition, to the last bit.

A reference in its simplest form lives here: the logs read with the mcap library message by
message and decoded whole (`avoid.wire.decode`), frames joined to their labels by (radar,
seq, t_sample_ns) with the last frame of a key winning, every detector scored on the whole
array, the thresholds of `avoid.roc.choose_thresholds` (the definition of the curve), and at
every threshold every frame matched by the Hungarian `match_frame` (bins) or one-to-one
against the local maxima of the runs of detected bins (obstacles). The JSON document of
``avoid roc --json`` must equal the reference's, byte for byte, for logs (a rotation between a
frame and its labels, frames without labels, a key logged twice, labels past bin 127, frames
with and without per-antenna bins), for ``--dataset`` and for ``--profiles/--labels``, at the
bin and the obstacle level, for several detectors; the operating point too.
"""

import json
from fractions import Fraction

import numpy as np
import pytest
from mcap.reader import make_reader

from avoid import detectors, wire
from avoid.cli import main
from avoid.frames import Labels, RadarFrame
from avoid.obstacles import cluster_peak_mask
from avoid.roc import choose_thresholds, evaluate, match_frame, pd_at_false_per_frame, pd_at_pfa
from radar_driver.sim.simulator import Simulator
from replay.logger import McapLogger
from replay.roc import join_log_frames, load_log_inputs, read_log_frames

pytestmark = pytest.mark.slow  # ~15 s: the reference matches every frame at every threshold

SPECS = ["os:k=0.7", "peaks", "safa", "ca:train=8,guard=2"]
TOL = 5
FRAME_TOPIC = "avoid/radar/front/frame"
LABELS_TOPIC = "avoid/radar/front/labels"
N_BINS = 256


# ----------------------------------------------------------------------------- the reference


def reference_inputs(paths):
    """Profiles and labels of the labelled frames, read message by message."""
    profiles_by_key, found = {}, []
    for path in paths:
        with open(path, "rb") as fh:
            for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
                kind = schema.name.rsplit(".", 1)[-1]
                radar = channel.topic.rsplit("/", 2)[-2]
                if kind == "RadarFrame":
                    f = wire.decode("RadarFrame", message.data)
                    profiles_by_key[(radar, f.seq, f.t_sample_ns)] = f.profile
                elif kind == "Labels":
                    lab = wire.decode("Labels", message.data)
                    found.append(((radar, lab.seq, lab.t_sample_ns), lab.bins))
    rows = [(profiles_by_key[k], b) for k, b in found if k in profiles_by_key]
    return np.stack([r for r, _ in rows]), [np.sort(np.array(b, np.int64)) for _, b in rows]


def _near(labels, n_bins):
    near = np.zeros((len(labels), n_bins), dtype=bool)
    for f, lab in enumerate(labels):
        for lb in lab:
            near[f, max(lb - TOL, 0) : lb + TOL + 1] = True
    return near


def reference_bin_points(scores, labels, thresholds=None):
    n_frames, n_bins = scores.shape
    t = choose_thresholds(scores, ~_near(labels, n_bins)) if thresholds is None else thresholds
    hits = np.zeros((n_frames, len(t)), dtype=np.int64)
    false_alarms = np.zeros((n_frames, len(t)), dtype=np.int64)
    for k, threshold in enumerate(t):
        for f, lab in enumerate(labels):
            hits[f, k], false_alarms[f, k] = match_frame(
                np.flatnonzero(scores[f] > threshold), lab, TOL
            )
    n = np.array([lab.size for lab in labels])
    # the exact ratios, correctly rounded: P_D the mean over the labelled frames of matched /
    # labels, P_FA the false alarms over frames * bins (as fractions, then to float)
    pd = [
        float(sum(Fraction(int(h), int(k)) for h, k in zip(col, n[n > 0])) / int((n > 0).sum()))
        for col in hits[n > 0].T
    ]
    pfa = [float(Fraction(int(f), n_frames * n_bins)) for f in false_alarms.sum(axis=0)]
    return [(float(a), b, c) for a, b, c in zip(t, pd, pfa)]


def reference_obstacle_points(scores, profiles, labels):
    n_frames, n_bins = scores.shape
    t = choose_thresholds(scores, ~_near(labels, n_bins))
    n = np.array([lab.size for lab in labels])
    out = []
    for threshold in t.tolist():
        hits, false = np.zeros(n_frames), 0
        for f, lab in enumerate(labels):
            peaks = cluster_peak_mask(profiles[f : f + 1], scores[f : f + 1] > threshold)[0]
            obstacles = np.flatnonzero(peaks)
            m = match_frame(obstacles, lab, TOL)[0] if lab.size and obstacles.size else 0
            hits[f] = m
            false += obstacles.size - m
        pd = sum(Fraction(int(h), int(k)) for h, k in zip(hits[n > 0], n[n > 0]))
        out.append((threshold, float(pd / int(np.count_nonzero(n))), false / n_frames))
    return out


def reference_document(profiles, labels, specs, level="bin"):
    p = np.asarray(profiles, dtype=np.float64)
    dets = []
    for spec in specs:
        scores = detectors.score(profiles, spec)
        entry = {"spec": spec, "name": spec.partition(":")[0]}
        if level == "bin":
            points = reference_bin_points(scores, labels)
            entry["points"] = [{"threshold": t, "pd": d, "pfa": f} for t, d, f in points]
            entry["pd_at_pfa"] = pd_at_pfa(points)
        else:
            ob = reference_obstacle_points(scores, p, labels)
            entry["points"] = [
                {"threshold": t, "pd": d, "pfa": fpf / p.shape[1], "false_per_frame": fpf}
                for t, d, fpf in ob
            ]
            entry["pd_at_pfa"] = pd_at_pfa([(t, d, fpf / p.shape[1]) for t, d, fpf in ob])
            entry["pd_at_false_per_frame"] = pd_at_false_per_frame(ob)
        dets.append(entry)
    doc = {"frames": p.shape[0], "bins": p.shape[1], "tolerance": TOL, "detectors": dets}
    if level == "obstacle":
        doc["level"] = level
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


# ----------------------------------------------------------------------------- the logs


def _labels_of(rng, n_bins):
    """0 to 24 labels, some in groups whose windows overlap, some past bin 127 (two-byte
    varints), unsorted as a reviewer might give them."""
    kind = rng.integers(4)
    if kind == 0:
        return ()
    centres = rng.choice(np.arange(3, n_bins - 3), rng.integers(1, 8), replace=False)
    bins = set()
    for c in centres.tolist():
        bins.update(range(c, min(c + int(rng.integers(1, 4)) * 2, n_bins), 2))
    out = list(bins)
    rng.shuffle(out)
    return tuple(out)


def _synthetic(config, rng, start_seq, n, t0_ns, skip=(), radar="front"):
    """n frames of Rayleigh clutter with echoes near their labels, and their Labels (None for
    the frames in ``skip``)."""
    frames, labels = [], []
    for i in range(n):
        seq = start_seq + i
        t = t0_ns + seq * 33_000_000
        bins = _labels_of(rng, N_BINS)
        profile = rng.rayleigh(0.05, N_BINS).astype(np.float32)
        # the echo up to the tolerance away from its label, as a reviewer marks it
        at = np.clip(
            np.array(bins, dtype=np.int64) + rng.integers(-TOL, TOL + 1, len(bins)), 0, N_BINS - 1
        )
        profile[at] += rng.uniform(0.05, 1.0, len(bins)).astype(np.float32)
        frames.append(RadarFrame(radar, seq, t, t, profile, config))
        labels.append(None if i in skip else Labels(radar, seq, t, t, bins, "sim"))
    return frames, labels


def _log(directory, messages):
    with McapLogger(directory, fsync=False) as log:
        for k, msg in enumerate(messages):
            topic = FRAME_TOPIC if isinstance(msg, RadarFrame) else LABELS_TOPIC
            log.write(
                topic,
                *wire.encode(msg),
                log_time_ns=msg.t_sample_ns + k,
                publish_time_ns=msg.t_sample_ns,
                sequence=k,
            )
    (path,) = log.paths
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("roc-identity")
    rng = np.random.default_rng(11)
    sim = Simulator("aisle", seed=2)
    config = sim.config
    paths = []
    # 1. the simulator's own frames (per-antenna bins, profile as the service logs it)
    msgs = []
    for seq in range(16):
        frame, truth = sim.frame(seq)
        t = frame.t_sample_ns
        msgs += [frame, Labels("front", frame.seq, t, t, tuple(truth.labels.tolist()), "sim")]
    paths.append(_log(root / "sim", msgs))
    # 2. a flight rotated between frame 29 and its labels, frames 7 and 12 unlabelled
    frames, labels = _synthetic(config, rng, 0, 48, 10**18, skip=(7, 12))
    first = [m for pair in zip(frames[:30], labels[:29] + [None]) for m in pair if m]
    second = [labels[29]] + [m for pair in zip(frames[30:], labels[30:]) for m in pair if m]
    paths += [_log(root / "rot-a", first), _log(root / "rot-b", second)]
    # 3. a flight whose sequence numbers overlap flight 2's (kept apart by the stamps), one
    # frame logged twice (the last one counts) and a Labels message without bins
    frames, labels = _synthetic(config, rng, 0, 40, 2 * 10**18)
    again = RadarFrame("front", 5, frames[5].t_sample_ns, 0, frames[5].profile * 2, config)
    empty = Labels("front", 9, frames[9].t_sample_ns, 0, (), "reviewer")
    msgs = [m for pair in zip(frames, labels) for m in pair if m] + [again, empty]
    paths.append(_log(root / "overlap", msgs))
    return paths


# ----------------------------------------------------------------------------- the tests


def _cli_json(tmp_path, argv, level="bin", name="roc"):
    out = tmp_path / f"{name}-{level}.json"
    args = ["roc", *argv, "--json", str(out), "--level", level]
    for spec in SPECS:
        args += ["--detector", spec]
    assert main(args) == 0
    return out.read_text()


_REFERENCES: dict = {}  # level -> the reference document of the module's logs (slow)


def _reference(logs, level):
    if level not in _REFERENCES:
        profiles, labels = reference_inputs(logs)
        _REFERENCES[level] = reference_document(profiles, labels, SPECS, level)
    return _REFERENCES[level]


@pytest.mark.parametrize("level", ["bin", "obstacle"])
def test_logs_give_the_reference_document_byte_for_byte(logs, tmp_path, level):
    profiles, labels = reference_inputs(logs)
    assert profiles.shape == (16 + 46 + 41, N_BINS)  # the rotated frame and the empty labels in
    got = _cli_json(tmp_path, [str(p) for p in logs], level)
    assert got == _reference(logs, level)


@pytest.mark.parametrize("level", ["bin", "obstacle"])
def test_dataset_and_the_pair_give_the_reference_document(logs, tmp_path, level):
    profiles, labels = reference_inputs(logs)
    np.save(tmp_path / "profiles.npy", profiles)
    obj = np.empty(len(labels), dtype=object)
    obj[:] = labels
    np.save(tmp_path / "labels.npy", obj, allow_pickle=True)
    want = _reference(logs, level)
    pair = ["--profiles", str(tmp_path / "profiles.npy"), "--labels", str(tmp_path / "labels.npy")]
    assert _cli_json(tmp_path, pair, level) == want
    assert _cli_json(tmp_path, ["--dataset", str(tmp_path)], level, "dataset") == want


def test_the_operating_point_is_the_reference_at_that_threshold(logs):
    profiles, labels = load_log_inputs(logs)[:2]
    ref_profiles, ref_labels = reference_inputs(logs)
    assert np.array_equal(profiles, ref_profiles)
    at = 2.5
    doc = evaluate(profiles, labels, ["os:k=0.7"], TOL, operating=[at])
    scores = detectors.score(ref_profiles, "os:k=0.7")
    ((t, d, f),) = reference_bin_points(scores, ref_labels, thresholds=np.array([at]))
    assert doc["detectors"][0]["operating_point"] == {"threshold": t, "pd": d, "pfa": f}


def test_logs_read_apart_and_joined_are_the_logs_read_together(logs):
    import pickle

    parts = [pickle.loads(pickle.dumps(read_log_frames(p))) for p in logs]
    profiles, labels, info = join_log_frames(parts)
    together = load_log_inputs(logs)
    assert np.array_equal(profiles, together[0])
    assert [lab.tolist() for lab in labels] == [lab.tolist() for lab in together[1]]
    assert info["frames_labelled"] == together[2]["frames_labelled"] == 103


def test_the_numpy_paths_give_what_the_kernels_give(logs, monkeypatch):
    from avoid import roc
    from avoid.detectors import cfar_os

    profiles, labels = load_log_inputs(logs)[:2]
    with_kernels = [evaluate(profiles, labels, SPECS, TOL, level=lv) for lv in ("bin", "obstacle")]
    assert roc.HIT_VALUES_KERNEL is not None and cfar_os.KERNEL is not None  # built here
    monkeypatch.setattr(roc, "HIT_VALUES_KERNEL", None)
    monkeypatch.setattr(cfar_os, "KERNEL", None)
    without = [evaluate(profiles, labels, SPECS, TOL, level=lv) for lv in ("bin", "obstacle")]
    assert json.dumps(with_kernels) == json.dumps(without)


@pytest.mark.parametrize(
    "topic, garbage, message",
    [
        (FRAME_TOPIC, b"\x0a\xff", "avoid/radar/front/frame: a RadarFrame payload does not parse"),
        (LABELS_TOPIC, b"\x2a\x05\x01", "Labels: payload does not parse"),
    ],
)
def test_a_corrupt_payload_is_one_line_naming_it(tmp_path, topic, garbage, message):
    from avoid.errors import InputError

    frames, labels = _synthetic(
        Simulator("aisle", seed=1).config, np.random.default_rng(1), 0, 3, 0
    )
    with McapLogger(tmp_path, fsync=False) as log:
        for k, msg in enumerate(m for pair in zip(frames, labels) for m in pair):
            t = FRAME_TOPIC if isinstance(msg, RadarFrame) else LABELS_TOPIC
            kind, payload = wire.encode(msg)
            log.write(
                t,
                kind,
                garbage if (t == topic and k > 2) else payload,
                log_time_ns=k,
                publish_time_ns=k,
                sequence=k,
            )
    with pytest.raises(InputError) as err:
        read_log_frames(log.paths[0])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_logs_scored_apart_give_the_document_of_logs_scored_together(logs):
    import pickle

    from replay.roc import join_contributions, log_contribution

    parts = [pickle.loads(pickle.dumps(log_contribution(p, SPECS))) for p in logs]
    profiles, labels, info, scores = join_contributions(parts, SPECS)
    together = load_log_inputs(logs)
    for level in ("bin", "obstacle"):
        apart = evaluate(profiles, labels, SPECS, TOL, level=level, scores=scores)
        assert apart == evaluate(*together[:2], SPECS, TOL, level=level)
