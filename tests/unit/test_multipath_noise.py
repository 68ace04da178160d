"""Thresholds that hold with the Hann window (generalised chi-square, `cell_threshold`) and the
per-cell path count of eqs. 18-19 (`design_path_count`).

The Monte Carlo makes noise-only frames exactly as the simulator and `avoid locate` / the NLOS
node do: complex white noise in fast time, the periodic Hann window, the range DFT with the
kernel exp(+2j pi k n / L) (``L * ifft``), ``z = conj(bins)``, and the fixed-echo rejection
(the newest of ``BLOCK`` frames minus their mean). On these frames (seed 7, 429 cells of 1 to
5 paths, 643,500 cell-trials) the new thresholds gave 1.017e-2 and 1.023e-3 (MPF), 1.006e-2 and
1.010e-3 (SLC) at asked rates of 1e-2 and 1e-3, all within 1.4 standard errors. The white-noise
thresholds of eqs. 8 and 13 (``chi2_threshold(M, pfa, sigma^2)``, what `avoid locate` and the
NLOS node used before) gave 0.145 and 0.052 for the MPF, 14.5 and 52 times the asked rate (a
Hann-windowed column collects ``35/18 = 1.94`` times the noise of a white one), and 1.60e-2 and
2.73e-3 for the SLC (the cells with adjacent bins). With each frame's own
``estimate_noise_var`` instead of the true variance, the new thresholds gave 1.05e-2 / 1.18e-3
(MPF) and 1.06e-2 / 1.22e-3 (SLC): the estimate's 10 % spread, not the law, adds about 20 % at
1e-3. With the estimate of the block's 8 residual frames (what the node and `avoid locate` now
use): 1.02e-2 / 1.03e-3 (MPF) and 1.02e-2 / 1.04e-3 (SLC).
"""

import json

import numpy as np
import pytest

from avoid.cli import main
from avoid.multipath.detect import (
    build_bases,
    cell_threshold,
    chi2_threshold,
    design_path_count,
    detection_probability,
    marcum_q,
    mpf_statistic,
    noise_threshold,
    paths_from_bins,
    plan_bases,
    slc_statistic,
)
from avoid.multipath.plan import load_plan
from avoid.multipath.received import (
    RangeModel,
    estimate_noise_var,
    zero_doppler_noise_factor,
    zero_doppler_reject,
)
from radar_driver.sim.dataset import load_dataset, write_dataset

N = 256  # the corridor-corner radar's samples
BLOCK = 8  # the NLOS node's and avoid locate's default fixed-echo block
HANN = RangeModel(N, 0.0732, window="hann")


def source_frames(rng, shape):
    """Noise-only profiles as the sources make them, complex128[*shape, N]; per-bin variance
    ``sum(w^2)`` for unit fast-time noise."""
    x = (rng.standard_normal((*shape, N)) + 1j * rng.standard_normal((*shape, N))) / np.sqrt(2)
    bins = np.fft.ifft(x * HANN.window_taps(), axis=-1) * N
    return np.conj(bins)


def cell_groups(rng, n_groups):
    """Groups of cells whose bins lie in private bands at least 3 bins apart, so the cells of a
    group are independent (the SLC's exactly, the MPF's up to the window's leakage): each
    group's frames serve all its cells. M from 1 to 5, fractional bins, and some paths one to
    two bins apart (correlated SLC bins)."""
    groups = []
    for _ in range(n_groups):
        rows, start = [], 2.0
        while True:
            m = int(rng.integers(1, 6))
            gaps = rng.uniform(1.0, 2.5, m - 1)
            b = start + rng.uniform(0, 1) + np.concatenate([[0.0], np.cumsum(gaps)])
            if b[-1] > N - 3:
                break
            rows.append(np.concatenate([b, np.full(5 - m, np.nan)]))
            start = b[-1] + 3.0
        groups.append(build_bases(paths_from_bins(HANN, np.array(rows))))
    return groups


@pytest.fixture(scope="module")
def monte_carlo():
    rng = np.random.default_rng(7)
    groups = cell_groups(rng, 12)
    var = zero_doppler_noise_factor(BLOCK) * np.sum(HANN.window_taps() ** 2)
    stats = {"mpf": [], "slc": []}
    estimated = []
    for bases in groups:
        x = source_frames(rng, (1500, BLOCK))
        residuals = x - x.mean(axis=1, keepdims=True)  # the NLOS node's fixed-echo rejection
        z = residuals[:, -1]
        estimated.append(
            np.array([[estimate_noise_var(f), estimate_noise_var(r)] for f, r in zip(z, residuals)])
        )
        for name, fn in (("mpf", mpf_statistic), ("slc", slc_statistic)):
            stats[name].append((bases, fn(bases, z)))
    return groups, var, stats, np.concatenate(estimated)


