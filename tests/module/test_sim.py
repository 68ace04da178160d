"""FMCW simulator: physics checks with tolerances derived from the signal model."""

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.frames import RadarConfig, RadarFrame
from radar_driver.sim.scenes import SCENES, RadarPose, Scatterers, Scene, make_scene
from radar_driver.sim.signal import (
    Paths,
    expected_profile_snr_db,
    frame_outputs,
    hann,
    hann_response,
    if_signal,
    noise_std_for_snr,
    range_cube,
    range_fft,
)
from radar_driver.sim.simulator import Simulator

CFG = RadarConfig()
DR = CFG.range_resolution_m


def _parabolic_peak(p):
    k = int(np.argmax(p))
    a, b, c = np.log(p[k - 1 : k + 2])
    return k + 0.5 * (a - c) / (a - 2 * b + c)


@pytest.mark.parametrize("range_m", [1.0, 3.37, 7.5, 12.81])
def test_lone_scatterer_lands_at_its_bin(range_m):
    prof, _ = frame_outputs(range_cube(CFG, Paths.direct([range_m], 0.2)))
    assert int(np.argmax(prof)) == round(range_m / DR)
    assert abs(_parabolic_peak(prof) - range_m / DR) < 0.5


@pytest.mark.parametrize("n_samples", [8, 64, 256, 512])
def test_hann_response_closed_form_equals_the_windowed_dft_sum(n_samples):
    # Given tone offsets over a bin (its centre and both edges included)
    offset = np.concatenate(
        [[0.0, 0.5, -0.5, 1e-13], np.random.default_rng(3).uniform(-0.5, 0.5, 200)]
    )
    # When the closed form and the direct sum over the window's samples are compared
    n = np.arange(n_samples)
    direct = np.abs(
        np.exp(-2j * np.pi * offset[:, None] * n[None, :] / n_samples) @ hann(n_samples)
    )
    # Then they agree to float64 rounding (a few ulp of an L-term sum)
    np.testing.assert_allclose(hann_response(offset, n_samples), direct, rtol=1e-12)


def test_fast_cube_equals_explicit_eq2():
    cfg = RadarConfig(n_tx=2, n_chirps=16)
    p = Paths.direct([2.0, 5.3], [0.4, -0.9], [1.0, 0.3j], [0.0, 1.5])
    explicit = range_fft(if_signal(cfg, p))
    fast = range_cube(cfg, p)
    assert np.max(np.abs(explicit - fast)) < 1e-4 * np.max(np.abs(explicit))


@pytest.mark.parametrize("n_tx", [1, 3])
@pytest.mark.parametrize("theta", [-0.7, 0.0, 0.35])
def test_phase_across_virtual_elements(n_tx, theta):
    cfg = RadarConfig(n_tx=n_tx, n_chirps=8)
    sim_snr_db = 60.0  # 1 m^2 at 4 m: 60 - 24 dB = 36 dB per element -> ~1 deg phase noise
    rng = np.random.default_rng(1)
    r = 4.0
    cube = range_cube(
        cfg, Paths.direct([r], theta, 1 / r**2), noise_std_for_snr(cfg, sim_snr_db), rng
    )
    _, bins = frame_outputs(cube)
    k = round(r / DR)
    v = np.arange(cfg.n_virtual)
    rel = bins[:, k] * np.conj(bins[0, k])
    err = np.angle(rel * np.exp(-1j * np.pi * v * np.sin(theta)))
    assert bins.shape == (cfg.n_virtual, cfg.n_samples)
    assert np.max(np.abs(np.degrees(err))) < 3.0


def test_noise_floor_matches_snr():
    snr_db = 30.0
    rng = np.random.default_rng(2)
    cube = range_cube(CFG, Paths.direct([], 0.0), noise_std_for_snr(CFG, snr_db), rng)
    noise_power = np.mean(np.abs(cube) ** 2)  # 128*4*256 samples: relative std ~0.3 %
    ref = range_cube(CFG, Paths.direct([40 * DR], 0.0, 1.0))[0, 0, 40]  # 1 m^2 at 1 m level
    assert np.abs(ref) == pytest.approx(hann(CFG.n_samples).sum(), rel=1e-4)
    measured = 10 * np.log10(np.abs(ref) ** 2 / noise_power)
    assert measured == pytest.approx(snr_db, abs=0.05)
    k, snr = expected_profile_snr_db(
        CFG, Paths.direct([40 * DR], 0.0, 1.0), noise_std_for_snr(CFG, snr_db)
    )
    assert k[0] == 40 and snr[0] == pytest.approx(snr_db, abs=1e-6)


def test_zero_doppler_removal_keeps_mover_only():
    rng = np.random.default_rng(3)
    p = Paths.direct([3.0, 6.0], 0.0, [1 / 9, 1 / 36], [0.0, 1.2])
    cube = range_cube(CFG, p, noise_std_for_snr(CFG, 60.0), rng)
    raw, _ = frame_outputs(cube)
    clean, bins = frame_outputs(cube, zero_doppler_removal=True)
    ks, km = round(3.0 / DR), round(6.0 / DR)
    floor = np.median(clean)
    assert raw[ks] > 30 * np.median(raw)  # 41 dB static echo is there before ...
    assert clean[ks] < 3 * floor  # ... and gone after, down to the noise
    assert clean[km] == pytest.approx(raw[km], rel=0.05)  # the mover is kept
    assert np.abs(bins[0, ks]) < 3 * floor
    zd, _ = frame_outputs(cube, "zero-doppler")
    assert zd[ks] > 30 * zd[km]  # zero-Doppler profile keeps the static echo, not the mover
    with pytest.raises(InputError):
        frame_outputs(cube, "zero-doppler", zero_doppler_removal=True)
    with pytest.raises(InputError):
        frame_outputs(cube, "nope")


