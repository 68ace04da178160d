"""Benchmark of the around-the-corner detectors on the paper's Table I problem.

Thai et al. 2019, Table I: N = 300 range samples, M(x, y) = 3 paths, a 40 x 40-cell area
(here the right arm of ``t_junction_plan()``, 0.25 m cells, two bounces per leg). Each cell
uses the M(x, y) <= 3 that eqs. 18-19 choose for it (``plan_bases``, the plan's
``design_snr_db``, P_FA 1e-3), as `avoid locate` and the service do. Timed in the same
process, one BLAS thread, best of several repeats:

- precomputation: ray tracing of the 1600 cells + QR bases + the per-cell thresholds
  (``cell_threshold``, MPF and SLC) (target <= 5 s);
- MPF per frame with the precomputed bases, one matrix product (target <= 10 ms, state
  <= 30 MB), against the naive MPF (the baseline): an explicit N x N projection matrix per cell
  (eq. 7), applied cell by cell in a Python loop (the paper's "stacking P");
- SLC per frame (target <= 2 ms);
- ray tracing at 4 bounces per leg, with the pruning of wall sequences (target <= 2 s)
  against the exhaustive search (``prune=False``, the baseline; skipped with
  ``--no-unpruned``), once each.

The naive state takes 1600 x 300 x 300 complex128 = 2.3 GB; by default only ``--naive-cells``
of the cells are built and timed, and the time is scaled to the whole grid (pass
``--naive-cells 1600`` to run all of it).

    python bench/bench_multipath.py [--repeats 5] [--frames 20] [--naive-cells 400]
                                    [--window none|hann] [--no-unpruned]

``--window hann`` (the simulator's and the service's profiles) adds the noise weights of the
coloured noise to the bases; ``none`` (default) is the paper's white-noise model.
"""

import _common  # noqa: E402  (before numpy: one BLAS thread, the repo on sys.path)
from _common import best_time  # noqa: E402

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from avoid.multipath import (  # noqa: E402
    RangeModel,
    cell_threshold,
    complex_noise,
    leg_sequences,
    mpf_statistic,
    plan_bases,
    reachable_sequences,
    slc_statistic,
    t_junction_plan,
    trace_grid,
)

TARGET_MPF_MS = 10.0
TARGET_STATE_MB = 30.0
TARGET_SLC_MS = 2.0
TARGET_PRECOMPUTE_S = 5.0
TARGET_TRACE4_S = 2.0


PFA = 1e-3


