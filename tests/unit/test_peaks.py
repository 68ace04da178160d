"""The prominence family against scipy's definition, its C kernel against its numpy path, and
the peak=1 modifier of every family."""

import numpy as np
import pytest
from scipy.signal import peak_prominences

from avoid.detectors import DETECTORS, parse_spec, score
from avoid.detectors import peaks as pk
from avoid.detectors._common import as_profiles
from avoid.errors import InputError, SpecError


def _profiles(rng, frames=120, bins=256):
    p = rng.random((frames, bins)) ** 3
    p[:, rng.integers(0, bins, 12)] += 2.0  # a few strong echoes
    p[:, 100:104] = p[:, 100:101]  # a plateau
    return p


@pytest.mark.filterwarnings("ignore:some peaks have a prominence of 0")  # plateaus: 0 is right
@pytest.mark.parametrize("wlen", [0, 3, 21, 101])
def test_prominence_is_scipys_at_every_local_maximum(rng, wlen):
    p = _profiles(rng)
    s = score(p, f"peaks:wlen={wlen}")
    x = as_profiles(p)
    for f in range(p.shape[0]):
        peaks = np.flatnonzero(pk.local_maxima(x[f : f + 1])[0])
        expect = peak_prominences(x[f], peaks, wlen=wlen or None)[0]
        np.testing.assert_allclose(s[f, peaks], expect, rtol=0, atol=1e-15)
        others = np.setdiff1d(np.arange(p.shape[1]), peaks)
        assert np.all(s[f, others] == 0.0)


@pytest.mark.skipif(pk.KERNEL is None, reason="the optional C kernel is not built here")
@pytest.mark.parametrize("wlen", [0, 21])
def test_kernel_equals_the_numpy_path(rng, wlen):
    x = as_profiles(_profiles(rng, frames=300))
    for mode in pk.MODES:
        np.testing.assert_array_equal(
            pk._score_chunk(x, wlen, mode, use_kernel=True),
            pk._score_chunk(x, wlen, mode, use_kernel=False),
        )


def test_modes_relative_and_db():
    p = np.array([[0.1, 0.5, 0.2, 1.0, 0.25, 0.4, 0.0]])
    # bases: bin 1 -> max(0.1 border, 0.2 before bin 3), bin 3 -> max(0.1, 0.0), bin 5 -> 0.25
    assert score(p, "peaks:mode=rel")[0, [1, 3, 5]] == pytest.approx([0.6, 0.9, 0.375])
    assert score(p, "peaks:mode=log")[0, 3] == pytest.approx(20 * np.log10(1.0 / 0.1))


def test_mode_floor_is_the_prominence_over_the_median():
    p = np.array([[0.1, 0.5, 0.2, 1.0, 0.3, 0.4, 0.0]])  # median 0.3
    assert score(p, "peaks:mode=floor")[0, [1, 3, 5]] == pytest.approx([1.0, 3.0, 1 / 3])
    # a stronger echo elsewhere leaves a noise peak's floor score as it was
    q = np.concatenate([p, p * [[1, 1, 1, 10, 1, 1, 1]]])
    s = score(q, "peaks:mode=floor")
    assert s[1, 5] == pytest.approx(s[0, 5])


def test_mode_mean_is_the_prominence_over_the_mean():
    p = np.array([[0.1, 0.5, 0.2, 1.0, 0.3, 0.4, 0.0]])  # mean 2.5 / 7
    m = 2.5 / 7
    assert score(p, "peaks:mode=mean")[0, [1, 3, 5]] == pytest.approx([0.3 / m, 0.9 / m, 0.1 / m])
    assert np.all(score(p * 7.0, "peaks:mode=mean") == score(p, "peaks:mode=mean"))


def test_plateau_counts_once_at_its_first_bin():
    p = np.array([[0.0, 0.2, 1.0, 1.0, 1.0, 0.3, 0.0]])
    s = score(p, "peaks")[0]
    assert np.flatnonzero(s).tolist() == [2] and s[2] == pytest.approx(1.0)


def test_bad_parameters():
    with pytest.raises(SpecError, match="wlen"):
        score(np.ones((1, 8)), "peaks:wlen=2")
    with pytest.raises(SpecError, match="mode"):
        parse_spec("peaks:mode=sqrt")
    with pytest.raises(SpecError, match="unknown parameter"):
        parse_spec("peaks:peak=1")
    with pytest.raises(InputError):
        score(np.full((1, 8), np.nan), "peaks")


@pytest.mark.parametrize("name", [n for n, f in DETECTORS.items() if "train" in f.params])
def test_peak_modifier_keeps_the_family_score_at_local_maxima_only(rng, name):
    p = _profiles(rng, frames=20)
    spec = f"{name}:train=8,guard=2"
    plain, kept = score(p, spec), score(p, spec + ",peak=1")
    is_peak = pk.local_maxima(p)
    np.testing.assert_array_equal(kept[is_peak], plain[is_peak])
    floor = plain.min(axis=1, keepdims=True)
    assert np.all(kept[~is_peak] == np.broadcast_to(floor, p.shape)[~is_peak])
    # at any threshold above the frame's lowest score, the detections of a run are its peaks
    t = np.quantile(plain, 0.9)
    detected = kept > t
    assert np.all(is_peak[detected])


def test_fused_refuses_missing_or_stale_parameters(monkeypatch):
    from avoid.detectors import fused, fused_params

    p = np.full((1, 64), 0.01)
    p[0, 30] = 1.0
    assert int(np.argmax(score(p, "fused")[0])) == 30
    monkeypatch.setitem(fused_params.PARAMS, "features_version", "fused-features-0")
    with pytest.raises(SpecError, match="stale.*refit with: python tools/fit_fused.py"):
        score(p, "fused")
    monkeypatch.setattr(fused_params, "PARAMS", None)
    with pytest.raises(SpecError, match="stale"):
        fused.load_params()


def test_fused_scores_peaks_from_their_features_and_ranks_other_bins_below():
    from scipy.signal import find_peaks

    from avoid.detectors import fused, fused_params

    rng = np.random.default_rng(5)
    p = np.abs(rng.normal(size=(6, 128))) + 0.01
    p[2] = 0.5  # a flat frame: no peak
    s = score(p, "fused")
    is_peak, f = fused.peak_features(p, **fused_params.PARAMS["window"])
    for i in (0, 1, 3):
        x = p[i] / p[i].max()
        at, props = find_peaks(x, prominence=0)  # scipy's definition of the features
        np.testing.assert_array_equal(np.flatnonzero(is_peak[i]), at)
        rows = f[is_peak[:i].sum() : is_peak[: i + 1].sum()]
        np.testing.assert_allclose(rows[:, 1], np.maximum(20 * np.log10(x[at]), -60))
        base = x[at] - props["prominences"]
        np.testing.assert_allclose(rows[:, 0], np.minimum(20 * np.log10(x[at] / base), 60))
        # the CFAR ratios are those families' scores at the peak, in dB
        for k, fam in ((2, "ca"), (3, "go"), (4, "so")):
            ref = score(p[i : i + 1], f"{fam}:train=10,guard=5")[0, at]
            np.testing.assert_allclose(rows[:, k], np.clip(20 * np.log10(ref), -60, 60), atol=1e-9)
        w, b = np.array(fused_params.PARAMS["weights"]), fused_params.PARAMS["bias"]
        np.testing.assert_allclose(s[i, at], rows @ w + b)
        others = np.delete(s[i], at)
        assert np.all(others == s[i, at].min() - 1.0)
    assert np.all(s[2] == 0.0)
