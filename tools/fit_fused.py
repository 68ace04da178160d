"""Fit the ``fused`` detector's linear score on the validated simulator and write its parameters.

    python tools/fit_fused.py [--layouts 40] [--iterations 60] [--out avoid/detectors/fused_params.py]

About 3 minutes on the 2-core machine of docs/BENCHMARKS.md.

Training data: the ``dense-aisle`` scene only, the regime of the simulator that reproduces the
detector ranking measured on the paper's real data (docs/VALIDATION.md), labelled as that
scene labels (``observed``: every peak the paper's labeller would mark on the measured
profile). ``--layouts`` layouts (seeds ``FIT_SEEDS``), 5 frames each 2 s apart (the design of
tests/module/test_validated_regime.py: layouts, not frames, carry the variety), split into
two training sets. No result, test or benchmark uses these seeds (tools/validate_sim.py:
600-719, 800-899, 1000-1199; docs/choose_default.py: 1300-1379). Never real data.

Two stages, on the features of `avoid.detectors.fused.peak_features` (one row per local
maximum of a profile):

1. **Logistic start.** Target 1 for a peak within the ROC tolerance (5 bins) of a label (the
   protocol counts it as a hit or ignores it), 0 for a peak farther from every label (a false
   alarm). Both classes carry the same total weight, features are standardised, and the
   weighted logistic loss with a small L2 penalty is minimised by L-BFGS (scipy).
2. **Direct search on the measures we report.** Starting from the logistic weights, a seeded
   random-direction hill climb maximises, averaged over the training sets, the mean of P_D at
   P_FA <= 0.5 % (bin level, as the paper scores) and P_D at <= 1 false obstacle per frame
   (obstacle level, what the avoidance acts on). Only the direction of the weights matters to
   a ROC, so the bias is 0 and the weights are scaled to a largest magnitude of 1.

The result is written as a Python module, so the detector needs no file I/O. Its service
threshold is then calibrated like every other spec's (``make thresholds``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avoid.detectors import fused  # noqa: E402
from avoid.roc import _near_mask, obstacle_roc_curve, pd_at_false_per_frame, pd_at_pfa, roc_curve  # noqa: E402
from radar_driver.sim.simulator import Simulator  # noqa: E402

FIT_SEEDS = tuple(range(7001, 7081))
TOLERANCE = 5
WINDOW = {"train": 10, "guard": 5}
SCENE = "dense-aisle"
FRAMES_PER_LAYOUT, FRAME_PERIOD_S = 5, 2.0
N_SETS = 2
PFA = "0.005"
FALSE_PER_FRAME = "1.0"
SEARCH_SEED = 0


def simulate(seeds) -> tuple[np.ndarray, list[np.ndarray]]:
    """Profiles [layouts x frames, bins] and labels of ``SCENE`` over ``seeds``."""
    from radar_driver.sim.scenes import make_scene

    profiles, labels = [], []
    for seed in seeds:
        sim = Simulator(make_scene(SCENE, seed), seed=seed, frame_period_s=FRAME_PERIOD_S)
        for frame, truth in sim.frames(FRAMES_PER_LAYOUT):
            profiles.append(frame.profile)
            labels.append(truth.labels.astype(np.int64))
    return np.stack(profiles).astype(np.float64), labels


def logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-3) -> np.ndarray:
    mean, scale = x.mean(axis=0), x.std(axis=0)
    scale[scale == 0] = 1.0
    z = (x - mean) / scale
    w_pos, w_neg = 0.5 / max(y.sum(), 1), 0.5 / max((~y).sum(), 1)
    sample_w = np.where(y, w_pos, w_neg)
    sign = np.where(y, 1.0, -1.0)

    def loss(theta):
        margin = sign * (z @ theta[:-1] + theta[-1])
        value = np.sum(sample_w * np.logaddexp(0.0, -margin)) + l2 * theta[:-1] @ theta[:-1]
        g = -sample_w * sign / (1.0 + np.exp(margin))
        grad = np.concatenate([z.T @ g + 2 * l2 * theta[:-1], [g.sum()]])
        return value, grad

    res = minimize(loss, np.zeros(z.shape[1] + 1), jac=True, method="L-BFGS-B")
    if not res.success:
        raise SystemExit(f"logistic fit did not converge: {res.message}")
    return res.x[:-1] / scale  # in the features' own units


def mean_pd(sets, weights: np.ndarray) -> float:
    """Mean over the datasets of (P_D at P_FA <= 0.5 % + P_D at <= 1 false obstacle per
    frame) / 2 of the score with these weights."""
    vals = []
    for profiles, is_peak, f, labels in sets:
        s = fused.spread_peak_scores(is_peak, f @ weights)
        by_bin = pd_at_pfa(roc_curve(s, labels, tolerance=TOLERANCE, n_points=100))[PFA]
        by_obstacle = pd_at_false_per_frame(
            obstacle_roc_curve(s, profiles, labels, tolerance=TOLERANCE, n_points=60)
        )[FALSE_PER_FRAME]
        vals.append(0.5 * ((by_bin or 0.0) + (by_obstacle or 0.0)))
    return float(np.mean(vals))


def search(sets, w0: np.ndarray, iterations: int) -> tuple[np.ndarray, float, float]:
    rng = np.random.default_rng(SEARCH_SEED)
    spread = np.concatenate([f for _, _, f, _ in sets]).std(axis=0)
    spread[spread == 0] = 1.0
    w, best = w0.copy(), mean_pd(sets, w0)
    start, step = best, 0.5
    for k in range(iterations):
        d = rng.normal(size=w.size) / spread * np.linalg.norm(w * spread)
        cand = w + step * d
        value = mean_pd(sets, cand)
        if value > best:
            w, best = cand, value
        else:
            step *= 0.97
        print(
            f"\r  search {k + 1}/{iterations}: objective {best:.3f}",
            end="",
            file=sys.stderr,
            flush=True,
        )
    print(file=sys.stderr)
    return w / np.abs(w).max(), start, best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", type=int, default=40, help="layouts (seeds) to train on")
    ap.add_argument("--iterations", type=int, default=60, help="direct-search steps")
    ap.add_argument("--out", default=str(ROOT / "avoid" / "detectors" / "fused_params.py"))
    args = ap.parse_args()
    if not N_SETS <= args.layouts <= len(FIT_SEEDS):
        raise SystemExit(f"--layouts must be in {N_SETS}..{len(FIT_SEEDS)}")
    seeds = FIT_SEEDS[: args.layouts]
    sets, used = [], []
    t0 = time.perf_counter()
    for part in np.array_split(np.array(seeds), N_SETS):
        p, lab = simulate(part.tolist())
        is_peak, f = fused.peak_features(p, **WINDOW)
        sets.append((p, is_peak, f, lab))
        used.append(f"{SCENE}/seeds {part[0]}-{part[-1]}")
        print(
            f"  {used[-1]}: {is_peak.sum()} peaks ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr,
        )
    x = np.concatenate([f for _, _, f, _ in sets])
    # a peak within the ROC tolerance of a label: the protocol's own near-label mask
    y = np.concatenate(
        [_near_mask(lab, is_peak.shape[1], TOLERANCE)[is_peak] for _, is_peak, _, lab in sets]
    )
    w0 = logistic(x, y)
    weights, start, best = search(sets, w0, args.iterations)
    text = f'''"""Fitted parameters of the ``fused`` detector (`avoid.detectors.fused`).

Written by ``{fused.REFIT} --layouts {args.layouts} --iterations {args.iterations}``; do not
edit by hand. Fitted on the validated simulator only: {SCENE}, {args.layouts} layouts of
{FRAMES_PER_LAYOUT} frames (seeds {seeds[0]}-{seeds[-1]}), {len(y)} peaks. Mean training objective (P_D at P_FA
<= 0.5 % and at <= 1 false obstacle per frame, averaged): {start:.3f} with the logistic
start, {best:.3f} after the direct search.
"""

PARAMS = {{
    "features_version": {fused.FEATURES_VERSION!r},
    "features": {list(fused.FEATURES)!r},
    "window": {WINDOW!r},
    "weights": {[round(float(v), 8) for v in weights]!r},
    "bias": 0.0,
    "fit_seeds": {list(seeds)!r},
}}
'''
    Path(args.out).write_text(text)
    print(
        f"weights {dict(zip(fused.FEATURES, np.round(weights, 3)))}; training objective "
        f"{start:.3f} -> {best:.3f}; wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