def rate(stats, method, pfa, noise_var, white=False):
    hits = n = 0
    for bases, t in stats[method]:
        if white:
            lam = chi2_threshold(bases.n_paths, pfa, noise_var)
        else:
            lam = cell_threshold(bases, pfa, method, noise_var)
        hits += int(np.sum(t > lam))
        n += t.size
    return hits / n, n


@pytest.mark.slow
@pytest.mark.parametrize("method", ["mpf", "slc"])
@pytest.mark.parametrize("pfa", [1e-2, 1e-3])
def test_false_alarm_rate_holds_with_the_hann_window(monte_carlo, method, pfa):
    _, var, stats, _ = monte_carlo
    measured, n = rate(stats, method, pfa, var)
    se = np.sqrt(pfa * (1 - pfa) / n)
    assert n > 400_000
    assert abs(measured - pfa) < 3 * se, (measured, pfa, se)


@pytest.mark.slow
def test_white_thresholds_were_far_off_for_the_mpf(monte_carlo):
    _, var, stats, _ = monte_carlo
    assert rate(stats, "mpf", 1e-2, var, white=True)[0] > 10 * 1e-2
    assert rate(stats, "mpf", 1e-3, var, white=True)[0] > 20 * 1e-3


@pytest.mark.slow
def test_estimated_noise_variance_is_the_per_bin_variance(monte_carlo):
    # estimate_noise_var of a windowed, block-rejected frame is sigma^2 = E|z_i|^2, the
    # noise_var of cell_threshold: unbiased within 1 %, with a 10 % spread for one frame and
    # a third of that for the block's 8 residual frames (what the node and avoid locate use)
    _, var, _, est = monte_carlo
    frame, block = est[:, 0] / var, est[:, 1] / var
    assert abs(frame.mean() - 1) < 0.01 and abs(block.mean() - 1) < 0.01
    assert 0.07 < frame.std() < 0.13 and block.std() < 0.5 * frame.std()


@pytest.mark.slow
def test_rate_with_the_estimated_noise_variance(monte_carlo):
    # thresholds scaled by the block's estimate instead of the true variance: the estimate's
    # spread raises the rate a little (3 % MPF, 4 % SLC at 1e-3; 18 and 22 % with one frame's)
    _, _, stats, est = monte_carlo
    for method in ("mpf", "slc"):
        for pfa in (1e-2, 1e-3):
            hits = n = 0
            for g, (bases, t) in enumerate(stats[method]):
                noise = est[g * len(t) : (g + 1) * len(t), 1]
                hits += int(np.sum(t > cell_threshold(bases, pfa, method) * noise[:, None]))
                n += t.size
            assert 0.9 < hits / n / pfa < 1.2, (method, pfa, hits / n)


@pytest.mark.slow
def test_block_sum_threshold_with_the_window():
    # the statistic summed over the K frames of a block after zero_doppler_reject: each noise
    # weight with K - 1 degrees of freedom, noise_var the variance before the rejection
    rng = np.random.default_rng(3)
    (bases,) = cell_groups(rng, 1)
    x = source_frames(rng, (4000, BLOCK))
    z = zero_doppler_reject(x.reshape(-1, N), block=BLOCK)
    var = np.sum(HANN.window_taps() ** 2)
    for method, fn in (("mpf", mpf_statistic), ("slc", slc_statistic)):
        t = fn(bases, z).reshape(4000, BLOCK, -1).sum(axis=1)
        lam = cell_threshold(bases, 1e-2, method, var, n_frames=BLOCK - 1)
        measured, n = np.mean(t > lam), t.size
        assert abs(measured - 1e-2) < 3 * np.sqrt(1e-2 * 0.99 / n), (method, measured)


def test_noise_covariance_is_that_of_the_windowed_dft(rng):
    z = source_frames(rng, (4000,))
    emp = z.T @ np.conj(z) / len(z) / np.sum(HANN.window_taps() ** 2)
    c = HANN.noise_covariance()
    assert np.allclose(c, c.conj().T)
    assert np.allclose(c[0, :3], [1.0, -2 / 3, 1 / 6]) and np.allclose(c[0, 3:-2], 0)
    assert np.max(np.abs(emp - c)) < 0.1
    assert np.allclose(RangeModel(N, 0.0732).noise_covariance(), np.eye(N))


def test_noise_weights_of_the_bases():
    paths = paths_from_bins(HANN, [[10.0, 11.0, np.nan], [40.0, 80.3, 150.6]])
    bases = build_bases(paths)
    # one Hann column collects N sum w^4 / (sum w^2)^2 = 35/18 of the noise
    assert np.allclose(bases.mpf_noise[1], 35 / 18, atol=0.02)
    # SLC: two adjacent bins (correlation -2/3) have weights 1 -+ 2/3, padding 0
    assert np.allclose(np.sort(bases.slc_noise[0]), [0.0, 1 / 3, 5 / 3])
    assert np.allclose(bases.slc_noise[1], 1.0)
    white = build_bases(paths_from_bins(RangeModel(N, 0.0732), [[10.0, 11.0, np.nan]]))
    assert np.allclose(white.mpf_noise, 1.0) and np.allclose(white.slc_noise, 1.0)


