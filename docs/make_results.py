"""Regenerate the numbers and figures of docs/RESULTS.md (the paper's study on simulated data).

    python docs/make_results.py [--frames 500] [--out docs]

Datasets (fixed seeds, written to build/results/, reused when present):

- ``aisle``: the drone flying toward shelves, benches and chairs, labelled like the paper's
  section V-A: every significant peak of the noise-free profile with a target echo, direct or
  multipath (``label_mode=peak``, ``label_multipath``, ``label_snr_db=10``), seed 2021;
- ``aisle-direct``: the same frames labelled with direct echoes only (``label_mode=echo``,
  ``label_snr_db=6``, the simulator's default), to show what the labelling does;
- ``people``: two people walking in an empty room, static radar, labelled with the people's
  direct echoes (the counterpart of the paper's indoor-GPS truth of sec. V-C), seed 2022.

The paper's detector is ``safa`` in its default mode, the reference code's quantiser
(``quant=paper``), at every D studied; ``quant=slots`` (this project's earlier reading of
eq. (21)) is kept at D = 15 as a named ablation row, since the earlier versions of these tables
had it as the headline.

The competitors' own parameter (OS k, CHA m, OR and TS-LN gamma) is chosen per scene on a
separate tuning dataset (seed + 1000, 200 frames) by P_D at P_FA <= 0.5 %, then every number is
reported on the held-out dataset: the paper tuned each rival "such that it performs at its best"
on the evaluation data itself; we do not.
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs"))

from avoid.roc import evaluate  # noqa: E402
from radar_driver.sim.dataset import load_dataset, write_dataset  # noqa: E402
from replay.roc import plot_roc  # noqa: E402

WINDOWS = [(10, 5), (20, 10), (16, 4)]
D_VALUES = [4, 9, 15]
#: The earlier reading of eq. (21), kept as an ablation row at every window.
SLOTS = "safa:D=15,quant=slots"
#: The paper's detector in the figures and the example: the reference code's mode, D = 9.
SAFA = "safa:D=9"
TUNING = {
    "os": ("k", [0.5, 0.7, 0.9]),
    "cha": ("m", [0.2, 0.4, 0.65]),
    "or": ("gamma", [1.0, 1.3, 2.0]),
    "tsln": ("gamma", [1.0, 1.8, 2.5]),
}
SCENES = {
    "aisle": dict(
        scene="aisle", seed=2021, label_mode="peak", label_multipath=True, label_snr_db=10.0
    ),
    "aisle-direct": dict(scene="aisle", seed=2021),
    "people": dict(scene="people", seed=2022),
}


def dataset(name: str, frames: int, tuning: bool = False) -> Path:
    kw = dict(SCENES[name])
    if tuning:
        kw["seed"] += 1000
    d = ROOT / "build" / "results" / f"{name}{'-tune' if tuning else ''}-{frames}"
    if not _current(d, kw["scene"], kw["seed"]):
        t0 = time.perf_counter()
        write_dataset(d, kw.pop("scene"), frames, kw.pop("seed"), **kw)
        print(f"  simulated {d.name} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return d


def _current(d: Path, scene: str, seed: int, **params) -> bool:
    """A cached dataset is reused only if its scene is the scene the simulator builds now."""
    from radar_driver.sim.scenes import make_scene

    meta = d / "meta.json"
    if not meta.exists():
        return False
    now = json.loads(json.dumps(make_scene(scene, seed, **params).params))
    return json.loads(meta.read_text()).get("scene_params") == now


def roc(d: Path, specs: list[str]) -> dict:
    ds = load_dataset(d)
    return evaluate(ds.profiles, ds.labels, specs, tolerance=5, n_points=120)


def tune(name: str) -> dict[str, str]:
    """The best parameter of each rival on the tuning dataset: {family: "key=value"}."""
    d = dataset(name, 200, tuning=True)
    best = {}
    for fam, (key, values) in TUNING.items():
        specs = [f"{fam}:{key}={v},train=10,guard=5" for v in values]
        res = roc(d, specs)
        scored = [(det["pd_at_pfa"]["0.005"] or 0.0, v) for det, v in zip(res["detectors"], values)]
        best[fam] = f"{key}={max(scored)[1]}"
    return best


#: Ablations of sec. V-F at D = 15, (10, 5), beside ``safa:D=15,train=10,guard=5``: the
#: uniform weights of eq. (14) in either mode, and the earlier quantiser with either norm.
#: (The earlier quantiser with its default weights and norm is the window loop's SLOTS row.)
ABLATIONS = [
    "safa:D=15,train=10,guard=5,weights=uniform",
    "safa:D=15,train=10,guard=5,quant=slots,weights=uniform",
    "safa:D=15,train=10,guard=5,quant=slots,norm=l2",
]
#: Specs whose floor (P_D and P_FA of the bins that reach the maximum score 1) and ceiling
#: (of every bin scoring above 0) are tabulated.
FLOOR_SPECS = [f"safa:D={D}" for D in D_VALUES] + [SLOTS]


def floor_cells(d: Path, specs: list[str]) -> tuple[list[str], list[str]]:
    """P_D and P_FA at both ends of the ROC, (10, 5): the floor and the ceiling.

    The floor: the bins scoring 1, the maximum (eq. 22), which T_2 -> 1 still detects. The
    ceiling: the bins scoring above 0, which T_2 -> 0 detects; with ``quant=paper`` a bin coded
    to the zero vector scores 0 and is never detected, so no threshold reaches a higher P_D.
    """
    from avoid.detectors import score
    from avoid.roc import roc_curve

    ds = load_dataset(d)
    floor, ceiling = [], []
    for spec in specs:
        s = score(ds.profiles, f"{spec},train=10,guard=5")
        (_, pd0, pfa0), (_, pd1, pfa1) = roc_curve(
            s, ds.labels, tolerance=5, thresholds=[0.0, 1.0 - 1e-9]
        )
        floor.append(f"{pd1:.3f}, {pfa1:.4f}")
        ceiling.append(f"{pd0:.3f}, {pfa0:.4f}")
    return floor, ceiling


def example_figure(d: Path, path: Path, frame: int = 250) -> None:
    """Paper's Figs. 3-4 analogue: one aisle profile with its labels, and the one-hot score."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from avoid.detectors import score

    ds = load_dataset(d)
    p = ds.profiles[frame] / ds.profiles[frame].max()
    lab = ds.labels[frame]
    s = score(ds.profiles[frame : frame + 1], f"{SAFA},train=10,guard=5")[0]
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, dpi=100)
    a.plot(20 * np.log10(p), lw=1)
    a.plot(lab, 20 * np.log10(p[lab]), "r*", label=f"labels ({lab.size})")
    a.set_ylabel("profile [dB re max]")
    a.legend(loc="upper right")
    a.set_title(f"aisle frame {frame}: range profile and labels (cf. Fig. 3)")
    b.plot(s, color="purple", lw=1, label="max_n (Phi_n - N_n), D = 9 (reference code)")
    det = np.flatnonzero(s > 0.95)
    b.plot(det, s[det], "r.", label="detected, T_2 = 0.95")
    b.axhline(0.95, color="grey", lw=0.8, ls="--")
    b.set_xlabel("range bin")
    b.set_ylabel("score")
    b.legend(loc="lower right")
    b.set_title("the paper's detector on it (cf. Fig. 4)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def table(rows: list[tuple[str, dict]]) -> str:
    out = ["| detector | P_D @ P_FA <= 0.25 % | <= 0.5 % | <= 1 % |", "|---|---|---|---|"]
    for spec, pd in rows:
        cells = ["-" if pd[k] is None else f"{pd[k]:.3f}" for k in ("0.0025", "0.005", "0.01")]
        out.append(f"| `{spec}` | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--out", default=str(ROOT / "docs"))
    args = ap.parse_args()
    out = Path(args.out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "results").mkdir(parents=True, exist_ok=True)
    md = []
    head = [
        "| scene | " + " | ".join(f"`{s}`" for s in FLOOR_SPECS) + " |",
        "|---" * (1 + len(FLOOR_SPECS)) + "|",
    ]
    floors, ceilings = list(head), list(head)
    for name in SCENES:
        print(f"{name}:", file=sys.stderr)
        d = dataset(name, args.frames)
        meta = json.loads((d / "meta.json").read_text())
        best = tune(name)
        rival = {fam: f"{fam}:{p}" for fam, p in best.items()}
        specs = []
        for train, guard in WINDOWS:
            w = f"train={train},guard={guard}"
            specs += [f"safa:D={D},{w}" for D in D_VALUES] + [f"{SLOTS},{w}"]
            specs += [f"{rival[f]},{w}" for f in ("os", "cha", "or", "tsln")]
            specs += [f"{f}:{w}" for f in ("ca", "go", "so")]
        specs += ABLATIONS
        res = roc(d, specs)
        res["dataset"] = {
            k: meta.get(k)
            for k in (
                "scene",
                "seed",
                "frames",
                "label_mode",
                "label_multipath",
                "label_snr_db",
                "snr_db",
            )
        }
        res["tuned_on_seed"] = SCENES[name]["seed"] + 1000
        res["tuned"] = best
        (out / "results" / f"roc-{name}.json").write_text(json.dumps(res, indent=1))
        by_spec = {det["spec"]: det for det in res["detectors"]}
        n_labels = sum(len(lab) for lab in load_dataset(d).labels) / res["frames"]
        md.append(
            f"### {name}\n\n{res['frames']} frames, {n_labels:.1f} labels per frame, "
            f"rivals tuned on seed {res['tuned_on_seed']}: {best}\n"
        )
        for train, guard in WINDOWS:
            w = f"train={train},guard={guard}"
            group = [s for s in specs if s.endswith(w)]
            md.append(
                f"(train, guard) = ({train}, {guard}) per side\n\n"
                + table([(s, by_spec[s]["pd_at_pfa"]) for s in group])
                + "\n"
            )
            fams = (
                [f"{SAFA},{w}", f"{SLOTS},{w}"]
                + [f"{rival[f]},{w}" for f in ("os", "cha", "or", "tsln")]
                + [f"ca:{w}"]
            )
            plot_roc(
                {**res, "detectors": [by_spec[s] for s in fams]},
                out / "figures" / f"roc-{name}-{train}-{guard}.png",
                title=f"{name}: all families, train={train}, guard={guard}",
            )
        abl = (
            ["safa:D=15,train=10,guard=5", ABLATIONS[0], f"{SLOTS},train=10,guard=5"]
            + ABLATIONS[1:]
            + [f"{rival['os']},train=10,guard=5"]
        )
        md.append(
            "Ablations (sec. V-F), (10, 5)\n\n"
            + table([(s, by_spec[s]["pd_at_pfa"]) for s in abl])
            + "\n"
        )
        plot_roc(
            {**res, "detectors": [by_spec[s] for s in abl]},
            out / "figures" / f"ablation-{name}.png",
            title=f"{name}: ablations of sec. V-F",
        )
        floor, ceiling = floor_cells(d, FLOOR_SPECS)
        floors.append(f"| {name} | " + " | ".join(floor) + " |")
        ceilings.append(f"| {name} | " + " | ".join(ceiling) + " |")
        dvar = [f"safa:D={D},train=20,guard=10" for D in D_VALUES]
        plot_roc(
            {**res, "detectors": [by_spec[s] for s in dvar]},
            out / "figures" / f"D-{name}.png",
            log_x=True,
            title=f"{name}: effect of D (train=20, guard=10), cf. Fig. 17",
        )
    md.append(
        "### The floor: P_D, P_FA of the bins at the maximum score 1 (T_2 -> 1), (10, 5)\n\n"
        + "\n".join(floors)
        + "\n"
    )
    md.append(
        "### The ceiling: P_D, P_FA of the bins scoring above 0 (T_2 -> 0), (10, 5)\n\n"
        + "\n".join(ceilings)
        + "\n"
    )
    example_figure(dataset("aisle", args.frames), out / "figures" / "example-aisle.png")
    (out / "results" / "tables.md").write_text("\n".join(md))
    print("\n".join(md))
    # the simulator against the paper's real data (docs/VALIDATION.md)
    sys.path.insert(0, str(ROOT / "tools"))
    import validate_sim

    print("\n### dense-aisle against the real data (docs/VALIDATION.md)\n")
    validate_sim.main(["--out", str(out / "results" / "validation.json")])
    return 0


if __name__ == "__main__":
    sys.exit(main())
