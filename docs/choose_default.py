"""Choose the service's default detector on what transfers to real radars.

    python docs/choose_default.py [--layouts 40] [--frames 300] [--json docs/results/default.json]

About 3 minutes on the 2-core machine of docs/BENCHMARKS.md. Prints the table of README's
"Detectors" section and writes the JSON.

Every candidate is scored on held-out data only (no seed here is used to fit ``fused``,
tools/fit_fused.py, or to validate the simulator, tools/validate_sim.py):

- ``dense-aisle``: the regime validated against the paper's real data (docs/VALIDATION.md),
  labelled as that regime labels; ``--layouts`` layouts (seeds 1300-), 5 frames each 2 s apart;
- ``aisle``: the calibrated aisle flight (seed 2021), every significant peak with a target
  echo labelled (docs/make_results.py);
- ``people``: a static radar, two people walking (seed 2022), their direct echoes labelled.

Measures, per scene: P_D at P_FA <= 0.5 % (bin level, the paper's protocol) and P_D at <= 1
false obstacle per frame (obstacle level, `avoid roc --level obstacle`); these two sweep the
threshold. Then what the service flies: the spec's calibrated threshold at ``detector.pfa``
= 1e-3 (`avoid.detectors.thresholds`, exponential noise: the simulator's profiles), its bin
P_D and its false alarms per frame (detections farther than the tolerance from every label)
on ``dense-aisle``; and its false alarms per 256 noise-only bins on held-out profiles of each
calibrated noise kind.

The rule, in this order:

1. the service must be able to fly it: a calibrated threshold for every noise kind (else
   ``detector.pfa`` cannot set it), and at that threshold on the validated regime a P_D of
   at least ``MIN_SERVICE_PD`` with at most ``MAX_FALSE_PER_FRAME`` false alarm per frame,
   and at most ``MAX_NOISE_FA`` false alarm per 256 noise-only bins of each kind (the real
   TI capture's target is 0.5 per frame in its ~66 noise-only bins);
2. among those, the best *worst case*: the minimum over the six swept measures of its P_D
   over the best P_D of any candidate on that measure (1.0: never behind). Ties within 0.01
   go to the higher service P_D.

A detector that ranks well when swept but whose calibrated threshold detects almost nothing
(``peaks``, ``fused``: scores relative to the frame's maximum, whose noise-only calibration
puts the threshold near the top noise peak) fails step 1: a ROC sweep picks its threshold
after the fact, the service cannot.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avoid.detectors import score  # noqa: E402
from avoid.detectors import thresholds as th  # noqa: E402
from avoid.roc import obstacle_roc_curve, pd_at_false_per_frame, pd_at_pfa, roc_curve  # noqa: E402
from radar_driver.sim.scenes import make_scene  # noqa: E402
from radar_driver.sim.simulator import Simulator  # noqa: E402

CANDIDATES = (
    "peaks",
    "peaks:mode=mean",
    "peaks:mode=floor",
    "peaks:mode=log",
    "peaks:mode=rel",
    "fused",
    "safa",
    "ca:peak=1",
    "go",
    "go:peak=1",
    "cha:m=0.4",
    "os",
)
TOLERANCE = 5
PFA = 1e-3
DENSE_SEEDS = tuple(range(1300, 1380))
AISLE_LABELS = dict(label_mode="peak", label_multipath=True, label_snr_db=10.0)
NOISE_SEED, NOISE_PROFILES = 4242, 400
MIN_SERVICE_PD, MAX_FALSE_PER_FRAME, MAX_NOISE_FA = 0.4, 1.0, 0.5


def dense_aisle(layouts: int):
    profiles, labels = [], []
    for seed in DENSE_SEEDS[:layouts]:
        sim = Simulator(make_scene("dense-aisle", seed), seed=seed, frame_period_s=2.0)
        for frame, truth in sim.frames(5):
            profiles.append(frame.profile)
            labels.append(truth.labels.astype(np.int64))
    return np.stack(profiles).astype(np.float64), labels


def flight(scene: str, seed: int, frames: int, **kwargs):
    sim = Simulator(make_scene(scene, seed), seed=seed, **kwargs)
    made = list(sim.frames(frames))
    return (
        np.stack([f.profile for f, _ in made]).astype(np.float64),
        [t.labels.astype(np.int64) for _, t in made],
    )


def swept(s: np.ndarray, profiles: np.ndarray, labels) -> tuple[float, float]:
    by_bin = pd_at_pfa(roc_curve(s, labels, tolerance=TOLERANCE, n_points=150))["0.005"]
    by_obstacle = pd_at_false_per_frame(
        obstacle_roc_curve(s, profiles, labels, tolerance=TOLERANCE, n_points=80)
    )["1.0"]
    return float(by_bin or 0.0), float(by_obstacle or 0.0)


def at_threshold(s: np.ndarray, labels, t: float) -> tuple[float, float]:
    """Bin P_D and false alarms per frame at threshold ``t``."""
    points = roc_curve(s, labels, tolerance=TOLERANCE, thresholds=np.array([t]))
    _, pd, pfa = points[0]
    return float(pd), float(pfa) * s.shape[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", type=int, default=40)
    ap.add_argument("--frames", type=int, default=300, help="frames of aisle and people")
    ap.add_argument("--json", default=str(ROOT / "docs" / "results" / "default.json"))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    scenes = {
        "dense-aisle": dense_aisle(args.layouts),
        "aisle": flight("aisle", 2021, args.frames, **AISLE_LABELS),
        "people": flight("people", 2022, args.frames),
    }
    noise = {k: th.noise_profiles(k, NOISE_PROFILES, NOISE_SEED) for k in th.NOISE_KINDS}
    print(f"simulated in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    rows = {}
    for spec in CANDIDATES:
        row = {}
        for name, (p, lab) in scenes.items():
            row[name] = swept(score(p, spec), p, lab)
        try:
            thr = {k: th.calibrated_threshold(spec, PFA, k) for k in th.NOISE_KINDS}
        except th.ThresholdError as exc:
            thr, row["refused"] = None, str(exc)
        if thr is not None:
            p, lab = scenes["dense-aisle"]
            row["service"] = at_threshold(score(p, spec), lab, thr["exponential"])
            row["noise_fa_per_256"] = {
                k: float((score(n, spec) > thr[k]).sum(axis=1).mean() * 256 / n.shape[1])
                for k, n in noise.items()
            }
            row["threshold"] = thr
        rows[spec] = row
        print(f"  {spec}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    keys = [(name, level) for name in scenes for level in (0, 1)]
    best = {k: max(rows[s][k[0]][k[1]] for s in CANDIDATES) for k in keys}
    for row in rows.values():
        row["worst_ratio"] = min(
            row[n][lv] / best[(n, lv)] if best[(n, lv)] else 1.0 for n, lv in keys
        )
    for row in rows.values():
        row["flies"] = (
            "service" in row
            and row["service"][0] >= MIN_SERVICE_PD
            and row["service"][1] <= MAX_FALSE_PER_FRAME
            and max(row["noise_fa_per_256"].values()) <= MAX_NOISE_FA
        )
    eligible = [s for s in CANDIDATES if rows[s]["flies"]]
    if not eligible:
        raise SystemExit("no candidate passes step 1 of the rule")
    top = max(rows[s]["worst_ratio"] for s in eligible)
    near = [s for s in eligible if rows[s]["worst_ratio"] >= top - 0.01]
    choice = max(near, key=lambda s: rows[s]["service"][0])
    doc = {
        "pfa": PFA,
        "tolerance": TOLERANCE,
        "dense_aisle_seeds": list(DENSE_SEEDS[: args.layouts]),
        "frames": args.frames,
        "rows": rows,
        "choice": choice,
    }
    Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    print(table(rows, choice))
    return 0


def table(rows: dict, choice: str) -> str:
    head = (
        "| detector | dense-aisle bin / obstacle | aisle bin / obstacle | people bin / "
        "obstacle | worst / best | service (pfa 1e-3) on dense-aisle: P_D, false per "
        "frame | noise-only false per 256 bins (exp / logn / TI) | flies |"
    )
    lines = [head, "|" + "---|" * 8]
    for spec, r in rows.items():
        name = f"**`{spec}`**" if spec == choice else f"`{spec}`"
        cells = [f"{r[n][0]:.2f} / {r[n][1]:.2f}" for n in ("dense-aisle", "aisle", "people")]
        if "service" in r:
            svc = f"{r['service'][0]:.2f}, {r['service'][1]:.2f}"
            fa = " / ".join(f"{r['noise_fa_per_256'][k]:.2f}" for k in th.NOISE_KINDS)
        else:
            svc, fa = "no calibrated threshold", "-"
        lines.append(
            f"| {name} | " + " | ".join(cells) + f" | {r['worst_ratio']:.2f} | {svc} | "
            f"{fa} | {'yes' if r['flies'] else 'no'} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
