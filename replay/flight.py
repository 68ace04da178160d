"""Read the logs of one flight into a `Flight` for `avoid review` (`read_flight`).

Times are seconds of log time from the first message of the flight. The RadarFrame,
Detections, Labels, FrameTiming, ObstacleMap, MavlinkTx (STATUSTEXT packets decoded with
pymavlink), VehicleState and Status channels are kept; the MCAP ``sequence`` of every topic is
checked for gaps.
"""

from __future__ import annotations

import math
import os
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avoid.errors import InputError
from replay.reader import LogError, open_logs, parse_frame

__all__ = [
    "Flight",
    "RadarTrack",
    "read_flight",
]


@dataclass
class RadarTrack:
    """What one radar's channels held, in file order (times: s from the flight start)."""

    radar_id: str
    seq: list[int] = field(default_factory=list)
    t_s: list[float] = field(default_factory=list)
    t_sample_ns: list[int] = field(default_factory=list)
    profiles: list[np.ndarray] = field(default_factory=list)
    range_m: np.ndarray | None = None  # range axis of the first frame
    max_range_m: float = float("nan")
    det_seq: list[int] = field(default_factory=list)
    det_t_s: list[float] = field(default_factory=list)
    det_count: list[int] = field(default_factory=list)
    det_ranges: list[np.ndarray] = field(default_factory=list)
    detectors: list[str] = field(default_factory=list)  # specs, in order of first use
    labels: dict[int, tuple[int, ...]] = field(default_factory=dict)  # frame seq -> bins
    label_sources: Counter = field(default_factory=Counter)
    latency_ms: list[float] = field(default_factory=list)


@dataclass
class Flight:
    """Everything `read_flight` took from the logs of one flight, for the summary and plots."""

    paths: list[Path]
    start_ns: int
    end_ns: int
    metadata: dict
    topics: dict[str, str]
    radars: dict[str, RadarTrack]
    seq_gaps: dict[str, dict]
    map_t_s: list[float] = field(default_factory=list)
    map_seq: list[int] = field(default_factory=list)
    maps: list[np.ndarray] = field(default_factory=list)
    map_layout: tuple[float, float, float] = (2 * math.pi / 72, 0.0, float("nan"))
    config_toml: str | None = None  # the effective config of the first log that has one
    mavlink_counts: Counter = field(default_factory=Counter)
    od_t_s: list[float] = field(default_factory=list)
    statustext: list[tuple[float, int, str]] = field(default_factory=list)  # t, severity, text
    mavlink_undecodable: int = 0
    status_lines: list[tuple[float, str, str]] = field(default_factory=list)  # t, level, text
    vehicle_states: int = 0
    messages: int = 0

    @property
    def duration_s(self) -> float:
        return max(0.0, (self.end_ns - self.start_ns) / 1e9)


class _SeqTracker:
    """Gaps in the MCAP ``sequence`` of one topic (uint32, wraps)."""

    __slots__ = ("last", "messages", "gaps", "missing", "backwards", "nonzero")

    def __init__(self):
        self.last = None
        self.messages = self.gaps = self.missing = self.backwards = 0
        self.nonzero = False

    def add(self, sequence: int) -> None:
        self.messages += 1
        self.nonzero |= sequence != 0
        if self.last is not None:
            step = (sequence - self.last) & 0xFFFFFFFF
            if step == 0 or step >= 1 << 31:  # repeated or went back (a restarted publisher)
                self.backwards += 1
            elif step > 1:
                self.gaps += 1
                self.missing += step - 1
        self.last = sequence

    def as_dict(self) -> dict:
        return {
            "messages": self.messages,
            "gaps": self.gaps,
            "missing": self.missing,
            "backwards": self.backwards,
        }


def _mavlink_parser():
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega  # (~60 ms: only for a log's MAVLink)

    return ardupilotmega.MAVLink(None)


def _say(line: str) -> None:
    print(f"avoid review: {line}", file=sys.stderr)


def read_flight(paths, *, progress: Callable[[int, int], None] | None = None) -> Flight:
    """Read the logs of one flight (files in the order given; a directory: its ``*.mcap``).

    Every file is opened and checked before any is read (`replay.reader.open_logs`: an
    unfinished file of a directory is skipped with a line on stderr).

    Raises
    ------
    LogError
        A missing, empty, non-MCAP or truncated file; a log without any RadarFrame message.
    """
    logs = open_logs(paths, on_skip=_say)
    try:
        return _read(logs, progress)
    finally:
        for lg in logs:
            lg.close()


