"""Benchmark of the fleet engine: ``avoid roc`` over many logs, serial and on Dask workers.

1. Frames/s of one detector (``os:k=0.7``, the service's operating point) over flight logs,
   reading included, in the same process: the in-memory path (every log's frames at once,
   `replay.roc.load_log_inputs` then `avoid.roc.evaluate`: the baseline), the logs scored
   apart in this process (`replay.roc.evaluate_logs`, `SerialEngine`: what ``avoid roc LOG...``
   runs), and on a `distributed.LocalCluster` of 1 and of 2 single-threaded worker processes
   (``--dask``; the cluster's start is not timed, each run is). Checks every document equals
   the baseline's, prints frames/s and the ratios. The logs are ``--logs`` (files or
   directories), or ``--make-logs N`` of the service's default flight (``avoid run --source
   sim:aisle,frames=1142,realtime=0``).
2. How the cost grows with the number of logs: 10, 100 and 1,000 small generated logs
   (``--small-frames`` frames each, Rayleigh clutter with labelled echoes), each size scored
   in a fresh process so that its peak memory (``ru_maxrss``) is its own, serially, by the
   in-memory path and by the logs apart. Prints seconds, ms per log and the peak RSS.

    python bench/bench_fleet.py [--logs LOG ... | --make-logs 8] [--repeats 2]
                                [--sizes 10,100,1000] [--small-frames 20]
"""

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from avoid import wire  # noqa: E402
from avoid.frames import Labels, RadarConfig, RadarFrame  # noqa: E402
from avoid.roc import evaluate  # noqa: E402
from replay.fleet import DaskEngine, SerialEngine  # noqa: E402
from replay.logger import McapLogger  # noqa: E402
from replay.reader import expand_paths  # noqa: E402
from replay.roc import evaluate_logs, load_log_inputs, service_thresholds  # noqa: E402

SPEC = "os:k=0.7"


def in_memory(paths) -> dict:
    profiles, labels, _ = load_log_inputs(paths)
    return evaluate(profiles, labels, [SPEC], 5, operating=service_thresholds([SPEC]))


def apart(paths, engine) -> dict:
    return evaluate_logs(paths, [SPEC], 5, operating=service_thresholds([SPEC]), engine=engine)[0]


