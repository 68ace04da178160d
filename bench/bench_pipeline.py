"""Benchmark of the service's per-frame path and a compressed soak.

1. Latency: frame arrival -> its map handed to the MAVLink link (a real pymavlink `udpout` to
   a loopback socket), in-process, 256-bin frames with 8 virtual antennas from the simulator
   (made beforehand, so their cost is not counted), paced at 30 FPS for 10 s; CPU of the
   process over that time. Baseline in the same run: the same pipeline with OS-CFAR.
   Targets: p99 <= 2 ms, CPU <= 5 % of one core.
2. Split: the same frames through `avoid node detector` and `avoid node sectors` processes
   over Zenoh on loopback: frame published -> obstacle map received.
3. Soak: 100,000 frames at full speed (``--soak N``): resident memory at 10 % and at the end, and
   latency p99 of the first and last tenth, no frame lost.
4. Live view: the paced run of 1 (default detector) with and without the live view
   (`replay.live.LiveView` on a free loopback port, no client connected), in alternation in
   this process (``--live-rounds N`` pairs): the CPU delta in % of a core. Target <= 1 %.
   The VM's noise in that delta is near the target, so the live view's own path is timed too:
   every `Pipeline._emit` of unpaced steps with no bus and no log (all of it is the live view's
   work: without one it returns at once), per frame and as % of a core at 30 FPS.

    python bench/bench_pipeline.py [--seconds 10] [--soak 100000 (0: none)] [--no-split]
        [--live-rounds 3 (0: none)]
"""

import os

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import resource  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402


import numpy as np  # noqa: E402

from radar_driver.sim.simulator import Simulator  # noqa: E402
from radar_driver.source import RadarSource, SourceSpec  # noqa: E402
from service.config import Config, load_config  # noqa: E402
from service.runner import Pipeline, make_bridge  # noqa: E402


class Frames(RadarSource):
    """A source replaying pre-made frames with fresh stamps, optionally paced."""

    kind = "bench"

    def __init__(self, frames, paced: bool, limit: int):
        super().__init__(SourceSpec("bench"))
        self.frames, self.paced, self.limit, self.i = frames, paced, limit, 0
        self.frame_period_s = 1 / 30
        self.t0 = time.monotonic()

    def _open(self) -> None:
        pass

    def _read(self, timeout_s):
        if self.i >= self.limit:
            self.exhausted = True
            return None
        if self.paced:
            due = self.t0 + self.i * self.frame_period_s
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        f = self.frames[self.i % len(self.frames)]
        self.i += 1
        return replace(f, seq=self.i, t_sample_ns=time.time_ns(), t_publish_ns=time.time_ns())


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6  # KiB -> MB


def paced_run(frames, detector: str, threshold: float, seconds: float, port: int, live=None):
    cfg = load_config(
        None,
        {},
        [
            f"detector.spec={detector}",
            f"detector.threshold={threshold}",
            "zenoh.enabled=false",
            f"mavlink.url=udpout:127.0.0.1:{port}",
        ],
    )
    bridge = make_bridge(cfg)
    n = int(seconds * 30)
    pipe = Pipeline(cfg, source=Frames(frames, True, n), bridge=bridge, live=live)
    for _ in range(30):  # warm-up outside the measurement
        pipe.step(0.1)
    pipe.stats.latency_ns.clear()
    pipe.source = Frames(frames, True, n)
    cpu0, t0 = time.process_time(), time.monotonic()
    while not pipe.source.exhausted:
        pipe.step(0.1)
    cpu, wall = time.process_time() - cpu0, time.monotonic() - t0
    bridge.close()
    lat = np.asarray(pipe.stats.latency_ns) / 1e6
    return lat, 100.0 * cpu / wall, bridge.status.sent


def split_run(frames, seconds: float):
    from service.bus import Bus

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    common = [
        "--set",
        "zenoh.mode=client",
        "--set",
        "zenoh.listen=",
        "--set",
        f"zenoh.connect={endpoint}",
    ]
    lat = []
    with Bus(listen=[endpoint], mode="router") as bus:
        procs = [
            subprocess.Popen(
                [sys.executable, "-m", "avoid.cli", "node", n, *common], stderr=subprocess.DEVNULL
            )
            for n in ("sectors", "detector")
        ]
        try:
            sub = bus.subscribe("obstacles", size=1024)
            time.sleep(2.0)
            src = Frames(frames, False, int(seconds * 30))
            sent = {}
            t0 = time.monotonic()
            while not src.exhausted:
                due = t0 + src.i / 30.0
                while time.monotonic() < due:  # receive while waiting for the next frame
                    m = sub.poll()
                    if m is not None:
                        lat.append((time.time_ns() - sent[m.t_sample_ns]) / 1e6)
                    else:
                        time.sleep(0.0002)
                f = src.read_frame(0.1)
                if f is None:
                    break
                sent[f.t_sample_ns] = time.time_ns()
                bus.publish(
                    "frame",
                    replace(f, radar_id="front", config=replace(f.config, radar_id="front")),
                    "front",
                )
                while (m := sub.poll()) is not None:
                    lat.append((time.time_ns() - sent[m.t_sample_ns]) / 1e6)
            deadline = time.monotonic() + 2.0
            while len(lat) < len(sent) and time.monotonic() < deadline:
                m = sub.get(0.1)
                if m is not None:
                    lat.append((time.time_ns() - sent[m.t_sample_ns]) / 1e6)
        finally:
            for p in procs:
                p.terminate()
                p.wait(10)
    return np.asarray(lat), len(sent)


