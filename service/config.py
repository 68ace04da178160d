"""The service configuration: one TOML file, typed and documented keys, layered overrides.

Every section is a frozen dataclass; every key carries metadata (``description``, ``unit``,
``min``, ``max``, ``choices``) from which `config_docs` generates ``docs/CONFIG.md``.

Layers, later wins: the dataclass defaults < the TOML file < the environment
(``AVOID_<SECTION>_<KEY>=value``, for systemd's ``EnvironmentFile=``) < the command line
(``--set section.key=value``). systemd's ``WATCHDOG_USEC`` (when it is meant for this process)
sets ``service.watchdog_s`` in the environment layer, before the ``AVOID_`` variables.

Unknown sections or keys, wrong types and out-of-range values raise `ConfigError`, one line
naming where the value came from, the key and the reason::

    systemd/avoid.toml: sectors.confirm_m: expected an integer >= 1, got 'two'
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import logging
import math
import os
import re
import textwrap
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_type_hints

from avoid.errors import RadarAvoidError

ENV_PREFIX = "AVOID_"


class ConfigError(RadarAvoidError, ValueError):
    """A config file, environment variable or ``--set`` override that cannot be accepted."""


def _key(
    default: Any,
    description: str,
    *,
    unit: str = "",
    min: float | None = None,
    max: float | None = None,
    choices: tuple[str, ...] = (),
    pattern: str = "",
    secret: bool = False,
    unset: bool = False,
) -> Any:
    """A dataclass field with the metadata the loader checks and the docs show; ``unset``: a
    float whose NaN (the default) means "not set"."""
    meta = {
        "description": description,
        "unit": unit,
        "min": min,
        "max": max,
        "choices": choices,
        "pattern": pattern,
        "secret": secret,
        "unset": unset,
    }
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class RadarSection:
    """The radar source and where it is mounted on the vehicle."""

    source: str = _key(
        "sim:aisle",
        "Radar source spec KIND[:ARGS]: sim:SCENE, "
        "ti-uart:CLI_PORT,DATA_PORT, ti-capture:FILE, dca1000[:k=v], "
        "dca1000-file:PATH,cfg=FILE (radar_driver.source.SOURCE_KINDS); "
        "name serial ports by /dev/serial/by-id paths",
    )
    radar_id: str = _key(
        "front",
        "Name of this radar in the Zenoh keys avoid/radar/<id>/...",
        pattern=r"[A-Za-z0-9_-]+",
    )
    mount_yaw_deg: float = _key(
        0.0,
        "Mount yaw of the boresight, clockwise from the nose (FRD)",
        unit="deg",
        min=-180.0,
        max=180.0,
    )
    mount_pitch_deg: float = _key(
        0.0, "Mount pitch of the boresight, up positive", unit="deg", min=-90.0, max=90.0
    )
    mount_roll_deg: float = _key(
        0.0, "Mount roll about the boresight", unit="deg", min=-180.0, max=180.0
    )
    mount_x_m: float = _key(
        0.0, "Mount position forward of the vehicle origin (FRD x)", unit="m", min=-10.0, max=10.0
    )
    mount_y_m: float = _key(
        0.0, "Mount position right of the vehicle origin (FRD y)", unit="m", min=-10.0, max=10.0
    )
    mount_z_m: float = _key(
        0.0, "Mount position below the vehicle origin (FRD z)", unit="m", min=-10.0, max=10.0
    )
    gate_near_bins: int = _key(
        -1,
        "Range bins at the start of the profile the detector "
        "ignores (DC, antenna coupling); -1 = the source's default "
        "(ti-uart, ti-capture, dca1000, dca1000-file: 4; sim, mcap: 0; "
        "avoid probe shows them)",
        min=-1,
        max=4096,
    )
    gate_far_bins: int = _key(
        -1,
        "Range bins at the end of the profile the detector ignores "
        "(TI's end-of-range rise); -1 = the source's default (ti-uart, "
        "ti-capture: 16; others: 0)",
        min=-1,
        max=4096,
    )


@dataclass(frozen=True)
class DetectorSection:
    """The range-bin detector."""

    spec: str = _key(
        "peaks:mode=mean",
        "Detector spec NAME[:KEY=VALUE,...] (families and parameters: "
        "avoid.detectors; why this default: README, Detectors)",
    )
    pfa: float = _key(
        1e-3,
        "Per-bin false-alarm rate: the threshold is the spec's calibrated "
        "threshold for this rate on noise-only profiles of detector.noise "
        "(avoid/detectors/thresholds.json, `make thresholds`), interpolated in "
        "log pfa",
        min=1e-5,
        max=1e-1,
    )
    noise: str = _key(
        "auto",
        "Noise statistics the threshold is calibrated on: exponential "
        "(linear magnitude of complex Gaussian noise: the simulator, DCA1000 raw "
        "ADC), ti-q9 (TI demo's log2 Q9 logMagRange, averaged over 4 antennas), "
        "lognormal (5.6 dB); auto = the source's kind (ti-uart, ti-capture: "
        "ti-q9; others: exponential)",
        choices=("auto", "exponential", "lognormal", "ti-q9"),
    )
    threshold: float = _key(
        math.nan,
        "Explicit threshold on the detector statistic instead of "
        "the calibrated one; nan = unset. It belongs to its spec: it applies "
        "only when set in the same or a later layer (defaults < file < "
        "environment < --set) than detector.spec, detector.pfa and "
        "detector.noise, else it is dropped with a WARNING naming both. A "
        "spec with neither is refused at start",
        unset=True,
    )


@dataclass(frozen=True)
class ObstaclesSection:
    """Detected range bins to obstacles (azimuth estimation)."""

    beamformer: str = _key("bartlett", "Azimuth estimator", choices=("bartlett", "capon"))
    fov_deg: float = _key(
        60.0,
        "Azimuth search half-width: +-fov_deg around the boresight",
        unit="deg",
        min=1.0,
        max=90.0,
    )


@dataclass(frozen=True)
class SectorsSection:
    """Obstacles to the 72 OBSTACLE_DISTANCE sectors (range gates, M-of-N, hold)."""

    min_range_m: float = _key(
        0.3,
        "Obstacles nearer than this are ignored (and min_distance)",
        unit="m",
        min=0.01,
        max=100.0,
    )
    max_range_m: float = _key(
        20.0,
        "Obstacles farther than this are ignored (and max_distance)",
        unit="m",
        min=0.1,
        max=655.0,
    )
    confirm_m: int = _key(
        2,
        "A sector reports an obstacle seen in confirm_m of the last confirm_n frames",
        min=1,
        max=100,
    )
    confirm_n: int = _key(3, "Window of the M-of-N confirmation, in frames", min=1, max=100)
    hold_s: float = _key(
        0.3,
        "A confirmed obstacle is kept this long after its last detection",
        unit="s",
        min=0.0,
        max=10.0,
    )
    ground_margin_m: float = _key(
        0.5,
        "Detections within this height above the ground are dropped",
        unit="m",
        min=0.0,
        max=10.0,
    )


@dataclass(frozen=True)
class MavlinkSection:
    """The link to the flight controller."""

    url: str = _key(
        "udpout:127.0.0.1:14550",
        "pymavlink connection string: udpout:HOST:PORT, "
        "tcp:HOST:PORT or a serial device path (with baud)",
    )
    baud: int = _key(
        921600, "Serial baud rate (ignored for UDP and TCP)", unit="bit/s", min=1200, max=4000000
    )
    rate_hz: float = _key(
        15.0, "OBSTACLE_DISTANCE send rate while the radar is fresh", unit="Hz", min=1.0, max=50.0
    )
    stale_after_s: float = _key(
        0.3,
        "Radar data older than this stops the sending (below the autopilots' 0.5 s timeout)",
        unit="s",
        min=0.05,
        max=0.5,
    )
    state_hz: float = _key(
        20.0,
        "Rate to ask the autopilot to stream ATTITUDE, "
        "LOCAL_POSITION_NED and GLOBAL_POSITION_INT at "
        "(MAV_CMD_SET_MESSAGE_INTERVAL, asked again while one is missing); "
        "0 = do not ask",
        unit="Hz",
        min=0.0,
        max=100.0,
    )
    system_id: int = _key(
        1, "MAVLink system id; 0 = follow the autopilot's heartbeat", min=0, max=255
    )
    component_id: int = _key(
        196, "MAVLink component id (196 = MAV_COMP_ID_OBSTACLE_AVOIDANCE)", min=1, max=255
    )
    signing_key: str = _key(
        "",
        "MAVLink 2 signing key, 64 hex digits; empty = unsigned. "
        "Prefer AVOID_MAVLINK_SIGNING_KEY in a mode-0600 EnvironmentFile",
        pattern=r"(|[0-9A-Fa-f]{64})",
        secret=True,
    )
    require_signing: bool = _key(
        False, "Drop incoming messages that are not signed with signing_key (needs signing_key)"
    )
    allow_remote: bool = _key(
        False,
        "Allow a network URL whose host is not loopback (a flight "
        "controller or ground station on another computer, udpin on "
        "every interface); off, such a URL is refused at start",
    )


@dataclass(frozen=True)
class ZenohSection:
    """Publishing every message on Zenoh (never a bare default config)."""

    enabled: bool = _key(True, "Publish on Zenoh")
    mode: str = _key("peer", "Zenoh session mode", choices=("peer", "client", "router"))
    listen: tuple[str, ...] = _key(
        ("tcp/127.0.0.1:7447",),
        "Endpoints to listen on (loopback by default; [] listens nowhere)",
        pattern=r"[a-z0-9]+/\S+",
    )
    connect: tuple[str, ...] = _key(
        (), "Endpoints to connect to (required in client mode)", pattern=r"[a-z0-9]+/\S+"
    )
    allow_remote: bool = _key(
        False,
        "Allow listen/connect endpoints that are not loopback "
        "(127.0.0.0/8, localhost, ::1); off, a non-loopback endpoint is "
        "refused at start",
    )
    multicast_scouting: bool = _key(
        False,
        "UDP multicast scouting (224.0.0.224:7446); off so nothing is sent on the other interfaces",
    )


@dataclass(frozen=True)
class LogSection:
    """MCAP logging."""

    enabled: bool = _key(True, "Write MCAP logs")
    dir: str = _key(
        "logs",
        "MCAP directory; a relative path is taken under $LOGS_DIRECTORY "
        "(systemd LogsDirectory=) when set, else under the working directory",
    )
    chunk_kib: int = _key(
        128, "MCAP chunk size: a kill -9 loses at most the open chunk", unit="KiB", min=4, max=65536
    )
    compression: str = _key(
        "lz4",
        "MCAP chunk compression: lz4 reads back about 4x faster than zstd (avoid roc over "
        "many logs) and costs the companion computer about 8x less, for about 7 % more bytes",
        choices=("lz4", "zstd", "none"),
    )
    flush_interval_s: float = _key(
        1.0,
        "End the open chunk, flush and fsync at least this often; "
        "a power cut loses at most this much",
        unit="s",
        min=0.05,
        max=600.0,
    )
    rotate_mb: int = _key(256, "Start a new file at this size", unit="MB", min=1, max=1_000_000)
    rotate_min: float = _key(
        60.0, "Start a new file at this age", unit="min", min=0.1, max=10_080.0
    )
    quota_mb: int = _key(
        0,
        "Disk quota of the log directory: the oldest logs are deleted to stay "
        "under it; 0 = no quota",
        unit="MB",
        min=0,
        max=100_000_000,
    )
    bins: bool = _key(
        True,
        "Log the per-antenna bins of every frame (needed to replay the "
        "beamformer; ~16 kB a frame of 8 antennas)",
    )
    foxglove: bool = _key(
        True,
        "Also write the Foxglove views (LaserScan of the sectors, "
        "SceneUpdate of the detections, transforms, log lines)",
    )


@dataclass(frozen=True)
class FoxgloveSection:
    """The live view for Foxglove (off by default; the live extra), on loopback.

    The log's channels served over Foxglove's WebSocket protocol by foxglove-sdk."""

    enabled: bool = _key(
        False,
        "Serve the live view (avoid run --foxglove): every channel of the "
        "MCAP log and its Foxglove views, sent only to a connected client "
        "that subscribed, never waited on by the safety path",
    )
    host: str = _key(
        "127.0.0.1",
        "Address to listen on: loopback only (127.0.0.0/8, localhost, ::1); "
        "another host is refused at start",
    )
    port: int = _key(
        8765,
        "TCP port of the WebSocket server (Foxglove: Open connection, "
        "ws://HOST:PORT); 0 = any free port, logged at start",
        min=0,
        max=65535,
    )


@dataclass(frozen=True)
class NlosSection:
    """Around the corner (off by default): moving targets out of line of sight, located with a
    floor plan and tracked (constant-velocity Kalman filter), published on avoid/nlos; a
    confirmed track heading for an opening becomes an obstacle there."""

    plan: str = _key(
        "",
        "Floor plan TOML (avoid/multipath/plan.py); empty = off. The radar is "
        "taken as static at the plan's pose",
    )
    method: str = _key(
        "mpf", "Multipath matched filter or square-law combiner", choices=("mpf", "slc")
    )
    pfa: float = _key(
        1e-3, "False-alarm rate per cell of the chi-square threshold", min=1e-9, max=0.5
    )
    block_frames: int = _key(8, "Frames whose mean is removed as fixed echoes", min=2, max=256)
    confirm_m: int = _key(
        3, "A track is confirmed when updated by a detection in M ...", min=1, max=64
    )
    confirm_n: int = _key(5, "... of its last N frames", min=1, max=64)
    gate_m: float = _key(
        2.0,
        "A detection farther than this from a track's predicted position never updates it",
        unit="m",
        min=0.05,
        max=10.0,
    )
    gate_sigma: float = _key(
        3.0,
        "Largest Mahalanobis distance of a detection to a track's prediction (its innovation "
        "covariance) for it to update the track",
        min=0.5,
        max=10.0,
    )
    meas_sigma_m: float = _key(
        0.5,
        "Localisation noise of a detection per axis, besides the cell's own (side^2 / 12 is "
        "added): the Kalman filter's measurement noise",
        unit="m",
        min=0.0,
        max=10.0,
    )
    accel_sigma_mps2: float = _key(
        1.0,
        "White-noise acceleration of the constant-velocity track model (per axis, spectral "
        "density squared)",
        unit="m/s^2",
        min=0.01,
        max=50.0,
    )
    init_speed_sigma_mps: float = _key(
        1.5,
        "Velocity standard deviation of a new track (starts at rest), per axis",
        unit="m/s",
        min=0.01,
        max=50.0,
    )
    max_misses: int = _key(
        3,
        "A track is deleted after this many frames in a row without a detection",
        min=1,
        max=64,
    )
    openings: tuple[str, ...] = _key(
        (),
        'Openings of the plan as "x,y" [m] (doorways, '
        'junctions), a TOML list such as ["7,1"]: a confirmed '
        "track heading for one is an obstacle there",
        pattern=r"-?[0-9.]+,-?[0-9.]+",
    )
    opening_radius_m: float = _key(
        1.5,
        "How near an opening a confirmed track's predicted path must come (heading for it) "
        "to put an obstacle there",
        unit="m",
        min=0.1,
        max=20.0,
    )
    opening_horizon_s: float = _key(
        1.5,
        "How far ahead a track's path is predicted (constant velocity) for the opening rule",
        unit="s",
        min=0.0,
        max=10.0,
    )


@dataclass(frozen=True)
class ServiceSection:
    """Running under systemd."""

    watchdog_s: float = _key(
        0.0,
        "systemd watchdog period; pinged every watchdog_s/2 from the "
        "main loop. Set from WATCHDOG_USEC when systemd exports it; 0 = off",
        unit="s",
        min=0.0,
        max=3600.0,
    )
    status_interval_s: float = _key(
        5.0, "Period of the STATUS= line sent to systemd", unit="s", min=0.1, max=3600.0
    )


@dataclass(frozen=True)
class Config:
    """The whole service configuration, one frozen section per package."""

    radar: RadarSection = field(default_factory=RadarSection)
    detector: DetectorSection = field(default_factory=DetectorSection)
    obstacles: ObstaclesSection = field(default_factory=ObstaclesSection)
    sectors: SectorsSection = field(default_factory=SectorsSection)
    mavlink: MavlinkSection = field(default_factory=MavlinkSection)
    zenoh: ZenohSection = field(default_factory=ZenohSection)
    log: LogSection = field(default_factory=LogSection)
    foxglove: FoxgloveSection = field(default_factory=FoxgloveSection)
    nlos: NlosSection = field(default_factory=NlosSection)
    service: ServiceSection = field(default_factory=ServiceSection)


def _sections() -> dict[str, type]:
    hints = get_type_hints(Config)
    return {f.name: hints[f.name] for f in fields(Config)}


def _keys(section_cls: type) -> dict[str, tuple[dataclasses.Field, Any]]:
    hints = get_type_hints(section_cls)
    return {f.name: (f, hints[f.name]) for f in fields(section_cls)}


def _unknown(name: str, known: list[str]) -> str:
    close = difflib.get_close_matches(name, known, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"{hint}known: {', '.join(known)}"


def _fmt_num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def _expected(tp: Any, meta: Mapping[str, Any]) -> str:
    """The phrase after 'expected' in an error line."""
    lo, hi = meta["min"], meta["max"]
    if meta["choices"]:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    if tp is bool:
        return "true or false"
    if tp in (int, float):
        what = "an integer" if tp is int else "a number"
        if lo is not None and hi is not None:
            return f"{what} in [{_fmt_num(lo)}, {_fmt_num(hi)}]"
        if lo is not None:
            return f"{what} >= {_fmt_num(lo)}"
        if hi is not None:
            return f"{what} <= {_fmt_num(hi)}"
        return what
    if tp == tuple[str, ...]:
        return "a list of strings" + (" like 'tcp/127.0.0.1:7447'" if meta["pattern"] else "")
    if meta["pattern"]:
        return f"a string matching {meta['pattern']}"
    return "a string"


def _from_text(raw: str, tp: Any) -> Any:
    """Parse an environment or ``--set`` string into the field's type (best effort)."""
    text = raw.strip()
    if tp is bool:
        low = text.lower()
        if low in ("true", "yes", "on", "1"):
            return True
        if low in ("false", "no", "off", "0"):
            return False
        return raw
    if tp in (int, float):
        try:
            return tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            return raw
    if tp == tuple[str, ...]:
        if text.startswith("["):
            try:
                return tomllib.loads(f"v = {text}")["v"]
            except tomllib.TOMLDecodeError:
                return raw
        return [item.strip() for item in text.split(",") if item.strip()]
    if text.startswith(('"', "'")):
        try:
            return tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            return raw
    return raw


