"""Signal model, MPF / SLC statistics, thresholds, Marcum-Q theory and path selection
(avoid.multipath.received, avoid.multipath.detect), with Monte Carlo checks against theory.

Conventions used throughout: complex noise with E|n_i|^2 = sigma^2 = 1; unit-norm columns;
the SNR of a frame is ||R alpha||^2 / sigma^2 (eq. 21), i.e. the energy of the noise-free
signal over the noise variance of one complex sample.
"""

import numpy as np
import pytest
from scipy import integrate, special, stats

from avoid.errors import InputError
from avoid.frames import RadarConfig
from avoid.multipath.detect import (
    bases_nbytes,
    build_bases,
    chi2_threshold,
    detection_probability,
    estimate_amplitudes,
    marcum_q,
    mpf_adaptive,
    mpf_statistic,
    paths_from_bins,
    resolve_paths,
    select_path_count,
    slc_statistic,
)
from avoid.multipath.plan import PlanError, t_junction_plan
from avoid.multipath.raytrace import trace_grid
from avoid.multipath.received import (
    RangeModel,
    complex_noise,
    estimate_noise_var,
    range_profile,
    zero_doppler_noise_factor,
    zero_doppler_reject,
)

PFA = 1e-3
N_MC = 32  # range bins of the Monte Carlo frames: the laws do not depend on N
MC_BINS = [3.3, 9.5, 15.8, 22.1, 28.6]  # fractional bins: columns overlap a little


def _se(p, n):
    return np.sqrt(p * (1 - p) / n)


def _one_cell(bins, n_bins=N_MC, dtype=np.complex128, n_paths=None):
    return build_bases(
        paths_from_bins(RangeModel(n_bins, 1.0), [bins]), n_paths=n_paths, dtype=dtype
    )


class TestSignalModel:
    def test_columns_are_the_range_fft_of_beat_tones(self):
        m = RangeModel(64, 0.1)
        b = np.array([3.0, 10.37, 40.5, 63.0])
        np.testing.assert_allclose(m.columns(b), range_profile(m.fast_time(b)), atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(m.columns(b), axis=-1), 1.0)
        # integer separations are orthogonal, the paper's uncorrelated resolved paths
        c = m.columns(np.array([5.0, 6.0, 9.0]))
        np.testing.assert_allclose(c @ c.conj().T, np.eye(3), atol=1e-12)
        assert np.all(m.columns(np.nan) == 0)

    def test_delay_to_bin_matches_radar_range_axis(self):
        cfg = RadarConfig()
        m = RangeModel.from_radar_config(cfg)
        assert m.n_bins == cfg.n_samples
        r = cfg.range_axis_m()[17]
        assert m.bin_of_length(2 * r) == pytest.approx(17.0)
        assert m.bin_of_delay(2 * r / 299_792_458.0) == pytest.approx(17.0)

    def test_synthesize(self):
        m = RangeModel(16, 1.0)
        s = m.synthesize([2.0, 7.0, np.nan], [1.0, 2j, 5.0])
        expect = np.zeros(16, complex)
        expect[2], expect[7] = 1.0, 2j
        np.testing.assert_allclose(s, expect, atol=1e-12)

    def test_zero_doppler_rejection(self, rng):
        f, n = 16, 40
        static = 100 * np.exp(2j * np.pi * rng.random(n))  # fixed echoes, every frame
        mover = np.zeros((f, n), complex)
        mover[:, 12] = np.exp(2j * np.pi * 0.23 * np.arange(f))  # a turning phase: Doppler
        out = zero_doppler_reject(static[None, :] + mover)
        np.testing.assert_allclose(out[:, :12], 0, atol=1e-9)
        assert np.abs(out[:, 12]).mean() > 0.8
        blocks = zero_doppler_reject(static[None, :] + mover, block=4)
        np.testing.assert_allclose(blocks[:, 0], 0, atol=1e-9)
        # noise variance after rejection: sigma^2 (1 - 1/K)
        noise = complex_noise(rng, (20000, 4, 8))
        rej = np.stack([zero_doppler_reject(x) for x in noise[:2000]])
        assert np.mean(np.abs(rej) ** 2) == pytest.approx(zero_doppler_noise_factor(4), rel=0.03)
        with pytest.raises(InputError):
            zero_doppler_reject(np.zeros(5))

    def test_estimate_noise_var(self, rng):
        z = complex_noise(rng, (50, 300), noise_var=2.5)
        z[:, 40] += 30.0  # a target bin does not move the median
        assert estimate_noise_var(z) == pytest.approx(2.5, rel=0.03)