def live_view_cost(frames, seconds: float, port: int, rounds: int):
    """CPU [% of a core] and latency p99 [ms] of the paced default pipeline without and with
    the live view (no client), ``rounds`` pairs in alternation (drift hits both alike)."""
    from replay.live import LiveView

    default = Config().detector
    off, on = [], []
    for _ in range(rounds):
        lat, cpu, _ = paced_run(frames, default.spec, default.threshold, seconds, port)
        off.append((cpu, np.percentile(lat, 99)))
        with LiveView("127.0.0.1", 0) as live:
            lat, cpu, _ = paced_run(
                frames, default.spec, default.threshold, seconds, port, live=live
            )
            assert live.sent == 0  # nobody connected: nothing sent
        on.append((cpu, np.percentile(lat, 99)))
    return np.asarray(off), np.asarray(on)


def live_emit_cost(frames, n: int = 600):
    """Time spent in `Pipeline._emit` per frame [us] and messages per frame, over ``n``
    unpaced steps with the live view (no client), with no bus and no log: with neither it
    returns at once, so this is the live view's whole cost on the pipeline's thread (an upper
    bound: the timing wrapper is counted too). The same without the live view, for reference."""
    from replay.live import LiveView

    cfg = load_config(None, {}, ["zenoh.enabled=false", "log.enabled=false"])
    out = []
    for live in (LiveView("127.0.0.1", 0), None):
        pipe = Pipeline(cfg, source=Frames(frames, False, 10**9), live=live)
        for _ in range(30):
            pipe.step(0.1)
        spent, calls, emit = [0], [0], pipe._emit

        def timed(*args, emit=emit, spent=spent, calls=calls):
            t0 = time.perf_counter_ns()
            emit(*args)
            spent[0] += time.perf_counter_ns() - t0
            calls[0] += 1

        pipe._emit = timed
        frames0 = pipe.stats.frames
        for _ in range(n):
            pipe.step(0.1)
        done = pipe.stats.frames - frames0
        out.append((spent[0] / done / 1e3, calls[0] / done))
        if live is not None:
            assert live.sent == 0 and not pipe.side_errors
            live.close()
    return out