def _read(logs, progress) -> Flight:

    topics: dict[str, str] = {}
    for lg in logs:
        topics.update(lg.topics)
    starts = [lg.start_ns for lg in logs if lg.counts and sum(lg.counts.values())]
    ends = [lg.end_ns for lg in logs if lg.counts and sum(lg.counts.values())]
    if "RadarFrame" not in topics.values():
        have = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "none"
        raise LogError(
            f"{logs[0].path}: no RadarFrame channel, which avoid review needs (channels: {have})"
        )
    start_ns = min(starts) if starts else 0
    end_ns = max(ends) if ends else 0
    metadata: dict = {}
    for lg in logs:
        for name, md in lg.metadata.items():
            metadata.setdefault(name, dict(md))
    flight = Flight(
        paths=[lg.path for lg in logs],
        start_ns=start_ns,
        end_ns=end_ns,
        metadata=metadata,
        topics=topics,
        radars={},
        seq_gaps={},
        config_toml=next((lg.config_toml for lg in logs if lg.config_toml), None),
    )
    trackers: dict[str, _SeqTracker] = {}
    total = sum(sum(lg.counts.values()) for lg in logs)
    mav = None
    done = 0

    def radar(rid: str) -> RadarTrack:
        tr = flight.radars.get(rid)
        if tr is None:
            tr = flight.radars[rid] = RadarTrack(rid)
        return tr

    for lg in logs:
        for m in lg.messages():
            done += 1
            if progress is not None and (done % 1000 == 0 or done == total):
                progress(done, total)
            if m.topic.startswith("foxglove/"):
                continue
            flight.messages += 1
            tracker = trackers.get(m.topic)
            if tracker is None:
                tracker = trackers[m.topic] = _SeqTracker()
            tracker.add(m.sequence)
            t_s = (m.log_time_ns - start_ns) / 1e9
            mt = m.message_type
            if mt == "RadarFrame":
                pb = parse_frame(m.payload, f"{lg.path}: {m.topic}")
                rid = pb.radar_id or _topic_radar(m.topic)
                tr = radar(rid)
                tr.seq.append(int(pb.seq))
                tr.t_s.append(t_s)
                tr.t_sample_ns.append(int(pb.t_sample_ns))
                tr.profiles.append(np.array(pb.profile, np.float32))
                if tr.range_m is None:
                    tr.range_m = np.array(pb.range_m, np.float64)
                    res = float(pb.config.range_resolution_m)
                    if tr.range_m.size != tr.profiles[-1].size and res > 0:
                        tr.range_m = np.arange(tr.profiles[-1].size) * res
                    tr.max_range_m = float(pb.config.max_range_m)
            elif mt == "Detections":
                d = _decode(m, lg)
                tr = radar(d.radar_id or _topic_radar(m.topic))
                tr.det_seq.append(int(d.seq))
                tr.det_t_s.append(t_s)
                tr.det_count.append(len(d.detections))
                tr.det_ranges.append(np.array([x.range_m for x in d.detections], np.float64))
                if d.detector and d.detector not in tr.detectors:
                    tr.detectors.append(d.detector)
            elif mt == "Labels":
                d = _decode(m, lg)
                tr = radar(d.radar_id or _topic_radar(m.topic))
                tr.labels[int(d.seq)] = tuple(int(b) for b in d.bins)
                tr.label_sources[d.source or "?"] += 1
            elif mt == "FrameTiming":
                d = _decode(m, lg)
                radar(d.radar_id or _topic_radar(m.topic)).latency_ms.append(d.latency_ns / 1e6)
            elif mt == "ObstacleMap":
                d = _decode(m, lg)
                flight.map_t_s.append(t_s)
                flight.map_seq.append(int(d.seq))
                flight.maps.append(np.asarray(d.distances_m, np.float64))
                flight.map_layout = (
                    d.increment_rad or 2 * math.pi / max(len(d.distances_m), 1),
                    d.angle_offset_rad,
                    d.max_range_m,
                )
            elif mt == "MavlinkTx":
                d = _decode(m, lg)
                name = d.msg_name or "?"
                flight.mavlink_counts[name] += 1
                if name == "OBSTACLE_DISTANCE":
                    flight.od_t_s.append(t_s)
                elif name == "STATUSTEXT":
                    if mav is None:
                        mav = _mavlink_parser()
                    try:
                        pkt = mav.decode(bytearray(d.packet))
                        text = (
                            pkt.text
                            if isinstance(pkt.text, str)
                            else bytes(pkt.text).decode("ascii", "replace")
                        )
                        flight.statustext.append((t_s, int(pkt.severity), text.rstrip("\0")))
                    except Exception:  # noqa: BLE001 (pymavlink's MAVError, struct errors on garbage)
                        flight.mavlink_undecodable += 1
            elif mt == "VehicleState":
                flight.vehicle_states += 1
            elif mt == "Status":
                d = _decode(m, lg)
                flight.status_lines.append((t_s, d.level, d.text))
    if not any(tr.seq for tr in flight.radars.values()):
        raise LogError(f"{logs[0].path}: the RadarFrame channel holds no frame: nothing to review")
    flight.seq_gaps = {t: tr.as_dict() for t, tr in trackers.items() if tr.nonzero}
    return flight


def _topic_radar(topic: str) -> str:
    parts = topic.split("/")
    return parts[2] if len(parts) >= 4 and parts[:2] == ["avoid", "radar"] else "?"


def _decode(m, lg):
    try:
        return m.decode()
    except InputError as exc:
        raise LogError(f"{lg.path}: {m.topic}: {exc}") from None
