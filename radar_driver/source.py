"""One interface for every source of `RadarFrame`: simulator, TI UART, TI capture file, DCA1000.

A source is chosen by a spec string ``KIND[:ARGS]`` (DESIGN.md, CLI):

==================================  =========================================================
``sim:SCENE[,seed=S,n_tx=N,...]``   the FMCW simulator, paced at its frame period
``ti-uart:CLI_PORT,DATA_PORT[,...]`` a TI mmWave out-of-box demo over its two UARTs
``ti-capture:FILE[,...]``           a raw byte capture of a TI data port, through the parser
``dca1000[:key=value,...]``         a TI DCA1000EVM streaming raw ADC over UDP
``dca1000-file:PATH[,cfg=...]``     raw ADC a DCA1000EVM recorded (mmWave Studio's files)
``mcap:LOG[,speed=X,radar=ID]``     a flight log replayed (`replay.source`)
==================================  =========================================================

Life cycle: ``open()``, then ``read_frame(timeout_s)`` as often as wanted (it returns a frame,
or None when none came within the timeout, and never raises on device trouble: the status says
what is wrong and the source reconnects by itself), ``close()``. ``status`` has the state (not
connected / no data / ok) and the counters. Sources are context managers and iterate over their
frames (a finite source, such as a capture file, ends).
"""

from __future__ import annotations

import importlib
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from enum import Enum

from avoid.errors import InputError, RadarAvoidError
from avoid.frames import Labels, RadarConfig, RadarFrame


class SourceError(RadarAvoidError):
    """A source spec that cannot be parsed or a source that cannot be opened at all."""


class SourceState(str, Enum):  # noqa: UP042 (str() and f-strings keep their form)
    NOT_CONNECTED = "not connected"
    NO_DATA = "no data"
    OK = "ok"


@dataclass
class SourceStatus:
    """State and counters of a source; ``as_dict`` is what ``avoid probe --json`` writes."""

    state: SourceState = SourceState.NOT_CONNECTED
    frames: int = 0  # frames delivered
    dropped_frames: int = 0  # frames the radar made that never arrived (frame-number gaps)
    shed_frames: int = 0  # frames that arrived but were shed (a reader too slow for the radar)
    bad_frames: int = 0  # frames that arrived but could not be used (do not match the config)
    partial_packets: int = 0  # a recording's cut first/last packet (not a loss of the radar)
    resyncs: int = 0  # times the parser lost and found the stream again
    bytes_discarded: int = 0  # bytes thrown away while resynchronising
    reconnects: int = 0  # successful reconnections after a loss
    last_error: str = ""  # the latest device error, for the user

    def as_dict(self) -> dict:
        d = asdict(self)
        d["state"] = self.state.value
        return d


Clock = Callable[[], int]  # nanoseconds
Sleep = Callable[[float], None]  # seconds; with an injected clock, a sleep that advances it


@dataclass
class SourceSpec:
    """A parsed spec: kind, positional arguments and ``key=value`` options (all strings)."""

    kind: str
    args: list[str] = field(default_factory=list)
    options: dict[str, str] = field(default_factory=dict)
    text: str = ""


def parse_source_spec(spec: str) -> SourceSpec:
    """Split ``KIND[:a,b,key=value,...]``; raise `SourceError` for an empty or unknown kind or
    an empty item."""
    if not isinstance(spec, str) or not spec.strip():
        raise SourceError(
            f"a source spec must be a non-empty string like 'sim:aisle', got {spec!r}"
        )
    text = spec.strip()
    kind, _, rest = text.partition(":")
    if kind not in SOURCE_KINDS:
        raise SourceError(f"unknown source {kind!r}; known: {', '.join(SOURCE_KINDS)}")
    args, options = [], {}
    items = [s.strip() for s in rest.split(",")] if rest.strip() else []
    if "" in items:
        raise SourceError(f"source spec {text!r} has an empty item (two commas, or one at an end)")
    for item in items:
        key, eq, value = item.partition("=")
        if eq:
            options[key.strip()] = value.strip()
        else:
            args.append(item)
    return SourceSpec(kind, args, options, text)


