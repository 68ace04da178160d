"""Benchmark of the ROC sweep (avoid/roc.py): 8 families x >= 50 thresholds, 100 x 254 bins.

Times scoring + `roc_curve` for ``ca go so os or tsln cha safa`` (train=10, guard=5) on
simulated profiles with 10 labels per frame, against a baseline in the same process: the same
scores and thresholds, with a per-threshold, per-frame Hungarian `match_frame` loop. Checks the
two give identical curves, prints the ratio, and fails (exit 1) when the sweep exceeds 3 s.

    python bench/bench_roc.py [--frames 100] [--bins 254] [--seed 0]
"""

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402


import numpy as np  # noqa: E402

from avoid.detectors import score  # noqa: E402
from avoid.roc import (  # noqa: E402
    _near_mask,
    check_labels,
    choose_thresholds,
    match_frame,
    roc_curve,
)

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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--bins", type=int, default=254)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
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
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
