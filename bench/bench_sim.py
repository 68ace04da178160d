"""Benchmark: FMCW simulator frame rate on one core, fast matrix-product cube vs a naive loop.

Full Table I cube (4 RX x 128 chirps x 256 samples), 20 scatterers in a 4-wall room with
their first- and second-order wall images. The naive baseline builds the same ADC cube with
one np.exp over [chirps, antennas, samples] per path, in the same process.
"""

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import time  # noqa: E402

import numpy as np  # noqa: E402

from avoid.frames import SPEED_OF_LIGHT_M_S, RadarConfig  # noqa: E402
from avoid.multipath.images import Wall, specular_paths  # noqa: E402
from radar_driver.sim.signal import (  # noqa: E402
    Paths,
    frame_outputs,
    noise_std_for_snr,
    range_cube,
    range_fft,
)


def make_paths(rng, cfg):
    walls = [
        Wall((-1, -4), (16, -4)),
        Wall((16, -4), (16, 4)),
        Wall((16, 4), (-1, 4)),
        Wall((-1, 4), (-1, -4)),
    ]
    pos = np.stack(
        [rng.uniform(1, 14, 20), rng.uniform(-3.5, 3.5, 20), rng.uniform(-0.5, 0.5, 20)], axis=1
    )
    vel = rng.normal(0, 0.5, (20, 3))
    ps = specular_paths(np.zeros(3), pos, walls, 2)
    keep = ps.length_m / 2 < 0.98 * cfg.max_range_m
    ps = ps.select(keep)
    amp = np.sqrt(rng.uniform(0.05, 2, 20))[ps.scatterer] / (ps.out_length_m * ps.back_length_m)
    amp = amp * 10 ** (-3 * ps.n_reflections / 20)
    rate = np.sum((ps.out_target_dir + ps.back_target_dir) * vel[ps.scatterer], axis=1)
    return Paths(ps.length_m, amp.astype(complex), rate, ps.departure_az_rad, ps.arrival_az_rad)


def naive_cube(cfg, p, noise_std, rng):
    c = SPEED_OF_LIGHT_M_S
    q = np.arange(cfg.n_chirps)[:, None, None]
    v = np.arange(cfg.n_virtual)[None, :, None]
    n = np.arange(cfg.n_samples)[None, None, :]
    adc = np.zeros((cfg.n_chirps, cfg.n_virtual, cfg.n_samples), complex)
    for i in range(len(p)):
        tau = p.length_m[i] / c + p.range_rate_m_s[i] * q * cfg.chirp_period_s / c
        adc += p.amplitude[i] * np.exp(
            1j
            * (
                -2 * np.pi * cfg.slope_hz_per_s * p.length_m[i] / c * n * cfg.sample_period_s
                - 2 * np.pi * cfg.carrier_hz * tau
                + np.pi * cfg.slope_hz_per_s * tau**2
                + np.pi * v * np.sin(p.arrival_az_rad[i])
            )
        )
    adc += (
        noise_std
        / np.sqrt(2)
        * (rng.standard_normal(adc.shape) + 1j * rng.standard_normal(adc.shape))
    )
    return range_fft(adc)


def rate(fn, min_time_s=2.0, min_reps=3):
    reps, t0 = 0, time.perf_counter()
    while reps < min_reps or time.perf_counter() - t0 < min_time_s:
        fn()
        reps += 1
    return reps / (time.perf_counter() - t0)


def main():
    cfg = RadarConfig()
    rng = np.random.default_rng(0)
    paths = make_paths(rng, cfg)
    noise = noise_std_for_snr(cfg, 60.0)

    def fast():
        frame_outputs(range_cube(cfg, paths, noise, rng))

    def full():  # geometry too: image method for the 20 scatterers every frame
        p = make_paths(np.random.default_rng(0), cfg)
        frame_outputs(range_cube(cfg, p, noise, rng))

    def naive():
        frame_outputs(naive_cube(cfg, paths, noise, rng))

    fps_fast = rate(fast)
    fps_full = rate(full)
    fps_naive = rate(naive, min_time_s=1.0, min_reps=2)
    print(
        f"cube {cfg.n_chirps} chirps x {cfg.n_rx} RX x {cfg.n_samples} samples, "
        f"{len(paths)} paths (20 scatterers, orders 0-2), 1 thread"
    )
    print(f"{'method':<34}{'frames/s':>10}{'ms/frame':>10}")
    for name, fps in (
        ("matmul cube", fps_fast),
        ("matmul cube + image method", fps_full),
        ("naive per-path np.exp loop", fps_naive),
    ):
        print(f"{name:<34}{fps:>10.1f}{1e3 / fps:>10.2f}")
    print(
        f"speed-up matmul / naive: {fps_fast / fps_naive:.0f}x "
        f"(target >= 30 frames/s: {'met' if fps_full >= 30 else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