def take_options(spec: SourceSpec, known: dict[str, type], defaults: dict | None = None) -> dict:
    """The options of ``spec`` converted to the types of ``known``; `SourceError` otherwise.

    Numbers are finite (no ``nan``, ``inf``), and an ``int`` option is a count, a seed or a
    port: >= 0 (``frames=-5`` is refused; 0 keeps its meaning, e.g. endless). A source checks
    its own ranges beyond that."""
    out = dict(defaults or {})
    for key, text in spec.options.items():
        if key not in known:
            raise SourceError(f"{spec.kind}: unknown option {key!r}; known: {', '.join(known)}")
        kind = known[key]
        try:
            if kind is bool:
                if text.lower() not in ("0", "1", "true", "false", "yes", "no"):
                    raise ValueError(text)
                out[key] = text.lower() in ("1", "true", "yes")
            else:
                out[key] = kind(text)
                if kind is float and not math.isfinite(out[key]):
                    raise SourceError(f"{spec.kind}: option {key}={text!r} must be finite")
                if kind is int and out[key] < 0:
                    raise SourceError(f"{spec.kind}: option {key}={text!r} must be >= 0")
        except ValueError:
            raise SourceError(
                f"{spec.kind}: option {key}={text!r} is not a {kind.__name__}"
            ) from None
    return out


class RadarSource(ABC):
    """Base of every source. Subclasses implement `_open`, `_read` and `_close`."""

    kind: str = ""

    def __init__(self, spec: SourceSpec, clock: Clock | None = None, sleep: Sleep | None = None):
        self.spec = spec
        self.clock: Clock = clock or time.time_ns
        self.sleep: Sleep = sleep or time.sleep  # pacing waits (simulator, replay)
        self._status = SourceStatus()
        self.config: RadarConfig | None = None
        self.frame_period_s: float | None = None
        self.exhausted = False  # a finite source has delivered its last frame

    # -- interface -----------------------------------------------------------------------
    def open(self) -> RadarSource:
        """Connect; raise `SourceError` only when the source can never work (bad arguments)."""
        self._open()
        return self

    def read_frame(self, timeout_s: float | None = None) -> RadarFrame | None:
        """The next frame, or None when none arrived within ``timeout_s`` (see ``status``)."""
        if self.exhausted:
            return None
        frame = self._read(timeout_s)
        if frame is not None:
            self._status.frames += 1
            self._status.state = SourceState.OK
        return frame

    def close(self) -> None:
        self._close()
        self._status.state = SourceState.NOT_CONNECTED

    @property
    def status(self) -> SourceStatus:
        return replace(self._status)

    def __enter__(self) -> RadarSource:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def __iter__(self) -> Iterator[RadarFrame]:
        while not self.exhausted:
            frame = self.read_frame(self.frame_period_s or 1.0)
            if frame is not None:
                yield frame

    # -- optional capabilities: what a source may do beyond frames (defaults: nothing) ----
    def take_vehicle_states(self) -> list:
        """The VehicleStates recorded with the frames read so far and not yet taken (a log
        being replayed: `replay.source.McapSource`); [] for a live radar."""
        return []

    def on_vehicle(self, state) -> None:  # noqa: B027 (a capability: none by default)
        """The autopilot's latest VehicleState (a simulator riding on the vehicle, ``follow=1``);
        ignored by a real radar."""

    def labels(self, frame: RadarFrame) -> Labels | None:
        """The truth of ``frame``, the last frame read (the simulator's, or labels logged with
        a replayed frame); None when the source has none."""
        return None

    # -- for subclasses ------------------------------------------------------------------
    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _read(self, timeout_s: float | None) -> RadarFrame | None: ...

    def _close(self) -> None:  # noqa: B027 (optional: most sources hold nothing)
        pass


