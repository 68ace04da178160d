"""Regenerate the numbers and figure of docs/RESULTS.md, "Beyond the paper".

    python docs/make_results_beyond.py [--frames 300] [--out docs]

Held-out datasets (written to build/results/, reused while the scene is unchanged; none of
their seeds is used to fit ``fused``, tools/fit_fused.py, or to calibrate ``aisle``,
tools/calibrate_aisle.py):

- ``aisle`` at difficulties 0.5, 1 (the calibrated scene), 2 and 4, three layouts each
  (seeds 2021, 2031, 2041), labelled like docs/make_results.py (every significant peak with a
  target echo, multipath included); the three seeds are pooled into one ROC per difficulty;
- ``people`` (seed 2022), labelled with the people's direct echoes.

Every family at the paper's window (train=10, guard=5 per side) with and without ``peak=1``
(the paper's detector ``safa`` in its default mode, the reference code's quantiser, D = 9; the
earlier quantiser ``quant=slots`` at D = 15 as one ablation row), ``peaks`` in its five modes
(``mode=mean`` is the service's default), ``fused``. The rivals' own parameter (OS k, CHA m,
OR and TS-LN gamma) is tuned per scene exactly as docs/make_results.py tunes it: on its
separate tuning flight (seed 3021 for ``aisle`` at the calibrated difficulty, 3022 for
``people``), the pick used at every difficulty. Bin level (the paper's protocol, P_D at P_FA
<= 0.5 %) and obstacle level (`avoid roc --level obstacle`: P_D at <= 1 false obstacle per
frame). Writes ``results/beyond.json``, ``results/beyond-tables.md`` and
``figures/difficulty.png``.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs"))

from make_results import _current, tune  # noqa: E402

from avoid.roc import evaluate  # noqa: E402
from radar_driver.sim.dataset import load_dataset, write_dataset  # noqa: E402

W = "train=10,guard=5"
FAMILIES = ("safa", "os", "cha", "ca", "go", "so", "or", "tsln")
#: Row labels: a family at the paper's window, with ``,peak=1``, and the peak detectors.
#: ``safa:quant=slots`` is the earlier reading of eq. (21), at D = 15: an ablation row.
SLOTS_ROW = "safa:quant=slots"
PEAKS = ("peaks", "peaks:mode=mean", "peaks:mode=floor", "peaks:mode=rel", "peaks:mode=log")
ROWS = list(FAMILIES) + [SLOTS_ROW] + [f"{f},peak=1" for f in FAMILIES] + list(PEAKS) + ["fused"]
PLOTTED = [
    "safa",
    "safa,peak=1",
    "os",
    "os,peak=1",
    "cha",
    "ca",
    "ca,peak=1",
    "go",
    "go,peak=1",
    "or",
    "peaks",
    "peaks:mode=mean",
    "fused",
]
OBSTACLE_LEVEL = "1.0"  # false obstacles per frame
DIFFICULTIES = (0.5, 1.0, 2.0, 4.0)
AISLE_SEEDS = (2021, 2031, 2041)
AISLE_LABELS = dict(label_mode="peak", label_multipath=True, label_snr_db=10.0)


def dataset(scene: str, seed: int, frames: int, difficulty: float | None = None) -> Path:
    tag = f"{scene}-{seed}" + ("" if difficulty is None else f"-d{difficulty:g}")
    d = ROOT / "build" / "results" / f"{tag}-{frames}"
    extra = {} if difficulty is None else {"difficulty": difficulty}
    kw = AISLE_LABELS if scene == "aisle" else {}
    if not _current(d, scene, seed, **extra):
        t0 = time.perf_counter()
        write_dataset(d, scene, frames, seed, **kw, **extra)
        print(f"  simulated {d.name} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return d


def pooled(dirs: list[Path]):
    sets = [load_dataset(d) for d in dirs]
    return (np.concatenate([s.profiles for s in sets]), [lab for s in sets for lab in s.labels])


def specs_of(tuned: dict[str, str]) -> dict[str, str]:
    """{row label: spec}: the rivals' own parameter as `make_results.tune` picks it."""
    family = {"safa": f"safa:D=9,{W}", "ca": f"ca:{W}", "go": f"go:{W}", "so": f"so:{W}"}
    family.update({f: f"{f}:{tuned[f]},{W}" for f in ("os", "cha", "or", "tsln")})
    out = dict(family)
    out.update({f"{f},peak=1": f"{spec},peak=1" for f, spec in family.items()})
    out[SLOTS_ROW] = f"safa:D=15,quant=slots,{W}"
    out.update({r: r for r in PEAKS + ("fused",)})
    return out


