"""Benchmark of ROC scoring: the sweep (avoid/roc.py), and ``avoid roc`` on flight logs.

1. The sweep: 8 families x >= 50 thresholds, 100 x 254 bins. Times scoring + `roc_curve` for
   ``ca go so os or tsln cha safa`` (train=10, guard=5) on simulated profiles with 10 labels
   per frame, against a baseline in the same process: the same scores and thresholds, with a
   per-threshold, per-frame Hungarian `match_frame` loop. Checks the two give identical
   curves, prints the ratio, and fails (exit 1) when the sweep exceeds 3 s.
2. Logs: ``avoid roc LOG...`` in process, reading included (`replay.roc.load_log_inputs`, then
   `avoid.roc.evaluate` with the service's operating point, as the CLI runs them), for
   ``os:k=0.7``, ``peaks`` and ``safa``, against a baseline in the same process: the reader
   of the earlier main (below: every message of the channels through the mcap library, each
   RadarFrame parsed whole by protobuf and its profile copied from the repeated field, each
   Labels decoded) and the sweep and OS-CFAR without the compiled kernels (their numpy and
   Python paths, main's algorithms). Checks the two documents are equal, prints frames/s and
   the ratio. The logs are ``--logs`` (files or directories), or made here (``avoid run
   --source sim:aisle,frames=N,realtime=0``, ``--make-logs`` of ``--frames-per-log``).

    python bench/bench_roc.py [--frames 100] [--bins 254] [--seed 0]
                              [--logs LOG ... | --make-logs 2 --frames-per-log 400] [--repeats 3]
"""

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


import numpy as np  # noqa: E402

from avoid import roc, wire  # noqa: E402
from avoid.detectors import cfar_os, score  # noqa: E402
from avoid.roc import (  # noqa: E402
    _near_mask,
    check_labels,
    choose_thresholds,
    evaluate,
    match_frame,
    roc_curve,
)
from replay.reader import expand_paths, open_log, parse_frame, require_topics  # noqa: E402
from replay.roc import load_log_inputs, service_thresholds  # noqa: E402

FAMILIES = ("ca", "go", "so", "os", "or", "tsln", "cha", "safa")
BUDGET_S = 3.0


def simulate(n_frames: int, n_bins: int, seed: int, n_labels: int = 10):
    """Rayleigh clutter plus ``n_labels`` echoes per frame (some closer than the tolerance)."""
    rng = np.random.default_rng(seed)
    profiles = rng.rayleigh(0.05, (n_frames, n_bins))
    labels = []
    for f in range(n_frames):
        lab = np.sort(rng.choice(n_bins, n_labels, replace=False))
        profiles[f, lab] += rng.uniform(0.03, 1.0, n_labels)
        labels.append(lab)
    return profiles, labels


def naive_curve(scores, labels, thresholds, tolerance=5):
    """Baseline: `match_frame` (Hungarian) for every threshold and frame."""
    n_bins = scores.shape[1]
    labelled = {f for f, lab in enumerate(labels) if lab.size}
    points = []
    for t in thresholds:
        pd, pfa = [], []
        for f, lab in enumerate(labels):
            hits, fa = match_frame(np.flatnonzero(scores[f] > t), lab, tolerance)
            pfa.append(fa / n_bins)
            if f in labelled:
                pd.append(hits / lab.size)
        points.append((float(t), float(np.mean(pd)), float(np.mean(pfa))))
    return points


LOG_SPECS = ("os:k=0.7", "peaks", "safa")


def baseline_log_inputs(paths):
    """The reader of the earlier main: every message of the frame and labels channels through
    the mcap library, RadarFrames parsed whole, Labels decoded, joined by key."""
    files = expand_paths(paths)
    profiles_by_key, found, frames_read = {}, [], 0
    for path in files:
        with open_log(path) as log:
            frame_topics = require_topics(log, "RadarFrame", "avoid roc")
            labels_topics = {t.rsplit("/", 1)[0] + "/labels" for t in frame_topics}
            for m in log.messages(frame_topics + sorted(labels_topics & set(log.topics))):
                radar = m.topic.rsplit("/", 2)[-2]
                if m.message_type == "RadarFrame":
                    pb = parse_frame(m.payload, f"{path}: {m.topic}")
                    profiles_by_key[(radar, pb.seq, pb.t_sample_ns)] = np.array(
                        pb.profile, np.float32
                    )
                    frames_read += 1
                else:
                    lab = wire.decode("Labels", m.payload)
                    found.append(((radar, lab.seq, lab.t_sample_ns), np.asarray(lab.bins)))
    rows = [(profiles_by_key[k], lab) for k, lab in found if k in profiles_by_key]
    profiles = np.stack([r for r, _ in rows])
    return profiles, check_labels([lab for _, lab in rows], *profiles.shape)


