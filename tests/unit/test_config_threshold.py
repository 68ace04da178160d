"""detector.threshold belongs to its spec: the layer rule, the refusal, the calibrated default."""

import logging
import math

import pytest

from avoid.detectors.thresholds import calibrated_threshold
from service.config import Config, ConfigError, config_to_toml, load_config, resolve_threshold


def write(tmp_path, text):
    path = tmp_path / "avoid.toml"
    path.write_text(text)
    return str(path)


FUSED_TOML = "[detector]\nspec = 'fused'\nthreshold = 3.4\n"


class TestRule:
    def test_default_is_the_calibrated_threshold(self):
        cfg = load_config(None, {}, [])
        assert math.isnan(cfg.detector.threshold)
        assert resolve_threshold(cfg.detector, cfg.radar.source) == calibrated_threshold(
            "peaks:mode=mean", 1e-3
        )

    def test_threshold_with_its_spec_applies(self, tmp_path):
        cfg = load_config(write(tmp_path, FUSED_TOML), {}, [])
        assert resolve_threshold(cfg.detector, cfg.radar.source) == 3.4

    def test_never_carried_over_to_a_later_spec(self, tmp_path, caplog):
        # given a file fitted for fused, when --detector peaks comes on the command line
        with caplog.at_level(logging.WARNING, logger="radar_avoid.config"):
            cfg = load_config(write(tmp_path, FUSED_TOML), {}, ["detector.spec=peaks"])
        # then 3.4 is not used for peaks, and the warning names both keys and their origins
        assert math.isnan(cfg.detector.threshold)
        assert resolve_threshold(cfg.detector, cfg.radar.source) == calibrated_threshold(
            "peaks", 1e-3
        )
        (rec,) = caplog.records
        assert "avoid.toml: detector.threshold = 3.4 dropped" in rec.getMessage()
        assert "detector.spec set by --set detector.spec=peaks" in rec.getMessage()

    def test_a_later_pfa_drops_it_too(self, tmp_path):
        cfg = load_config(write(tmp_path, FUSED_TOML), {"AVOID_DETECTOR_PFA": "1e-2"}, [])
        assert resolve_threshold(cfg.detector, cfg.radar.source) == calibrated_threshold(
            "fused", 1e-2
        )

    def test_same_layer_applies_whatever_the_order(self):
        for order in (
            ["detector.threshold=0.5", "detector.spec=peaks"],
            ["detector.spec=peaks", "detector.threshold=0.5"],
        ):
            assert resolve_threshold(load_config(None, {}, order).detector, "sim:aisle") == 0.5

    def test_later_threshold_applies(self, tmp_path):
        cfg = load_config(
            write(tmp_path, "[detector]\nspec = 'peaks'\n"), {}, ["detector.threshold=0.2"]
        )
        assert resolve_threshold(cfg.detector, cfg.radar.source) == 0.2

    def test_uncalibrated_spec_without_threshold_is_refused(self):
        with pytest.raises(
            ConfigError,
            match=r"^--set detector\.spec=os:k=0\.5: detector\.spec: "
            r"os:k=0\.5: no calibrated threshold",
        ):
            load_config(None, {}, ["detector.spec=os:k=0.5"])

    def test_unreachable_rate_is_refused(self):
        # the paper's detector saturates: no threshold reaches 1e-3 within a factor 2
        with pytest.raises(ConfigError, match=r"safa: no threshold reaches pfa 0\.001"):
            load_config(None, {}, ["detector.spec=safa"])

    def test_pfa_outside_the_grid_is_refused(self):
        with pytest.raises(ConfigError, match=r"detector\.pfa: expected a number in"):
            load_config(None, {}, ["detector.pfa=0.5"])

    def test_logged_config_replays_its_threshold(self, tmp_path):
        # a run logs the resolved threshold; read back, it is explicit in the same layer
        from service.config import with_threshold

        cfg = with_threshold(load_config(None, {}, ["detector.spec=peaks"]))
        back = load_config(write(tmp_path, config_to_toml(cfg)), {}, [])
        assert (
            back == cfg
            and resolve_threshold(back.detector, back.radar.source) == cfg.detector.threshold
        )

    def test_unset_round_trips(self, tmp_path):
        assert load_config(write(tmp_path, config_to_toml(Config())), {}, []) == Config()


def test_auto_noise_follows_the_source():
    from avoid.detectors.thresholds import calibrated_threshold

    ti = load_config(None, {}, ["radar.source=ti-capture:x.bin", "detector.spec=ca"])
    assert resolve_threshold(ti.detector, ti.radar.source) == calibrated_threshold(
        "ca", 1e-3, "ti-q9"
    )
    sim = load_config(None, {}, ["detector.spec=ca"])
    assert resolve_threshold(sim.detector, sim.radar.source) == calibrated_threshold(
        "ca", 1e-3, "exponential"
    )
    forced = load_config(
        None, {}, ["radar.source=ti-capture:x.bin", "detector.spec=ca", "detector.noise=lognormal"]
    )
    assert resolve_threshold(forced.detector, forced.radar.source) == calibrated_threshold(
        "ca", 1e-3, "lognormal"
    )
