"""Localisation of a target behind the corner of a simulated T-junction
(avoid.multipath.localize, eqs. 11 and 15).

The simulated target is at the centre of cell (15.125, 15.125), in the right arm of
:func:`t_junction_plan`, with no line of sight to the radar. Its echo is the sum of *all* its
traced paths (up to 16, amplitudes from the ray tracer's geometric gains), while the detectors
model only the M = 3 strongest resolved paths (Table I), so the model is deliberately
incomplete. SNR is eq. 21 per frame, ``||s||^2 / sigma^2`` of the noise-free target echo s
before zero-Doppler rejection, with sigma^2 = 1.
"""

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.multipath.detect import (
    build_bases,
    chi2_threshold,
    mpf_statistic,
    resolve_paths,
    slc_statistic,
)
from avoid.multipath.localize import localize
from avoid.multipath.plan import t_junction_plan
from avoid.multipath.raytrace import trace_grid, trace_points
from avoid.multipath.received import RangeModel, complex_noise, zero_doppler_reject

TARGET = (15.125, 15.125)
PFA = 1e-3


@pytest.fixture(scope="module")
def scene():
    plan = t_junction_plan()
    model = RangeModel()  # N = 300 bins of 0.1875 m
    bases = build_bases(resolve_paths(trace_grid(plan), model, max_columns=3))
    truth = trace_points(plan, [TARGET])
    assert not (truth.n_reflections[0, : truth.count[0]] == 0).any()  # no line of sight
    bins = model.bin_of_length(truth.length_m[0])
    return plan, model, bases, bins, truth.gain[0]


def _echo(model, bins, gain, rng, n_frames, snr_db):
    """Target echo of n_frames frames: every path's phase turns at random between frames (a
    moving target), scaled to the SNR per frame."""
    phase = np.exp(2j * np.pi * rng.random((n_frames, gain.size)))
    s = model.synthesize(bins, gain * phase)
    return s * np.sqrt(10 ** (snr_db / 10) / np.mean(np.sum(np.abs(s) ** 2, axis=1)))


def _error_m(loc):
    return float(np.hypot(loc.best.x_m - TARGET[0], loc.best.y_m - TARGET[1]))


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_mpf_single_frame_at_15_db(scene, seed):
    """One frame at SNR 15 dB (the paper's Figs. 8-9), no clutter: MPF arg-max within 0.75 m."""
    plan, model, bases, bins, gain = scene
    rng = np.random.default_rng(seed)
    z = _echo(model, bins, gain, rng, 1, 15.0)[0] + complex_noise(rng, model.n_bins)
    loc = localize(mpf_statistic(bases, z), chi2_threshold(bases.n_paths, PFA), bases)
    assert _error_m(loc) < 0.75
    assert loc.best.detected


@pytest.mark.parametrize("seed", [10, 11, 12])
def test_block_of_frames_with_fixed_echoes(scene, seed):
    """16 frames at 10 dB each with fixed wall echoes 40 dB above the noise in 10 % of the
    bins: zero-Doppler rejection, MPF and SLC summed over the block (2 M (K - 1) degrees of
    freedom), both arg-maxes within 0.75 m."""
    plan, model, bases, bins, gain = scene
    rng = np.random.default_rng(seed)
    k = 16
    clutter = 100.0 * np.exp(2j * np.pi * rng.random(model.n_bins))
    clutter *= rng.random(model.n_bins) < 0.1
    z = _echo(model, bins, gain, rng, k, 10.0) + clutter + complex_noise(rng, (k, model.n_bins))
    zr = zero_doppler_reject(z)
    lam = chi2_threshold(bases.n_paths, PFA, noise_var=1.0, n_frames=k - 1)
    for stat in (mpf_statistic, slc_statistic):
        loc = localize(stat(bases, zr).sum(axis=0), lam, bases, n_peaks=5)
        assert _error_m(loc) < 0.75, stat.__name__
        assert loc.best.detected
        # the report: several local maxima, strongest first, each with its level and threshold
        levels = [p.t_level for p in loc.peaks]
        assert len(loc.peaks) == 5 and levels == sorted(levels, reverse=True)
        assert all(np.isfinite(p.threshold) for p in loc.peaks)
        assert np.nanmax(loc.ambiguity_db) == 0.0
        assert loc.t_map.shape == loc.threshold_map.shape == plan.shape


def test_ratio_criterion_and_plain_grid():
    class Grid:
        shape = (2, 3)
        cells_m = np.array([[x, y] for y in (0.0, 1.0) for x in (0.0, 1.0, 2.0)])

    t = np.array([1.0, 8.0, 1.0, 6.0, 1.0, 1.0])
    thr = np.array([1.0, 8.0, 1.0, 2.0, np.inf, 1.0])  # cell 4 has no path
    by_t = localize(t, thr, Grid(), criterion="t")
    by_ratio = localize(t, thr, Grid(), criterion="ratio")
    assert by_t.best.cell == 1 and not by_t.best.detected  # T = threshold is not above it
    assert by_ratio.best.cell == 3 and by_ratio.best.detected
    assert np.isnan(by_t.t_map[1, 1])
    with pytest.raises(InputError):
        localize(t[:5], thr[:5], Grid())
    with pytest.raises(InputError):
        localize(t, thr, Grid(), criterion="max")