def _check(value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    """Return the value converted to the field's type, or raise ValueError(expected ...)."""
    bad = ValueError(_expected(tp, meta))
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if tp is int or tp is float:
        if isinstance(value, bool) or not isinstance(value, int if tp is int else (int, float)):
            raise bad
        value = tp(value)
        if meta.get("unset") and math.isnan(value):
            return math.nan  # the default's own object, so that an unset config compares equal
        if not math.isfinite(value):
            raise bad
        if (meta["min"] is not None and value < meta["min"]) or (
            meta["max"] is not None and value > meta["max"]
        ):
            raise bad
        return value
    if tp == tuple[str, ...]:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise bad
        if meta["pattern"] and not all(re.fullmatch(meta["pattern"], v) for v in value):
            raise bad
        return tuple(value)
    if not isinstance(value, str):
        raise bad
    if meta["choices"] and value not in meta["choices"]:
        raise bad
    if meta["pattern"] and not re.fullmatch(meta["pattern"], value):
        raise bad
    return value


def _show(value: Any, meta: Mapping[str, Any]) -> str:
    if meta.get("secret") and isinstance(value, str):
        return f"a {len(value)}-character string (not shown)"
    return repr(value)


class _Layers:
    """Collects checked values per section.key, remembering the source of each."""

    def __init__(self) -> None:
        self.values: dict[str, dict[str, Any]] = {}
        self.origin: dict[str, str] = {}
        self.order: dict[str, int] = {}
        self.sections = _sections()

    def set(self, origin: str, section: str, key: str, value: Any, *, text: bool) -> None:
        if section not in self.sections:
            raise ConfigError(
                f"{origin}: unknown section {section!r}; {_unknown(section, list(self.sections))}"
            )
        keys = _keys(self.sections[section])
        if key not in keys:
            raise ConfigError(
                f"{origin}: {section}.{key}: unknown key; {_unknown(key, list(keys))}"
            )
        f, tp = keys[key]
        parsed = _from_text(value, tp) if text and isinstance(value, str) else value
        try:
            checked = _check(parsed, tp, f.metadata)
        except ValueError as exc:
            raise ConfigError(
                f"{origin}: {section}.{key}: expected {exc}, got {_show(value, f.metadata)}"
            ) from None
        self.values.setdefault(section, {})[key] = checked
        self.origin[f"{section}.{key}"] = origin
        self.order[f"{section}.{key}"] = len(self.order) + 1

    def build(self) -> Config:
        parts = {name: cls(**self.values.get(name, {})) for name, cls in self.sections.items()}
        config = Config(**parts)
        _cross_check(config, self)
        return _check_threshold(config, self)


def _cross_check(config: Config, layers: _Layers) -> None:
    """Constraints between keys; the error names the source of the pair's last-set key."""

    def fail(key: str, reason: str, other: str = "") -> None:
        if layers.order.get(other, 0) > layers.order.get(key, 0):
            key = other
        raise ConfigError(f"{layers.origin.get(key, 'defaults')}: {key}: {reason}")

    s = config.sectors
    if s.min_range_m >= s.max_range_m:
        fail(
            "sectors.max_range_m",
            f"min_range_m must be below max_range_m, got "
            f"{_fmt_num(s.min_range_m)} >= {_fmt_num(s.max_range_m)}",
            "sectors.min_range_m",
        )
    if s.confirm_m > s.confirm_n:
        fail(
            "sectors.confirm_m",
            f"confirm_m must be <= confirm_n, got {s.confirm_m} > {s.confirm_n}",
            "sectors.confirm_n",
        )
    if config.mavlink.require_signing and not config.mavlink.signing_key:
        fail(
            "mavlink.require_signing",
            "true needs mavlink.signing_key (64 hex digits)",
            "mavlink.signing_key",
        )
    from mavlink.url import (  # (the config is checked before the pipeline's imports: a bad one exits fast)
        UrlError,
        check_url,
        is_loopback_host,
        remote_host,
    )

    try:
        check_url(config.mavlink.url)
    except UrlError as exc:
        fail("mavlink.url", str(exc))
    remote = remote_host(config.mavlink.url)
    if remote is not None and not config.mavlink.allow_remote:
        fail(
            "mavlink.url",
            f"{remote} is not loopback: vehicle state would be taken from, or "
            "obstacles sent, beyond this computer; set mavlink.allow_remote = true to allow "
            "it",
            "mavlink.allow_remote",
        )
    if remote is not None:
        logging.getLogger("radar_avoid.config").warning(
            "mavlink.url: %s is not loopback (mavlink.allow_remote = true): the link is open "
            "beyond this computer",
            remote,
        )
    z = config.zenoh
    if z.enabled and z.mode == "client" and not z.connect:
        fail("zenoh.connect", "client mode needs at least one endpoint to connect to", "zenoh.mode")
    for name in ("listen", "connect"):
        remote = [e for e in getattr(z, name) if not _loopback_endpoint(e)]
        if remote and not z.allow_remote:
            fail(
                f"zenoh.{name}",
                f"{', '.join(remote)} is not a loopback endpoint: every "
                "message would be offered beyond this computer; set zenoh.allow_remote = "
                "true to allow it",
                "zenoh.allow_remote",
            )
        if remote and z.enabled:
            logging.getLogger("radar_avoid.config").warning(
                "zenoh.%s: %s is not loopback (zenoh.allow_remote = true): the bus is open "
                "beyond this computer",
                name,
                ", ".join(remote),
            )
    if not is_loopback_host(config.foxglove.host):
        fail(
            "foxglove.host",
            f"{config.foxglove.host} is not loopback: the live view serves every message "
            "to whoever connects, so it listens on this computer only",
        )
    _check_spec(config, layers.origin)


def _loopback_endpoint(endpoint: str) -> bool:
    """Whether a Zenoh endpoint ``PROTO/HOST:PORT`` names a loopback host (127.0.0.0/8,
    localhost, ::1); unix sockets and the like are local too."""
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "udp", "quic", "tls", "ws"):
        return proto in ("unixsock-stream", "unixpipe", "vsock")
    from mavlink.url import (
        is_loopback_host,  # (the config is checked before the pipeline's imports: a bad one exits fast)
    )

    return is_loopback_host(addr.rsplit(":", 1)[0].strip("[]").split("#")[0])