class TestNoiseThreshold:
    def test_white_weights_give_the_chi2_threshold(self):
        for m in (1, 2, 5):
            for f in (1, 7):
                got = noise_threshold(np.ones(m), 1e-3, 2.5, n_frames=f)
                assert got == pytest.approx(float(chi2_threshold(m, 1e-3, 2.5, f)), rel=1e-12)

    def test_exact_tail_of_two_unequal_exponentials(self):
        # P(a E1 + b E2 > t) = (a e^{-t/a} - b e^{-t/b}) / (a - b)
        a, b = 5 / 3, 1 / 3
        t = float(noise_threshold([a, b], 1e-3))
        tail = (a * np.exp(-t / a) - b * np.exp(-t / b)) / (a - b)
        assert 1e-3 * (1 - 2e-4) < tail <= 1e-3 * (1 + 1e-9)  # truncation: at most 1e-4

    def test_between_the_bounds_and_vectorised(self):
        w = np.array([[0.7, 1.4, 2.3], [1.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
        lam = noise_threshold(w, 1e-2)
        q3, q2 = chi2_threshold(3, 1e-2), chi2_threshold(2, 1e-2)
        assert 0.7 * q3 < lam[0] < 2.3 * q3 and 1.0 * q2 < lam[1] < 2.0 * q2
        assert np.isinf(lam[2])
        assert noise_threshold(w[1], 1e-2) == pytest.approx(lam[1])

    def test_cell_threshold_without_a_window_is_eqs_8_13(self):
        bases = build_bases(paths_from_bins(RangeModel(N, 0.0732), [[3.2, 9.0, np.nan]]))
        for method in ("mpf", "slc"):
            lam = cell_threshold(bases, 1e-3, method, 2.0)
            assert lam == pytest.approx(chi2_threshold(bases.n_paths, 1e-3, 2.0))
        with pytest.raises(ValueError, match="method"):
            cell_threshold(bases, 1e-3, "mf")


class TestDesignPathCount:
    def test_unequal_gains_keep_fewer_paths_than_equal_gains(self):
        gains = np.array([[1.0, 1.0, 1.0, 1.0], [1.0, 0.3, 0.1, 0.03]])
        paths = paths_from_bins(HANN, [[20.0, 60.0, 100.0, 140.0]] * 2, gain=gains)
        m = design_path_count(paths, 1e-3, snr_db=15.0)
        assert m[1] < m[0]
        # consistent with eq. 19 by the Marcum Q-function: M maximises P_D at 15 dB per cell
        for row, m_opt in zip(gains, m):
            amp = row * np.sqrt(10**1.5 / np.sum(row**2))
            pd = [
                marcum_q(k, np.sqrt(2 * np.sum(amp[:k] ** 2)), np.sqrt(2 * chi2_threshold(k, 1e-3)))
                for k in range(1, 5)
            ]
            assert m_opt == 1 + int(np.argmax(pd))
            assert np.allclose(pd, detection_probability(np.cumsum(amp**2), np.arange(1, 5), 1e-3))

    def test_count_bounds_and_empty_cells(self):
        paths = paths_from_bins(HANN, [[20.0, 60.0, np.nan], [np.nan] * 3])
        m = design_path_count(paths, 1e-3)
        assert m.tolist() == [2, 0]
        bases = build_bases(paths, n_paths=m)
        assert bases.n_paths.tolist() == [2, 0]
        assert np.isinf(cell_threshold(bases, 1e-3)[1])


@pytest.mark.slow
def test_avoid_locate_runs_with_the_per_cell_path_count(tmp_path, capsys):
    # the tiny corridor-corner dataset of `avoid sim dataset --frames 16 --seed 11`
    d = write_dataset(tmp_path / "D", "corridor-corner", 16, seed=11)
    out = tmp_path / "loc.json"
    assert (
        main(["locate", "--plan", str(d / "plan.toml"), "--dataset", str(d), "--json", str(out)])
        == 0
    )
    assert "frame 0:" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    plan, ds = load_plan(d / "plan.toml"), load_dataset(d)
    model = RangeModel(ds.bins.shape[2], ds.meta["radar_config"]["range_resolution_m"], "hann")
    bases = plan_bases(plan, model, 1e-3)
    assert bases.n_paths.max() <= plan.n_columns
    unit = cell_threshold(bases, 1e-3, "mpf")
    z = zero_doppler_reject(np.conj(ds.bins[:, 0, :].astype(np.complex128)), block=8)
    for i, frame in enumerate(doc["frames"]):
        noise_var = estimate_noise_var(z[i - i % 8 : i - i % 8 + 8])  # its block's bins
        for det in frame["detections"]:
            cell = plan.cell_of((det["x_m"], det["y_m"]))
            assert det["threshold"] == pytest.approx(unit[cell] * noise_var)
