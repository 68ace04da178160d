"""service.config: precedence, every error kind, list parsing, the example file, the docs."""

import os
import tomllib
from dataclasses import fields
from pathlib import Path

import pytest

from avoid.errors import RadarAvoidError
from service.config import (
    Config,
    ConfigError,
    config_docs,
    config_to_toml,
    load_config,
    resolve_log_dir,
)

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "systemd" / "avoid.toml"


def write(tmp_path, text, name="avoid.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


class TestDefaults:
    def test_no_file(self):
        assert load_config(None, {}, []) == Config()

    def test_example_file_loads_to_the_defaults(self):
        assert load_config(str(EXAMPLE), {}, []) == Config()

    def test_example_file_sets_every_key(self):
        data = tomllib.loads(EXAMPLE.read_text())
        for section in fields(Config):
            keys = {f.name for f in fields(section.default_factory)}
            assert set(data[section.name]) == keys, section.name

    def test_docs_file_is_generated(self):
        # Regenerate with: python -m service.config > docs/CONFIG.md
        assert (ROOT / "docs" / "CONFIG.md").read_text() == config_docs()

    def test_docs_list_every_key(self):
        docs = config_docs()
        for section in fields(Config):
            for f in fields(section.default_factory):
                assert f"`{section.name}.{f.name}`" in docs
                assert f.metadata["description"]

    def test_zenoh_defaults_stay_on_loopback(self):
        z = Config().zenoh
        assert z.listen == ("tcp/127.0.0.1:7447",)
        assert z.connect == ()
        assert z.multicast_scouting is False

    def test_frozen(self):
        with pytest.raises(AttributeError):
            Config().sectors.confirm_m = 5


class TestPrecedence:
    def test_file_env_cli(self, tmp_path):
        path = write(
            tmp_path,
            "[mavlink]\nrate_hz = 10\nurl = 'udpout:10.0.0.2:14550'\n"
            "allow_remote = true\n"
            "[sectors]\nhold_s = 0.5\n",
        )
        env = {"AVOID_MAVLINK_RATE_HZ": "12", "AVOID_SECTORS_HOLD_S": "0.7"}
        config = load_config(path, env, ["sectors.hold_s=0.9"])
        assert config.mavlink.url == "udpout:10.0.0.2:14550"  # file over defaults
        assert config.mavlink.rate_hz == 12.0  # environment over file
        assert config.sectors.hold_s == 0.9  # command line over environment
        assert config.sectors.confirm_m == 2  # untouched default

    def test_later_set_wins(self):
        config = load_config(None, {}, ["sectors.confirm_n=5", "sectors.confirm_n=4"])
        assert config.sectors.confirm_n == 4

    def test_unrelated_environment_is_ignored(self):
        assert load_config(None, {"PATH": "/bin", "RADAR_AVOID_FUZZ_INPUTS": "3"}, []) == Config()

    def test_int_accepted_for_float(self, tmp_path):
        config = load_config(write(tmp_path, "[obstacles]\nfov_deg = 45\n"), {}, [])
        assert config.obstacles.fov_deg == 45.0
        assert isinstance(config.obstacles.fov_deg, float)

    def test_env_and_cli_types(self):
        env = {
            "AVOID_ZENOH_ENABLED": "no",
            "AVOID_RADAR_RADAR_ID": "42",
            "AVOID_MAVLINK_SYSTEM_ID": "0",
        }
        config = load_config(
            None,
            env,
            [
                "log.enabled=false",
                "radar.source=sim:aisle,seed=3",
                'detector.spec="os:k=0.5"',
                "detector.threshold=3",
            ],
        )
        assert config.zenoh.enabled is False
        assert config.radar.radar_id == "42"  # a string key stays a string
        assert config.mavlink.system_id == 0
        assert config.log.enabled is False
        assert config.radar.source == "sim:aisle,seed=3"
        assert config.detector.spec == "os:k=0.5"

    def test_value_with_equals_sign(self):
        config = load_config(
            None, {}, ["detector.spec=cha:m=0.2,train=10,guard=5", "detector.threshold=2.5"]
        )
        assert config.detector.spec == "cha:m=0.2,train=10,guard=5"


class TestWatchdog:
    def test_from_watchdog_usec(self):
        config = load_config(None, {"WATCHDOG_USEC": "5000000"}, [])
        assert config.service.watchdog_s == 5.0

    def test_for_this_pid(self):
        env = {"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid())}
        assert load_config(None, env, []).service.watchdog_s == 4.0

    def test_for_another_pid_is_ignored(self):
        env = {"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid() + 1)}
        assert load_config(None, env, []).service.watchdog_s == 0.0

    def test_over_the_file_under_the_cli(self, tmp_path):
        path = write(tmp_path, "[service]\nwatchdog_s = 9\n")
        assert load_config(path, {"WATCHDOG_USEC": "2000000"}, []).service.watchdog_s == 2.0
        config = load_config(path, {"WATCHDOG_USEC": "2000000"}, ["service.watchdog_s=3"])
        assert config.service.watchdog_s == 3.0

    def test_bad_watchdog_usec(self):
        with pytest.raises(ConfigError, match="WATCHDOG_USEC: expected an integer"):
            load_config(None, {"WATCHDOG_USEC": "five"}, [])


class TestLists:
    @pytest.mark.parametrize(
        "raw, expected",
        [
            ("tcp/127.0.0.1:7447", ("tcp/127.0.0.1:7447",)),
            ("tcp/127.0.0.1:1, tcp/127.0.0.1:2", ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2")),
            ('["tcp/127.0.0.1:1", "udp/127.0.0.1:2"]', ("tcp/127.0.0.1:1", "udp/127.0.0.1:2")),
            ("", ()),
            ("[]", ()),
        ],
    )
    def test_cli_and_env(self, raw, expected):
        assert load_config(None, {}, [f"zenoh.listen={raw}"]).zenoh.listen == expected
        assert load_config(None, {"AVOID_ZENOH_LISTEN": raw}, []).zenoh.listen == expected

    def test_toml_list(self, tmp_path):
        path = write(tmp_path, '[zenoh]\nconnect = ["tcp/127.0.0.1:7448"]\n')
        assert load_config(path, {}, []).zenoh.connect == ("tcp/127.0.0.1:7448",)

    def test_file_string_is_not_a_list(self, tmp_path):
        path = write(tmp_path, '[zenoh]\nconnect = "tcp/127.0.0.1:7448"\n')
        with pytest.raises(ConfigError, match=r"zenoh\.connect: expected a list of strings"):
            load_config(path, {}, [])

    def test_bad_endpoint(self):
        with pytest.raises(ConfigError, match=r"zenoh\.listen: expected a list of strings"):
            load_config(None, {}, ["zenoh.listen=127.0.0.1:7447"])


class TestErrors:
    """Every error is a ConfigError (so the CLI exits 2) with one line naming source and key."""

    def check(self, match, path=None, env=None, overrides=()):
        with pytest.raises(ConfigError, match=match) as info:
            load_config(path, env or {}, list(overrides))
        assert isinstance(info.value, RadarAvoidError)
        assert "\n" not in str(info.value)
        return str(info.value)

    def test_wrong_type_in_file(self, tmp_path):
        path = write(tmp_path, '[sectors]\nconfirm_m = "two"\n')
        msg = self.check("sectors.confirm_m", path)
        assert msg == f"{path}: sectors.confirm_m: expected an integer in [1, 100], got 'two'"

    def test_a_file_that_is_not_utf8_text(self, tmp_path):
        path = tmp_path / "binary.toml"
        path.write_bytes(b"[radar]\nsource = 'sim:aisle'\n\xff\xfe")
        msg = self.check("not a UTF-8 text file", path)
        assert msg.startswith(f"{path}: not a UTF-8 text file (byte ")

    def test_an_override_names_the_option_the_user_typed(self):
        msg = self.check("detector.spec", overrides=[("--detector bogus", "detector.spec=bogus")])
        assert msg.startswith("--detector bogus: detector.spec: unknown detector 'bogus'")
        assert "--set" not in msg

    def test_unknown_key(self, tmp_path):
        path = write(tmp_path, "[detector]\nsector = 36\n")
        self.check(rf"^{path}: detector\.sector: unknown key; did you mean 'spec'\?", path)

    def test_unknown_section(self, tmp_path):
        self.check(
            r"unknown section 'sector'; did you mean 'sectors'", write(tmp_path, "[sector]\nx=1\n")
        )

    def test_section_not_a_table(self, tmp_path):
        self.check(r"sectors: expected a table \[sectors\]", write(tmp_path, 'sectors = "x"\n'))

    def test_invalid_toml(self, tmp_path):
        self.check(r"invalid TOML", write(tmp_path, "[sectors\n"))

    def test_missing_file(self, tmp_path):
        self.check(r"nope\.toml: cannot read", str(tmp_path / "nope.toml"))

    def test_bool_is_not_an_int(self, tmp_path):
        path = write(tmp_path, "[sectors]\nconfirm_n = true\n")
        self.check(r"confirm_n: expected an integer", path)

    def test_int_is_not_a_bool(self, tmp_path):
        self.check(
            r"zenoh\.enabled: expected true or false, got 1",
            write(tmp_path, "[zenoh]\nenabled = 1\n"),
        )

    def test_out_of_range(self):
        self.check(
            r"^--set mavlink\.rate_hz=0: mavlink\.rate_hz: expected a number in \[1, 50\], "
            r"got '0'$",
            overrides=["mavlink.rate_hz=0"],
        )

    def test_not_finite(self):
        self.check(
            r"detector\.threshold: expected a number, got 'inf'",
            overrides=["detector.threshold=inf"],
        )
        self.check(
            r"sectors\.hold_s: expected a number in \[0, 10\], got 'nan'",
            overrides=["sectors.hold_s=nan"],
        )

    def test_choice(self):
        self.check(
            r"obstacles\.beamformer: expected one of 'bartlett', 'capon', got 'music'",
            env={"AVOID_OBSTACLES_BEAMFORMER": "music"},
        )

    def test_env_names_the_variable(self):
        self.check(
            r"^environment AVOID_SECTORS_CONFIRM_M: sectors\.confirm_m: expected an integer",
            env={"AVOID_SECTORS_CONFIRM_M": "two"},
        )

    def test_env_unknown_key(self):
        self.check(
            r"environment AVOID_SECTORS_CONFRIM_M: sectors\.confrim_m: unknown key",
            env={"AVOID_SECTORS_CONFRIM_M": "2"},
        )

    def test_env_unknown_section(self):
        self.check(
            r"environment AVOID_RADER_SOURCE: unknown section 'rader'",
            env={"AVOID_RADER_SOURCE": "sim:aisle"},
        )

    def test_set_without_equals(self):
        self.check(
            r"--set sectors\.confirm_m: expected section\.key=value",
            overrides=["sectors.confirm_m"],
        )

    def test_set_without_section(self):
        self.check(r"--set confirm_m=2: expected section\.key=value", overrides=["confirm_m=2"])

    def test_bad_bool_text(self):
        self.check(
            r"log\.enabled: expected true or false, got 'maybe'", overrides=["log.enabled=maybe"]
        )

    def test_pattern(self):
        self.check(r"radar\.radar_id: expected a string matching", overrides=["radar.radar_id=a b"])

    def test_ranges_inverted(self):
        self.check(
            r"^--set sectors\.min_range_m=30: sectors\.min_range_m: min_range_m must be "
            r"below max_range_m, got 30 >= 20$",
            overrides=["sectors.min_range_m=30"],
        )

    def test_m_of_n(self, tmp_path):
        path = write(tmp_path, "[sectors]\nconfirm_m = 4\n")
        self.check(
            rf"^{path}: sectors\.confirm_m: confirm_m must be <= confirm_n, got 4 > 3$", path
        )

    def test_signing_needs_a_key(self):
        self.check(
            r"mavlink\.require_signing: true needs mavlink\.signing_key",
            overrides=["mavlink.require_signing=true"],
        )

    def test_signing_key_is_not_shown(self):
        msg = self.check(
            r"mavlink\.signing_key: expected a string matching",
            env={"AVOID_MAVLINK_SIGNING_KEY": "secret-words"},
        )
        assert "secret-words" not in msg

    def test_client_needs_connect(self):
        self.check(r"zenoh\.mode: client mode needs", overrides=["zenoh.mode=client"])

    def test_detector_spec(self):
        self.check(
            r"^--set detector\.spec=safa:X=1: detector\.spec: safa: unknown parameter 'X'",
            overrides=["detector.spec=safa:X=1"],
        )

    def test_radar_source(self):
        self.check(r"radar\.source: unknown source 'usb'", overrides=["radar.source=usb:0"])


class TestToml:
    def test_round_trip(self, tmp_path):
        config = load_config(
            None,
            {},
            [
                "zenoh.connect=tcp/127.0.0.1:7448",
                "sectors.hold_s=1e-3",
                'radar.source=ti-capture:/tmp/a "b".bin',
            ],
        )
        path = write(tmp_path, config_to_toml(config))
        assert load_config(path, {}, []) == config

    def test_secret_redacted(self):
        key = "ab" * 32
        config = load_config(None, {"AVOID_MAVLINK_SIGNING_KEY": key}, [])
        assert config.mavlink.signing_key == key
        text = config_to_toml(config)
        assert key not in text
        assert "redacted" in text

    def test_commented_example_is_the_generated_text(self):
        # The example file is this text under a short header.
        assert EXAMPLE.read_text().endswith(config_to_toml(Config(), comments=True))


class TestLogDir:
    def test_relative_under_logs_directory(self):
        log = Config().log
        assert resolve_log_dir(log, {"LOGS_DIRECTORY": "/var/log/avoid"}) == Path(
            "/var/log/avoid/logs"
        )
        assert resolve_log_dir(log, {}) == Path("logs")

    def test_absolute_kept(self):
        log = load_config(None, {}, ["log.dir=/media/sd/mcap"]).log
        base = {"LOGS_DIRECTORY": "/var/log/avoid"}
        assert resolve_log_dir(log, base) == Path("/media/sd/mcap")


def test_every_section_is_described_by_a_whole_sentence():
    # The docs and the example file take a section's first paragraph, not its first line
    # (which cut the NLOS section's sentence in two)
    from service.config import _section_doc, _sections

    for name, cls in _sections().items():
        text = _section_doc(cls)
        assert text.endswith("."), (name, text)
        assert text.replace("\n", " ") in " ".join(config_docs().split()), name