class SimSource(RadarSource):
    """The simulator as a source: ``sim:SCENE[,seed=S,n_tx=N,snr_db=X,frames=N,realtime=1,
    frame_period_s=P,difficulty=D,fail_after_s=T]`` (``frame_period_s``: default the scene's,
    1/30 s but for ``t-junction``'s 0.15 s; ``difficulty``: clutter and obstacle density of ``aisle``,
    default 1; ``fail_after_s``: the radar goes away after T s of its time and sends nothing
    more, the source staying open with status "no data", as an unplugged radar; for
    rehearsing what the service and the autopilot do then).

    Frames are stamped from the simulator's own time line starting at the clock's value at
    ``open``. ``realtime=1`` paces them at the frame period (the default, as a radar would);
    ``realtime=0`` delivers them as fast as they are made. ``frames=N`` makes it finite.
    """

    kind = "sim"
    OPTIONS = {
        "seed": int,
        "n_tx": int,
        "snr_db": float,
        "frames": int,
        "realtime": bool,
        "frame_period_s": float,
        "follow": bool,
        "difficulty": float,
        "fail_after_s": float,
    }

    def _open(self) -> None:
        from radar_driver.sim.scenes import SCENES  # (the simulator, only for a sim: source)
        from radar_driver.sim.simulator import Simulator  # (the simulator, only for a sim: source)

        if len(self.spec.args) != 1:
            raise SourceError(
                f"sim: expected one scene name (sim:aisle), known: {', '.join(SCENES)}"
            )
        opts = take_options(
            self.spec,
            self.OPTIONS,
            {"seed": 0, "realtime": True, "frames": 0},
        )
        scene = self.spec.args[0]
        if scene not in SCENES:
            raise SourceError(f"sim: unknown scene {scene!r}; known: {', '.join(SCENES)}")
        self._t0_ns = self.clock()
        try:
            self._sim = Simulator(
                scene,
                seed=opts["seed"],
                n_tx=opts.get("n_tx"),
                snr_db=opts.get("snr_db"),
                frame_period_s=opts.get("frame_period_s"),  # None: the scene's (1/30 s)
                t0_ns=self._t0_ns,
                difficulty=opts.get("difficulty"),
            )
        except InputError as exc:
            raise SourceError(f"sim: {exc}") from None
        self._limit = opts["frames"]
        fail_after_s = opts.get("fail_after_s")
        if fail_after_s is not None and not fail_after_s >= 0:
            raise SourceError(f"sim: fail_after_s must be >= 0, got {fail_after_s:g}")
        self._fail_at_ns = (
            None if fail_after_s is None else self._t0_ns + int(round(fail_after_s * 1e9))
        )
        self._realtime = opts["realtime"]
        self._seq = 0
        self.last_truth = None
        self._vehicle = None
        if opts.get("follow"):
            self._scene_pose = self._sim.scene.radar_pose
            self._sim.scene.radar_pose = self._followed_pose
        self.config = self._sim.config
        self.frame_period_s = self._sim.frame_period_s
        self._status.state = SourceState.NO_DATA

    def _read(self, timeout_s: float | None) -> RadarFrame | None:
        if self._limit and self._seq >= self._limit:
            self.exhausted = True
            return None
        due_ns = self._t0_ns + int(round(self._seq * self.frame_period_s * 1e9))
        if self._fail_at_ns is not None and due_ns >= self._fail_at_ns:  # the radar is gone
            self._status.state = SourceState.NO_DATA
            self._status.last_error = "simulated radar failure (fail_after_s)"
            if timeout_s:
                self.sleep(timeout_s)
            return None
        if self._realtime:
            wait_s = (due_ns - self.clock()) / 1e9
            if timeout_s is not None and wait_s > timeout_s:
                self.sleep(max(timeout_s, 0.0))
                self._status.state = SourceState.NO_DATA
                return None
            if wait_s > 0:
                self.sleep(wait_s)
        frame, self.last_truth = self._sim.frame(self._seq)
        self._truth_seq = frame.seq
        self._seq += 1
        return replace(
            frame,
            t_publish_ns=max(self.clock(), frame.t_sample_ns)
            if self._realtime
            else frame.t_sample_ns,
        )

    def labels(self, frame: RadarFrame) -> Labels | None:
        """The ground truth of ``frame`` (the last one read) as `Labels`, for the log."""
        if self.last_truth is None or frame.seq != self._truth_seq:
            return None
        return Labels(
            frame.radar_id,
            frame.seq,
            frame.t_sample_ns,
            frame.t_publish_ns,
            tuple(int(b) for b in self.last_truth.labels),
            "sim",
        )

    def on_vehicle(self, state) -> None:
        """The vehicle's latest state (used with ``follow=1``)."""
        self._vehicle = state

    def _followed_pose(self, t_s: float):
        return _follow_pose(self._scene_pose(0.0), self._vehicle)


def _follow_pose(start, vehicle):
    """The radar pose of a follow-mode simulator: on the vehicle the autopilot reports.

    The autopilot's home (the origin of LOCAL_POSITION_NED) is the scene's start pose on the
    scene's ground: x = start x + north, y = start y + east (the scene's x axis points north,
    z down), z = the vehicle's down (0 on the ground, -1.2 at 1.2 m), yaw the vehicle's, pitch
    the start's + the vehicle's. Before the first position, the scene's start pose.
    """
    from radar_driver.sim.scenes import RadarPose  # (the simulator, only for a sim: source)

    if vehicle is None or vehicle.position_ned_m is None:
        return RadarPose(start.position_m, (0.0, 0.0, 0.0), start.yaw_rad, start.pitch_rad)
    n, e, d = vehicle.position_ned_m
    x0, y0, _ = start.position_m
    return RadarPose(
        (x0 + n, y0 + e, d), (0.0, 0.0, 0.0), vehicle.yaw_rad, start.pitch_rad + vehicle.pitch_rad
    )


