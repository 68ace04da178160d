"""The service: `avoid run` (the whole pipeline in one process) and `avoid node NAME` (one node
of it as its own process, over Zenoh).

In-process, one loop reads the radar (with a timeout of one frame period, so the watchdog and
the MAVLink link are serviced even when the radar stalls), runs the detector, the sector map
and the bridge, and publishes every message on Zenoh when enabled. Time comes from an injected
clock. The per-frame latency from a frame's arrival to the moment its map is handed to the
MAVLink link (or, for a split pipeline, published) is measured on every frame.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

import avoid
from avoid import wire
from avoid.errors import RadarAvoidError
from avoid.frames import FrameTiming, MavlinkTx, Mount, ObstacleMap, RadarConfig, Status
from avoid.nodes import DetectorNode, Node, SectorNode
from avoid.obstacles import ObstacleParams
from avoid.ratewatch import RateWatch
from avoid.sectors import SectorMapper, SectorParams
from avoid.topics import key
from mavlink.bridge import Bridge, BridgeParams
from mavlink.encode import obstacle_distance_time_usec
from radar_driver.source import make_source as _make
from radar_driver.source import range_gates
from replay.logger import FoxgloveViews, LogNode, McapLogger, McapLogHandler
from service.config import (
    Config,
    ConfigError,
    config_to_toml,
    noise_kind,
    resolve_log_dir,
    resolve_threshold,
    with_threshold,
)
from service.notify import Notifier

log = logging.getLogger("radar_avoid.service")


def _mount(cfg: Config) -> Mount:
    r = cfg.radar
    return Mount(
        math.radians(r.mount_yaw_deg),
        math.radians(r.mount_pitch_deg),
        math.radians(r.mount_roll_deg),
        (r.mount_x_m, r.mount_y_m, r.mount_z_m),
    )


def make_detector(cfg: Config) -> DetectorNode:
    """The detector node, its threshold resolved once here (`resolve_threshold`)."""

    gates = range_gates(cfg.radar.source, cfg.radar.gate_near_bins, cfg.radar.gate_far_bins)
    return DetectorNode(
        cfg.detector.spec,
        resolve_threshold(cfg.detector, cfg.radar.source),
        ObstacleParams(
            beamformer=cfg.obstacles.beamformer, fov_rad=math.radians(cfg.obstacles.fov_deg)
        ),
        near_bins=gates.near_bins,
        far_bins=gates.far_bins,
    )


def _resolved(cfg: Config) -> Config:
    """The config with its detector threshold resolved, logged once at start (and so written to
    the MCAP file's config.toml, which `avoid replay` reads back)."""
    out = with_threshold(cfg)
    d = cfg.detector
    how = (
        "explicit"
        if not math.isnan(d.threshold)
        else (f"calibrated: pfa {d.pfa:g}, {noise_kind(d, cfg.radar.source)} noise")
    )
    log.info("detector %s: threshold %.6g (%s)", d.spec, out.detector.threshold, how)
    return out


def make_sectors(cfg: Config) -> SectorNode:
    s = cfg.sectors
    params = SectorParams(
        min_range_m=s.min_range_m,
        max_range_m=s.max_range_m,
        fov_rad=math.radians(cfg.obstacles.fov_deg),
        confirm_m=s.confirm_m,
        confirm_n=s.confirm_n,
        hold_s=s.hold_s,
        ground_margin_m=s.ground_margin_m,
    )
    return SectorNode(SectorMapper(params), opening_rule=_opening_rule(cfg))


def _opening_rule(cfg: Config):
    """The opening rule of the ``[nlos]`` section (`opening_detections` with its openings,
    radius, horizon and plan), or None when NLOS or its openings are off."""
    n = cfg.nlos
    if not (n.plan and n.openings):
        return None
    from avoid.multipath.plan import load_plan  # (NLOS, off by default)
    from avoid.multipath.tracker import opening_detections  # (NLOS, off by default)

    openings = []
    for text in n.openings:
        try:
            x, y = (float(v) for v in text.split(","))
        except ValueError:
            raise ConfigError(f'nlos.openings: {text!r} is not "x,y" in metres') from None
        openings.append((x, y))
    return partial(
        opening_detections,
        openings_m=tuple(openings),
        radius_m=n.opening_radius_m,
        plan=load_plan(n.plan),
        horizon_s=n.opening_horizon_s,
    )


def bridge_params(cfg: Config):
    """The `BridgeParams` of the effective config."""

    m = cfg.mavlink
    return BridgeParams(
        rate_hz=m.rate_hz,
        stale_after_s=m.stale_after_s,
        min_cm=int(round(cfg.sectors.min_range_m * 100)),
        max_cm=int(round(cfg.sectors.max_range_m * 100)),
        system_id=m.system_id or None,
        component_id=m.component_id,
        signing_key_hex=m.signing_key or None,
        require_signing=m.require_signing,
        state_hz=m.state_hz,
    )


def make_bridge(cfg: Config):

    m = cfg.mavlink
    url = m.url
    if url.startswith("/dev/") and "," not in url:
        url = f"{url},{m.baud}"
    return Bridge(url, bridge_params(cfg))


def make_source(cfg: Config, clock=None, sleep=None):

    return _make(cfg.radar.source, clock=clock, sleep=sleep)


def with_mount(config: RadarConfig, cfg: Config) -> RadarConfig:
    return replace(config, radar_id=cfg.radar.radar_id, mount=_mount(cfg))


class LatencyWindow:
    """The latest ``size`` per-frame latencies [ns] in a preallocated ring: a service that
    runs for days keeps a constant memory (a list would grow by ~36 bytes per frame)."""

    def __init__(self, size: int = 100_000):
        self._ring = np.zeros(int(size), dtype=np.int64)
        self._n = 0  # latencies ever appended

    def append(self, latency_ns: int) -> None:
        self._ring[self._n % self._ring.size] = latency_ns
        self._n += 1

    def clear(self) -> None:
        self._n = 0

    def __len__(self) -> int:
        return min(self._n, self._ring.size)

    def __array__(self, dtype=None, copy=None):
        """Oldest first."""
        if self._n <= self._ring.size:
            out = self._ring[: self._n].copy()
        else:
            i = self._n % self._ring.size
            out = np.concatenate([self._ring[i:], self._ring[:i]])
        return out if dtype is None else out.astype(dtype)


@dataclass
class RunStats:
    """What the service has done; the status line (`line`) and the end summary (`summary`)
    print it. `Pipeline.step` counts the frames, detections and maps; `run` notes the stale
    periods of the bridge (`note_stale`) and, at the end, what the link sent, the autopilot
    it saw and the log files (`finish`)."""

    frames: int = 0
    detections: int = 0
    maps: int = 0
    latency_ns: LatencyWindow = field(default_factory=LatencyWindow)
    nearest_m: float = math.inf
    started_ns: int = 0
    ended_ns: int | None = None  # set by `finish`
    nominal_hz: float = math.nan  # the source's nominal frame rate
    rate_hz: float = math.nan  # the OBSTACLE_DISTANCE rate asked (mavlink.rate_hz)
    sent_by_type: dict[str, int] = field(default_factory=dict)  # MAVLink messages sent
    link: str = ""  # the MAVLink connection string
    autopilot: tuple[int, int, str] | None = None  # (sysid, compid, MAV_TYPE) seen, if any
    stale_periods: int = 0  # periods the bridge held the radar data stale
    stale_ns: int = 0  # their total length (an open one counted up to `finish`)
    stale_since_ns: int | None = None
    log_paths: list[str] = field(default_factory=list)
    log_on: bool = False

    def note_stale(self, stale: bool, now_ns: int) -> None:
        """The bridge's stale flag at ``now_ns``: a period opens when it turns true and is
        added to ``stale_ns`` when it turns false again."""
        if stale and self.stale_since_ns is None:
            self.stale_periods += 1
            self.stale_since_ns = now_ns
        elif not stale and self.stale_since_ns is not None:
            self.stale_ns += now_ns - self.stale_since_ns
            self.stale_since_ns = None

    def finish(self, now_ns: int) -> None:
        """The end of the run: an open stale period is closed at ``now_ns``."""
        self.note_stale(False, now_ns)
        self.ended_ns = now_ns

    def summary(self) -> list[str]:
        """The end summary of `avoid run`, after `finish`: what was sent, the frames, the
        autopilot, the stale periods and the log files, one line each."""
        end = self.started_ns if self.ended_ns is None else self.ended_ns
        dt = max((end - self.started_ns) / 1e9, 1e-9)
        fresh_s = max(dt - self.stale_ns / 1e9, 0.0)
        n_od = self.sent_by_type.get("OBSTACLE_DISTANCE", 0)
        od_rate = f"{n_od / fresh_s:.1f} Hz" if fresh_s > 0 else "-"
        others = ", ".join(
            f"{name} {n}"
            for name, n in sorted(self.sent_by_type.items())
            if name != "OBSTACLE_DISTANCE"
        )
        near = "none" if not math.isfinite(self.nearest_m) else f"{self.nearest_m:.2f} m"
        lines = [
            f"done: after {dt:.1f} s, frames {self.frames} ({self.frames / dt:.1f}/s delivered; "
            f"the source's nominal rate {self.nominal_hz:.1f}/s), detections "
            f"{self.detections}, nearest {near}, latency p50 {self.latency_ms(50):.2f} ms "
            f"p99 {self.latency_ms(99):.2f} ms",
            f"sent to {self.link or 'no link'}: OBSTACLE_DISTANCE {n_od} ({od_rate} over the "
            f"{fresh_s:.1f} s the radar was fresh; asked {self.rate_hz:g} Hz)"
            + (f"; {others}" if others else ""),
        ]
        if self.autopilot is None:
            lines.append("autopilot: no autopilot heartbeat seen")
        else:
            sysid, compid, kind = self.autopilot
            lines.append(f"autopilot: sysid {sysid}, compid {compid}, {kind}")
        lines.append(
            "radar stale: never"
            if not self.stale_periods
            else f"radar stale: {self.stale_periods} period"
            f"{'s' if self.stale_periods > 1 else ''}, {self.stale_ns / 1e9:.1f} s in all"
        )
        if not self.log_on:
            lines.append("log: off")
        else:
            lines.append("log: " + (", ".join(self.log_paths) or "none written"))
        return lines

    def latency_ms(self, q: float) -> float:
        """Percentile ``q`` of the latest 10,000 frames' latencies [ms] (nan before any)."""
        if not len(self.latency_ns):
            return float("nan")
        return float(np.percentile(np.asarray(self.latency_ns)[-10_000:] / 1e6, q))

    def line(self, now_ns: int) -> str:
        dt = max((now_ns - self.started_ns) / 1e9, 1e-9)
        near = "none" if not math.isfinite(self.nearest_m) else f"{self.nearest_m:.2f} m"
        return (
            f"frames {self.frames} ({self.frames / dt:.1f}/s), detections "
            f"{self.detections}, nearest {near}, latency p50 {self.latency_ms(50):.2f} ms "
            f"p99 {self.latency_ms(99):.2f} ms"
        )


class RadarNode(Node):
    """The radar as a node: nothing in (each `update` reads the source, up to one frame period),
    its frames out, with the configured mount in their config (`with_mount`) and its radar id.
    """

    def __init__(self, source, cfg: Config):
        self.source, self.cfg = source, cfg
        self._config_in = self._config = None

    @property
    def exhausted(self) -> bool:
        return self.source.exhausted

    def read(self, timeout_s: float):
        """The next frame, mounted, or None after ``timeout_s``."""
        frame = self.source.read_frame(timeout_s)
        if frame is None:
            return None
        if frame.config is not self._config_in:  # sources reuse one config object
            self._config_in = frame.config
            self._config = with_mount(frame.config, self.cfg)
        return replace(frame, radar_id=self._config.radar_id, config=self._config)

    def update(self, message, now_ns: int):
        return self.read(self.source.frame_period_s or 0.1)

    def close(self) -> None:
        self.source.close()


class Pipeline:
    """radar -> the node table's stages -> bridge (-> logger) in one process, stepped by `step`.

    The stages are the rows of `NODES` that are not I/O, each made from the config (a row the
    config turns off, NLOS without a plan, is left out) and run in the table's order:
    a stage takes the message its row names as input when an earlier stage (or the radar) gave
    one in this step, and each message is told first to the side inputs that name its topic,
    as the bus does between processes. ``bridge``, ``bus`` and ``logger`` are optional (None:
    no MAVLink, no Zenoh, no log), so tests and replays can run the pure chain; ``clock``
    gives nanoseconds (default `time.time_ns`). ``live`` (a `replay.live.LiveView`) is served
    the same bytes as the log, for its subscribers only.
    """

    def __init__(
        self, cfg: Config, *, source, bridge=None, bus=None, logger=None, live=None, clock=None
    ):
        self.cfg = cfg
        self.logger = logger
        self.live = live  # a replay.live.LiveView (avoid run --foxglove), or None
        self.clock = clock or time.time_ns
        self.radar = RadarNode(source, cfg)
        self.stages: list[tuple[str, Stage, Node]] = [
            (name, row, node)
            for name, row in NODES.items()
            if not row.io and row.on(cfg)
            for node in (row.make(cfg),)
        ]
        self.nodes = {name: node for name, _, node in self.stages}
        self._sides: dict[str, list[Callable]] = {}
        for _, row, node in self.stages:
            for topic, method in row.side:
                self._sides.setdefault(topic, []).append(getattr(node, method))
        self.bridge = bridge
        self.bus = bus
        self.stats = RunStats(started_ns=self.clock())
        self.last_map: ObstacleMap | None = None
        self._bad_frames = 0
        self._status_seq = 0
        self._tx_seq = 0
        self.side_errors: dict[str, int] = {}  # exceptions of each side job, never raised
        self.views = None
        if logger is not None and cfg.log.foxglove:
            self.views = FoxgloveViews(logger)

    @property
    def detector(self) -> DetectorNode:
        return self.nodes["detector"]

    @property
    def source(self):
        return self.radar.source

    @source.setter
    def source(self, source) -> None:
        """Read another source from the next step on (the stages keep their state)."""
        self.radar = RadarNode(source, self.cfg)

    def _tell(self, topic: str, message) -> None:
        for side_input in self._sides.get(topic, ()):
            side_input(message)

    def _chain(self, frame) -> list[tuple[str, object]] | None:
        """The stages' messages of one frame, (topic, message) in table order; None when a
        stage refused it (a bad frame, a clock jump of a restarted source): the frame is
        dropped and every stage starts afresh, and the service keeps running."""
        given = {"frame": frame}
        out = []
        self._tell("frame", frame)
        try:
            for name, row, node in self.stages:
                message = given.get(row.takes)
                if message is None:
                    continue
                if row.side_job:
                    result = self._side(name, node.update, message, self.clock())
                else:
                    result = node.update(message, self.clock())
                if result is None:
                    continue
                given[row.gives] = result
                out.append((row.gives, result))
                self._tell(row.gives, result)
        except RadarAvoidError as exc:
            self._bad_frames += 1
            if self._bad_frames <= 3 or self._bad_frames % 100 == 0:
                log.warning("frame %d dropped (%d so far): %s", frame.seq, self._bad_frames, exc)
            for _, _, node in self.stages:
                node.reset()
            return None
        return out

    def step(self, timeout_s: float) -> ObstacleMap | None:
        """Read one frame (or time out), process it, service the link; the map made, if any.

        The MAVLink link is served before anything is published on Zenoh: the safety path
        first. The latency of a frame is from its arrival to the end of the bridge step that
        took its map.
        """
        frame = self.radar.read(timeout_s)
        arrival = self.clock()
        replayed_states = self.source.take_vehicle_states()  # a log being replayed
        for state in replayed_states:
            self._tell("vehicle", state)
        messages = self._chain(frame) if frame is not None else None
        if messages is None:
            frame = None
        produced = dict(messages or ())
        obstacle_map = produced.get("obstacles")
        state = self.bridge.step(self.clock(), obstacle_map) if self.bridge is not None else None
        if state is not None:
            self._tell("vehicle", state)
            self.source.on_vehicle(state)  # a simulator that rides on the vehicle
        sent = self.bridge.take_sent() if self.bridge is not None else []
        if frame is not None:
            latency_ns = self.clock() - arrival
            self.stats.latency_ns.append(latency_ns)
            self.stats.frames += 1
            detections = produced.get("detections")
            self.stats.detections += len(detections.detections) if detections else 0
            if obstacle_map is not None:
                self.stats.maps += 1
                finite = obstacle_map.distances_m[np.isfinite(obstacle_map.distances_m)]
                self.stats.nearest_m = float(finite.min()) if finite.size else math.inf
                self.last_map = obstacle_map
        for replayed in replayed_states:
            self._emit("vehicle", replayed)
        if frame is not None:
            self._emit("frame", frame, frame.radar_id)
            for topic, message in messages:
                self._emit(topic, message, getattr(message, "radar_id", "radar0"))
            labels = self._side("labels", self.source.labels, frame)  # truth, logged labels
            if labels is not None:
                self._emit("labels", replace(labels, radar_id=frame.radar_id), frame.radar_id)
            self._emit(
                "timing",
                FrameTiming(
                    frame.radar_id, frame.seq, frame.t_sample_ns, self.clock(), arrival, latency_ns
                ),
                frame.radar_id,
            )
        for name, packet in sent:
            self._tx_seq += 1
            # an OBSTACLE_DISTANCE is stamped with its map's sample time (its time_usec)
            t_sample = (
                obstacle_distance_time_usec(packet) * 1000
                if name == "OBSTACLE_DISTANCE"
                else self.clock()
            )
            self._emit("mavlink_tx", MavlinkTx(self._tx_seq, t_sample, self.clock(), name, packet))
        if state is not None:
            self._emit("vehicle", state)
        return obstacle_map

    def _side(self, job: str, fn, *args):
        """``fn(*args)`` of a side job (log, zenoh, foxglove views, nlos, labels), or None when
        it raised: the exception is counted in ``side_errors`` and said (an ERROR line, a
        Status, a STATUSTEXT) the first time and every 1000th, never raised, so the safety
        path (radar -> OBSTACLE_DISTANCE) goes on."""
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 (whatever breaks a side job, avoidance goes on)
            n = self.side_errors[job] = self.side_errors.get(job, 0) + 1
            if n == 1 or n % 1000 == 0:
                text = f"{job} failed ({n} so far): {type(exc).__name__}: {exc}"
                log.error("%s; obstacle avoidance goes on", text)
                if self.bridge is not None:
                    self.bridge.statustext(f"{job} failed", self.clock())
                self.emit_status("runner", "error", text)
            return None

    def _publish(
        self,
        k: str,
        message_type: str,
        payload: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int,
        log_payload: bytes | None = None,
        live: bool = False,
    ) -> None:
        """One message on Zenoh, in the log (``log_payload`` when the log keeps less) and, with
        ``live``, to the live view's subscribers (the bytes Zenoh carries)."""
        if self.bus is not None:
            self._side("zenoh", self.bus.put, k, message_type, payload)
        if live:
            self._side(
                "live view",
                lambda: self.live.write(
                    k,
                    message_type,
                    payload,
                    log_time_ns=log_time_ns,
                    publish_time_ns=publish_time_ns,
                    sequence=sequence,
                ),
            )
        if self.logger is not None:
            self._side(
                "log",
                lambda: self.logger.write(
                    k,
                    message_type,
                    payload if log_payload is None else log_payload,
                    log_time_ns=log_time_ns,
                    publish_time_ns=publish_time_ns,
                    sequence=sequence & 0xFFFFFFFF,
                ),
            )

    def emit_status(self, node: str, level: str, text: str) -> None:
        """A Status message (the status line: rates, nearest obstacle, latency) on Zenoh and
        in the log."""
        if self.bus is None and self.logger is None:
            return
        now = self.clock()
        self._status_seq += 1
        self._emit("status", Status(self._status_seq, now, now, node, level, text))

    def _emit(self, name: str, message, radar_id: str = "radar0") -> None:
        """Encode once; put on Zenoh, write to the log and serve to the live view, the very same
        bytes. The live view takes them for a channel a client subscribed to, and only then
        (with no bus and no log) is a message encoded for it; its views likewise."""
        if self.bus is None and self.logger is None and self.live is None:
            return
        k = key(name, radar_id)
        live = self.live is not None and bool(
            self._side("live view", self.live.wants, k, type(message).__name__)
        )
        if self.bus is not None or self.logger is not None or live:
            message_type, payload = wire.encode(message)
            log_payload = None
            if (
                self.logger is not None
                and name == "frame"
                and message.bins is not None
                and not self.cfg.log.bins
            ):
                log_payload = wire.encode(replace(message, bins=None))[1]  # log.bins = false
            t_ns = self.clock()
            self._publish(
                k,
                message_type,
                payload,
                log_time_ns=t_ns,
                publish_time_ns=int(message.t_publish_ns),
                sequence=int(message.seq),
                log_payload=log_payload,
                live=live,
            )
        else:
            t_ns = self.clock()
        if self.views is not None:
            self._side("foxglove views", self.views.on_message, message, t_ns)
        if self.live is not None:
            self._side("live view", self.live.on_message, message, t_ns)


class _Stop:
    """SIGTERM, SIGINT and SIGHUP set a flag; the loop notices within one step and stops
    cleanly (the log closed and complete). SIGHUP does not reload the config: a shell's
    hang-up or a `kill -HUP` is a clean stop, and systemd restarts the unit to apply a new
    config."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)

    def __init__(self):
        self.requested = False
        self._previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}

    def _handle(self, signum, frame):
        self.requested = True

    def restore(self) -> None:
        """Put back the handlers that were there before (a run inside a larger program)."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def make_nlos(cfg: Config):
    """The NLOS node of the ``[nlos]`` section (on with a plan: `nlos_on`)."""
    n = cfg.nlos
    from avoid.multipath.plan import load_plan  # (NLOS, off by default)
    from avoid.multipath.tracker import NlosNode  # (NLOS, off by default)

    return NlosNode(
        load_plan(n.plan),
        method=n.method,
        pfa=n.pfa,
        block=n.block_frames,
        confirm_m=n.confirm_m,
        confirm_n=n.confirm_n,
        gate_m=n.gate_m,
        meas_sigma_m=n.meas_sigma_m,
        accel_sigma_mps2=n.accel_sigma_mps2,
        init_speed_sigma_mps=n.init_speed_sigma_mps,
        gate_sigma=n.gate_sigma,
        max_misses=n.max_misses,
    )


def nlos_on(cfg: Config) -> bool:
    return bool(cfg.nlos.plan)


def make_logger(cfg: Config, file_name: str | None = None, clock=None):
    """The MCAP logger of the effective config, or None when logging is off; ``file_name``
    names its first file, ``clock`` replaces the wall clock (see `McapLogger`)."""
    if not cfg.log.enabled:
        return None

    toml = config_to_toml(cfg).encode()
    lg = cfg.log
    return McapLogger(
        resolve_log_dir(lg, os.environ),
        metadata={
            "software_version": avoid.__version__,
            "radar_source": cfg.radar.source,
            "radar_id": cfg.radar.radar_id,
            "detector": cfg.detector.spec,
        },
        attachments=[("config.toml", "application/toml", toml)],
        chunk_size=lg.chunk_kib * 1024,
        compression=lg.compression,
        flush_interval_s=lg.flush_interval_s,
        rotate_bytes=lg.rotate_mb * 1_000_000,
        rotate_s=lg.rotate_min * 60.0,
        max_total_bytes=lg.quota_mb * 1_000_000 or None,
        file_name=file_name,
        **({} if clock is None else {"clock": clock}),
    )


def _bus_from(cfg: Config):
    if not cfg.zenoh.enabled:
        return None
    from service.bus import Bus  # (zenoh, imported only when the bus is on)

    return Bus(cfg.zenoh.listen, cfg.zenoh.connect, cfg.zenoh.mode)


def _live_from(cfg: Config):
    """The live view of the ``[foxglove]`` section (`replay.live.LiveView`), or None when off."""
    if not cfg.foxglove.enabled:
        return None
    from replay.live import LiveView  # (foxglove-sdk, imported only when the live view is on)

    live = LiveView(cfg.foxglove.host, cfg.foxglove.port)
    log.info("live view on %s (Foxglove: Open connection, Foxglove WebSocket)", live.url)
    return live


def _side_job(name: str, start, disabled: list[str]):
    """``start()``, or None with an ERROR line when it fails: logging and Zenoh are side jobs,
    and the safety path (radar -> OBSTACLE_DISTANCE) never waits on them."""
    try:
        return start()
    except Exception as exc:  # noqa: BLE001 (whatever stops a side job, avoidance goes on)
        text = f"{name} disabled: {exc}"
        log.error("%s; obstacle avoidance goes on without it", text)
        disabled.append(text)
        return None


def run(
    cfg: Config,
    duration_s: float | None = None,
    status_every_s: float = 1.0,
    out=sys.stderr,
    clock=None,
    sleep=None,
) -> RunStats:
    """`avoid run`: the whole pipeline until SIGTERM/SIGINT/SIGHUP or ``duration_s``.

    ``clock`` (ns) and ``sleep`` (s) replace the system's for every stamp, deadline and
    pacing wait, so a simulated flight runs in simulated time (`sleep` advances ``clock``).
    """

    stamp = clock or time.time_ns
    monotonic_ns = clock or time.monotonic_ns
    notifier = Notifier.from_env(watchdog_s=cfg.service.watchdog_s or None)
    stop = _Stop()
    bridge = bus = logger = source = stats = live = None
    handler = live_handler = None
    try:
        source = make_source(cfg, clock, sleep).open()
        cfg = _resolved(cfg)  # after the source: a bad source is still the one line on stderr
        disabled = []  # side jobs that could not start: avoidance goes on without them
        logger = _side_job("log", lambda: make_logger(cfg, clock=clock), disabled)
        if logger is not None and cfg.log.foxglove:
            handler = McapLogHandler(logger)
            logging.getLogger("radar_avoid").addHandler(handler)
        bridge = make_bridge(cfg)
        bus = _side_job("zenoh", lambda: _bus_from(cfg), disabled)
        live = _side_job("live view", lambda: _live_from(cfg), disabled)
        if live is not None:
            live_handler = McapLogHandler(live)
            logging.getLogger("radar_avoid").addHandler(live_handler)
        pipe = Pipeline(
            cfg, source=source, bridge=bridge, bus=bus, logger=logger, live=live, clock=stamp
        )
        for text in disabled:
            pipe.emit_status("runner", "warning", text)
        period = source.frame_period_s or 0.1
        stats = pipe.stats
        stats.nominal_hz = 1.0 / period
        stats.rate_hz = cfg.mavlink.rate_hz
        stats.link = bridge.status.url
        stats.log_on = logger is not None
        frames_watch = RateWatch("radar frames", 1.0 / period)
        send_watch = RateWatch("OBSTACLE_DISTANCE", cfg.mavlink.rate_hz)
        t_end = None if duration_s is None else monotonic_ns() + int(duration_s * 1e9)
        ready = False
        status_every_ns = int(status_every_s * 1e9)
        next_status = monotonic_ns() + status_every_ns
        tty = out.isatty()
        while not stop.requested and not source.exhausted:
            if t_end is not None and monotonic_ns() >= t_end:
                break
            # the link is serviced four times per send period, so the latest map goes out at
            # mavlink.rate_hz whatever the radar's frame rate (a 10 Hz radar, 15 Hz maps) and
            # no gap between two OBSTACLE_DISTANCE exceeds 1.25 periods
            pipe.step(min(period, 0.25 / cfg.mavlink.rate_hz))
            notifier.watchdog()
            now_ns = pipe.clock()
            stats.note_stale(bridge.logic.stale, now_ns)
            if not (bridge.logic.fresh(now_ns) and bridge.status.connected):
                send_watch.reset()  # not meant to send now (stale radar, link down)
            for watch, count in (
                (frames_watch, pipe.stats.frames),
                (send_watch, bridge.status.sent_by_type.get("OBSTACLE_DISTANCE", 0)),
            ):
                said = watch.update(count, now_ns)
                if said is not None:
                    (log.warning if watch.low else log.info)("%s", said)
                    pipe.emit_status("runner", "warning" if watch.low else "info", said)
                    bridge.statustext(said, now_ns, warning=watch.low)
            if not ready and source.status.state.value == "ok" and bridge.status.connected:
                notifier.ready()
                ready = True
            if monotonic_ns() >= next_status:
                next_status += status_every_ns
                line = (
                    pipe.stats.line(stamp())
                    + "".join(f"; {w.name} LOW" for w in (frames_watch, send_watch) if w.low)
                    + "".join(f"; {job} errors {n}" for job, n in pipe.side_errors.items())
                )
                notifier.status(line)
                pipe.emit_status("runner", "info", line)
                print(
                    ("\r" + line + "   ") if tty else line,
                    end="" if tty else "\n",
                    file=out,
                    flush=True,
                )
        notifier.stopping()
        pipe.emit_status("runner", "info", "stopped: " + pipe.stats.line(stamp()))
        if tty:
            print(file=out)
        stats.finish(stamp())
        stats.sent_by_type = dict(bridge.status.sent_by_type)
        stats.autopilot = _autopilot_seen(bridge.status)
        return stats
    finally:
        if source is not None:
            source.close()
        if bridge is not None:
            bridge.close()
        if bus is not None:
            bus.close()
        if live_handler is not None:
            logging.getLogger("radar_avoid").removeHandler(live_handler)
        if live is not None:
            live.close()
        if handler is not None:
            logging.getLogger("radar_avoid").removeHandler(handler)
        if logger is not None:
            logger.close(drop_empty=True)  # a start that failed leaves no empty file
            if stats is not None:
                stats.log_paths = [str(p) for p in logger.paths]
        stop.restore()


def _autopilot_seen(status) -> tuple[int, int, str] | None:
    """(sysid, compid, its MAV_TYPE's name) of the autopilot a link saw, or None."""
    if status.autopilot_sysid is None:
        return None
    from pymavlink.dialects.v20 import common  # (pymavlink: loaded by the link already)

    entry = common.enums["MAV_TYPE"].get(status.autopilot_type)
    kind = entry.name if entry is not None else f"MAV_TYPE {status.autopilot_type}"
    return status.autopilot_sysid, status.autopilot_compid, kind


@dataclass(frozen=True)
class Stage:
    """One row of the node table: a `avoid.nodes.Node` made from the config (``on``: whether
    the config turns it on), the topic its ``update`` takes (None: a producer, called again and again; ``"*"``:
    every topic, raw), the topic its result goes to, and the side inputs (topic, method) it is
    told of before each message (`avoid.topics`).

    ``io`` rows (the radar, the bridge, the logger) are the ends of the chain: `Pipeline` is
    handed them, and chains the others. A ``side_job`` stage's exceptions are counted, never
    raised, so the safety path goes on. ``idle_s``: ``update(None, now_ns)`` after that long
    without a message (a link to serve). ``drain_s``: on stop, what still arrives is taken for
    up to that long (the logger writes what was sent before the stop). ``bus_mode``: the
    Zenoh mode of its process's session whatever zenoh.mode says (the router's ``router``).
    ``threshold``: the node needs the detector's threshold resolved at start (and said in
    one INFO line): the detector, and the logger, whose config.toml carries it.
    """

    make: Callable[[Config], Node]
    takes: str | None
    gives: str | None
    side: tuple[tuple[str, str], ...] = ()
    io: bool = False
    side_job: bool = False
    idle_s: float | None = None
    drain_s: float = 0.0
    on: Callable[[Config], bool] = lambda cfg: True
    bus_mode: str | None = None
    threshold: bool = False


def make_radar(cfg: Config) -> RadarNode:
    return RadarNode(make_source(cfg).open(), cfg)


def make_log_node(cfg: Config) -> LogNode:
    logger = make_logger(cfg)
    if logger is None:
        raise ConfigError("avoid node logger: log.enabled is false")
    return LogNode(logger, FoxgloveViews(logger) if cfg.log.foxglove else None)


class RouterNode(Node):
    """The bus of a split pipeline: its process's Zenoh session is a router on zenoh.listen
    (``bus_mode``), which routes between the nodes connected to it; the node itself does
    nothing (each `update` waits a tenth of a second, so a stop is seen soon)."""

    def update(self, message, now_ns: int):
        time.sleep(0.1)


def make_router(cfg: Config) -> RouterNode:
    listen = cfg.zenoh.listen
    if not listen:
        raise ConfigError("avoid node router: zenoh.listen is empty: a router needs an endpoint")
    log.info("zenoh router on %s: the nodes connect to it as clients", ", ".join(listen))
    return RouterNode()


#: The node table, in pipeline order: every node of the pipeline, its topics and its factory.
#: `Pipeline` chains the stages between the radar and the bridge in one process; ``avoid node
#: NAME`` runs any row as its own process over Zenoh (`_run_stage`). Adding a row adds a node
#: to both.
NODES: dict[str, Stage] = {
    "radar": Stage(make_radar, None, "frame", io=True),
    "detector": Stage(make_detector, "frame", "detections", threshold=True),
    "nlos": Stage(make_nlos, "frame", "nlos", side_job=True, on=nlos_on),
    "sectors": Stage(
        make_sectors,
        "detections",
        "obstacles",
        (("frame", "on_frame"), ("vehicle", "on_vehicle"), ("nlos", "on_nlos")),
    ),
    "bridge": Stage(make_bridge, "obstacles", "vehicle", io=True, idle_s=0.01),
    "logger": Stage(make_log_node, "*", None, io=True, drain_s=1.0, threshold=True),
    "router": Stage(make_router, None, None, io=True, bus_mode="router"),
}


def _describe(message) -> str:
    seq = getattr(message, "seq", None)
    return type(message).__name__ + ("" if seq is None else f" {seq}")


def _run_stage(name: str, cfg: Config, bus, alive: Callable[[], bool], clock) -> None:
    """A row of the node table as its own process: each message of its input topic through
    ``update`` to its output topic, the side inputs first; a message it cannot take yet
    (``ready``) waits up to 0.5 s for them; one it refuses (`RadarAvoidError`) is dropped with
    a warning and the node reset. Ends when ``alive()`` turns false (after ``drain_s``) or
    the node is exhausted; the node is closed."""
    row = NODES[name]
    node = row.make(cfg)
    try:
        _serve(name, row, node, bus, alive, clock)
    finally:
        node.close()


def _serve(name: str, row: Stage, node: Node, bus, alive, clock) -> None:
    if row.takes is None:
        receive = lambda: None  # noqa: E731 (a producer: its update reads its own input)
    elif row.takes == "*":
        receive = bus.subscribe_all().poll_raw
    else:
        sub = bus.subscribe(row.takes, size=256)
        receive = partial(sub.get, row.idle_s or 0.05)
    sides = [(bus.subscribe(topic, size=256), getattr(node, method)) for topic, method in row.side]

    def take_sides() -> None:
        for side_sub, tell in sides:
            while (m := side_sub.poll()) is not None:
                tell(m)

    stopped = None  # when alive() turned false
    while not node.exhausted:
        if stopped is None and not alive():
            stopped = time.monotonic()
        if stopped is not None and time.monotonic() - stopped >= row.drain_s:
            break
        take_sides()
        message = receive()
        if message is None and row.takes is not None:
            if stopped is not None and time.monotonic() - stopped >= 0.2:
                break  # stopped a while ago and nothing more came: all taken
            if row.takes == "*":
                time.sleep(0.001)  # (a raw poll does not wait)
            if row.idle_s is None:
                continue
        deadline = time.monotonic() + 0.5
        while message is not None and not node.ready(message) and time.monotonic() < deadline:
            take_sides()
            time.sleep(0.002)
        try:
            out = node.update(message, clock())
        except RadarAvoidError as exc:
            log.warning("%s: %s dropped: %s", name, _describe(message), exc)
            node.reset()
            continue
        if out is not None and row.gives is not None:
            bus.publish(row.gives, out, getattr(out, "radar_id", "radar0"))


def run_node(name: str, cfg: Config, duration_s: float | None = None) -> int:
    """`avoid node NAME`: one row of the node table as its own process, over Zenoh."""
    from service.bus import Bus, BusError  # (zenoh, imported only when the bus is on)

    if name not in NODES:
        raise ConfigError(f"unknown node {name!r}; known: {', '.join(NODES)}")
    if not NODES[name].on(cfg):
        raise ConfigError(
            f"avoid node {name}: off in this config (its [{name}] section turns it on, "
            "docs/CONFIG.md)"
        )
    if NODES[name].threshold:
        cfg = _resolved(cfg)
    stop = _Stop()
    t_end = None if duration_s is None else time.monotonic() + duration_s

    def alive() -> bool:
        return not stop.requested and (t_end is None or time.monotonic() < t_end)

    z = cfg.zenoh
    try:
        try:
            bus = Bus(z.listen, z.connect, NODES[name].bus_mode or z.mode)
        except BusError as exc:
            if not z.listen or name == "router":
                raise
            raise BusError(
                f"{exc}; one process listens on an endpoint: a split pipeline runs `avoid node "
                "router` there and the nodes connect to it as clients (README, Split pipeline)"
            ) from None
        with bus:
            _run_stage(name, cfg, bus, alive, time.time_ns)
        return 0
    finally:
        stop.restore()
