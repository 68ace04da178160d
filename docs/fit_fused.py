"""Fit the ``fused`` detector's logistic model on simulated data and write its parameters.

    python docs/fit_fused.py [--frames 300] [--out avoid/detectors/fused_params.py]

Training data: the simulator's ``aisle`` scene (labelled like
docs/make_results.py: every significant peak of the noise-free profile, multipath included)
and its ``people`` scene (direct echoes), on the seeds in ``FIT_SEEDS`` only. No result, test
or benchmark uses these seeds (docs/make_results.py uses 2021-2024 and 4000+, the tests
single-digit seeds), so every number reported for ``fused`` is on held-out data.

The ``aisle`` data cover difficulties 0.5, 1 and 2 (docs/CALIBRATION.md), so the model does
not learn one clutter density.

Per local maximum of a profile: the features of `avoid.detectors.fused.peak_features`;
target 1 for a peak within the ROC tolerance (5 bins) of a label (the protocol counts it as
a hit or ignores it, never as a false alarm), 0 for a peak farther from every label (a false
alarm). Both classes carry the same total weight; features are standardised for the fit and
the weights written back in the features' own units; the weighted logistic loss with a small
L2 penalty is minimised by L-BFGS (scipy). The result is written as a Python module, so the
detector needs no file I/O.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avoid.detectors import fused  # noqa: E402
from radar_driver.sim.simulator import Simulator  # noqa: E402

FIT_SEEDS = (7001, 7002, 7003)
TOLERANCE = 5
WINDOW = {"train": 10, "guard": 5, "D": 15}
DATASETS = (
    ("aisle", dict(label_mode="peak", label_multipath=True, label_snr_db=10.0), (0.5, 1.0, 2.0)),
    ("people", dict(), (1.0,)),
)


def simulate(scene: str, seed: int, frames: int, difficulty: float, kwargs: dict):
    extra = {} if difficulty == 1.0 else {"difficulty": difficulty}
    sim = Simulator(scene, seed=seed, **kwargs, **extra)
    made = [sim.frame(i) for i in range(frames)]
    return (np.stack([f.profile for f, _ in made]).astype(np.float64),
            [t.labels.astype(np.int64) for _, t in made])


def training_rows(profiles, labels):
    is_peak, f = fused.peak_features(profiles, **WINDOW)
    near = np.zeros(is_peak.shape, dtype=bool)
    for i, lab in enumerate(labels):
        for b in lab:
            near[i, max(b - TOLERANCE, 0): b + TOLERANCE + 1] = True
    return f, near[is_peak]


def fit(x: np.ndarray, y: np.ndarray, l2: float = 1e-3):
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
        raise SystemExit(f"fit did not converge: {res.message}")
    weights = res.x[:-1] / scale  # back to the features' own units
    return weights, float(res.x[-1] - mean @ weights), float(res.fun)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames per dataset and seed")
    ap.add_argument("--out", default=str(ROOT / "avoid" / "detectors" / "fused_params.py"))
    args = ap.parse_args()
    xs, ys, used = [], [], []
    for scene, kwargs, difficulties in DATASETS:
        for difficulty in difficulties:
            for seed in FIT_SEEDS:
                p, lab = simulate(scene, seed, args.frames, difficulty, kwargs)
                x, y = training_rows(p, lab)
                xs.append(x)
                ys.append(y)
                used.append(f"{scene}@{difficulty:g}/seed {seed}")
                print(f"  {used[-1]}: {y.sum()} positive, {(~y).sum()} negative peaks",
                      file=sys.stderr)
    x, y = np.concatenate(xs), np.concatenate(ys)
    weights, bias, loss = fit(x, y)
    text = f'''"""Fitted parameters of the ``fused`` detector (`avoid.detectors.fused`).

Written by ``{fused.REFIT} --frames {args.frames}``; do not edit by hand. Fitted on
{len(used)} simulated datasets ({", ".join(sorted({u.split("/")[0] for u in used}))}; seeds
{", ".join(map(str, FIT_SEEDS))}), {int(y.sum())} positive and {int((~y).sum())} negative peaks;
weighted logistic loss {loss:.4f}.
"""

PARAMS = {{
    "features_version": {fused.FEATURES_VERSION!r},
    "features": {list(fused.FEATURES)!r},
    "window": {WINDOW!r},
    "weights": {[round(float(v), 8) for v in weights]!r},
    "bias": {round(bias, 8)!r},
    "fit_seeds": {list(FIT_SEEDS)!r},
}}
'''
    Path(args.out).write_text(text)
    print(f"weights {dict(zip(fused.FEATURES, np.round(weights, 3)))}, bias {bias:.3f}; "
          f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
