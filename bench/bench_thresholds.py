"""Benchmark: regenerating the calibrated-threshold table of every shipped spec (`make thresholds`).

Target (thresholds issue): calibrating all families <= 60 s on one core. The baseline, timed in
the same process on the same profiles, is scoring the calibration profiles once per spec (what
no calibration can avoid); the ratio says what the rule and the clutter simulation add.
``--pfa-table`` also prints the measured P_FA / asked on held-out noise (the test's seeds).

    python bench/bench_thresholds.py [--pfa-table]
"""

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from avoid.detectors import score  # noqa: E402
from avoid.detectors import thresholds as th  # noqa: E402
from radar_driver.sim.threshold_table import regenerate  # noqa: E402

TARGET_S = 60.0


def pfa_table(n_profiles: int = 640, seed: int = 99) -> None:
    noise = {k: th.noise_profiles(k, n_profiles, seed) for k in th.NOISE_KINDS}
    print(
        f"\nmeasured P_FA / asked on held-out noise ({n_profiles} x {th.N_BINS} bins per kind, "
        f"seed {seed})"
    )
    print(
        f"{'spec':28s} "
        + " ".join(f"{k + ' ' + f'{p:g}':>18s}" for k in th.NOISE_KINDS for p in (1e-3, 1e-2))
    )
    for spec in th.CALIBRATED_SPECS:
        cells = []
        for k in th.NOISE_KINDS:
            s = score(noise[k], spec)
            for p in (1e-3, 1e-2):
                try:
                    t = th.calibrated_threshold(spec, p, k)
                    cells.append(f"{np.mean(s > t) / p:18.2f}")
                except th.ThresholdError:
                    cells.append(f"{'unreachable':>18s}")
        print(f"{spec:28s} " + " ".join(cells))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pfa-table", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    table = regenerate()
    t_cal = time.perf_counter() - t0
    noise = {k: th.noise_profiles(k, th.CAL_PROFILES, th.CAL_SEED) for k in th.NOISE_KINDS}
    t0 = time.perf_counter()
    for spec in th.CALIBRATED_SPECS:
        for k in th.NOISE_KINDS:
            score(noise[k], spec)
    t_base = time.perf_counter() - t0
    n = len(table["entries"])
    print(
        f"{n} specs x {len(th.NOISE_KINDS)} noise kinds x {th.CAL_PROFILES} profiles x "
        f"{th.N_BINS} bins + {table['clutter_profiles']} clutter profiles, one thread"
    )
    print(f"scoring only (baseline): {t_base:6.1f} s")
    print(f"calibration (make thresholds): {t_cal:6.1f} s, {t_cal / t_base:.2f}x the baseline")
    ok = t_cal <= TARGET_S
    print(
        f"calibrating all families: {t_cal:.1f} s (target <= {TARGET_S:.0f} s): "
        f"{'PASS' if ok else 'FAIL'}"
    )
    if args.pfa_table:
        pfa_table()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
