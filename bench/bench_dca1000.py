"""Benchmark of the DCA1000 receiver: the paper's frame at 30 FPS over loopback UDP.

The paper's frame is 256 samples x 128 chirps x 4 RX, complex int16 = 524,288 B, 360.09
packets of 1456 B (frames do not align to packets). A sender process streams it like the FPGA
does (u32 sequence, 48-bit byte count, payload; one frame's packets back to back every
1/FPS s) to 127.0.0.1 for ``--seconds``; the receiver in this process counts the frames it
gets and its CPU time.

CPU is measured with ``time.process_time()`` of this (receiving) process only, so the sender
process is not counted: it covers the receive thread (``recv_into``, assembly by byte count)
and the caller's ``read_frame`` (deinterleave, range FFT, zero-Doppler bins, profile). CPU %
is that time over the wall time of the run (100 % = one core).

The baseline, in the same process on the same stream, is a naive receiver: ``recv`` into new
bytes objects appended to a Python list, ``b"".join`` once a frame's worth arrived (by packet,
blind to loss and reordering), then the same deinterleave and DSP. Both are timed with and
without the DSP (``--no-dsp`` reports only the receive side).

    python bench/bench_dca1000.py [--seconds 5] [--fps 30] [--no-dsp]
"""

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import multiprocessing as mp  # noqa: E402
import socket  # noqa: E402
import struct  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402


import numpy as np  # noqa: E402

from avoid.frames import RadarConfig  # noqa: E402
from radar_driver.dca1000_signal import deinterleave, frame_bytes, frame_from_adc, interleave  # noqa: E402
from radar_driver.sim.signal import Paths, if_signal  # noqa: E402
from radar_driver.source import make_source  # noqa: E402

PAYLOAD_BYTES = 1456
CFG = RadarConfig()  # the paper's Table I: 256 x 128 x 4 RX, 1 TX