@dataclass(frozen=True)
class RangeGates:
    """Bins at both ends of the range profile that a source's radar fills with artefacts, not
    echoes: the detector never looks at them (`avoid.nodes.DetectorNode`)."""

    near_bins: int  # bins 0 .. near_bins - 1: DC and TX-to-RX antenna coupling
    far_bins: int  # the last far_bins bins: the rise TI's processing leaves at the end of range
    why: str

    def describe(self, range_resolution_m: float, n_bins: int) -> str:
        near = (
            f"near {self.near_bins} bins (< {self.near_bins * range_resolution_m:.2f} m)"
            if self.near_bins
            else "near none"
        )
        far = (
            f"far {self.far_bins} bins (> {(n_bins - self.far_bins) * range_resolution_m:.2f} m)"
            if self.far_bins
            else "far none"
        )
        return f"{near}, {far}"


#: The default range gates of each source kind (``radar.gate_near_bins``,
#: ``radar.gate_far_bins`` override them). TI's out-of-box demo range profile (xWR14xx,
#: xWR16xx, xWR18xx, xWR68xx alike) has the DC and antenna-coupling peak in its first bins and
#: a rise of the noise floor over its last ~16 bins (seen on public captures of SDK 2.x-3.x
#: demos); raw ADC through our own range FFT (DCA1000) keeps the coupling peak but not the
#: demo's end-of-range rise; the simulator has neither, and a log replays with the gates of
#: its recorded config.
DEFAULT_RANGE_GATES: dict[str, RangeGates] = {
    "sim": RangeGates(0, 0, "the simulator has no coupling peak and no end-of-range rise"),
    "ti-uart": RangeGates(4, 16, "TI out-of-box demo: DC/coupling peak, end-of-range rise"),
    "ti-capture": RangeGates(4, 16, "TI out-of-box demo: DC/coupling peak, end-of-range rise"),
    "dca1000": RangeGates(4, 0, "raw ADC: DC/coupling peak (no demo processing at the end)"),
    "dca1000-file": RangeGates(4, 0, "raw ADC: DC/coupling peak (no demo processing at the end)"),
    "mcap": RangeGates(0, 0, "a log's frames: set the gates of the radar that recorded it"),
}


#: The noise statistics of each source kind's range profile, which its calibrated thresholds
#: assume (``detector.noise = "auto"``; `avoid.detectors.thresholds.NOISE_KINDS`): TI's demo
#: sends log2 magnitudes in Q9 averaged over its antennas; raw ADC and the simulator give
#: linear magnitudes of complex Gaussian noise; a log replays its recorded config.
NOISE_KINDS: dict[str, str] = {
    "sim": "exponential",
    "ti-uart": "ti-q9",
    "ti-capture": "ti-q9",
    "dca1000": "exponential",
    "dca1000-file": "exponential",
    "mcap": "exponential",
}


def range_gates(source_spec: str, near_bins: int = -1, far_bins: int = -1) -> RangeGates:
    """The range gates of a source spec: its kind's defaults, each replaced where >= 0."""
    default = DEFAULT_RANGE_GATES[parse_source_spec(source_spec).kind]
    if near_bins < 0 and far_bins < 0:
        return default
    return RangeGates(
        default.near_bins if near_bins < 0 else int(near_bins),
        default.far_bins if far_bins < 0 else int(far_bins),
        "configured",
    )


SOURCE_KINDS: dict[str, str] = {
    "sim": "radar_driver.source:SimSource",
    "ti-uart": "radar_driver.ti_uart:TiUartSource",
    "ti-capture": "radar_driver.ti_uart:TiCaptureSource",
    "dca1000": "radar_driver.dca1000:Dca1000Source",
    "dca1000-file": "radar_driver.dca1000_file:Dca1000FileSource",
    "mcap": "replay.source:McapSource",
}


def make_source(spec: str, clock: Clock | None = None, sleep: Sleep | None = None) -> RadarSource:
    """The (unopened) source a spec names; `SourceError` for a bad spec. ``clock`` and
    ``sleep`` replace `time.time_ns` and `time.sleep` (a simulated flight in simulated time)."""
    parsed = parse_source_spec(spec)
    module_name, _, cls_name = SOURCE_KINDS[parsed.kind].partition(":")
    try:
        cls = getattr(importlib.import_module(module_name), cls_name)
    except (ImportError, AttributeError) as exc:
        raise SourceError(f"{parsed.kind}: driver not available ({exc})") from None
    return cls(parsed, clock=clock, sleep=sleep)
