"""Benchmark of the flight log: what logging costs, a 1-hour log written fast, and scoring it.

1. Cost: the in-process pipeline on 256-bin, 8-antenna simulator frames (made beforehand),
   with the MCAP logger (every default topic: frames with their bins, detections, labels,
   timing, obstacles, vehicle states, the Foxglove views) and without it, in the same run; the
   difference per frame, as a share of one core at 30 FPS. Target: <= 5 %.
2. A 1-hour log at 30 FPS (108,000 frames) written at full speed: resident memory at 10 % and
   at the end, bytes per hour (the disk budget), and indexing (the file opens with its
   summary).
3. `avoid roc` on that log (reading profiles and labels of 100,000+ frames, scoring, the ROC
   sweep) against the same frames from .npy files in the same run. Target: <= 60 s.

    python bench/bench_logging.py [--frames 108000] [--cost-frames 3000] [--dir DIR]
"""

import _common  # noqa: F401  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from avoid.frames import Labels, VehicleState  # noqa: E402
from radar_driver.sim.simulator import Simulator  # noqa: E402
from radar_driver.source import RadarSource, SourceSpec  # noqa: E402
from replay.reader import open_log  # noqa: E402
from avoid.roc import evaluate  # noqa: E402
from replay.roc import load_log_inputs  # noqa: E402
from service.config import load_config  # noqa: E402
from service.runner import Pipeline, make_logger  # noqa: E402

DETECTOR = "safa:D=15,train=10,guard=5"


class Frames(RadarSource):
    """Pre-made frames with increasing stamps, their truth as labels, a vehicle state each."""

    kind = "bench"

    def __init__(self, frames, truths, limit: int, t0_ns: int = 1_700_000_000 * 10**9):
        super().__init__(SourceSpec("bench"))
        self.frames, self.truths, self.limit, self.i, self.t0_ns = frames, truths, limit, 0, t0_ns
        self.frame_period_s = 1 / 30

    def _open(self) -> None:
        pass

    def _stamp(self, i: int) -> int:
        return self.t0_ns + int(i * 1e9 / 30)

    def _read(self, timeout_s):
        if self.i >= self.limit:
            self.exhausted = True
            return None
        f = self.frames[self.i % len(self.frames)]
        t = self._stamp(self.i)
        self.i += 1
        return replace(f, seq=self.i, t_sample_ns=t, t_publish_ns=t)

    def labels(self, frame):
        truth = self.truths[(frame.seq - 1) % len(self.truths)]
        return Labels(
            frame.radar_id,
            frame.seq,
            frame.t_sample_ns,
            frame.t_publish_ns,
            tuple(int(b) for b in truth.labels),
            "sim",
        )

    def take_vehicle_states(self):
        t = self._stamp(self.i)
        return [VehicleState(self.i, t, t, 0.01, -0.02, 0.3, 1.5, True)]


def pipeline(frames, truths, n: int, log_dir: Path | None):
    cfg = load_config(
        None,
        {},
        [
            f"detector.spec={DETECTOR}",
            # safa's scores saturate on noise, so it has no calibrated threshold: an explicit
            # one (what is logged, not how well it detects, is measured here)
            "detector.threshold=0.999",
            "zenoh.enabled=false",
            f"log.dir={log_dir or 'unused'}",
        ],
    )
    logger = make_logger(cfg) if log_dir is not None else None
    return Pipeline(
        cfg, source=Frames(frames, truths, n), logger=logger, clock=time.time_ns
    ), logger


def cpu_per_frame(frames, truths, n: int, log_dir: Path | None) -> float:
    pipe, logger = pipeline(frames, truths, n, log_dir)
    for _ in range(50):
        pipe.step(0.0)
    t0 = time.process_time()
    while not pipe.source.exhausted:
        pipe.step(0.0)
    cpu = time.process_time() - t0
    if logger is not None:
        logger.close()
    return cpu / (n - 50)