def test_profile_modes_agree_on_a_static_target():
    p = Paths.direct([5.0], 0.0, 1 / 25)
    cube = range_cube(CFG, p)
    k = round(5.0 / DR)
    values = [frame_outputs(cube, m)[0][k] for m in ("noncoherent", "zero-doppler", "single")]
    np.testing.assert_allclose(values, values[0], rtol=1e-4)


def _single_target_scene(pos, vel=(0.0, 0.0, 0.0)):
    sc = Scatterers.make([pos], 1.0, True, velocity_m_s=vel)
    return Scene("one", {}, (), lambda t: RadarPose((0.0, 0.0, 0.0)), lambda t: sc, snr_db=60.0)


def test_simulator_frames_geometry_and_labels():
    pos = (6.0 * np.cos(0.3), 6.0 * np.sin(0.3), 0.0)
    sim = Simulator(_single_target_scene(pos), seed=1, n_tx=2, frame_period_s=0.05)
    frames = list(sim.frames(2))
    (f0, t0), (f1, t1) = frames
    assert isinstance(f0, RadarFrame) and f0.profile.dtype == np.float32
    assert f0.bins.dtype == np.complex64 and f0.bins.shape == (8, 256)
    assert (f0.seq, f1.seq) == (0, 1) and f1.t_sample_ns - f0.t_sample_ns == 50_000_000
    assert t0.labels.tolist() == [round(6.0 / DR)]
    assert t0.path_azimuth_rad[0] == pytest.approx(0.3)
    # 60 dB - 40 log10(6) = 28.9 dB, less the Hann scalloping loss at this bin offset
    assert 20 < t0.path_snr_db[0] < 29.0


def test_label_threshold_and_multipath_flag():
    sim = Simulator("aisle", seed=4, label_snr_db=200.0)
    _, truth = sim.frame(0)
    assert truth.labels.size == 0
    sim = Simulator("aisle", seed=4, label_multipath=True)
    _, truth = sim.frame(0)
    assert set(truth.direct_labels) <= set(truth.labels)
    assert set(truth.multipath_labels) <= set(truth.labels)
    assert np.all(np.diff(truth.labels) > 0)


def test_aisle_label_count_is_dense():
    sim = Simulator("aisle", seed=0)
    truths = [t for _, t in sim.frames(6)]
    # the shelves and benches (the first 22 scatterers): as before the clutter calibration,
    # whose label threshold follows the noise level (docs/CALIBRATION.md)
    good = [
        t.path_target
        & (t.path_snr_db >= sim.label_snr_db)
        & (t.path_n_reflections == 0)
        & (t.path_scatterer < 22)
        for t in truths
    ]
    counts = [len(np.unique(t.path_bin[g])) for t, g in zip(truths, good)]
    assert 8 <= np.mean(counts) <= 20
    # all obstacles, with the furniture in the far part of the hall
    assert 25 <= np.mean([len(t.labels) for t in truths]) <= 60


def test_people_scene_static_clutter_removed():
    sim = Simulator("people", seed=5)
    assert sim.zero_doppler_removal
    frame, truth = sim.frame(3)
    clutter = ~truth.path_target & (truth.path_n_reflections == 0)
    assert np.all(truth.path_snr_db[clutter] < 0)  # removed by zero-Doppler removal
    assert 1 <= truth.labels.size <= 4  # two people, torso and head


def test_scenes_are_seeded():
    a = Simulator("people", seed=7).frame(2)[0].profile
    b = Simulator("people", seed=7).frame(2)[0].profile
    c = Simulator("people", seed=8).frame(2)[0].profile
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_unknown_scene_lists_known():
    with pytest.raises(InputError, match="aisle"):
        make_scene("warehouse", 0)
    assert set(SCENES) == {"aisle", "people", "corridor-corner", "dense-aisle", "t-junction"}


def test_corridor_corner_runs():
    sim = Simulator("corridor-corner", seed=1, label_multipath=True)
    frame, truth = sim.frame(0)
    assert frame.profile.shape == (256,)
    with pytest.raises(InputError):
        next(sim.frames(0))


def test_adc_noise_is_circular_complex_gaussian():
    # Given 131,072 ADC noise samples of std 0.3 (fixed seed)
    from scipy import stats

    from radar_driver.sim.signal import _noise

    cfg = RadarConfig()
    z = _noise(cfg, 0.3, np.random.default_rng(5), 512).ravel().astype(np.complex128)
    n = z.size
    # Then the power is 0.09 within 4 standard errors (E|z|^4 = 2 s^4, so sd = s^2 / sqrt(n))
    assert np.mean(np.abs(z) ** 2) == pytest.approx(0.09, abs=4 * 0.09 / np.sqrt(n))
    # and |z| / s is Rayleigh(1/sqrt 2), the phase uniform, re and im Gaussian: KS distances
    # below the 0.1 % critical value 1.95 / sqrt(n)
    crit = 1.95 / np.sqrt(n)
    assert stats.kstest(np.abs(z) / 0.3, stats.rayleigh(scale=np.sqrt(0.5)).cdf).statistic < crit
    assert stats.kstest(np.angle(z), stats.uniform(-np.pi, 2 * np.pi).cdf).statistic < crit
    assert stats.kstest(z.real / (0.3 / np.sqrt(2)), "norm").statistic < crit
    assert abs(np.mean(z.real * z.imag)) < 4 * 0.045 / np.sqrt(n)  # uncorrelated re, im
