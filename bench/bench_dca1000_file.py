"""Benchmark of the DCA1000 recording source: the paper's frame read from a split recording.

The paper's frame is 256 samples x 128 chirps x 4 RX, complex int16 = 524,288 B. ``--frames``
of them (default 60, 31.5 MB) are written as mmWave Studio does, ``adc_data_Raw_0.bin`` and
``adc_data_Raw_1.bin`` split at a byte that is not a frame boundary, with the ``.cfg`` of that
geometry, into a temporary directory. The source (``dca1000-file:...,speed=0``: no pacing) is
opened and read to its end, best of ``--repeats`` (the files are in the page cache after the
first pass: this times the source, not the disk). Every frame goes through the live path's
DSP (deinterleave, range FFT, zero-Doppler bins, profile).

The baseline, in the same process, is the same frames from memory: the words already in
arrays, through `deinterleave` and `frame_from_adc` only, so the ratio is what reading the
files costs on top of the DSP.

    python bench/bench_dca1000_file.py [--frames 60] [--repeats 5]
"""

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from radar_driver.dca1000_signal import deinterleave, frame_bytes, frame_from_adc, interleave  # noqa: E402
from radar_driver.dca1000_file import read_layout  # noqa: E402
from radar_driver.sim.signal import Paths, if_signal  # noqa: E402
from radar_driver.source import make_source  # noqa: E402

TARGET_FPS = 30.0
# The paper's Table I as an mmWave SDK cfg: 4 RX, TX0, 256 samples at 6250 ksps (160 ns),
# 50 MHz/us, 80 us chirps (idle 10 + ramp end 70), 128 loops, 30 frames/s.
CFG = """channelCfg 15 1 0
profileCfg 0 77 10 6 70 0 0 50 1 256 6250 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
frameCfg 0 0 128 0 33.333 1 0
adcCfg 2 1
"""


def make_recording(root: Path, n_frames: int) -> tuple[str, list[np.ndarray]]:
    """The recording on disk and its frames' words in memory; returns (spec, words)."""
    cfg = root / "paper.cfg"
    cfg.write_text(CFG)
    layout = read_layout({"cfg": str(cfg)})
    c = layout.config
    assert layout.frame_bytes == frame_bytes(256, 128, 4) == 524_288
    rng = np.random.default_rng(1)
    adc = if_signal(c, Paths.direct([3.0, 7.5], [0.2, -0.4]), noise_std=0.05, rng=rng)
    one = interleave(adc, "xwr16xx", scale=2000.0)
    words = [one] * n_frames
    raw = one.tobytes()
    cut = (n_frames // 2) * len(raw) + 100_001  # inside a frame, at an odd byte
    with (
        open(root / "adc_data_Raw_0.bin", "wb") as f0,
        open(root / "adc_data_Raw_1.bin", "wb") as f1,
    ):
        for k in range(n_frames):
            start = k * len(raw)
            if start + len(raw) <= cut:
                f0.write(raw)
            elif start >= cut:
                f1.write(raw)
            else:
                f0.write(raw[: cut - start])
                f1.write(raw[cut - start :])
    return f"dca1000-file:{root}/adc_data_Raw_0.bin,cfg={cfg},speed=0", words


def run_source(spec: str) -> int:
    with make_source(spec) as src:
        return sum(1 for _ in src)


def run_memory(words, config) -> int:
    n = 0
    for w in words:
        adc = deinterleave(w, "xwr16xx", True, False, 256, 128, 4, 1)
        frame_from_adc(adc, config)
        n += 1
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-dca1000-file-") as tmp:
        spec, words = make_recording(Path(tmp), args.frames)
        config = read_layout({"cfg": str(Path(tmp) / "paper.cfg")}).config
        sizes = [p.stat().st_size for p in sorted(Path(tmp).glob("adc_data_Raw_*.bin"))]
        print(
            f"DCA1000 recording: {args.frames} frames of 524,288 B (256 x 128 x 4 RX IQ int16) "
            f"in 2 files of {sizes[0]:,} + {sizes[1]:,} B, split mid-frame; speed=0; "
            f"best of {args.repeats}"
        )
        assert run_source(spec) == args.frames  # and warms the page cache
        t_file = _common.best_time(lambda: run_source(spec), args.repeats)
        t_mem = _common.best_time(lambda: run_memory(words, config), args.repeats)
    fps_file, fps_mem = args.frames / t_file, args.frames / t_mem
    print(
        f"dca1000-file source : {fps_file:7.1f} frames/s ({1e3 * t_file / args.frames:.2f} "
        f"ms/frame, {args.frames * 524_288 / t_file / 1e6:.0f} MB/s)"
    )
    print(
        f"from memory (base.) : {fps_mem:7.1f} frames/s ({1e3 * t_mem / args.frames:.2f} "
        "ms/frame: deinterleave + frame_from_adc only)"
    )
    print(
        f"file / memory: {fps_file / fps_mem:.2f}x "
        f"(reading the files costs {1e3 * (t_file - t_mem) / args.frames:.2f} ms/frame)"
    )
    met = fps_file >= TARGET_FPS
    print(f"target >= {TARGET_FPS:g} frames/s: {'met' if met else 'NOT met'}")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
