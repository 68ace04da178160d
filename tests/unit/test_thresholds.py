"""avoid.detectors.thresholds: the stored table is current, and its thresholds mean a rate.

Held-out check: ``HELD_OUT`` profiles of 256 bins per noise kind (1.6e5 bins; other seeds than
the calibration's). At pfa 1e-3 that is ~160 expected false alarms, a binomial standard error
of ~8 % (~1/sqrt(160)); neighbouring bins are correlated by the window and each profile is
normalised to its maximum, which inflates it, but even twice that (16 %, so 3 standard errors =
0.5 in ln) stays below ln 2 = 0.69, the factor the test allows. At 1e-2 it is ~2.5 %.
"""

import math

import numpy as np
import pytest

from avoid.detectors import score
from avoid.detectors import thresholds as th

HELD_OUT = 640
HELD_OUT_SEED = 99
LEVELS = (1e-3, 1e-2)
# The paper's detector saturates: 6 % of noise bins score exactly 1.0, its maximum (quant=paper,
# D = 9, the default since main's "safa:" change; both names below are that one spec), so no
# threshold gives a P_FA between 0 and 6 %.
UNREACHABLE = {"safa", "safa:D=9,train=10,guard=5"}


@pytest.fixture(scope="module")
def held_out():
    return {k: th.noise_profiles(k, HELD_OUT, HELD_OUT_SEED) for k in th.NOISE_KINDS}


def test_table_holds_the_calibrated_specs():
    table = th.load_table()
    assert set(table["entries"]) == {th.canonical_spec(s) for s in th.CALIBRATED_SPECS}


def test_table_is_current():
    # Stale (code, defaults or constants changed): regenerate with `make thresholds`.
    stale = th.stale_entries()
    assert not stale, "\n".join(stale)


def test_a_changed_detector_is_reported_stale():
    table = th.load_table()
    canon = th.canonical_spec("ca")
    entry = dict(table["entries"][canon], probe="0" * 16)
    tampered = {**table, "entries": {canon: entry}}
    (msg,) = th.stale_entries(tampered)
    assert "stale for 'ca'" in msg and "make thresholds" in msg
    changed = {**table, "generator": {**table["generator"], "profiles": 1}}
    assert "generation constants differ" in th.stale_entries(changed)[0]


@pytest.mark.parametrize("spec", ["go", "peaks:mode=log"])
def test_regeneration_is_bit_for_bit(spec):
    # the noise part of the rule, exactly; the clutter part needs the simulator (`make
    # thresholds` regenerates it), so the stored clutter-shifted points are checked to lie
    # within the rule's band instead
    stored = th.load_table()["entries"][th.canonical_spec(spec)]
    fresh = th.calibrate(spec, clutter=None)
    assert fresh["probe"] == stored["probe"]
    assert fresh["minimax"] == stored["minimax"]
    for kind in th.NOISE_KINDS:
        s, f = stored["kinds"][kind], fresh["kinds"][kind]
        for t_s, t_f, fac in zip(s["threshold"], f["threshold"], s["factor"]):
            assert t_s is not None and t_f is not None
            assert t_s >= t_f  # clutter only raises the threshold
            if t_s != t_f:
                assert fac <= th.CLUTTER_MARGIN * (1 + 1e-12)


def test_equivalent_specs_are_one_entry():
    assert th.canonical_spec("os") == th.canonical_spec("os:k=0.7,train=10,guard=5")
    assert th.calibrated_threshold("os", 1e-3) == th.calibrated_threshold("os:guard=5,k=0.7", 1e-3)


def test_lookup_interpolates_in_log_pfa():
    grid = th.PFA_GRID
    a, b = th.calibrated_threshold("ca", grid[8]), th.calibrated_threshold("ca", grid[9])
    mid = math.sqrt(grid[8] * grid[9])
    assert th.calibrated_threshold("ca", mid) == pytest.approx(0.5 * (a + b), rel=1e-12)
    assert a > b  # a higher rate, a lower threshold


@pytest.mark.parametrize("pfa", [1e-6, 0.2, float("nan")])
def test_pfa_outside_the_grid_is_refused(pfa):
    with pytest.raises(th.ThresholdError, match="outside the calibrated range 1e-05 .. 0.1"):
        th.calibrated_threshold("ca", pfa)


def test_unknown_spec_and_kind_are_refused():
    with pytest.raises(th.ThresholdError, match="no calibrated threshold"):
        th.calibrated_threshold("os:k=0.5", 1e-3)
    with pytest.raises(th.ThresholdError, match="unknown noise kind"):
        th.calibrated_threshold("ca", 1e-3, noise="weibull")


@pytest.mark.parametrize("spec", th.CALIBRATED_SPECS)
def test_held_out_pfa_within_a_factor_2(spec, held_out):
    for kind in th.NOISE_KINDS:
        for pfa in LEVELS:
            if spec in UNREACHABLE:
                with pytest.raises(th.ThresholdError, match="no threshold reaches"):
                    th.calibrated_threshold(spec, pfa, kind)
                continue
            t = th.calibrated_threshold(spec, pfa, kind)
            measured = float(np.mean(score(held_out[kind], spec) > t))
            assert pfa / 2 <= measured <= pfa * 2, (spec, kind, pfa, measured)


def test_noise_kinds_have_their_documented_statistics():
    exp = th.noise_profiles("exponential", 256, 1) ** 2
    logn = th.noise_profiles("lognormal", 256, 1) ** 2
    # 10 log10 of an exponential power has a std of 5.57 dB; the log-normal is given the same
    for p in (exp, logn):
        assert np.std(10 * np.log10(p)) == pytest.approx(th.LOGNORMAL_SIGMA_DB, rel=0.03)
    # neighbouring bins correlate as behind a Hann window: |rho_1|^2 = 4/9 in power
    c = np.corrcoef(exp[:, :-1].ravel(), exp[:, 1:].ravel())[0, 1]
    assert c == pytest.approx(4 / 9, abs=0.03)
    # TI's: Q9 values (multiples of 1/512 in log2)
    raw = np.log2(th.noise_profiles("ti-q9", 8, 1)) * th.TI_Q
    assert np.allclose(raw, np.rint(raw), atol=1e-6)