def _sender(address, raw: bytes, n_frames: int, fps: float, t0: float, done) -> None:
    """The FPGA: stream ``n_frames`` copies of ``raw`` as one byte stream, paced at ``fps``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
    fb = len(raw)
    ring = raw + raw[:PAYLOAD_BYTES]
    seq, off = 1, 0
    for k in range(n_frames):
        due = t0 + k / fps
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        end = (k + 1) * fb
        while off < end:
            n = min(PAYLOAD_BYTES, end - off) if k == n_frames - 1 else PAYLOAD_BYTES
            pos = off % fb
            pkt = struct.pack("<IIH", seq, off & 0xFFFFFFFF, off >> 32) + ring[pos : pos + n]
            while True:
                try:
                    sock.sendto(pkt, address)
                    break
                except BlockingIOError:  # pragma: no cover - a full send buffer
                    time.sleep(0.0001)
            seq += 1
            off += n
    sock.close()
    done.set()


def _frame_raw() -> bytes:
    rng = np.random.default_rng(1)
    adc = if_signal(CFG, Paths.direct([3.0, 7.5], [0.2, -0.4]), noise_std=0.05, rng=rng)
    words = interleave(adc, "xwr16xx", scale=2000.0)
    assert words.nbytes == frame_bytes(256, 128, 4) == 524_288
    return words.tobytes()


def _start_sender(address, raw, n_frames, fps):
    ctx = mp.get_context("spawn")
    done = ctx.Event()
    t0 = time.monotonic() + 0.5
    proc = ctx.Process(target=_sender, args=(address, raw, n_frames, fps, t0, done))
    proc.start()
    return proc, done, t0


def run_driver(n_frames: int, fps: float, dsp: bool) -> dict:
    """The Dca1000Source (listen-only) against the sender; CPU of this process."""
    src = make_source(
        f"dca1000:bind=127.0.0.1,data_port=0,cfg_bind_port=0,start=0,frame_period_s={1.0 / fps}"
    )
    src.open()
    proc, done, t0 = _start_sender(src.data_address, _frame_raw(), n_frames, fps)
    got = complete = 0
    cpu0 = None
    last = time.monotonic() + 30.0
    while time.monotonic() < last:
        if cpu0 is None and time.monotonic() >= t0 - 0.05:
            cpu0, wall0 = time.process_time(), time.monotonic()
        if dsp:
            f = src.read_frame(0.1)
            if f is not None:
                got += 1
                complete += f.complete
        else:
            with src._cond:
                if not src._queue:
                    src._cond.wait(0.1)
                item = src._queue.popleft() if src._queue else None
            if item is not None:
                got += 1
                complete += item[2]
        if done.is_set() and got >= n_frames:
            break
        if done.is_set() and last > time.monotonic() + 1.0:
            last = time.monotonic() + 1.0  # drain what is left, then stop
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    counters = src.counters
    status = src.status
    src.close()
    proc.join(timeout=10)
    return {
        "frames": got,
        "complete": complete,
        "cpu_s": cpu,
        "wall_s": wall,
        "lost_packets": counters["lost_packets"],
        "dropped": status.dropped_frames,
        "rcvbuf": src.rcvbuf_bytes,
        "last_error": status.last_error,
    }


def run_naive(n_frames: int, fps: float, dsp: bool) -> dict:
    """Baseline: recv() into a list, join per frame's worth of bytes, same DSP."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    fb = frame_bytes(256, 128, 4)
    proc, done, t0 = _start_sender(sock.getsockname(), _frame_raw(), n_frames, fps)
    parts, have, got = [], 0, 0
    cpu0 = None
    last = time.monotonic() + 30.0
    while time.monotonic() < last:
        if cpu0 is None and time.monotonic() >= t0 - 0.05:
            cpu0, wall0 = time.process_time(), time.monotonic()
        try:
            pkt = sock.recv(65536)
        except TimeoutError:
            if done.is_set():
                break
            continue
        parts.append(pkt[10:])
        have += len(pkt) - 10
        if have >= fb:
            blob = b"".join(parts)
            frame, rest = blob[:fb], blob[fb:]
            parts, have = [rest], len(rest)
            got += 1
            if dsp:
                adc = deinterleave(
                    np.frombuffer(frame, "<i2"), "xwr16xx", True, False, 256, 128, 4, 1
                )
                frame_from_adc(adc, CFG)
        if done.is_set() and got >= n_frames:
            break
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    sock.close()
    proc.join(timeout=10)
    return {"frames": got, "complete": got, "cpu_s": cpu, "wall_s": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--no-dsp", action="store_true", help="time the receive side only")
    args = ap.parse_args(argv)
    n = int(round(args.seconds * args.fps))
    dsp = not args.no_dsp
    print(
        f"DCA1000 loopback: {n} frames of 524,288 B (256 x 128 x 4 RX IQ int16) at "
        f"{args.fps:g} FPS, {PAYLOAD_BYTES} B packets; DSP in the loop: {dsp}"
    )
    print("CPU = time.process_time() of the receiving process (sender is another process)")
    res = {}
    for name, fn in (("driver", run_driver), ("naive", run_naive)):
        r = res[name] = fn(n, args.fps, dsp)
        extra = ""
        if name == "driver":
            extra = (
                f", complete {r['complete']}, lost packets {r['lost_packets']}, "
                f"dropped frames {r['dropped']}, SO_RCVBUF granted {r['rcvbuf']} B"
            )
        print(
            f"{name:7s}: {r['frames']}/{n} frames received ({n - r['frames']} lost){extra}; "
            f"{r['frames'] / r['wall_s']:.1f} frames/s over {r['wall_s']:.2f} s; "
            f"CPU {r['cpu_s']:.3f} s = {100 * r['cpu_s'] / r['wall_s']:.1f} % of a core, "
            f"{1e3 * r['cpu_s'] / max(r['frames'], 1):.2f} ms/frame"
        )
    ratio = (res["naive"]["cpu_s"] / max(res["naive"]["frames"], 1)) / (
        res["driver"]["cpu_s"] / max(res["driver"]["frames"], 1)
    )
    print(f"CPU per frame, naive / driver: {ratio:.2f}x")
    return 0 if res["driver"]["frames"] == n and res["driver"]["complete"] == n else 1


if __name__ == "__main__":
    sys.exit(main())