class TestBases:
    @pytest.fixture(scope="class")
    @staticmethod
    def grid():
        plan = t_junction_plan()
        table = trace_grid(plan)
        return plan, table, resolve_paths(table, RangeModel(), max_columns=5)

    def test_resolved_paths_are_separated_and_in_range(self, grid):
        _, table, rp = grid
        b = rp.bins
        d = np.abs(b[:, :, None] - b[:, None, :])
        off = ~np.eye(b.shape[1], dtype=bool)[None]
        assert np.all(np.nan_to_num(d[np.broadcast_to(off, d.shape)], nan=9.0) >= 1.0)
        assert np.nanmax(b) <= 299
        assert np.all(np.diff(rp.gain, axis=1) <= 0)  # strongest first
        assert (rp.count >= 1).all()

    def test_mpf_equals_explicit_projection(self, grid, rng):
        _, _, rp = grid
        bases = build_bases(rp, n_paths=3, dtype=np.complex128)
        z = complex_noise(rng, 300)
        t = mpf_statistic(bases, z)
        for c in (0, 333, 1234, 1599):
            m = bases.n_paths[c]
            r = rp.model.columns(rp.bins[c, :m]).T  # N x M
            p = r @ np.linalg.solve(r.conj().T @ r, r.conj().T)  # eq. 7
            assert t[c] == pytest.approx(np.linalg.norm(p @ z) ** 2, rel=1e-10)
            q = np.conj(bases.qh[:, c, :m])
            np.testing.assert_allclose(q.conj().T @ q, np.eye(m), atol=1e-12)
        t32 = mpf_statistic(build_bases(rp, n_paths=3), z)  # complex64 state
        np.testing.assert_allclose(t32, t, rtol=2e-5)

    def test_slc_sums_the_path_bins(self, grid, rng):
        _, _, rp = grid
        bases = build_bases(rp, n_paths=3)
        z = complex_noise(rng, (2, 300))
        t = slc_statistic(bases, z)
        c = 700
        idx = np.floor(rp.bins[c, : bases.n_paths[c]] + 0.5).astype(int)
        assert t[1, c] == pytest.approx(np.sum(np.abs(z[1, idx]) ** 2))
        assert t.shape == (2, 1600)

    def test_state_bytes(self, grid):
        _, _, rp = grid
        bases = build_bases(rp, n_paths=3)
        assert bases.nbytes == bases_nbytes(1600, 300, 3, np.complex64)
        assert bases.nbytes < 30e6
        with pytest.raises(PlanError, match=r"need [\d.]+ MB, over the memory budget of 1 MB"):
            build_bases(rp, n_paths=3, memory_budget_mb=1.0)

    def test_amplitude_estimate_is_exact_without_noise(self):
        m = RangeModel(64, 1.0)
        bases = build_bases(paths_from_bins(m, [[10.3, 20.6, 33.0]]), dtype=np.complex128)
        alpha = np.array([2.0 - 1j, 0.5j, -1.2])
        a = estimate_amplitudes(bases, m.synthesize([10.3, 20.6, 33.0], alpha))  # eq. 4
        np.testing.assert_allclose(a[0], alpha, atol=1e-10)

    def test_bad_input(self, grid):
        _, _, rp = grid
        bases = build_bases(rp, n_paths=1)
        with pytest.raises(InputError, match="N = 300"):
            mpf_statistic(bases, np.zeros(299, complex))
        with pytest.raises(InputError):
            chi2_threshold(2, 1.5)
        with pytest.raises(InputError):
            resolve_paths(grid[1], RangeModel(), min_separation_bins=0.5)


