"""Bartlett and Capon over a lambda/2 ULA, with plane waves made from the array convention."""

import numpy as np
import pytest

from avoid.beamform import (
    angle_grid,
    doa_bartlett,
    doa_capon,
    parabolic_offset,
    spectrum_peaks,
    steering_matrix,
)
from avoid.errors import InputError

GRID = angle_grid()
DEG = np.pi / 180


def plane_waves(n_el, azimuths_deg, amplitudes, rng=None, noise=0.0, phases=None):
    a = steering_matrix(n_el, np.deg2rad(azimuths_deg))
    ph = np.ones(len(amplitudes)) if phases is None else np.exp(1j * np.asarray(phases))
    x = a @ (np.asarray(amplitudes) * ph)
    if noise:
        x = x + noise * (rng.normal(size=n_el) + 1j * rng.normal(size=n_el)) / np.sqrt(2)
    return x


class TestSteering:
    def test_phase_progression(self):
        a = steering_matrix(8, [np.arcsin(0.5)])
        np.testing.assert_allclose(np.angle(a[1:, 0] / a[:-1, 0]), np.pi * 0.5)

    def test_grid(self):
        assert GRID[0] == pytest.approx(-60 * DEG) and GRID[-1] == pytest.approx(60 * DEG)
        with pytest.raises(InputError, match="field of view"):
            angle_grid(0.0)


class TestBartlett:
    @pytest.mark.parametrize("az", [-50.0, -20.0, 0.0, 7.3, 33.0, 55.0])
    def test_single_target_within_half_degree(self, rng, az):
        # Given one plane wave at 25 dB SNR per element on 8 elements
        x = plane_waves(8, [az], [1.0], rng, noise=10 ** (-25 / 20))
        found, _ = spectrum_peaks(doa_bartlett(x, steering_matrix(8, GRID)), GRID, max_peaks=1)
        # Then the spectrum peaks within 0.5 degree of it
        assert np.rad2deg(found[0]) == pytest.approx(az, abs=0.5)

    def test_unit_wave_peak_power_is_one(self):
        x = plane_waves(8, [10.0], [1.0])
        p = doa_bartlett(x, steering_matrix(8, np.deg2rad([10.0])))
        assert p[0] == pytest.approx(1.0)

    def test_two_targets_30_degrees_apart(self, rng):
        # Two equal echoes in one range bin at -15 and +15 degrees (Rayleigh width ~14 deg)
        x = plane_waves(8, [-15.0, 15.0], [1.0, 0.9], rng, noise=0.02, phases=[0.0, 1.0])
        found, _ = spectrum_peaks(doa_bartlett(x, steering_matrix(8, GRID)), GRID, max_peaks=2)
        assert sorted(np.rad2deg(found)) == pytest.approx([-15.0, 15.0], abs=2.0)

    def test_columns_independent(self, rng):
        x = np.stack([plane_waves(8, [a], [1.0]) for a in (-30.0, 0.0, 20.0)], axis=1)
        p = doa_bartlett(x, steering_matrix(8, GRID))
        assert p.shape == (GRID.size, 3)
        assert np.rad2deg(GRID[p.argmax(axis=0)]) == pytest.approx([-30, 0, 20], abs=0.25)

    def test_bad_input(self):
        with pytest.raises(InputError, match="4 antennas"):
            doa_bartlett(np.ones(4, complex), steering_matrix(8, GRID))
        with pytest.raises(InputError, match="NaN"):
            doa_bartlett(np.array([np.nan, 1, 1, 1]), steering_matrix(4, GRID))


