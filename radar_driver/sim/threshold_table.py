"""`make thresholds`: regenerate the detectors' calibrated-threshold table.

    python -m radar_driver.sim.threshold_table [--specs SPEC ...] [--out PATH] [--check]

The noise-only profiles and the rule live in `avoid.detectors.thresholds` (pure computation);
this entry point adds the clutter-only profiles, which need the simulator: ``CLUTTER_FRAMES``
frames of the calibrated ``aisle`` scene (seed ``CLUTTER_SEED``, the flight toward the
shelves) with every labelled scatterer removed, so that what is left is the floor, the point
clutter and their wall images, never an obstacle. ``--specs`` replaces the shipped list
(`CALIBRATED_SPECS`) and ``--add`` adds specs to the stored table; ``--check`` only reports
whether the stored table is stale. On a terminal, a progress bar goes to stderr
(`replay.progress`: this entry point is of the I/O layer, like the dataset writer).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields, replace

import numpy as np

from avoid.detectors import thresholds as th
from radar_driver.sim.scenes import Scatterers, make_scene
from radar_driver.sim.simulator import Simulator
from replay.progress import job_progress

CLUTTER_FRAMES = 96
CLUTTER_SEED = 4242
CLUTTER_PERIOD_S = 0.25  # frames 0.25 s apart: 24 s of flight, 7 m of the hall


def clutter_profiles(n_frames: int = CLUTTER_FRAMES, seed: int = CLUTTER_SEED) -> np.ndarray:
    """Clutter-only profiles [n_frames, 256]: the ``aisle`` scene without its obstacles."""

    scene = make_scene("aisle", seed)
    full = scene.scatterers

    def clutter_only(t_s: float) -> Scatterers:
        s = full(t_s)
        keep = ~np.asarray(s.target, bool)
        return Scatterers(*(getattr(s, f.name)[keep] for f in fields(Scatterers)))

    sim = Simulator(
        replace(scene, scatterers=clutter_only), seed=seed, frame_period_s=CLUTTER_PERIOD_S
    )
    return np.stack([np.asarray(sim.frame(i)[0].profile, np.float64) for i in range(n_frames)])


def regenerate(specs=th.CALIBRATED_SPECS, progress=None) -> dict:
    """The table of ``specs`` with the simulator's clutter profiles."""
    return th.calibrate_table(specs, clutter_profiles(), progress=progress)


def write_table(table: dict, path) -> None:
    with open(path, "w") as fh:
        json.dump(table, fh, indent=1)
        fh.write("\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m radar_driver.sim.threshold_table", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--specs", nargs="+", help="calibrate these specs instead of the shipped list")
    ap.add_argument("--add", nargs="+", metavar="SPEC", help="add these specs to the table")
    ap.add_argument("--out", default=str(th.TABLE_PATH), help="table path (default: the package's)")
    ap.add_argument("--check", action="store_true", help="only report a stale table")
    args = ap.parse_args(argv)
    if args.check:
        stale = th.stale_entries(th.load_table(args.out))
        for line in stale:
            print(line, file=sys.stderr)
        return 1 if stale else 0
    t0 = time.perf_counter()
    if args.add:
        table = th.load_table(args.out)
        with job_progress("thresholds", unit="spec") as progress:
            extra = th.calibrate_table(args.add, clutter_profiles(), progress=progress)
        if table["generator"] != extra["generator"]:
            print(
                "the stored table has other generation constants: regenerate it whole",
                file=sys.stderr,
            )
            return 2
        table = {**table, "entries": {**table["entries"], **extra["entries"]}}
    else:
        with job_progress("thresholds", unit="spec") as progress:
            table = regenerate(args.specs or th.CALIBRATED_SPECS, progress=progress)
    write_table(table, args.out)
    print(
        f"wrote {args.out}: {len(table['entries'])} specs in {time.perf_counter() - t0:.1f} s",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