def rss_now_mb() -> float:
    import os

    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=108_000, help="frames of the long log")
    ap.add_argument("--cost-frames", type=int, default=3000)
    ap.add_argument("--dir", help="where to write the logs (default: a temporary directory)")
    ap.add_argument(
        "--roc-only",
        action="store_true",
        help="only part 3, on the long log a previous run left in --dir",
    )
    args = ap.parse_args()
    if args.roc_only and not args.dir:
        ap.error("--roc-only needs the --dir of a previous run")
    work = Path(args.dir or tempfile.mkdtemp(prefix="bench-logging-"))
    work.mkdir(parents=True, exist_ok=True)
    sim = Simulator("aisle", seed=1, n_tx=2, label_mode="peak")
    made = [sim.frame(i) for i in range(90)]
    frames, truths = [m[0] for m in made], [m[1] for m in made]
    ok = True
    try:
        if args.roc_only:
            return roc_part(sorted((work / "long").glob("*.mcap")), work)
        # 1. cost
        without = min(cpu_per_frame(frames, truths, args.cost_frames, None) for _ in range(2))
        with_log = min(
            cpu_per_frame(frames, truths, args.cost_frames, work / f"cost{i}") for i in range(2)
        )
        cost = with_log - without
        share = 100 * cost * 30
        print(
            f"logging cost: pipeline {without * 1e3:.3f} ms/frame without the logger, "
            f"{with_log * 1e3:.3f} ms with it: {cost * 1e3:.3f} ms/frame = {share:.1f} % of "
            f"a core at 30 FPS (target <= 5 %); logging / pipeline {cost / without:.2f}"
        )
        ok &= share <= 5.0
        for i in range(2):
            shutil.rmtree(work / f"cost{i}")

        # 2. a 1-hour log, fast
        long_dir = work / "long"
        pipe, logger = pipeline(frames, truths, args.frames, long_dir)
        t0 = time.monotonic()
        rss = []
        while not pipe.source.exhausted:
            pipe.step(0.0)
            if pipe.stats.frames in (args.frames // 10, args.frames - 1) and len(rss) < 2:
                rss.append(rss_now_mb())
        logger.close()
        wall = time.monotonic() - t0
        files = sorted(long_dir.glob("*.mcap"))
        size = sum(p.stat().st_size for p in files)
        hours = args.frames / 30 / 3600
        t1 = time.monotonic()
        n_indexed = 0
        for p in files:
            with open_log(p) as log:
                n_indexed += log.counts.get("avoid/radar/front/frame", 0)
        print(
            f"1-hour log: {args.frames} frames in {wall:.0f} s ({args.frames / wall:.0f} "
            f"frames/s), {len(files)} file(s), {size / 1e9:.2f} GB = {size / hours / 1e9:.2f} "
            f"GB per hour at 30 FPS; RSS {rss[0]:.0f} MB at 10 % -> {rss[-1]:.0f} MB at the "
            f"end; {n_indexed} frames indexed, summaries opened in "
            f"{time.monotonic() - t1:.2f} s"
        )
        ok &= n_indexed == args.frames and rss[-1] - rss[0] < 50

        ok &= roc_part(files, work) == 0
    finally:
        if args.dir is None:
            shutil.rmtree(work, ignore_errors=True)
    print(f"targets: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


def roc_part(files, work: Path) -> int:
    """3. roc on the long log, against the same frames from .npy files."""
    t0 = time.monotonic()
    profiles, labels, info = load_log_inputs(files)
    t_read = time.monotonic() - t0
    result = evaluate(profiles, labels, [DETECTOR])
    t_log = time.monotonic() - t0
    np.save(work / "profiles.npy", profiles)
    lab = np.empty(len(labels), dtype=object)
    lab[:] = labels
    np.save(work / "labels.npy", lab, allow_pickle=True)
    t0 = time.monotonic()
    p2 = np.load(work / "profiles.npy")
    l2 = list(np.load(work / "labels.npy", allow_pickle=True))
    evaluate(p2, l2, [DETECTOR])
    t_npy = time.monotonic() - t0
    pd = result["detectors"][0]["pd_at_pfa"]["0.005"]
    print(
        f"avoid roc on the log: {info['frames_labelled']} frames in {t_log:.1f} s "
        f"(reading {t_read:.1f} s), target <= 60 s; from .npy files {t_npy:.1f} s; "
        f"log / npy {t_log / t_npy:.2f}; P_D at P_FA 0.5 % = {pd}"
    )
    return 0 if t_log <= 60 else 1


if __name__ == "__main__":
    sys.exit(main())