class TestCapon:
    def test_single_target(self, rng):
        x = plane_waves(8, [21.0], [1.0], rng, noise=0.01)
        found, _ = spectrum_peaks(doa_capon(x, steering_matrix(8, GRID)), GRID, max_peaks=1)
        assert np.rad2deg(found[0]) == pytest.approx(21.0, abs=0.5)

    @pytest.mark.parametrize("phase", [0.0, 1.0, 2.0, 3.0])
    def test_resolves_closer_than_bartlett(self, rng, phase):
        # Two coherent echoes 8 degrees apart on 8 elements, half Bartlett's resolution:
        # Bartlett merges them or pulls them apart by > 2 degrees; Capon with forward-backward
        # spatial smoothing puts both within 0.5 degree.
        x = plane_waves(8, [-4.0, 4.0], [1.0, 1.0], rng, noise=1e-3, phases=[0.0, phase])
        st = steering_matrix(8, GRID)
        bart, _ = spectrum_peaks(doa_bartlett(x, st), GRID, max_peaks=2, rel_threshold_db=10)
        capon, _ = spectrum_peaks(
            doa_capon(x, st, loading=1e-3), GRID, max_peaks=2, rel_threshold_db=10
        )
        assert len(bart) == 1 or np.max(np.abs(np.abs(np.rad2deg(bart)) - 4.0)) > 2.0
        assert sorted(np.rad2deg(capon)) == pytest.approx([-4.0, 4.0], abs=0.5)

    def test_bad_subarray(self):
        with pytest.raises(InputError, match="subarray"):
            doa_capon(np.ones(4, complex), steering_matrix(4, GRID), subarray=5)


class TestPeaks:
    def test_parabolic_offset(self):
        # samples of y = -(x - 0.3)^2 at -1, 0, 1
        y = [-(1.3**2), -(0.3**2), -(0.7**2)]
        assert parabolic_offset(*y) == pytest.approx(0.3)
        assert parabolic_offset(1.0, 1.0, 1.0) == 0.0

    def test_relative_threshold_and_order(self):
        theta = np.linspace(-1, 1, 9)
        p = np.array([0, 1, 0, 0.2, 0, 0.5, 0, 0, 0.0])
        found, powers = spectrum_peaks(p, theta, max_peaks=3, rel_threshold_db=6.0)
        assert powers.tolist() == [1.0, 0.5]  # 0.2 is 7 dB down


def test_batched_peaks_equal_per_spectrum(rng):
    # Random smooth spectra with several maxima: the vectorised picker agrees row by row
    st = steering_matrix(8, GRID)
    x = rng.normal(size=(8, 40)) + 1j * rng.normal(size=(8, 40))
    spectra = doa_bartlett(x, st).T
    from avoid.beamform import spectra_peaks

    batch = spectra_peaks(spectra, GRID, max_peaks=3, rel_threshold_db=6.0)
    for row, spectrum in zip(batch, spectra):
        one, _ = spectrum_peaks(spectrum, GRID, max_peaks=3, rel_threshold_db=6.0)
        np.testing.assert_allclose(row[: one.size], one, atol=1e-12)
        assert np.all(np.isnan(row[one.size :]))


def test_batched_peaks_equal_per_spectrum_with_ties_and_edges(rng):
    # Small integer spectra: plateaus, equal peaks and maxima at both ends of the grid
    theta = np.linspace(-1.0, 1.0, 7)
    from avoid.beamform import spectra_peaks

    spectra = rng.integers(0, 4, size=(500, 7)).astype(float) + 1.0
    batch = spectra_peaks(spectra, theta, max_peaks=2, rel_threshold_db=3.0)
    for row, spectrum in zip(batch, spectra):
        one, _ = spectrum_peaks(spectrum, theta, max_peaks=2, rel_threshold_db=3.0)
        np.testing.assert_allclose(row[: one.size], one, atol=1e-12)
        assert np.all(np.isnan(row[one.size :]))


def test_one_degree_grid_with_refinement_is_accurate_to_hundredths_of_a_degree():
    # The default obstacle grid (1 deg): the parabolic vertex of a lone plane wave's Bartlett
    # peak lies within 0.02 deg of the truth over the field of view (8 elements)
    from avoid.beamform import angle_grid, spectra_peaks
    from avoid.obstacles import ObstacleParams

    params = ObstacleParams()
    grid = angle_grid(params.fov_rad, params.angle_step_rad)
    truth = np.deg2rad(np.linspace(-55.0, 55.0, 331))
    x = steering_matrix(8, truth)  # one column per source angle
    found = spectra_peaks(doa_bartlett(x, steering_matrix(8, grid)).T, grid, max_peaks=1)[:, 0]
    assert np.rad2deg(np.max(np.abs(found - truth))) < 0.02
