"""Validate the ``dense-aisle`` scene against the detector ranking on the paper's real data.

    python tools/validate_sim.py            # the report on the held-out seeds (about 1 minute)
    python tools/validate_sim.py --fit --passes 2   # the search (calibration seeds), then the report

Ground truth (``REAL``): P_D at P_FA <= 0.5 % and <= 1 % of eight detector specs on the paper's
real AWR1443 data (100 indoor profiles, 1,095 visual labels, 10-17 per profile), scored with
this repo's protocol (`avoid.roc.evaluate`, 5-bin tolerance). Only those aggregate numbers,
the label count and what the paper says of its data are used; no real profile is read.

Protocol:

- a simulated *dataset* is ``LAYOUTS_PER_DATASET`` (4) seeds, each a layout of the scene,
  ``FRAMES_PER_SEED`` (25) frames each, ``FRAME_PERIOD_S`` (0.4 s) apart along the approach:
  100 profiles, like the real set (several approaches toward shelves, benches and chairs);
- calibration seeds ``CAL_SEEDS`` (600-607, two datasets pooled) and ``REFINE_SEEDS``
  (600-719) for the search; held-out
  seeds ``HELD_OUT`` (800-819, five datasets) and ``SPREAD_SEEDS`` (1000-1199) for the report;
  the test (``tests/module/test_validated_regime.py``) uses 820-899. No other result or test
  uses them
  (tools/calibrate_aisle.py: 100-119, 300-319; docs/make_results.py: 2021-2024, +1000, 4000+;
  tools/fit_fused.py: 7001-7003; the other tests: single digits and 300-315);
- search (``--fit``): a coordinate search over the physical knobs of ``GRID``, each in turn,
  the others held, ``--passes`` sweeps; for every scene candidate, every labeller setting of
  ``LABEL_GRID`` (the profiles do not change with it, only the labels); loss =
  sum over the four main specs of ((P_D - real) / tolerance)^2, plus the label count term
  ((mean labels per profile - 10.95) / 1)^2, plus ((violation) / 0.02)^2 for each broken pair
  of the order peaks > safa > os, cha, plus ((fraction of profiles with a label count
  outside 10-17) / 0.3)^2. A candidate replaces the best only if it lowers the loss by more
  than ``MIN_GAIN``. A second stage (``REFINE``) then sweeps the receiver noise level on
  120 layouts of 5 frames (``REFINE_SEEDS``, 600-719), the labeller re-chosen for each;
- report: every spec of ``REAL`` on each held-out dataset; the table gives the mean over the
  five datasets and the spread (standard deviation) between them, which is the sampling
  spread of one 100-profile dataset, i.e. of the real numbers themselves.

Writes ``docs/results/validation.json``; prints the markdown table of docs/VALIDATION.md.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avoid.detectors import score  # noqa: E402
from avoid.roc import pd_at_pfa, roc_curve  # noqa: E402
from radar_driver.sim.scenes import make_scene  # noqa: E402
from radar_driver.sim.simulator import Simulator, labeller_rng, observed_peaks  # noqa: E402

SCENE = "dense-aisle"
FRAMES_PER_SEED = 25
FRAME_PERIOD_S = 0.4
LAYOUTS_PER_DATASET = 4
CAL_SEEDS = tuple(range(600, 608))
HELD_OUT = tuple(range(800, 820))
#: The test's design: many layouts, few frames each (the P_D of a layout's frames are
#: correlated, so layouts, not frames, set the spread), the same 10 s of flight.
TEST_SEEDS = tuple(range(820, 900))
TEST_FRAMES_PER_SEED, TEST_FRAME_PERIOD_S = 5, 2.0
#: Seeds of five more sets of the test's design, of ``SPREAD_LAYOUTS`` layouts each, to
#: measure its spread (the test's 80 layouts: that sd / sqrt(2), the layouts are independent).
SPREAD_SEEDS = tuple(range(1000, 1200))
SPREAD_LAYOUTS = 40

#: P_D at P_FA <= 0.5 % and <= 1 % on the paper's real data (this repo's protocol).
REAL = {
    "peaks": (0.915, 0.966),
    "ca:peak=1": (0.746, 0.850),
    "safa:D=9,train=10,guard=5": (0.729, 0.863),
    "fused": (0.679, 0.774),
    "go": (0.609, 0.730),
    "os:k=0.7,train=10,guard=5": (0.606, 0.739),
    "cha:m=0.4": (0.598, 0.770),
    "safa:D=15,quant=slots": (0.043, 0.855),
}
#: The four reproduced at P_FA <= 0.5 %: target and tolerance. The paper's own reference code
#: gives 0.78 for its detector on the same data (0.729 is this repo's port of it).
MAIN = {
    "peaks": (0.91, 0.05),
    "safa:D=9,train=10,guard=5": (0.78, 0.07),
    "os:k=0.7,train=10,guard=5": (0.60, 0.07),
    "cha:m=0.4": (0.60, 0.07),
}
REAL_LABELS_PER_PROFILE = 10.95  # 1,095 labels over 100 profiles, 10-17 each

#: Scene knobs searched (the scene's other parameters keep their defaults).
GRID = {
    "n_objects": [15, 20, 25, 30, 40],
    "rcs_dbsm": [(-20.0, 0.0), (-15.0, 0.0), (-10.0, 0.0), (-15.0, 5.0)],
    "range_m": [(2.0, 9.0), (3.0, 9.0), (3.0, 12.0), (2.0, 7.0)],
    "snr_db": [44.0, 48.0, 52.0, 56.0],
    "floor_sigma0": [0.003, 0.01, 0.03],
}
LABEL_GRID = {
    "label_prominence_db": [4.0, 5.0, 6.0, 8.0],
    "label_level_db": [-19.0, -20.0, -21.0, -22.0, -23.0],
    "label_jitter_db": [1.0, 2.0, 3.0],
}
MIN_GAIN = 0.05
#: Second stage: the receiver noise level, the knob the CFARs' P_D moves most with, over a
#: finer grid, on the test's design (many layouts, few frames: layouts set the spread) with
#: 120 layouts: the first stage's 8 layouts leave a noise of ~0.05 on the CFARs' P_D, the
#: size of its last steps; 120 layouts of 5 frames, ~0.02.
REFINE = {"snr_db": [46.0, 47.0, 48.0, 50.0]}
REFINE_SEEDS = tuple(range(600, 720))


def simulate(
    scene_params: dict,
    seeds,
    frames_per_seed: int = FRAMES_PER_SEED,
    frame_period_s: float = FRAME_PERIOD_S,
):
    """Profiles float32 [frames_per_seed, L] and the simulator's labels, per seed."""
    profiles, labels = [], []
    for seed in seeds:
        sim = Simulator(
            make_scene(SCENE, seed, **scene_params), seed=seed, frame_period_s=frame_period_s
        )
        frames = list(sim.frames(frames_per_seed))
        profiles.append(np.stack([fr.profile for fr, _ in frames]))
        labels.append([truth.labels for _, truth in frames])
    return profiles, labels