def baseline_roc(paths, spec):
    kernels = roc.HIT_VALUES_KERNEL, cfar_os.KERNEL
    roc.HIT_VALUES_KERNEL = cfar_os.KERNEL = None  # the Python and numpy paths
    try:
        profiles, labels = baseline_log_inputs(paths)
        return evaluate(profiles, labels, [spec], 5, operating=service_thresholds([spec]))
    finally:
        roc.HIT_VALUES_KERNEL, cfar_os.KERNEL = kernels


def new_roc(paths, spec):
    profiles, labels, _ = load_log_inputs(paths)
    return evaluate(profiles, labels, [spec], 5, operating=service_thresholds([spec]))


def make_logs(directory: Path, n_logs: int, frames: int) -> list[Path]:
    """``n_logs`` logs of the service's default flight, ``frames`` frames each."""
    out = []
    for seed in range(1, n_logs + 1):
        target = directory / f"log{seed}"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "avoid.cli",
                "run",
                "--source",
                f"sim:aisle,seed={seed},frames={frames},realtime=0",
                "--set",
                f"log.dir={target}",
                "--set",
                "zenoh.enabled=false",
                "--mavlink",
                "udpout:127.0.0.1:9",
            ],
            check=True,
            capture_output=True,
        )
        out += sorted(target.glob("*.mcap"))
    return out


def bench_logs(paths, repeats: int) -> bool:
    n_frames = load_log_inputs(paths)[2]["frames_labelled"]
    print(f"avoid roc on {len(paths)} log(s), {n_frames} labelled frames, reading included")
    print(f"  {'detector':10} {'baseline':>16} {'new':>16}  {'ratio':>6}  same document")
    ok = True
    for spec in LOG_SPECS:
        same = baseline_roc(paths, spec) == new_roc(paths, spec)
        t_old = _common.best_time(lambda s=spec: baseline_roc(paths, s), max(1, repeats // 2))
        t_new = _common.best_time(lambda s=spec: new_roc(paths, s), repeats)
        print(
            f"  {spec:10} {n_frames / t_old:9.0f} frames/s {n_frames / t_new:9.0f} frames/s "
            f"{t_old / t_new:6.1f}x  {'yes' if same else 'NO'}"
        )
        ok &= same
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--bins", type=int, default=254)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--logs", nargs="+", help="labelled MCAP logs (default: made here)")
    parser.add_argument("--make-logs", type=int, default=2)
    parser.add_argument("--frames-per-log", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if not sweep(args):
        return 1
    if args.logs:
        return 0 if bench_logs(expand_paths(args.logs), args.repeats) else 1
    with tempfile.TemporaryDirectory() as tmp:
        paths = make_logs(Path(tmp), args.make_logs, args.frames_per_log)
        return 0 if bench_logs(paths, args.repeats) else 1


def sweep(args) -> bool:
    profiles, labels = simulate(args.frames, args.bins, args.seed)
    labels = check_labels(labels, args.frames, args.bins)
    specs = [f"{name}:train=10,guard=5" for name in FAMILIES]
    score(profiles, specs[0])  # warm-up: imports and first-call overheads

    t0 = time.perf_counter()
    all_scores = [score(profiles, spec) for spec in specs]
    t_score = time.perf_counter() - t0
    t0 = time.perf_counter()
    curves = [roc_curve(s, labels) for s in all_scores]
    t_sweep = time.perf_counter() - t0

    far = ~_near_mask(labels, args.bins, 5)
    t0 = time.perf_counter()
    baseline = [naive_curve(s, labels, choose_thresholds(s, far)) for s in all_scores]
    t_naive = time.perf_counter() - t0

    n_points = [len(c) for c in curves]
    same = all(
        len(a) == len(b) and np.allclose(np.array(a), np.array(b), rtol=0, atol=1e-12)
        for a, b in zip(curves, baseline)
    )
    total = t_score + t_sweep
    print(
        f"ROC sweep: {len(specs)} detectors x {min(n_points)}..{max(n_points)} thresholds on "
        f"{args.frames} frames x {args.bins} bins, 10 labels per frame"
    )
    print(f"  scoring                 {t_score:8.3f} s")
    print(f"  sweep (fast)            {t_sweep:8.3f} s")
    print(f"  sweep (naive Hungarian) {t_naive:8.3f} s")
    print(
        f"  speed-up of the sweep   {t_naive / t_sweep:8.1f} x   "
        f"(scoring + sweep: {(t_score + t_naive) / total:.1f} x)"
    )
    print(f"  identical curves        {'yes' if same else 'NO'}")
    ok = total <= BUDGET_S and same and min(n_points) >= 50
    print(
        f"  scoring + sweep         {total:8.3f} s  <= {BUDGET_S:.0f} s: {'PASS' if ok else 'FAIL'}"
    )
    return ok


if __name__ == "__main__":
    sys.exit(main())