def make_flights(directory: Path, n_logs: int, frames: int) -> list[Path]:
    """``n_logs`` logs of the service's default flight (two at a time: the machine's cores)."""
    procs, out = [], []
    for seed in range(1, n_logs + 1):
        target = directory / f"log{seed}"
        argv = [sys.executable, "-m", "avoid.cli", "run", "--source"]
        argv += [f"sim:aisle,seed={seed},frames={frames},realtime=0", "--set", f"log.dir={target}"]
        argv += ["--set", "zenoh.enabled=false", "--mavlink", "udpout:127.0.0.1:9"]
        procs.append(subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        if len(procs) == 2 or seed == n_logs:
            for p in procs:
                if p.wait() != 0:
                    raise SystemExit(f"avoid run failed ({p.returncode})")
            procs = []
        out.append(target)
    return sorted(p for d in out for p in d.glob("*.mcap"))


def bench_workers(paths, repeats: int) -> bool:
    n_frames = load_log_inputs(paths)[2]["frames_labelled"]
    print(
        f"1. avoid roc {SPEC} on {len(paths)} log(s), {n_frames} labelled frames, reading included"
    )
    want = in_memory(paths)
    t_base = _common.best_time(lambda: in_memory(paths), repeats)
    rows = [("in memory (baseline)", t_base, True)]
    serial = SerialEngine()
    rows.append(
        (
            "apart, this process",
            _common.best_time(lambda: apart(paths, serial), repeats),
            apart(paths, serial) == want,
        )
    )
    for n in (1, 2):
        with DaskEngine(None, n) as engine:
            same = apart(paths, engine) == want  # also the warm-up: imports on the workers
            rows.append(
                (
                    f"apart, Dask {n} worker{'s' if n > 1 else ''}",
                    _common.best_time(lambda e=engine: apart(paths, e), repeats),
                    same,
                )
            )
    ok = True
    for name, t, same in rows:
        print(
            f"   {name:24} {n_frames / t:9.0f} frames/s  {t:6.2f} s  {t_base / t:5.2f}x the baseline  same document: {'yes' if same else 'NO'}"
        )
        ok &= same
    one, two = rows[2][1], rows[3][1]
    print(f"   2 Dask workers / 1 Dask worker: {one / two:.2f}x")
    return ok


# ----------------------------------------------------------------------------- scale


def small_logs(directory: Path, n_logs: int, frames: int, seed: int = 3) -> None:
    """``n_logs`` labelled logs of ``frames`` frames (Rayleigh clutter, 4-12 echoes with their
    labels), one per flight folder."""
    rng = np.random.default_rng(seed)
    config = RadarConfig()
    n_bins = int(config.n_samples)
    for i in range(n_logs):
        with McapLogger(directory / f"flight{i}", fsync=False) as log:
            for k in range(frames):
                t = 10**18 + i * 10**12 + k * 33_000_000
                lab = np.sort(rng.choice(n_bins, int(rng.integers(4, 13)), replace=False))
                profile = rng.rayleigh(0.05, n_bins).astype(np.float32)
                profile[lab] += rng.uniform(0.05, 1.0, lab.size).astype(np.float32)
                frame = RadarFrame("front", k, t, t, profile, config)
                labels = Labels("front", k, t, t, tuple(lab.tolist()), "sim")
                for topic, msg in (("frame", frame), ("labels", labels)):
                    log.write(
                        f"avoid/radar/front/{topic}",
                        *wire.encode(msg),
                        log_time_ns=t,
                        publish_time_ns=t,
                    )


def scale_run(directory: str, how: str) -> dict:
    """One size, in this (fresh) process: seconds and the peak RSS."""
    paths = expand_paths([directory], recursive=True)
    t0 = time.perf_counter()
    doc = in_memory(paths) if how == "memory" else apart(paths, SerialEngine())
    seconds = time.perf_counter() - t0
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"seconds": seconds, "rss_mb": rss_mb, "frames": doc["frames"], "logs": len(paths)}


def bench_scale(sizes, frames: int) -> None:
    print(
        f"2. cost against the number of logs ({frames} frames each, {SPEC}, serial, a fresh process per run)"
    )
    print(f"   {'logs':>5} {'frames':>7}   {'in memory':>24}   {'logs apart':>24}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            d = Path(tmp) / f"n{n}"
            small_logs(d, n, frames)
            cells = []
            for how in ("memory", "apart"):
                res = subprocess.run(
                    [sys.executable, __file__, "--scale-run", str(d), how],
                    check=True,
                    capture_output=True,
                    text=True,
                )
                r = json.loads(res.stdout.splitlines()[-1])
                cells.append(
                    f"{r['seconds']:6.2f} s {1e3 * r['seconds'] / n:6.1f} ms/log {r['rss_mb']:5.0f} MB"
                )
            print(f"   {n:5d} {n * frames:7d}   {cells[0]:>24}   {cells[1]:>24}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", nargs="+", help="labelled MCAP logs or directories")
    parser.add_argument("--make-logs", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--sizes", default="10,100,1000")
    parser.add_argument("--small-frames", type=int, default=20)
    parser.add_argument("--scale-run", nargs=2, metavar=("DIR", "HOW"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.scale_run:
        print(json.dumps(scale_run(*args.scale_run)))
        return 0
    if args.logs:
        ok = bench_workers(expand_paths(args.logs, recursive=True), args.repeats)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            ok = bench_workers(make_flights(Path(tmp), args.make_logs, 1142), args.repeats)
    if args.sizes:  # "" skips part 2
        bench_scale([int(n) for n in args.sizes.split(",")], args.small_frames)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