def labels_of(
    profiles, seeds, prominence_db: float, level_db: float, jitter_db: float
) -> list[np.ndarray]:
    """The ``observed`` labels of per-seed profiles for another labeller setting (the same
    judgement-noise streams as the simulator's, :func:`labeller_rng`)."""
    return [
        observed_peaks(p, prominence_db, level_db, jitter_db, labeller_rng(seed, seq))
        for seed, block in zip(seeds, profiles)
        for seq, p in enumerate(block)
    ]


def pd_levels(scores: np.ndarray, labels) -> tuple[float, float]:
    pts = roc_curve(scores, labels, tolerance=5, n_points=120)
    pd = pd_at_pfa(pts, (0.005, 0.01))
    return tuple(0.0 if v is None else float(v) for v in pd.values())


def loss(pd: dict, counts: np.ndarray) -> float:
    total = sum(((pd[s] - t) / tol) ** 2 for s, (t, tol) in MAIN.items())
    total += (float(np.mean(counts)) - REAL_LABELS_PER_PROFILE) ** 2
    total += (float(np.mean((counts < 10) | (counts > 17))) / 0.3) ** 2
    p, sf, os_, cha = (pd[s] for s in MAIN)
    for hi, lo in ((p, sf), (sf, os_), (sf, cha)):
        total += (max(lo - hi, 0.0) / 0.02) ** 2
    return float(total)