def _check_spec(config: Config, origin: Mapping[str, str]) -> None:
    """The detector and source specs, with the parsers their packages use."""
    from avoid.detectors import (
        parse_spec,  # (the config is checked before the pipeline's imports: a bad one exits fast)
    )
    from radar_driver.source import (
        parse_source_spec,  # (the config is checked before the pipeline's imports: a bad one exits fast)
    )

    for key, value, parse in (
        ("detector.spec", config.detector.spec, parse_spec),
        ("radar.source", config.radar.source, parse_source_spec),
    ):
        try:
            parse(value)
        except RadarAvoidError as exc:
            raise ConfigError(f"{origin.get(key, 'defaults')}: {key}: {exc}") from None


def _layer(origin: str | None) -> int:
    """Rank of a value's origin: 0 defaults, 1 the file, 2 the environment, 3 --set."""
    if not origin or origin == "defaults":
        return 0
    if origin.startswith("--set "):
        return 3
    return 2 if origin.startswith("environment ") else 1


_THRESHOLD_OWNERS = ("detector.spec", "detector.pfa", "detector.noise")


def _check_threshold(config: Config, layers: _Layers) -> Config:
    """An explicit detector.threshold belongs to its spec: dropped (WARNING) when the spec, the
    pfa or the noise kind was set in a later layer; then the threshold must resolve."""
    d = config.detector
    origin = layers.origin
    if not math.isnan(d.threshold):
        mine = origin.get("detector.threshold", "defaults")
        later = [k for k in _THRESHOLD_OWNERS if _layer(origin.get(k)) > _layer(mine)]
        if later:
            logging.getLogger("radar_avoid.config").warning(
                "%s: detector.threshold = %s dropped: %s set %s in a later layer; the "
                "threshold of %s is its calibrated one at pfa %g",
                mine,
                _fmt_num(d.threshold),
                " and ".join(later),
                " and ".join(f"by {origin[k]}" for k in later),
                d.spec,
                d.pfa,
            )
            config = dataclasses.replace(
                config, detector=dataclasses.replace(d, threshold=math.nan)
            )
    try:
        resolve_threshold(config.detector, config.radar.source)
    except RadarAvoidError as exc:
        key = max(_THRESHOLD_OWNERS, key=lambda k: layers.order.get(k, 0))
        raise ConfigError(f"{origin.get(key, 'defaults')}: {key}: {exc}") from None
    return config