def _precompute(plan, model):
    bases = plan_bases(plan, model, PFA)  # ray tracing, paths, M(x, y), bases
    return bases, cell_threshold(bases, PFA, "mpf"), cell_threshold(bases, PFA, "slc")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=20, help="frames per timed call")
    ap.add_argument("--naive-cells", type=int, default=400)
    ap.add_argument("--window", choices=("none", "hann"), default="none")
    ap.add_argument(
        "--no-unpruned", action="store_true", help="skip the exhaustive 4-bounce tracing"
    )
    args = ap.parse_args()
    plan = t_junction_plan()
    model = RangeModel(300, 0.1875, window=args.window)
    rng = np.random.default_rng(0)

    t0 = time.perf_counter()
    table = trace_grid(plan)
    t_trace = time.perf_counter() - t0
    t0 = time.perf_counter()
    bases, _, _ = _precompute(plan, model)
    t_bases = time.perf_counter() - t0 - t_trace
    t_pre = best_time(lambda: _precompute(plan, model), max(1, args.repeats // 2))
    n_cells = bases.n_cells
    m_hist = np.bincount(bases.n_paths, minlength=4)

    z = complex_noise(rng, (args.frames, model.n_bins), dtype=np.complex64)
    f = args.frames

    def per_frame(fn):
        def run():
            for k in range(f):
                fn(z[k])

        return best_time(run, args.repeats) / f

    t_mpf = per_frame(lambda x: mpf_statistic(bases, x))
    t_slc = per_frame(lambda x: slc_statistic(bases, x))
    t_mpf_batch = best_time(lambda: mpf_statistic(bases, z), args.repeats) / f
    t_slc_batch = best_time(lambda: slc_statistic(bases, z), args.repeats) / f

    # naive baseline: explicit N x N projections (eq. 7), one matrix-vector product per cell
    k = min(args.naive_cells, n_cells)
    cells = np.linspace(0, n_cells - 1, k).astype(int)
    q = np.conj(bases.qh[:, cells, :]).astype(np.complex128).transpose(1, 0, 2)  # [k, N, M]
    t0 = time.perf_counter()
    proj = np.einsum("cnm,ckm->cnk", q, q.conj())  # P = Q Q^H = R (R^H R)^-1 R^H
    t_naive_build = (time.perf_counter() - t0) * n_cells / k
    zz = z.astype(np.complex128)

    def naive(x):
        out = np.empty(k)
        for i in range(k):
            px = proj[i] @ x
            out[i] = np.vdot(px, px).real
        return out

    nf = min(f, 5)  # the naive loop is slow: fewer frames per timed call
    t_naive = best_time(lambda: [naive(zz[j]) for j in range(nf)], args.repeats) / nf
    t_naive_full = t_naive * n_cells / k
    agree = np.max(
        np.abs(naive(zz[0]) - mpf_statistic(bases, z[0])[cells]) / np.maximum(naive(zz[0]), 1e-12)
    )
    naive_mb = n_cells * model.n_bins**2 * 16 / 1e6

    state_mb = bases.nbytes / 1e6
    print(
        f"Table I problem: N = {model.n_bins}, {plan.shape[1]} x {plan.shape[0]} = {n_cells} "
        f"cells, M(x, y) <= 3 by eqs. 18-19 at {plan.design_snr_db:g} dB (cells with "
        f"M = 1, 2, 3: {m_hist[1]}, {m_hist[2]}, {m_hist[3]}), window {args.window}, "
        f"{len(plan.walls)} walls, {plan.max_bounces} bounces per leg; "
        f"one thread, best of {args.repeats}"
    )
    print(
        f"precompute: ray tracing {t_trace:.3f} s + bases and thresholds {t_bases:.3f} s; best "
        f"{t_pre:.3f} s (target <= {TARGET_PRECOMPUTE_S:g} s)"
    )
    print(
        f"path table {table.nbytes / 1e6:.2f} MB ({table.width} paths/cell); MPF/SLC state "
        f"{state_mb:.2f} MB (complex64; target <= {TARGET_STATE_MB:g} MB); naive stacked P "
        f"{naive_mb:.0f} MB (complex128)"
    )
    print(
        f"naive timed on {k} of {n_cells} cells, scaled x{n_cells / k:.2f}; max relative "
        f"difference to the MPF on those cells {agree:.1e}"
    )
    print(f"{'per frame':40s} {'ms':>9s} {'vs naive':>9s}")
    rows = [
        ("MPF naive (N x N P per cell, loop)", t_naive_full),
        ("MPF precomputed QR, one frame", t_mpf),
        (f"MPF precomputed QR, {f} frames batched", t_mpf_batch),
        ("SLC, one frame", t_slc),
        (f"SLC, {f} frames batched", t_slc_batch),
    ]
    for name, t in rows:
        print(f"{name:40s} {1e3 * t:9.3f} {t_naive_full / t:9.1f}")
    print(f"naive P construction (scaled): {t_naive_build:.2f} s")
    plan4 = t_junction_plan(max_bounces=4)
    t0 = time.perf_counter()
    table4 = trace_grid(plan4)
    t_trace4 = time.perf_counter() - t0
    n_seq = len(reachable_sequences(plan4))
    line = (
        f"ray tracing at 4 bounces per leg: pruned {t_trace4:.2f} s ({n_seq} of "
        f"{len(leg_sequences(len(plan4.walls), 4))} wall sequences; target <= "
        f"{TARGET_TRACE4_S:g} s)"
    )
    if not args.no_unpruned:
        t0 = time.perf_counter()
        full4 = trace_grid(plan4, prune=False)
        t_full4 = time.perf_counter() - t0
        same = np.array_equal(table4.out_walls, full4.out_walls) and np.allclose(
            table4.length_m, full4.length_m, equal_nan=True
        )
        line += f", exhaustive {t_full4:.2f} s ({t_full4 / t_trace4:.1f}x), same paths: {same}"
    print(line)
    ok = (
        1e3 * t_mpf <= TARGET_MPF_MS
        and state_mb <= TARGET_STATE_MB
        and 1e3 * t_slc <= TARGET_SLC_MS
        and t_pre <= TARGET_PRECOMPUTE_S
        and t_trace4 <= TARGET_TRACE4_S
    )
    print(
        f"MPF {1e3 * t_mpf:.2f} ms (<= {TARGET_MPF_MS:g}), state {state_mb:.1f} MB "
        f"(<= {TARGET_STATE_MB:g}), SLC {1e3 * t_slc:.3f} ms (<= {TARGET_SLC_MS:g}), "
        f"precompute {t_pre:.2f} s (<= {TARGET_PRECOMPUTE_S:g}), tracing at 4 bounces "
        f"{t_trace4:.2f} s (<= {TARGET_TRACE4_S:g}): {'PASS' if ok else 'FAIL'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
