"""Label modes of the simulator: every echo, or the significant peaks a person would mark."""

import numpy as np
import pytest

from avoid.errors import InputError
from avoid.frames import RadarConfig
from radar_driver.sim.scenes import RadarPose, Scatterers, Scene
from radar_driver.sim.simulator import Simulator

DR = RadarConfig().range_resolution_m


def scene(ranges_m, rcs_m2):
    pos = [(r, 0.0, -1.0) for r in ranges_m]
    parts = [Scatterers.make([p], s, target=True, multipath=False) for p, s in zip(pos, rcs_m2)]
    scat = Scatterers.concat(parts)
    return Scene("t", {}, (), lambda t: RadarPose((0.0, 0.0, -1.0)), lambda t: scat)


def test_echo_hidden_in_a_main_lobe_is_not_a_peak_label():
    # Given a strong echo at bin 60, a 25 dB weaker one at bin 61 (inside its Hann main lobe),
    # and a lone weak echo at bin 120
    sc = scene([60 * DR, 61 * DR, 120 * DR], [1.0, 10 ** (-2.5) * (61 / 60) ** 4, 0.01])
    echo = Simulator(sc, seed=1, snr_db=80.0, label_snr_db=10.0).frame(0)[1]
    peak = Simulator(sc, seed=1, snr_db=80.0, label_snr_db=10.0, label_mode="peak").frame(0)[1]
    # Then echo labels mark all three, peak labels only the two visible peaks
    assert echo.labels.tolist() == [60, 61, 120]
    assert peak.labels.tolist() == [60, 120]


def test_peak_mode_keeps_the_noise_of_echo_mode():
    sc = scene([60 * DR], [1.0])
    a = Simulator(sc, seed=4).frame(0)[0].profile
    b = Simulator(sc, seed=4, label_mode="peak").frame(0)[0].profile
    np.testing.assert_allclose(a, b, rtol=1e-5)


def test_peak_below_label_snr_is_not_labelled():
    # 1 m^2 at 60 bins (4.4 m): 70 - 40 log10(4.4) = 44 dB; at snr_db = 40 it is 14 dB
    sc = scene([60 * DR], [1.0])
    assert Simulator(sc, seed=1, snr_db=40.0, label_snr_db=10.0, label_mode="peak").frame(0)[
        1
    ].labels.tolist() == [60]
    assert (
        Simulator(sc, seed=1, snr_db=40.0, label_snr_db=20.0, label_mode="peak")
        .frame(0)[1]
        .labels.size
        == 0
    )


def test_unknown_label_mode():
    with pytest.raises(InputError, match="label_mode"):
        Simulator(scene([5.0], [1.0]), label_mode="visual")