def noise_kind(detector: DetectorSection, source: str) -> str:
    """detector.noise, with ``auto`` replaced by the source kind's
    (`radar_driver.source.NOISE_KINDS`)."""
    if detector.noise != "auto":
        return detector.noise
    from radar_driver.source import (  # (the config is checked before the pipeline's imports: a bad one exits fast)
        NOISE_KINDS,
        parse_source_spec,
    )

    return NOISE_KINDS[parse_source_spec(source).kind]


def resolve_threshold(detector: DetectorSection, source: str) -> float:
    """The detector's threshold: the explicit one, else the calibrated one of its spec at its
    pfa and noise kind (`noise_kind`; `avoid.detectors.thresholds.calibrated_threshold`; raises
    `ThresholdError`). The one function `avoid run`, `avoid node` and `avoid replay` use."""
    if not math.isnan(detector.threshold):
        return float(detector.threshold)
    from avoid.detectors.thresholds import (
        calibrated_threshold,  # (the config is checked before the pipeline's imports: a bad one exits fast)
    )

    return calibrated_threshold(detector.spec, detector.pfa, noise_kind(detector, source))


def with_threshold(config: Config) -> Config:
    """``config`` with detector.threshold resolved (`resolve_threshold`): what a run logs, so
    that a replay of the log uses the very threshold the run did."""
    return dataclasses.replace(
        config,
        detector=dataclasses.replace(
            config.detector, threshold=resolve_threshold(config.detector, config.radar.source)
        ),
    )


