"""Fit the ``fused`` detector's linear score on simulated data and write its parameters.

    python docs/fit_fused.py [--frames 300] [--iterations 60] [--out avoid/detectors/fused_params.py]

About 5 minutes on the 2-core machine of docs/BENCHMARKS.md (2 to simulate, 3 to search).

Training data: the simulator's ``aisle`` scene (labelled like docs/make_results.py: every
significant peak of the noise-free profile, multipath included) at difficulties 0.5, 1 and 2
(docs/CALIBRATION.md), so that the model does not learn one clutter density, and its
``people`` scene (direct echoes), on the seeds in ``FIT_SEEDS`` only. No result, test or
benchmark uses these seeds (docs/make_results.py and docs/make_results_beyond.py use
2021-2041, 3021-3022 and 4000+, docs/calibrate_aisle.py 100-119 and 300-319, the tests single
digits), so every number reported for ``fused`` is on held-out data.

Two stages, on the features of `avoid.detectors.fused.peak_features` (one row per local
maximum of a profile):

1. **Logistic start.** Target 1 for a peak within the ROC tolerance (5 bins) of a label (the
   protocol counts it as a hit or ignores it), 0 for a peak farther from every label (a false
   alarm). Both classes carry the same total weight, features are standardised, and the
   weighted logistic loss with a small L2 penalty is minimised by L-BFGS (scipy).
2. **Direct search on the measures we report.** The logistic loss weighs every peak, but the
   ROC at a low false-alarm rate only looks at the strongest false alarms. Starting from the
   logistic weights, a seeded random-direction hill climb maximises, averaged over the
   training datasets, the mean of two measures of `replay.roc`: P_D at P_FA <= 0.5 % (bin
   level, as the paper scores) and P_D at <= 1 false obstacle per frame (obstacle level,
   what the avoidance acts on). The bin level alone gives a score that ranks the flank
   peaks of a strong echo high, which costs half the obstacle-level P_D. The steps are scaled
   by each feature's spread and shrink on every rejected step; ``--iterations`` steps. Only the direction of the weights matters to a ROC, so the bias is
   0 and the weights are scaled to a largest magnitude of 1.

The result is written as a Python module, so the detector needs no file I/O.

Last, the script prints the threshold the service uses (``detector.threshold``): the highest
P_D at <= 1 false obstacle per frame on a validation flight, ``aisle`` seed
``VALIDATION_SEED`` at the calibrated difficulty, which neither the fit nor any result uses.
``--threshold-only`` prints it for the shipped parameters without refitting.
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
from radar_driver.sim.simulator import Simulator  # noqa: E402
from replay.roc import (_near_mask, obstacle_roc_curve, pd_at_false_per_frame,  # noqa: E402
                        pd_at_pfa, roc_curve)

FIT_SEEDS = (7001, 7002, 7003)
TOLERANCE = 5
WINDOW = {"train": 10, "guard": 5}
DATASETS = (
    ("aisle", dict(label_mode="peak", label_multipath=True, label_snr_db=10.0), (0.5, 1.0, 2.0)),
    ("people", dict(), (1.0,)),
)
PFA = "0.005"
FALSE_PER_FRAME = "1.0"
SEARCH_SEED = 0
VALIDATION_SEED = 5001


def simulate(scene: str, seed: int, frames: int, difficulty: float, kwargs: dict):
    extra = {} if difficulty == 1.0 else {"difficulty": difficulty}
    sim = Simulator(scene, seed=seed, **kwargs, **extra)
    made = [sim.frame(i) for i in range(frames)]
    return (np.stack([f.profile for f, _ in made]).astype(np.float64),
            [t.labels.astype(np.int64) for _, t in made])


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
        by_obstacle = pd_at_false_per_frame(obstacle_roc_curve(
            s, profiles, labels, tolerance=TOLERANCE, n_points=60))[FALSE_PER_FRAME]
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
        print(f"\r  search {k + 1}/{iterations}: objective {best:.3f}", end="",
              file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return w / np.abs(w).max(), start, best


def service_threshold(frames: int) -> None:
    """Print the threshold of the shipped model at <= 1 false obstacle per frame on the
    validation flight (module docstring)."""
    from avoid.detectors import score

    p, lab = simulate("aisle", VALIDATION_SEED, frames, 1.0, DATASETS[0][1])
    points = obstacle_roc_curve(score(p, "fused"), p, lab, tolerance=TOLERANCE, n_points=300)
    ok = [pt for pt in points if pt[2] <= float(FALSE_PER_FRAME)]
    t, pd, fpf = max(ok, key=lambda pt: pt[1])
    print(f"service threshold: {t:.2f} (validation aisle seed {VALIDATION_SEED}: P_D {pd:.3f} "
          f"at {fpf:.2f} false obstacles per frame)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames per dataset and seed")
    ap.add_argument("--iterations", type=int, default=60, help="direct-search steps")
    ap.add_argument("--out", default=str(ROOT / "avoid" / "detectors" / "fused_params.py"))
    ap.add_argument("--threshold-only", action="store_true",
                    help="only print the service threshold of the shipped parameters")
    args = ap.parse_args()
    if args.threshold_only:
        service_threshold(args.frames)
        return 0
    sets, used = [], []
    t0 = time.perf_counter()
    for scene, kwargs, difficulties in DATASETS:
        for difficulty in difficulties:
            for seed in FIT_SEEDS:
                p, lab = simulate(scene, seed, args.frames, difficulty, kwargs)
                is_peak, f = fused.peak_features(p, **WINDOW)
                sets.append((p, is_peak, f, lab))
                used.append(f"{scene}@{difficulty:g}/seed {seed}")
                print(f"  {used[-1]}: {is_peak.sum()} peaks ({time.perf_counter() - t0:.0f} s)",
                      file=sys.stderr)
    x = np.concatenate([f for _, _, f, _ in sets])
    # a peak within the ROC tolerance of a label: the protocol's own near-label mask
    y = np.concatenate([_near_mask(lab, is_peak.shape[1], TOLERANCE)[is_peak]
                        for _, is_peak, _, lab in sets])
    w0 = logistic(x, y)
    weights, start, best = search(sets, w0, args.iterations)
    text = f'''"""Fitted parameters of the ``fused`` detector (`avoid.detectors.fused`).

Written by ``{fused.REFIT} --frames {args.frames} --iterations {args.iterations}``; do not edit
by hand. Fitted on {len(used)} simulated datasets ({", ".join(sorted({u.split("/")[0] for u in used}))};
seeds {", ".join(map(str, FIT_SEEDS))}), {len(y)} peaks. Mean training objective (P_D at P_FA
<= 0.5 % and at <= 1 false obstacle per frame, averaged): {start:.3f} with the logistic
start, {best:.3f} after the direct search.
"""

PARAMS = {{
    "features_version": {fused.FEATURES_VERSION!r},
    "features": {list(fused.FEATURES)!r},
    "window": {WINDOW!r},
    "weights": {[round(float(v), 8) for v in weights]!r},
    "bias": 0.0,
    "fit_seeds": {list(FIT_SEEDS)!r},
}}
'''
    Path(args.out).write_text(text)
    print(f"weights {dict(zip(fused.FEATURES, np.round(weights, 3)))}; training objective "
          f"{start:.3f} -> {best:.3f}; wrote {args.out}")
    if Path(args.out).resolve() == Path(fused.__file__).with_name("fused_params.py").resolve():
        import importlib

        from avoid.detectors import fused_params

        importlib.reload(fused_params)
        service_threshold(args.frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