def rss_now_mb() -> float:
    """Resident memory now [MB] (Linux /proc; tracemalloc would slow the loop 3x)."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def soak(frames, n: int):
    cfg = load_config(None, {}, ["zenoh.enabled=false"])
    pipe = Pipeline(cfg, source=Frames(frames, False, n))
    t0 = time.monotonic()
    snap = []
    while not pipe.source.exhausted:
        pipe.step(0.1)
        if pipe.stats.frames in (n // 10, n - 1) and len(snap) < 2:
            snap.append(rss_now_mb())
    wall = time.monotonic() - t0
    lat = np.asarray(pipe.stats.latency_ns) / 1e6
    tenth = max(len(lat) // 10, 1)
    return (
        pipe.stats.frames,
        wall,
        snap,
        np.percentile(lat[:tenth], 99),
        np.percentile(lat[-tenth:], 99),
    )


def idle_gap_cost(frames, gaps_s=(0.0, 0.005, 1 / 30), n: int = 150):
    """Detector + sectors time of one frame, run right after the previous one and after an
    idle gap spent spinning (so neither sleep nor frequency scaling enters): on a VM the
    caches are shared with other guests, and a gap of a frame period makes the same work
    slower. A small-footprint loop (a sort) is timed alongside as the control."""
    cfg = load_config(None, {}, ["zenoh.enabled=false"])
    pipe = Pipeline(cfg, source=Frames(frames, False, 10**9))
    pipe.step(0.1)
    frame = pipe.radar.read(0.1)  # mounted, as the pipeline's stages take it
    small = np.random.default_rng(0).random(256)

    def pipeline_work():
        pipe.nodes["sectors"].update(pipe.detector.update(frame, 0), time.time_ns())

    def control_work():
        for _ in range(50):
            np.sort(small)

    out = {}
    for name, work in (("detector+sectors", pipeline_work), ("control", control_work)):
        for gap in gaps_s:
            times = []
            for _ in range(n):
                due = time.perf_counter() + gap
                while time.perf_counter() < due:
                    pass
                t0 = time.perf_counter_ns()
                work()
                times.append(time.perf_counter_ns() - t0)
            out[name, gap] = float(np.median(times)) / 1e3
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--soak", type=int, default=100_000)
    ap.add_argument("--no-split", action="store_true")
    ap.add_argument("--live-rounds", type=int, default=3)
    args = ap.parse_args()
    sim = Simulator("aisle", seed=1, n_tx=2)
    frames = [sim.frame(i)[0] for i in range(90)]
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    port = rx.getsockname()[1]
    print(
        f"in-process, 256 bins x 8 antennas, 30 FPS for {args.seconds:g} s, MAVLink to "
        f"udpout 127.0.0.1:{port}"
    )
    results = {}
    default = Config().detector
    for name, spec, threshold in (
        (f"default ({default.spec})", default.spec, default.threshold),
        ("safa", "safa:D=9,train=10,guard=5", 0.95),
        ("os (baseline)", "os:k=0.7", 0.95),
    ):
        lat, cpu, sent = paced_run(frames, spec, threshold, args.seconds, port)
        results[name] = (lat, cpu)
        print(
            f"  {name:16s} latency p50 {np.percentile(lat, 50):.3f} ms, p99 "
            f"{np.percentile(lat, 99):.3f} ms, max {lat.max():.3f} ms; CPU {cpu:.1f} % of a "
            f"core; {sent} MAVLink messages sent"
        )
    ratio = np.percentile(results["os (baseline)"][0], 99) / np.percentile(results["safa"][0], 99)
    print(f"  p99 ratio os / safa: {ratio:.2f}")
    lat, cpu = results[f"default ({default.spec})"]
    p99 = np.percentile(lat, 99)
    ok = p99 <= 2.0 and cpu <= 5.0
    print(f"  targets (the default detector) p99 <= 2 ms, CPU <= 5 %: {'met' if ok else 'NOT met'}")
    gap = idle_gap_cost(frames)
    for name in ("detector+sectors", "control"):
        cells = ", ".join(
            f"{us:.0f} us after {g * 1e3:.0f} ms" for (n, g), us in gap.items() if n == name
        )
        print(f"  idle-gap sensitivity, {name} (median): {cells}")
    if args.live_rounds > 0:  # (--live-rounds 0: no live-view measurement)
        off, on = live_view_cost(frames, args.seconds, port, args.live_rounds)
        delta = on[:, 0] - off[:, 0]
        live_ok = delta.mean() <= 1.0
        ok = ok and live_ok
        print(
            f"  live view, no client ({args.live_rounds} pairs): CPU {off[:, 0].mean():.2f} -> "
            f"{on[:, 0].mean():.2f} % of a core, delta {delta.mean():+.2f} (pairs "
            f"{', '.join(f'{d:+.2f}' for d in delta)}); latency p99 {off[:, 1].mean():.3f} -> "
            f"{on[:, 1].mean():.3f} ms; target delta <= 1 %: {'met' if live_ok else 'NOT met'}"
        )
    if args.live_rounds > 0:
        (us, per_frame), (us_off, _) = live_emit_cost(frames)
        print(
            f"  live view path, no client: {us:.1f} us a frame in Pipeline._emit "
            f"({per_frame:.1f} messages; {us_off:.1f} us without the live view) = "
            f"{us * 30 / 1e4:.3f} % of a core at 30 FPS"
        )
    if not args.no_split:
        lat, n = split_run(frames, args.seconds)
        print(
            f"split over Zenoh (detector and sectors processes): {lat.size}/{n} maps, latency "
            f"p50 {np.percentile(lat, 50):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms"
        )
    if args.soak > 0:  # (--soak 0: no soak)
        frames_done, wall, mem, p99_first, p99_last = soak(frames, args.soak)
        print(
            f"soak: {frames_done}/{args.soak} frames in {wall:.0f} s ({frames_done / wall:.0f}"
            f" frames/s); RSS {mem[0]:.1f} MB at 10 % -> {mem[-1]:.1f} MB at the end; "
            f"latency p99 first tenth {p99_first:.3f} ms, last tenth {p99_last:.3f} ms; "
            f"max RSS {rss_mb():.0f} MB"
        )
    rx.close()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
