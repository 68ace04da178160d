"""Benchmark of detector scoring: 10,000 profiles x 256 bins on one core.

Targets: the paper's detector (safa, the reference code's quant=paper at D=9) >= 20,000
profiles/s and >= 3x faster than OS-CFAR by a selection per cell (its numpy path,
``np.partition`` of every cell's training cells: the O(L N_tc) cost the paper contrasts with
its O(L D)), timed in the same process on the same profiles. Our OS-CFAR's compiled kernel
carries its order statistic from bin to bin instead, and is printed beside (the "vs OS"
column). ``peaks`` and ``fused`` as ratios of the paper's detector's cost (the best detector
at most 3x). Every family is timed as the best of several repeats (the VM's timer noise is
large).

    python bench/bench_detectors.py [--frames 10000] [--bins 256] [--repeats 5]
"""

import _common  # noqa: E402  (before numpy: one BLAS thread, the repo on sys.path)
from _common import best_time  # noqa: E402

import argparse  # noqa: E402
import sys  # noqa: E402


import numpy as np  # noqa: E402

from avoid.detectors import score  # noqa: E402
from avoid.detectors import cfar_os, safa  # noqa: E402
from avoid.detectors._common import as_profiles  # noqa: E402

SPECS = [
    "safa:D=9,train=10,guard=5",
    "safa:D=15,train=10,guard=5",
    "safa:D=9,train=10,guard=5,weights=uniform",
    "safa:D=15,train=10,guard=5,quant=slots",
    "safa:D=4,train=10,guard=5,quant=slots",
    "safa:D=15,train=10,guard=5,norm=l2,quant=slots",
    "os:k=0.7,train=10,guard=5",
    "ca:train=10,guard=5",
    "go:train=10,guard=5",
    "so:train=10,guard=5",
    "or:gamma=1.3,train=10,guard=5",
    "tsln:gamma=1.8,train=10,guard=5",
    "cha:m=0.4,train=10,guard=5",
    "peaks",
    "peaks:mode=log",
    "peaks:mode=mean",
    "fused",
    "os:k=0.7,train=10,guard=5,peak=1",
    "safa:D=9,train=10,guard=5,peak=1",
    "ca:train=10,guard=5,peak=1",
]
# cost per profile vs the paper's detector (at most 3x), of the detectors RESULTS.md ranks first
BEYOND = (
    "peaks",
    "peaks:mode=log",
    "peaks:mode=mean",
    "fused",
    "go:train=10,guard=5",
    "ca:train=10,guard=5,peak=1",
)
BASELINE = "os:k=0.7,train=10,guard=5"
TARGET_RATE = 20_000.0
TARGET_RATIO = 3.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--bins", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    # Rayleigh noise with a few strong echoes per frame: the level statistics of a range profile
    profiles = rng.rayleigh(0.02, (args.frames, args.bins))
    idx = rng.integers(0, args.bins, (args.frames, 12))
    np.put_along_axis(profiles, idx, rng.uniform(0.05, 1.0, idx.shape), axis=1)
    times = {spec: best_time(lambda s=spec: score(profiles, s), args.repeats) for spec in SPECS}
    # the numpy implementation of safa, used where the C kernel could not be built
    fallback = "safa:D=9,train=10,guard=5 (numpy fallback)"
    times[fallback] = best_time(
        lambda: safa._score_paper_numpy(as_profiles(profiles), 10, 5, 9, "centroid"), args.repeats
    )
    # OS-CFAR's compiled kernel against its numpy path (np.partition), same process, same profiles
    os_numpy = "os:k=0.7,train=10,guard=5 (numpy path)"
    kernel, cfar_os.KERNEL = cfar_os.KERNEL, None
    try:
        times[os_numpy] = best_time(lambda: score(profiles, BASELINE), args.repeats)
    finally:
        cfar_os.KERNEL = kernel
    if safa.PAPER_KERNEL is None:
        print("note: the C kernel is not built; 'safa' rows are the numpy fallback")
    base = times[BASELINE]
    print(f"{args.frames} profiles x {args.bins} bins, best of {args.repeats}, one thread")
    print(f"{'detector':46s} {'s':>7s} {'profiles/s':>11s} {'vs OS':>6s}")
    for spec, t in times.items():
        print(f"{spec:46s} {t:7.3f} {args.frames / t:11.0f} {base / t:6.2f}")
    if kernel is not None:
        print(f"os kernel: {times[os_numpy] / base:.1f}x faster than its numpy path")
    t_safa = times[SPECS[0]]
    rate, ratio = args.frames / t_safa, times[os_numpy] / t_safa
    ok = rate >= TARGET_RATE and ratio >= TARGET_RATIO
    for spec in BEYOND:
        print(f"{spec}: {times[spec] / t_safa:.2f}x the cost of safa D=9 per profile")
    print(
        f"safa D=9 (quant=paper): {rate:.0f} profiles/s (target >= {TARGET_RATE:.0f}), "
        f"{ratio:.2f}x OS-CFAR by selection (target >= {TARGET_RATIO:.0f}x), "
        f"{base / t_safa:.2f}x our OS-CFAR kernel: {'PASS' if ok else 'FAIL'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