def both_levels(profiles, labels, specs: dict[str, str]) -> dict:
    out = {}
    label_of = {spec: label for label, spec in specs.items()}
    for level in ("bin", "obstacle"):
        t0 = time.perf_counter()
        res = evaluate(
            profiles, labels, list(specs.values()), tolerance=5, n_points=120, level=level
        )
        print(f"    {level} level in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        out[level] = {label_of[d["spec"]]: d for d in res["detectors"]}
    return out


def cell(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def table(results: dict, columns: list[str]) -> str:
    head = (
        "| detector | "
        + " | ".join(f"{c} bin" for c in columns)
        + " | "
        + " | ".join(f"{c} obstacle" for c in columns)
        + " |"
    )
    out = [head, "|---" * (1 + 2 * len(columns)) + "|"]
    for row in ROWS:
        bins = [cell(results[c]["bin"][row]["pd_at_pfa"]["0.005"]) for c in columns]
        obs = [
            cell(results[c]["obstacle"][row]["pd_at_false_per_frame"][OBSTACLE_LEVEL])
            for c in columns
        ]
        out.append(f"| `{row}` | " + " | ".join(bins + obs) + " |")
    return "\n".join(out)


def figure(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(14, 4.8), dpi=100, sharex=True)
    colors = dict(
        zip(PLOTTED, list(plt.get_cmap("tab10").colors) + ["black", "darkcyan", "magenta"])
    )
    for spec in PLOTTED:
        style = "--" if spec.endswith("peak=1") else "-"
        width = 2.5 if spec in ("fused", "peaks", "peaks:mode=mean") else 1.5
        name = spec
        bins = [
            results[f"aisle@{d:g}"]["bin"][spec]["pd_at_pfa"]["0.005"] or 0.0 for d in DIFFICULTIES
        ]
        obs = [
            results[f"aisle@{d:g}"]["obstacle"][spec]["pd_at_false_per_frame"][OBSTACLE_LEVEL]
            or 0.0
            for d in DIFFICULTIES
        ]
        for ax, values in zip(axes, (bins, obs)):
            ax.plot(
                DIFFICULTIES, values, style, marker="o", lw=width, color=colors[spec], label=name
            )
    axes[0].set_ylabel("P_D at P_FA <= 0.5 % (bin level)")
    axes[1].set_ylabel(f"P_D at <= {OBSTACLE_LEVEL} false obstacle / frame")
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.set_xticks(DIFFICULTIES, [f"{d:g}" for d in DIFFICULTIES])
        ax.set_xlabel("aisle difficulty (unlabelled clutter density; 1 = calibrated)")
        ax.set_ylim(0, 1)
        ax.axvline(1.0, color="0.8", lw=0.8)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle(
        f"held-out aisle, seeds {', '.join(map(str, AISLE_SEEDS))} pooled (dashed: peak=1)"
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument(
        "--plot-only",
        action="store_true",
        help="redraw figures/difficulty.png from results/beyond.json",
    )
    args = ap.parse_args()
    out = Path(args.out)
    if args.plot_only:
        saved = json.loads((out / "results" / "beyond.json").read_text())
        figure(saved["results"], out / "figures" / "difficulty.png")
        return 0
    results = {}
    specs = {scene: specs_of(tune(scene)) for scene in ("aisle", "people")}
    for d in DIFFICULTIES:
        print(f"aisle at difficulty {d:g}:", file=sys.stderr)
        results[f"aisle@{d:g}"] = both_levels(
            *pooled([dataset("aisle", s, args.frames, d) for s in AISLE_SEEDS]), specs["aisle"]
        )
    print("people:", file=sys.stderr)
    results["people"] = both_levels(
        *pooled([dataset("people", 2022, args.frames)]), specs["people"]
    )
    (out / "results").mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    slim = {
        name: {
            level: {
                spec: {k: det[k] for k in ("pd_at_pfa", "pd_at_false_per_frame") if k in det}
                for spec, det in by.items()
            }
            for level, by in r.items()
        }
        for name, r in results.items()
    }
    (out / "results" / "beyond.json").write_text(
        json.dumps(
            {
                "frames_per_seed": args.frames,
                "aisle_seeds": list(AISLE_SEEDS),
                "people_seed": 2022,
                "specs": specs,
                "results": slim,
            },
            indent=1,
        )
    )
    md = table(results, [f"aisle@{d:g}" for d in DIFFICULTIES] + ["people"])
    md += "\n\nSpecs: " + "; ".join(
        f"{scene}: " + ", ".join(f"`{specs[scene][f]}`" for f in ("os", "cha", "or", "tsln"))
        for scene in specs
    )
    (out / "results" / "beyond-tables.md").write_text(md + "\n")
    figure(results, out / "figures" / "difficulty.png")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