def best_labeller(per_seed, seeds) -> tuple[float, dict, dict, tuple]:
    """The labeller setting of ``LABEL_GRID`` with the lowest loss on the profiles."""
    profiles = np.concatenate(per_seed)
    scores = {s: score(profiles, s) for s in MAIN}
    best = (np.inf, None, None, None)
    for prom, level, jitter in itertools.product(*LABEL_GRID.values()):
        labels = labels_of(per_seed, seeds, prom, level, jitter)
        counts = np.array([lab.size for lab in labels])
        if not counts.any():
            continue
        pd = {s: pd_levels(scores[s], labels)[0] for s in MAIN}
        lo = loss(pd, counts)
        if lo < best[0]:
            n = (float(counts.mean()), float(np.mean((counts < 10) | (counts > 17))))
            best = (
                lo,
                dict(label_prominence_db=prom, label_level_db=level, label_jitter_db=jitter),
                pd,
                n,
            )
    return best


def fit(passes: int, refine_only: bool = False) -> dict:
    """Coordinate search on the calibration seeds; returns the best scene parameters."""
    defaults = make_scene(SCENE, 0).params
    current = {
        k: (tuple(defaults[k]) if isinstance(defaults[k], list) else defaults[k]) for k in GRID
    }

    def evaluate_candidate(params, seeds=CAL_SEEDS, design=(FRAMES_PER_SEED, FRAME_PERIOD_S)):
        t0 = time.perf_counter()
        res = best_labeller(simulate(params, seeds, *design)[0], seeds)
        print(
            f"  {params} -> loss {res[0]:.2f} labeller {res[1]} labels {res[3][0]:.1f} "
            f"(outside 10-17: {res[3][1]:.2f}) "
            + " ".join(f"{s.split(':')[0]}={v:.2f}" for s, v in res[2].items())
            + f" ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        return res

    best_params = dict(current)
    best = (np.inf,) if refine_only else evaluate_candidate(current)
    for p in range(0 if refine_only else passes):
        print(f"pass {p + 1}", flush=True)
        for key, values in GRID.items():
            for v in values:
                if v == best_params[key]:
                    continue
                cand = dict(best_params, **{key: v})
                res = evaluate_candidate(cand)
                if res[0] < best[0] - MIN_GAIN:
                    best, best_params = res, cand
                    print(f"  * new best: {key}={v}", flush=True)
    print(f"refine on seeds {REFINE_SEEDS[0]}-{REFINE_SEEDS[-1]}", flush=True)
    best = (np.inf,)
    for key, values in REFINE.items():
        for v in values:
            cand = dict(best_params, **{key: v})
            res = evaluate_candidate(
                cand, REFINE_SEEDS, (TEST_FRAMES_PER_SEED, TEST_FRAME_PERIOD_S)
            )
            if res[0] < best[0]:
                best, refined = res, cand
    out = dict(refined, **best[1])
    print(
        "best:",
        json.dumps({k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}),
        f"loss {best[0]:.2f}",
    )
    return out


def report(params: dict | None = None, seeds=HELD_OUT) -> dict:
    """Every ``REAL`` spec on each held-out dataset: per-dataset P_D, mean and spread."""
    params = params or {}
    per_seed, per_seed_labels = simulate(params, seeds)
    scene_defaults = make_scene(SCENE, seeds[0], **params)
    datasets = []
    for i in range(0, len(seeds) - LAYOUTS_PER_DATASET + 1, LAYOUTS_PER_DATASET):
        profiles = np.concatenate(per_seed[i : i + LAYOUTS_PER_DATASET])
        labels = [lab for block in per_seed_labels[i : i + LAYOUTS_PER_DATASET] for lab in block]
        counts = [lab.size for lab in labels]
        pd = {s: pd_levels(score(profiles, s), labels) for s in REAL}
        datasets.append(
            dict(
                seeds=list(seeds[i : i + LAYOUTS_PER_DATASET]),
                pd=pd,
                labels_mean=float(np.mean(counts)),
                labels_min=int(min(counts)),
                labels_max=int(max(counts)),
            )
        )
    summary = {}
    for s in REAL:
        v = np.array([d["pd"][s] for d in datasets])  # [datasets, 2]
        summary[s] = dict(
            real=list(REAL[s]),
            sim_mean=v.mean(axis=0).tolist(),
            sim_sd=v.std(axis=0, ddof=1).tolist() if len(v) > 1 else [0.0, 0.0],
        )
    counts = np.array([d["labels_mean"] for d in datasets])
    # the spread of the test's design: five sets of len(TEST_SEEDS) layouts
    per_seed, per_seed_labels = simulate(
        params, SPREAD_SEEDS, TEST_FRAMES_PER_SEED, TEST_FRAME_PERIOD_S
    )
    k = SPREAD_LAYOUTS
    test_sets = []
    for i in range(0, len(SPREAD_SEEDS) - k + 1, k):
        profiles = np.concatenate(per_seed[i : i + k])
        labels = [lab for block in per_seed_labels[i : i + k] for lab in block]
        test_sets.append({s: pd_levels(score(profiles, s), labels)[0] for s in MAIN})
    test_design = {
        s: dict(
            mean=float(np.mean([t[s] for t in test_sets])),
            sd=float(np.std([t[s] for t in test_sets], ddof=1)),
        )
        for s in MAIN
    }
    return dict(
        test_design=dict(
            layouts=k,
            frames_per_seed=TEST_FRAMES_PER_SEED,
            frame_period_s=TEST_FRAME_PERIOD_S,
            seeds=[SPREAD_SEEDS[0], SPREAD_SEEDS[-1]],
            pd=test_design,
            sets=test_sets,
        ),
        scene=SCENE,
        scene_params=scene_defaults.params,
        frames_per_seed=FRAMES_PER_SEED,
        frame_period_s=FRAME_PERIOD_S,
        layouts_per_dataset=LAYOUTS_PER_DATASET,
        held_out_seeds=list(seeds),
        datasets=datasets,
        summary=summary,
        labels_per_profile=dict(
            real=REAL_LABELS_PER_PROFILE,
            sim_mean=float(counts.mean()),
            sim_min=min(d["labels_min"] for d in datasets),
            sim_max=max(d["labels_max"] for d in datasets),
        ),
        main=MAIN,
    )


def table(res: dict) -> str:
    """The sim-versus-real markdown table of a `report` result."""
    n = len(res["datasets"])
    out = [
        f"`{res['scene']}` on held-out seeds {res['held_out_seeds'][0]}-"
        f"{res['held_out_seeds'][-1]}: {n} datasets of {res['layouts_per_dataset']} layouts "
        f"x {res['frames_per_seed']} frames; sim = mean +- spread (sd) between datasets",
        "",
        "| detector spec | real @ 0.5 % | sim @ 0.5 % | real @ 1 % | sim @ 1 % | main: target |",
        "|---|---|---|---|---|---|",
    ]
    for s, row in res["summary"].items():
        m, sd = row["sim_mean"], row["sim_sd"]
        tgt = res["main"].get(s)
        mark = (
            ""
            if tgt is None
            else (
                f"{tgt[0]:.2f} +- {tgt[1]:.2f} "
                + ("ok" if abs(m[0] - tgt[0]) <= tgt[1] else "**out**")
            )
        )
        name = f"`{s}`" + (
            " (real: the model then fitted on `aisle`; sim: the shipped one)"
            if s == "fused"
            else ""
        )
        out.append(
            f"| {name} | {row['real'][0]:.3f} | {m[0]:.3f} +- {sd[0]:.3f} | "
            f"{row['real'][1]:.3f} | {m[1]:.3f} +- {sd[1]:.3f} | {mark} |"
        )
    lp = res["labels_per_profile"]
    out.append(
        f"| labels per profile | {lp['real']:.2f} (10-17) | {lp['sim_mean']:.2f} "
        f"({lp['sim_min']}-{lp['sim_max']}) | | | |"
    )
    td = res["test_design"]
    out += [
        "",
        f"Spread of the test's design ({td['layouts']} layouts x {td['frames_per_seed']} "
        f"frames, {td['frame_period_s']} s apart; five sets, seeds {td['seeds'][0]}-"
        f"{td['seeds'][1]}): P_D at P_FA <= 0.5 %, mean +- sd: "
        + ", ".join(f"`{s}` {v['mean']:.3f} +- {v['sd']:.3f}" for s, v in td["pd"].items()),
    ]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit", action="store_true", help="run the search first (slow)")
    ap.add_argument("--passes", type=int, default=1)
    ap.add_argument(
        "--refine-only",
        action="store_true",
        help="with --fit: only the second stage, from the scene's defaults",
    )
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "validation.json"))
    args = ap.parse_args(argv)
    params = None
    if args.fit:
        params = fit(args.passes, args.refine_only)
    res = report(params)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    print(table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