def _watchdog_from_env(env: Mapping[str, str]) -> float | None:
    """WatchdogSec in seconds from WATCHDOG_USEC, if systemd meant it for this process."""
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid and pid.strip() != str(os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        raise ConfigError(
            f"environment WATCHDOG_USEC: expected an integer number of microseconds, got {usec!r}"
        ) from None
    if value <= 0:
        raise ConfigError(f"environment WATCHDOG_USEC: expected an integer > 0, got {usec!r}")
    return value / 1e6


def load_config(
    path: str | os.PathLike | None,
    env: Mapping[str, str],
    overrides: list[str],
    *,
    toml_text: str | None = None,
    origin: str = "",
) -> Config:
    """Load the effective configuration.

    Parameters
    ----------
    path : str, os.PathLike or None
        A TOML file with one table per section; None uses the defaults alone.
    env : Mapping[str, str]
        The environment (``os.environ``): every ``AVOID_<SECTION>_<KEY>`` variable (upper case)
        is applied, and ``WATCHDOG_USEC`` sets ``service.watchdog_s`` unless ``WATCHDOG_PID``
        names another process.
    overrides : list of str or (str, str)
        ``section.key=value`` strings from ``--set``, applied last, in order; a pair
        ``(origin, "section.key=value")`` names in errors the option the user typed instead
        (``--detector bogus``, a convenience flag for ``detector.spec``).
    toml_text, origin : str, optional
        The file's text itself instead of ``path`` (the config stored in a log), and the name
        errors give it.

    Returns
    -------
    Config
        Defaults < file < environment < overrides.

    Raises
    ------
    ConfigError
        One line with the source, the key and the reason: an unreadable file, invalid TOML,
        an unknown section or key, a wrong type, a value out of range, or inconsistent keys.

    Notes
    -----
    Environment and ``--set`` values are strings: numbers use TOML syntax, booleans accept
    true/false/yes/no/on/off/1/0, lists accept a TOML list or comma-separated items. In the
    file every value must have its TOML type.
    """
    layers = _Layers()
    if path is not None or toml_text is not None:
        origin = origin or str(path)
        try:
            if toml_text is not None:
                data = tomllib.loads(toml_text)
            else:
                with open(path, "rb") as fh:
                    data = tomllib.load(fh)
        except OSError as exc:
            raise ConfigError(f"{origin}: cannot read: {exc.strerror or exc}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(
                f"{origin}: not a UTF-8 text file (byte {exc.start}: {exc.reason}); "
                "a config is TOML text"
            ) from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{origin}: invalid TOML: {exc}") from None
        for section, table in data.items():
            if section not in layers.sections:
                raise ConfigError(
                    f"{origin}: unknown section {section!r}; "
                    f"{_unknown(section, list(layers.sections))}"
                )
            if not isinstance(table, dict):
                raise ConfigError(
                    f"{origin}: {section}: expected a table [{section}], got {table!r}"
                )
            for key, value in table.items():
                layers.set(origin, section, key, value, text=False)

    watchdog_s = _watchdog_from_env(env)
    if watchdog_s is not None:
        layers.set("environment WATCHDOG_USEC", "service", "watchdog_s", watchdog_s, text=False)
    section_names = sorted(layers.sections, key=len, reverse=True)
    for name in sorted(env):
        if not name.startswith(ENV_PREFIX):
            continue
        rest = name[len(ENV_PREFIX) :]
        section = next((s for s in section_names if rest.startswith(s.upper() + "_")), None)
        origin = f"environment {name}"
        if section is None:
            raise ConfigError(
                f"{origin}: unknown section {rest.partition('_')[0].lower()!r}; "
                f"expected {ENV_PREFIX}<SECTION>_<KEY> with a section of "
                f"{', '.join(layers.sections)}"
            )
        key = rest[len(section) + 1 :].lower()
        layers.set(origin, section, key, env[name], text=True)

    for item in overrides:
        origin, item = item if isinstance(item, tuple) else (f"--set {item}", item)
        dotted, eq, value = item.partition("=")
        section, dot, key = dotted.strip().partition(".")
        if not eq or not dot or not section or not key:
            raise ConfigError(f"{origin}: expected section.key=value")
        layers.set(origin, section, key, value, text=True)
    return layers.build()


def resolve_log_dir(log: LogSection, env: Mapping[str, str]) -> Path:
    """The MCAP directory: ``log.dir``, a relative one under ``$LOGS_DIRECTORY`` when set."""
    path = Path(log.dir)
    base = env.get("LOGS_DIRECTORY", "").split(":")[0]
    if not path.is_absolute() and base:
        return Path(base) / path
    return path


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value)