class TestTheory:
    def test_threshold_matches_chi2_and_paper_form(self):
        for m in range(1, 6):
            lam = chi2_threshold(m, PFA, noise_var=2.0)
            # T / (sigma^2 / 2) ~ chi2(2M)
            assert lam == pytest.approx(stats.chi2.isf(PFA, 2 * m) * 2.0 / 2, rel=1e-10)
            # eq. 8 with the paper's per-real-component variance sigma_p^2 = sigma^2 / 2
            paper = 2 * (2.0 / 2) * special.gammaincinv(m, 1 - PFA)
            assert lam == pytest.approx(paper, rel=1e-8)
        assert chi2_threshold(0, PFA) == np.inf

    def test_marcum_q_is_eq_10(self):
        for m, a, b in ((1, 1.5, 2.0), (3, 2.0, 4.0), (5, 0.7, 3.1)):

            def f(x, a=a, m=m):
                return (
                    x * (x / a) ** (m - 1) * np.exp(-((x - a) ** 2) / 2) * special.ive(m - 1, a * x)
                )

            ref = integrate.quad(f, b, np.inf)[0]
            assert marcum_q(m, a, b) == pytest.approx(ref, rel=1e-7)

    @pytest.mark.parametrize("m", [1, 2, 3, 4, 5])
    def test_monte_carlo_false_alarm_and_detection(self, m):
        """P_FA = 1e-3: empirical rates within 3 standard errors of theory (MPF and SLC)."""
        rng = np.random.default_rng(100 + m)
        bases = _one_cell(MC_BINS[:m])
        lam = chi2_threshold(m, PFA)
        n0 = 50_000
        z0 = complex_noise(rng, (n0, N_MC))  # all trials drawn at once
        for stat in (mpf_statistic, slc_statistic):
            fa = np.mean(stat(bases, z0)[:, 0] > lam)
            assert abs(fa - PFA) < 3 * _se(PFA, n0), (stat.__name__, fa)
        # H1: deterministic amplitudes (decreasing, distinct phases), SNR = 10 dB (eq. 21)
        model = bases.model
        s = model.synthesize(MC_BINS[:m], 0.8 ** np.arange(m) * np.exp(1j * np.arange(m)))
        s *= np.sqrt(10.0 / np.sum(np.abs(s) ** 2))
        n1 = 20_000
        z1 = s + complex_noise(rng, (n1, N_MC))
        for stat in (mpf_statistic, slc_statistic):
            pd_theory = detection_probability(stat(bases, s)[0], m, PFA)  # eqs. 9, 14
            pd = np.mean(stat(bases, z1)[:, 0] > lam)
            assert abs(pd - pd_theory) < 3 * _se(pd_theory, n1), (stat.__name__, pd, pd_theory)
            assert 0.2 < pd_theory < 0.95  # an informative operating point

    def test_integrated_frames_after_zero_doppler(self):
        """K frames of one rejection block summed: chi2 with 2 M (K - 1) degrees of freedom."""
        rng = np.random.default_rng(7)
        m, k, n = 2, 4, 20_000
        bases = _one_cell(MC_BINS[:m])
        z = complex_noise(rng, (n, k, N_MC)) + 50.0  # plus a static echo in every bin
        z = z - z.mean(axis=1, keepdims=True)  # zero_doppler_reject, vectorised over trials
        t = mpf_statistic(bases, z.reshape(n * k, N_MC))[:, 0].reshape(n, k).sum(axis=1)
        fa = np.mean(t > chi2_threshold(m, PFA, n_frames=k - 1))
        assert abs(fa - PFA) < 3 * _se(PFA, n)

    def test_mpf_beats_slc_beats_single_path_mf(self):
        """At equal SNR (||R alpha||^2 / sigma^2 = 10 dB) and P_FA = 1e-3, three paths of equal
        amplitude, off bin centres by 0.2-0.3 bin (the SLC loses the scalloping, the
        single-path matched filter, MF, uses only the strongest path)."""
        rng = np.random.default_rng(11)
        bins = [5.2, 14.0, 23.3]
        mpf_b = _one_cell(bins)
        mf_b = _one_cell(bins, n_paths=1)
        model = mpf_b.model
        s = model.synthesize(bins, np.exp(1j * np.array([0.0, 2.0, 4.0])))
        s *= np.sqrt(10.0 / np.sum(np.abs(s) ** 2))
        n = 20_000
        z = s + complex_noise(rng, (n, N_MC))
        pd = {
            "mpf": np.mean(mpf_statistic(mpf_b, z)[:, 0] > chi2_threshold(3, PFA)),
            "slc": np.mean(slc_statistic(mpf_b, z)[:, 0] > chi2_threshold(3, PFA)),
            "mf": np.mean(mpf_statistic(mf_b, z)[:, 0] > chi2_threshold(1, PFA)),
        }
        theory = {
            "mpf": detection_probability(mpf_statistic(mpf_b, s)[0], 3, PFA),
            "slc": detection_probability(slc_statistic(mpf_b, s)[0], 3, PFA),
            "mf": detection_probability(mpf_statistic(mf_b, s)[0], 1, PFA),
        }
        se = _se(0.5, n)
        assert pd["mpf"] > pd["slc"] + 3 * se and pd["slc"] > pd["mf"] + 3 * se, pd
        assert theory["mpf"] > theory["slc"] > theory["mf"]
        for k in pd:
            assert abs(pd[k] - theory[k]) < 3 * _se(theory[k], n), (k, pd[k], theory[k])


