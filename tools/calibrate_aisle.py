"""Calibrate the ``aisle`` scene's clutter on the paper's KS distances (Figs. 15-16).

    python tools/calibrate_aisle.py [--passes 2] [--frames 15] [--figures] [--report-only]

Target: the KS distances of the paper's indoor range-profile data to its best log-normal and
exponential fits, 0.048 and 0.056 (:data:`radar_driver.sim.calibration.PAPER_KS`), measured
with :func:`radar_driver.sim.calibration.ks_distances` (pooled, un-normalised profiles of one
flight, echo bins only; see that module for the definition and why).

Protocol:

- calibration seeds ``CAL_SEEDS`` (100-119), held-out seeds ``HELD_OUT`` (300-319); no other
  test or result uses them (the tests use single-digit seeds, ``tests/module/test_calibration.py``
  the held-out 300-315; ``docs/make_results.py`` 2021-2024, +1000 and 4000+;
  ``tools/fit_fused.py`` 7001-7003);
- frames: the first 500 frames of the flight (the span of a ``make results`` dataset), every
  ``500 // --frames``-th (15 frames by default: the distances of a seed move by <= 0.003 from
  25 to 50 frames, while they spread by ~0.01-0.015 between seeds, i.e. between scene
  layouts, which more frames do not average out: hence 20 seeds, and the mean over seeds is
  the calibrated quantity);
- loss per candidate: ``|mean_s ks_ln - 0.048| + |mean_s ks_exp - 0.056|`` plus half the
  standard errors of the two means, with candidates over the path budget (``MAX_PATHS``
  paths per frame on average: the simulator's cost is linear in paths, see
  ``bench/bench_sim.py``) rejected;
- a candidate that would become the best must also keep the make-results task meaningful
  (``detection``: P_D >= ``MIN_PD`` at P_FA <= 0.5 % for the paper's detector, OS- and
  CHA-CFAR on the first calibration seed, labelled as docs/make_results.py labels ``aisle``);
- coordinate search: each parameter in turn over its values in ``GRID``, the others held,
  keeping the best if it lowers the loss by more than ``MIN_GAIN``; ``--passes`` sweeps.

The printed table and the held-out numbers are those of docs/CALIBRATION.md; ``--figures``
writes ``docs/figures/calibration/{before,after}.png`` (the paper's Figs. 15-16 analogue:
the pooled data of four held-out seeds against the two fitted densities, before and after).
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

from avoid.multipath.images import Wall  # noqa: E402
from radar_driver.sim.calibration import PAPER_KS, echo_bins, fits, ks_distances, ks_per_profile  # noqa: E402
from radar_driver.sim.scenes import RadarPose, Scatterers, Scene, floor_patches, make_scene  # noqa: E402
from radar_driver.sim.simulator import Simulator  # noqa: E402

CAL_SEEDS = tuple(range(100, 120))
HELD_OUT = tuple(range(300, 320))
FLIGHT_FRAMES = 500
MAX_PATHS = 900
ALTITUDE_M = 1.2

#: Parameters searched and their values (the scene's other parameters keep their defaults).
GRID = {
    "snr_db": [60.0, 65.0, 70.0, 75.0],
    "hall_length_m": [15.0, 20.0, 25.0],
    "n_floor": [150, 250, 400],
    "floor_sigma0": [0.003, 0.01, 0.03],
    "floor_spread_db": [0.0, 5.0, 10.0],
    "n_far": [0, 50, 100, 150],
    "far_rcs_dbsm": [(-15.0, 0.0), (-12.0, 4.0), (-11.0, 4.5), (-10.0, 5.0), (-8.0, 6.0)],
}
# Not searched: the unlabelled point clutter (n_clutter, n_clutter_mp), which the difficulty
# knob scales. It moves the KS distances little (10 + 2 scatterers: 0.051/0.060 on seeds
# 100-107, against 0.051/0.062 without), but every one of them is an unlabelled peak that
# sets the detection task's difficulty; its level at difficulty 1 is chosen for that
# (docs/CALIBRATION.md).

#: The starting point of the search: the result of the earlier rounds (docs/CALIBRATION.md).
START = dict(
    snr_db=70.0,
    hall_length_m=25.0,
    n_floor=150,
    floor_sigma0=0.01,
    floor_spread_db=5.0,
    n_far=150,
    far_rcs_dbsm=(-11.0, 4.5),
    n_clutter=10,
    n_clutter_mp=2,
)

#: A candidate must keep the make-results task meaningful: on ``DETECTION_FRAMES`` frames of
#: the first calibration seed, labelled as docs/make_results.py labels ``aisle``, every
#: detector of ``DETECTION_SPECS`` reaches P_D >= ``MIN_PD`` at P_FA <= 0.5 %.
DETECTION_SPECS = (
    "safa:D=15,train=10,guard=5",
    "os:k=0.5,train=10,guard=5",
    "cha:m=0.2,train=10,guard=5",
)
DETECTION_FRAMES = 150
MIN_PD = 0.4

#: A candidate replaces the best only if it lowers the loss by more than this: about the
#: standard error of the loss over 20 seeds, so that the search does not chase noise.
MIN_GAIN = 0.002


def aisle_before(seed: int) -> Scene:
    """The ``aisle`` scene as it was before the calibration (verbatim), for the report."""
    rng = np.random.default_rng(seed)
    parts = []
    oid = 0
    for xs in (9.5, 11.0, 12.5):
        ys = rng.uniform(-2.0, 2.0, 4)
        zs = -rng.uniform(0.3, 1.8, 4)
        pos = np.stack([xs + rng.uniform(-0.2, 0.2, 4), ys, zs], axis=1)
        parts.append(Scatterers.make(pos, 10 ** rng.uniform(-1.0, 0.5, 4), True, object_id=oid))
        oid += 1
    n_other = 10
    pos = np.stack(
        [
            rng.uniform(2.0, 14.0, n_other),
            rng.uniform(-3.0, 3.0, n_other),
            -rng.uniform(0.4, 1.0, n_other),
        ],
        axis=1,
    )
    parts.append(
        Scatterers(
            pos,
            np.zeros((n_other, 3)),
            10 ** rng.uniform(-1.7, 0.3, n_other),
            np.ones(n_other, bool),
            np.ones(n_other, bool),
            np.arange(oid, oid + n_other),
        )
    )
    parts.append(floor_patches(rng, (0.3, 18.0), (-3.5, 3.5), 150, 0.003))
    static = Scatterers.concat(parts)
    walls = (
        Wall((-2.0, -3.5), (16.0, -3.5), "right"),
        Wall((-2.0, 3.5), (16.0, 3.5), "left"),
        Wall((15.0, -3.5), (15.0, 3.5), "back"),
    )

    def pose(t_s: float) -> RadarPose:
        return RadarPose((0.3 * t_s, 0.0, -1.2), (0.3, 0.0, 0.0), 0.0, -0.12)

    return Scene("aisle", {"before": True}, walls, pose, lambda t_s: static, snr_db=60.0)


def profiles(scene: Scene, seed: int, step: int) -> tuple[np.ndarray, float]:
    """Profiles of frames 0, step, ... < FLIGHT_FRAMES, and the mean path count per frame."""
    sim = Simulator(scene, seed=seed)
    seqs = range(0, FLIGHT_FRAMES, step)
    p = np.array([sim.frame(q)[0].profile for q in seqs], dtype=float)
    n_paths = float(np.mean([len(sim.paths(q * sim.frame_period_s)[0]) for q in seqs[::5]]))
    return p, n_paths


def evaluate(build, seeds, step: int) -> dict:
    """KS distances per seed (pooled statistic, echo bins), their mean/sd, and cost."""
    bins = echo_bins(min_range_m=ALTITUDE_M)
    rows, paths, per_frame, full = [], [], [], []
    for s in seeds:
        p, n_paths = profiles(build(s), s, step)
        rows.append(ks_distances(p, bins))
        full.append(ks_distances(p))
        per_frame.append(np.median(ks_per_profile(p), axis=0))
        paths.append(n_paths)
    r = np.array(rows)
    return dict(
        ks=r,
        mean=r.mean(axis=0),
        sd=r.std(axis=0),
        paths=float(np.mean(paths)),
        per_frame=np.mean(per_frame, axis=0),
        all_bins=np.mean(full, axis=0),
    )


def detection(params: dict) -> dict:
    """P_D at P_FA <= 0.5 % of ``DETECTION_SPECS`` (make_results labels, first cal seed)."""
    from avoid.roc import evaluate as roc

    seed = CAL_SEEDS[0]
    sim = Simulator(
        make_scene("aisle", seed, **params),
        seed=seed,
        label_mode="peak",
        label_multipath=True,
        label_snr_db=10.0,
    )
    made = [sim.frame(q) for q in range(DETECTION_FRAMES)]
    res = roc(
        np.array([f.profile for f, _ in made]),
        [t.labels for _, t in made],
        list(DETECTION_SPECS),
        tolerance=5,
        n_points=120,
    )
    return {d["spec"].split(",")[0]: (d["pd_at_pfa"]["0.005"] or 0.0) for d in res["detectors"]}


def loss(res: dict) -> float:
    if res["paths"] > MAX_PATHS:
        return np.inf
    m, se = res["mean"], res["sd"] / np.sqrt(len(res["ks"]))
    return float(abs(m[0] - PAPER_KS[0]) + abs(m[1] - PAPER_KS[1]) + 0.5 * (se[0] + se[1]))


def fmt(res: dict) -> str:
    m, sd = res["mean"], res["sd"]
    return f"ln {m[0]:.3f}+-{sd[0]:.3f}  exp {m[1]:.3f}+-{sd[1]:.3f}  paths {res['paths']:.0f}"


def search(passes: int, step: int) -> dict:
    cur = dict(START)

    def build_of(params):
        return lambda s: make_scene("aisle", s, **params)

    best = evaluate(build_of(cur), CAL_SEEDS, step)
    best_loss = loss(best)
    pd = detection(cur)
    print(
        f"start                                  {fmt(best)}  loss {best_loss:.4f} P_D "
        + " ".join(f"{k} {v:.2f}" for k, v in pd.items()),
        flush=True,
    )
    for sweep in range(passes):
        changed = False
        for key, values in GRID.items():
            for v in values:
                if v == cur[key]:
                    continue
                cand = dict(cur, **{key: v})
                t0 = time.perf_counter()
                res = evaluate(build_of(cand), CAL_SEEDS, step)
                val = loss(res)
                note = ""
                if val < best_loss - MIN_GAIN:
                    pd = detection(cand)
                    note = " P_D " + " ".join(f"{k} {v:.2f}" for k, v in pd.items())
                    if min(pd.values()) < MIN_PD:
                        note += " (rejected)"
                    else:
                        cur, best, best_loss, changed = cand, res, val, True
                print(
                    f"pass {sweep + 1} {key:>17} = {str(v):<14} {fmt(res)}  loss {val:.4f}"
                    f"{note}  ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
            print(f"  -> {key} = {cur[key]}", flush=True)
        if not changed:
            break
    print(
        "best:", json.dumps({k: (list(v) if isinstance(v, tuple) else v) for k, v in cur.items()})
    )
    return cur


def figure(build, seeds, path: Path, title: str) -> tuple[float, float]:
    """Paper's Figs. 15-16 analogue: pooled echo-bin data of ``seeds`` (frames 0-490, every
    10th), their histogram and both fitted PDFs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    bins = echo_bins(min_range_m=ALTITUDE_M)
    p = np.concatenate([profiles(build(s), s, 10)[0] for s in seeds])
    x = p[:, bins].ravel()
    d_ln, d_ex = ks_distances(p, bins)
    (s, scale), e_scale = fits(x)
    x = x / e_scale  # plot in units of the mean (the exponential scale)
    scale /= e_scale
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=100)
    edges = np.logspace(np.log10(x.min()), np.log10(x.max()), 80)
    grid = np.sqrt(edges[1:] * edges[:-1])
    for ax, (name, pdf, d, paper) in zip(
        axes,
        [
            ("log-normal", stats.lognorm.pdf(grid, s, 0, scale), d_ln, PAPER_KS[0]),
            ("exponential", stats.expon.pdf(grid, 0, 1.0), d_ex, PAPER_KS[1]),
        ],
    ):
        h, _, _ = ax.hist(x, bins=edges, density=True, color="0.7", label="simulated RP data")
        ax.plot(grid, pdf, "r", lw=1.5, label=f"ML {name} fit")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(h[h > 0].min() / 3, h.max() * 3)
        ax.set_xlabel("profile magnitude / mean")
        ax.set_ylabel("density")
        ax.set_title(f"{name}: KS {d:.3f} (paper {paper})")
        ax.legend(loc="lower left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return d_ln, d_ex


def report(params: dict | None, step: int) -> None:
    """Before/after numbers on the held-out seeds."""
    after = (
        (lambda s: make_scene("aisle", s))
        if params is None
        else (lambda s: make_scene("aisle", s, **params))
    )
    for name, build in (("before", aisle_before), ("after", after)):
        res = evaluate(build, HELD_OUT, step)
        print(
            f"held-out {name:>6}: pooled echo bins {fmt(res)}; "
            f"pooled all bins ln {res['all_bins'][0]:.3f} exp {res['all_bins'][1]:.3f}; "
            f"per-frame median (all bins) ln {res['per_frame'][0]:.3f} "
            f"exp {res['per_frame'][1]:.3f}"
        )
        print("   per seed:", " ".join(f"{a:.3f}/{b:.3f}" for a, b in res["ks"]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--passes", type=int, default=2)
    ap.add_argument("--frames", type=int, default=15, help="frames per seed")
    ap.add_argument(
        "--report-only",
        action="store_true",
        help="skip the search; report the scene's current defaults",
    )
    ap.add_argument("--figures", action="store_true", help="write docs/figures/calibration/")
    args = ap.parse_args()
    params = None
    step = max(FLIGHT_FRAMES // args.frames, 1)
    if not args.report_only:
        params = search(args.passes, step)
    report(params, step)
    if args.figures:
        out = ROOT / "docs" / "figures" / "calibration"
        after = (
            (lambda s: make_scene("aisle", s))
            if params is None
            else (lambda s: make_scene("aisle", s, **params))
        )
        eb = echo_bins(min_range_m=ALTITUDE_M)
        for name, build in (("before", aisle_before), ("after", after)):
            d = figure(
                build,
                HELD_OUT[:4],
                out / f"{name}.png",
                f"aisle {name} calibration: held-out seeds {HELD_OUT[0]}-{HELD_OUT[3]} "
                f"pooled, frames 0-490 every 10th, echo bins {eb.start}-{eb.stop - 1}",
            )
            print(f"wrote {out / f'{name}.png'} (KS {d[0]:.3f} / {d[1]:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