def config_to_toml(config: Config, *, comments: bool = False) -> str:
    """The configuration as TOML text (the effective config written to logs and MCAP files).

    Parameters
    ----------
    config : Config
        The configuration to write.
    comments : bool
        Put each key's description, unit and range above it (the example file's form).

    Returns
    -------
    str
        TOML that `load_config` reads back to ``config``, except that a secret (a non-empty
        ``mavlink.signing_key``) is written as ``""`` with a "redacted" comment.
    """
    out: list[str] = []
    for name, cls in _sections().items():
        section = getattr(config, name)
        if out:
            out.append("")
        if comments:
            out.extend(f"# {line}" for line in _section_doc(cls).splitlines())
        out.append(f"[{name}]")
        for key, (f, tp) in _keys(cls).items():
            value = getattr(section, key)
            meta = f.metadata
            if comments:
                out += textwrap.wrap(
                    _doc_line(tp, meta),
                    98,
                    initial_indent="# ",
                    subsequent_indent="# ",
                    break_on_hyphens=False,
                )
            if meta["secret"] and value:
                out.append(f'{key} = ""  # redacted: a key is set')
            else:
                out.append(f"{key} = {_toml_value(value)}")
    return "\n".join(out) + "\n"


def _type_name(tp: Any) -> str:
    return {bool: "bool", int: "int", float: "float", str: "string"}.get(tp, "list of strings")