class TestPathSelection:
    def test_picks_the_m_that_maximises_pd(self):
        # SNR of the paths: 10, 8, 7, -3, -12 dB, listed out of order (eq. 20 sorts them)
        snr_db = np.array([-3.0, 10.0, -12.0, 7.0, 8.0])
        a = np.sqrt(10 ** (snr_db / 10)) * np.exp(1j * np.arange(5))
        m_opt, pd = select_path_count(a, PFA)
        srt = np.sort(10 ** (snr_db / 10))[::-1]
        brute = [detection_probability(srt[:m].sum(), m, PFA) for m in range(1, 6)]  # eq. 19
        np.testing.assert_allclose(pd, brute, rtol=1e-10)
        assert int(m_opt) == int(np.argmax(brute)) + 1 == 3  # neither 1 nor all 5

    def test_geometric_losses_have_an_interior_optimum(self):
        # Fig. 4: |alpha_k| = g^(k-1) |alpha_1|; the optimum grows as the loss shrinks
        # (13 dB first path, 20 candidate paths)
        k = np.arange(20)
        m_opt = [int(select_path_count(np.sqrt(20.0) * g**k, PFA)[0]) for g in (0.5, 0.7, 0.9)]
        assert 1 < m_opt[0] < m_opt[1] < m_opt[2] < 20

    def test_vectorised_and_count(self):
        a = np.array([[3.0, 2.9, 2.8, 0.0], [3.0, 0.1, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
        m_opt, pd = select_path_count(a, PFA, count=[3, 1, 0])
        assert m_opt.tolist()[1:] == [1, 0] and m_opt[0] == 3
        assert np.isnan(pd[0, 3]) and np.isnan(pd[1, 1:]).all()

    def test_adaptive_mpf(self, rng):
        m = RangeModel(64, 1.0)
        bases = build_bases(
            paths_from_bins(m, [[10.3, 20.6, 33.0], [5.0, 40.0, np.nan]]), dtype=np.complex128
        )
        # strong, useful, negligible: the adaptive test drops the third path
        s = m.synthesize([10.3, 20.6, 33.0], np.array([6.0, 4.0, 0.01]))
        z = s + 0.1 * complex_noise(rng, 64)
        t, m_hat, thr = mpf_adaptive(bases, z, PFA)
        assert m_hat.tolist() == [2, m_hat[1]] and 1 <= m_hat[1] <= 2
        sub = build_bases(paths_from_bins(m, [[10.3, 20.6]]), dtype=np.complex128)
        assert t[0] == pytest.approx(mpf_statistic(sub, z)[0], rel=1e-9)
        assert thr[0] == pytest.approx(chi2_threshold(2, PFA))
        # when every path is kept it is the plain MPF
        big = m.synthesize([10.3, 20.6, 33.0], np.array([6.0, 5.0, 4.0]))
        t, m_hat, _ = mpf_adaptive(bases, big, PFA)
        assert m_hat[0] == 3
        assert t[0] == pytest.approx(mpf_statistic(bases, big)[0], rel=1e-9)