def _range_text(meta: Mapping[str, Any]) -> str:
    if meta["choices"]:
        return " | ".join(meta["choices"])
    lo, hi = meta["min"], meta["max"]
    if lo is not None and hi is not None:
        return f"{_fmt_num(lo)} .. {_fmt_num(hi)}"
    if lo is not None:
        return f">= {_fmt_num(lo)}"
    if hi is not None:
        return f"<= {_fmt_num(hi)}"
    if meta["pattern"]:
        return f"`{meta['pattern']}`"
    return ""


def _doc_line(tp: Any, meta: Mapping[str, Any]) -> str:
    extra = [_type_name(tp)]
    if meta["unit"]:
        extra.append(meta["unit"])
    rng = _range_text(meta)
    if rng:
        extra.append(rng)
    return f"{meta['description']} ({', '.join(extra)})"


def _section_doc(cls) -> str:
    """The first paragraph of a section's docstring, its lines as written (the whole
    sentence, where a first line alone would cut it)."""
    return "\n".join(line.strip() for line in cls.__doc__.strip().split("\n\n")[0].splitlines())


def config_docs() -> str:
    """Markdown reference of every key, generated from the field metadata (docs/CONFIG.md).

    Returns
    -------
    str
        A title, the precedence rules and one table per section with the key, type, default,
        unit, range and description.
    """
    out = [
        "# Configuration",
        "",
        "Generated from the field metadata in `service/config.py` by `config_docs()`; "
        "regenerate with `python -m service.config > docs/CONFIG.md` (a test checks it).",
        "",
        "One TOML file (`systemd/avoid.toml` is the example, every key at its default), one "
        "table per section. Precedence, later wins: defaults < the file (`--config FILE`) < "
        "environment variables `AVOID_<SECTION>_<KEY>` (upper case, e.g. "
        "`AVOID_MAVLINK_URL`; the `AVOID_` prefix is reserved) < `--set section.key=value` "
        "on the command line. systemd's `WATCHDOG_USEC` sets `service.watchdog_s` in the "
        "environment layer. Environment and `--set` values use TOML syntax for numbers, "
        "true/false (or yes/no/on/off/1/0) for booleans and a TOML list or comma-separated "
        "items for lists. Unknown sections or keys, wrong types and out-of-range values are "
        "refused with one line (exit status 2).",
    ]
    defaults = Config()
    for name, cls in _sections().items():
        out += [
            "",
            f"## [{name}]",
            "",
            _section_doc(cls),
            "",
            "| Key | Type | Default | Unit | Range | Description |",
            "|---|---|---|---|---|---|",
        ]
        for key, (f, tp) in _keys(cls).items():
            meta = f.metadata
            default = _toml_value(getattr(getattr(defaults, name), key))
            cells = [
                f"`{name}.{key}`",
                _type_name(tp),
                f"`{default}`",
                meta["unit"],
                _range_text(meta),
                meta["description"],
            ]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    import sys

    sys.stdout.write(config_docs())
