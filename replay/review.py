"""Review a flight log: summary, plots, recovery of a broken log, reviewer labels (`avoid review`).

``avoid review LOG... [--out DIR] [--at T,...] [--json OUT]``
    `summarize` one flight (one or more rotated MCAP files, in order), print `format_summary`
    and draw `plot_review`'s PNGs into ``--out`` (default ``<first log stem>-review/`` next
    to the first log): ``waterfall.png``, ``nearest.png``, ``sectors.png``, ``latency.png``
    and, when the log holds labels, ``roc.png``.
``avoid review --recover BAD.mcap --out GOOD.mcap``
    `replay.reader.recover` a truncated log (a power cut, a killed logger).
``avoid review LOG.mcap --label LABELS --out LABELED.mcap``
    `add_labels`: copy the log with a reviewer's labels channel per radar.

Times in the summary and on every plot are seconds of log time from the first message of
the flight. Stale periods are read from the STATUSTEXT packets the bridge sent (their text,
`mavlink.bridge.STALE_TEXT` / `FRESH_TEXT`, decoded with pymavlink); gaps of more than
`OD_GAP_S` between OBSTACLE_DISTANCE sends while frames kept arriving are reported beside
them, as a cross-check that needs no STATUSTEXT.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from avoid.errors import DatasetError, InputError
from replay.reader import LogError, expand_paths, open_log, open_logs
from replay.progress import tty_progress

__all__ = [
    "BASELINE_SPEC", "OD_GAP_S", "Flight", "RadarTrack", "add_labels", "format_summary",
    "load_labels", "nearest_series", "od_gaps", "parse_at", "plot_review", "read_flight",
    "roc_of", "run_cli", "stale_periods", "summarize", "summary_of", "to_json",
]

BASELINE_SPEC = "os:k=0.7"  # the ROC baseline scored beside the log's own detector(s)
OD_GAP_S = 0.3  # an OBSTACLE_DISTANCE gap longer than this while frames arrive is reported
ROC_TOLERANCE = 5  # bins, as `avoid roc`
ROC_MAX_FRAMES = 5000  # labelled frames scored at most (evenly spaced beyond)
PROGRESS_MIN_MESSAGES = 20_000  # a shorter read shows no progress line (about 2 min of flight)
PROGRESS_MIN_BYTES = 64 << 20  # nor does the recovery of a smaller file
WATERFALL_MAX_COLUMNS = 1500  # longer flights are max-pooled in time to this many columns
WATERFALL_MAX_MARKERS = 60_000  # detections drawn at most (evenly thinned beyond)
WATERFALL_FLOOR_DB = -40.0


# --------------------------------------------------------------------------- reading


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
        return {"messages": self.messages, "gaps": self.gaps, "missing": self.missing,
                "backwards": self.backwards}


def _mavlink_parser():
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega.MAVLink(None)


def _review_progress(what: str):

    return tty_progress(f"review: {what}")


def _finish(progress) -> None:
    if progress is not None:
        progress.finish()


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
    from avoid import wire

    topics: dict[str, str] = {}
    for lg in logs:
        topics.update(lg.topics)
    starts = [lg.start_ns for lg in logs if lg.counts and sum(lg.counts.values())]
    ends = [lg.end_ns for lg in logs if lg.counts and sum(lg.counts.values())]
    if "RadarFrame" not in topics.values():
        have = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "none"
        raise LogError(f"{logs[0].path}: no RadarFrame channel, which avoid review needs "
                       f"(channels: {have})")
    start_ns = min(starts) if starts else 0
    end_ns = max(ends) if ends else 0
    metadata: dict = {}
    for lg in logs:
        for name, md in lg.metadata.items():
            metadata.setdefault(name, dict(md))
    flight = Flight(paths=[lg.path for lg in logs], start_ns=start_ns, end_ns=end_ns,
                    metadata=metadata, topics=topics, radars={}, seq_gaps={})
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
            if progress is not None and total >= PROGRESS_MIN_MESSAGES and (
                    done % 2000 == 0 or done == total):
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
                pb = wire.PROTO["RadarFrame"]()
                try:
                    pb.ParseFromString(m.payload)
                except Exception:
                    raise LogError(f"{lg.path}: {m.topic}: a RadarFrame payload does not "
                                   f"parse") from None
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
                flight.map_layout = (d.increment_rad or 2 * math.pi / max(len(d.distances_m), 1),
                                     d.angle_offset_rad, d.max_range_m)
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
                        text = pkt.text if isinstance(pkt.text, str) else \
                            bytes(pkt.text).decode("ascii", "replace")
                        flight.statustext.append((t_s, int(pkt.severity),
                                                  text.rstrip("\0")))
                    except Exception:  # pymavlink's MAVError and struct errors on garbage
                        flight.mavlink_undecodable += 1
            elif mt == "VehicleState":
                flight.vehicle_states += 1
            elif mt == "Status":
                d = _decode(m, lg)
                flight.status_lines.append((t_s, d.level, d.text))
    if not any(tr.seq for tr in flight.radars.values()):
        raise LogError(f"{logs[0].path}: the RadarFrame channel holds no frame: nothing to "
                       f"review")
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


# --------------------------------------------------------------------------- summary


def _percentiles(values) -> dict | None:
    a = np.asarray(values, np.float64)
    if a.size == 0:
        return None
    p50, p90, p99 = np.percentile(a, [50, 90, 99])
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99), "max": float(a.max()),
            "frames": int(a.size)}


def _frame_rate(tr: RadarTrack) -> float | None:
    if len(tr.seq) < 2:
        return None
    span = (tr.t_sample_ns[-1] - tr.t_sample_ns[0]) / 1e9
    if span <= 0:
        span = tr.t_s[-1] - tr.t_s[0]
    return (len(tr.seq) - 1) / span if span > 0 else None


def _dropped(seqs: list[int]) -> tuple[int, int]:
    """(dropped frames, gaps): frames missing between consecutive seqs that go forward."""
    if len(seqs) < 2:
        return 0, 0
    d = np.diff(np.asarray(seqs, np.int64))
    jumps = d[d > 1]
    return int((jumps - 1).sum()), int(jumps.size)


def nearest_series(flight: Flight) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], nearest finite sector distance [m], nan where no sector holds an obstacle)."""
    t = np.asarray(flight.map_t_s, np.float64)
    if not flight.maps:
        return t, np.zeros(0)
    out = np.full(t.size, np.nan)
    for i, d in enumerate(flight.maps):
        finite = d[np.isfinite(d)]
        if finite.size:
            out[i] = finite.min()
    return t, out


def stale_periods(flight: Flight) -> list[dict]:
    """Stale periods from the bridge's STATUSTEXT pairs: [{start_s, end_s (None: to the end of
    the log), duration_s}]."""
    from mavlink.bridge import FRESH_TEXT, STALE_TEXT

    out: list[dict] = []
    start = None
    for t, _sev, text in flight.statustext:
        low = text.lower()
        if text == STALE_TEXT[:50] or "stale" in low:
            if start is None:
                start = t
        elif text == FRESH_TEXT[:50] or "fresh" in low:
            if start is not None:
                out.append({"start_s": start, "end_s": t, "duration_s": t - start})
                start = None
    if start is not None:
        out.append({"start_s": start, "end_s": None, "duration_s": flight.duration_s - start})
    return out


def od_gaps(flight: Flight, gap_s: float = OD_GAP_S) -> list[dict]:
    """Gaps longer than ``gap_s`` between OBSTACLE_DISTANCE sends while frames kept arriving
    (at least one frame logged inside the gap), including one after the last send."""
    if not flight.od_t_s:
        return []
    frames = np.sort(np.concatenate([np.asarray(tr.t_s) for tr in flight.radars.values()]))
    od = np.asarray(flight.od_t_s)
    bounds = list(zip(od[:-1], od[1:]))
    if frames.size and frames[-1] > od[-1]:
        bounds.append((od[-1], frames[-1]))
    out = []
    for a, b in bounds:
        if b - a > gap_s:
            inside = np.count_nonzero((frames > a) & (frames < b))
            if inside:
                out.append({"start_s": float(a), "end_s": float(b), "duration_s": float(b - a),
                            "frames_inside": int(inside)})
    return out


def _roc_track(flight: Flight) -> RadarTrack | None:
    tracks = [tr for tr in flight.radars.values() if tr.labels and tr.seq]
    return max(tracks, key=lambda tr: len(tr.labels)) if tracks else None


def roc_of(flight: Flight, extra_specs: Iterable[str] = (BASELINE_SPEC,),
           tolerance: int = ROC_TOLERANCE) -> dict | None:
    """`replay.roc.evaluate` of the labelled frames of the radar with the most labels, for the
    log's detector spec(s) and ``extra_specs``; None without labels.

    Profiles and labels are matched by frame seq; frames without a Labels message are left
    out (unlabelled, not "no obstacle"); only frames of the most common profile length count;
    more than `ROC_MAX_FRAMES` labelled frames are thinned to that many, evenly spaced.
    Adds ``"radar_id"`` and ``"labelled_frames"`` (before thinning) to the result.
    """
    from avoid import detectors
    from replay.roc import evaluate

    tr = _roc_track(flight)
    if tr is None:
        return None
    lengths = Counter(p.size for p in tr.profiles)
    n_bins = lengths.most_common(1)[0][0]
    if n_bins == 0:
        return None
    rows, labs = [], []
    for seq, prof in zip(tr.seq, tr.profiles):
        lab = tr.labels.get(seq)
        if lab is not None and prof.size == n_bins:
            rows.append(prof)
            labs.append(np.asarray(lab, np.int64))
    if not rows or not any(lab.size for lab in labs):
        return None
    labelled = len(rows)
    if labelled > ROC_MAX_FRAMES:  # a long flight: evenly spaced frames keep it to seconds
        pick = np.linspace(0, labelled - 1, ROC_MAX_FRAMES).round().astype(int)
        rows, labs = [rows[i] for i in pick], [labs[i] for i in pick]
    specs: list[str] = []
    for spec in [*tr.detectors, *extra_specs]:
        try:
            text = detectors.parse_spec(spec).text
        except InputError:
            continue
        except Exception:  # a spec of another version: skip it, score the rest
            continue
        if text not in specs:
            specs.append(text)
    if not specs:
        return None
    result = evaluate(np.vstack(rows), labs, specs, tolerance)
    result["radar_id"] = tr.radar_id
    result["labelled_frames"] = labelled
    return result


def summary_of(flight: Flight, roc: dict | None = None, *, roc_error: str | None = None
               ) -> dict:
    """The summary document of a `Flight` (plain JSON types; inf/nan become None in `to_json`).

    ``roc``: an `roc_of` result to summarise (P_D at the P_FA levels per spec);
    ``roc_error``: why the labels could not be scored, if so.
    """
    md = flight.metadata.get("radar_avoid", {})
    radars = {}
    all_counts, all_lat, detectors_used = [], [], []
    total_dropped = 0
    for rid, tr in sorted(flight.radars.items()):
        dropped, gaps = _dropped(tr.seq)
        total_dropped += dropped
        all_counts += tr.det_count
        all_lat += tr.latency_ms
        detectors_used += [d for d in tr.detectors if d not in detectors_used]
        radars[rid] = {
            "frames": len(tr.seq),
            "frame_rate_hz": _frame_rate(tr),
            "dropped_frames": dropped,
            "frame_seq_gaps": gaps,
            "bins": int(tr.profiles[0].size) if tr.profiles else None,
            "max_range_m": tr.max_range_m,
            "detectors": list(tr.detectors),
            "detections_per_frame": _mean_max(tr.det_count),
            "latency_ms": _percentiles(tr.latency_ms),
            "labelled_frames": sum(1 for s in tr.seq if s in tr.labels),
            "label_sources": dict(tr.label_sources),
        }
    frames = sum(r["frames"] for r in radars.values())
    rates = [r["frame_rate_hz"] for r in radars.values() if r["frame_rate_hz"]]
    t, near = nearest_series(flight)
    if near.size and np.isfinite(near).any():
        i = int(np.nanargmin(near))
        nearest = {"min_m": float(near[i]), "t_s": float(t[i]), "maps": int(near.size),
                   "maps_without_obstacle": int(np.count_nonzero(np.isnan(near)))}
    else:
        nearest = {"min_m": None, "t_s": None, "maps": int(near.size),
                   "maps_without_obstacle": int(near.size)}
    sources = Counter()
    for tr in flight.radars.values():
        sources.update(tr.label_sources)
    labelled = sum(r["labelled_frames"] for r in radars.values())
    warnings = [f"{tt:.1f} s {lvl}: {txt}" for tt, lvl, txt in flight.status_lines
                if lvl not in ("info", "debug", "")]
    out = {
        "files": [str(p) for p in flight.paths],
        "software_version": md.get("software_version") or md.get("version"),
        "radar_source": md.get("radar_source"),
        "radar_ids": sorted(flight.radars) or ([md["radar_id"]] if "radar_id" in md else []),
        "metadata_radar_id": md.get("radar_id"),
        "duration_s": flight.duration_s,
        "messages": flight.messages,
        "frames": frames,
        "frame_rate_hz": (sum(rates) if len(rates) > 1 else rates[0]) if rates else None,
        "dropped_frames": total_dropped,
        "sequence_gaps": {topic: g for topic, g in sorted(flight.seq_gaps.items())},
        "latency_ms": _percentiles(all_lat),
        "detections_per_frame": _mean_max(all_counts),
        "detectors": detectors_used,
        "nearest_obstacle": nearest,
        "mavlink_sent": dict(sorted(flight.mavlink_counts.items())),
        "mavlink_undecodable": flight.mavlink_undecodable,
        "statustext": [{"t_s": tt, "severity": sev, "text": txt}
                       for tt, sev, txt in flight.statustext],
        "stale": {
            "method": "STATUSTEXT stale/fresh packets in avoid/mavlink/tx",
            "periods": stale_periods(flight),
            "obstacle_distance_gaps": od_gaps(flight),
            "gap_threshold_s": OD_GAP_S,
        },
        "labels": {"frames_labelled": labelled, "frames": frames, "sources": dict(sources)},
        "status": {"lines": len(flight.status_lines),
                   "last": flight.status_lines[-1][2] if flight.status_lines else None,
                   "warnings": warnings[:20]},
        "vehicle_states": flight.vehicle_states,
        "radars": radars,
        "roc": None,
        "roc_error": roc_error,
    }
    if roc is not None:
        out["roc"] = {"radar_id": roc.get("radar_id"), "frames": roc["frames"],
                      "labelled_frames": roc.get("labelled_frames", roc["frames"]),
                      "bins": roc["bins"], "tolerance": roc["tolerance"],
                      "detectors": [{"spec": d["spec"], "pd_at_pfa": d["pd_at_pfa"]}
                                    for d in roc["detectors"]]}
    return out


def _mean_max(values) -> dict | None:
    if not values:
        return None
    a = np.asarray(values)
    return {"mean": float(a.mean()), "max": int(a.max())}


def summarize(paths, *, progress: Callable[[int, int], None] | None = None) -> dict:
    """The summary of one flight (one or more rotated files, in order), with ROC numbers when
    the log holds labels. See `summary_of` for the keys; `format_summary` prints it."""
    flight = read_flight(paths, progress=progress)
    roc, error = _roc_or_error(flight)
    return summary_of(flight, roc, roc_error=error)


def _roc_or_error(flight: Flight) -> tuple[dict | None, str | None]:
    """`roc_of`, or (None, why) when the log's labels cannot be scored (e.g. a bin outside
    the profile): the rest of the review goes on."""
    try:
        return roc_of(flight), None
    except InputError as exc:
        return None, str(exc)


def _clean(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (np.floating,)):
        return _clean(float(value))
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def to_json(summary: dict) -> str:
    """The summary as strict JSON: inf and nan written as null."""
    return json.dumps(_clean(summary), indent=1, allow_nan=False) + "\n"


def _f(value, fmt: str = ".2f", none: str = "-") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return none
    return format(value, fmt)


def format_summary(s: dict) -> str:
    """The text block ``avoid review`` prints."""
    files = s["files"]
    more = len(files) - 1
    name = Path(files[0]).name + (f" (+{more} more file{'s' if more > 1 else ''})"
                                  if more else "")
    lines = [f"flight   {name}: {_f(s['duration_s'], '.1f')} s, {s['messages']} messages, "
             f"software {s['software_version'] or '?'}"]
    radar_bits = []
    for rid, r in s["radars"].items():
        radar_bits.append(f"{rid}: {r['frames']} frames at {_f(r['frame_rate_hz'], '.1f')} Hz, "
                          f"{r['dropped_frames']} dropped ({r['frame_seq_gaps']} gap(s)), "
                          f"{r['bins']} bins")
    src = f" [{s['radar_source']}]" if s.get("radar_source") else ""
    lines.append("radar    " + "; ".join(radar_bits) + src)
    lines.append(f"detector {', '.join(s['detectors']) or '?'}")
    dpf = s["detections_per_frame"]
    if dpf:
        lines.append(f"detections per frame: mean {dpf['mean']:.1f}, max {dpf['max']}")
    lat = s["latency_ms"]
    if lat:
        lines.append(f"latency  p50 {lat['p50']:.2f} ms, p90 {lat['p90']:.2f} ms, "
                     f"p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms ({lat['frames']} frames)")
    else:
        lines.append("latency  - (no FrameTiming)")
    n = s["nearest_obstacle"]
    if n["min_m"] is not None:
        lines.append(f"nearest  {n['min_m']:.2f} m at {n['t_s']:.2f} s ({n['maps']} maps, "
                     f"{n['maps_without_obstacle']} without an obstacle)")
    else:
        lines.append(f"nearest  no obstacle in {n['maps']} maps")
    sent = s["mavlink_sent"]
    lines.append("mavlink  " + (", ".join(f"{k} {v}" for k, v in
                                         sorted(sent.items(), key=lambda kv: -kv[1]))
                                or "nothing sent"))
    st = s["stale"]
    per = st["periods"]
    per_txt = ", ".join(f"{p['start_s']:.2f}-{_f(p['end_s'], '.2f', 'end')} s" for p in per)
    lines.append(f"stale    {len(per)} period(s) by STATUSTEXT" + (f": {per_txt}" if per else ""))
    gaps = st["obstacle_distance_gaps"]
    if gaps:
        gap_txt = ", ".join(f"{g['start_s']:.2f}-{g['end_s']:.2f} s" for g in gaps[:6])
        more = f" (+{len(gaps) - 6})" if len(gaps) > 6 else ""
        limit_ms = st["gap_threshold_s"] * 1e3
        lines.append(f"         {len(gaps)} OBSTACLE_DISTANCE gap(s) > {limit_ms:.0f} ms while "
                     f"frames arrived: {gap_txt}{more}")
    bad = {t: g for t, g in s["sequence_gaps"].items() if g["gaps"] or g["backwards"]}
    if bad:
        for k, (t, g) in enumerate(bad.items()):
            lines.append(("seq gaps " if k == 0 else " " * 9)
                         + f"{t}: {g['gaps']} gap(s), {g['missing']} missing"
                         + (f", went back {g['backwards']} time(s)" if g["backwards"] else ""))
    else:
        lines.append(f"seq gaps none ({len(s['sequence_gaps'])} topics)")
    lab = s["labels"]
    if lab["frames_labelled"]:
        srcs = ", ".join(f"{k} {v}" for k, v in lab["sources"].items())
        lines.append(f"labels   {lab['frames_labelled']} of {lab['frames']} frames ({srcs})")
    else:
        lines.append("labels   none")
    if s["status"]["warnings"]:
        lines.append(f"status   {len(s['status']['warnings'])} warning(s), first: "
                     f"{s['status']['warnings'][0]}")
    roc = s.get("roc")
    if s.get("roc_error"):
        lines.append(f"ROC      not scored: {s['roc_error']}")
    if roc:
        levels = list(roc["detectors"][0]["pd_at_pfa"]) if roc["detectors"] else []
        width = max(len(d["spec"]) for d in roc["detectors"])
        thinned = (f" (evenly spaced of {roc['labelled_frames']})"
                   if roc["labelled_frames"] > roc["frames"] else "")
        lines.append(f"ROC      radar {roc['radar_id']}, {roc['frames']} labelled frames"
                     f"{thinned}, tolerance {roc['tolerance']} bins; P_D at P_FA <= "
                     + " / ".join(levels))
        for d in roc["detectors"]:
            vals = "  ".join(_f(v, ".3f") for v in d["pd_at_pfa"].values())
            lines.append(f"         {d['spec']:<{width}}  {vals}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- plots


def parse_at(text: str | None) -> list[float] | None:
    """``--at T[,T...]``: seconds from the start, finite and >= 0 (InputError otherwise)."""
    if text is None:
        return None
    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            v = float(part)
        except ValueError:
            raise InputError(f"--at: {part!r} is not a time in seconds "
                             f"(give T[,T...], e.g. --at 1.5,3)") from None
        if not math.isfinite(v) or v < 0:
            raise InputError(f"--at: {part} must be a finite time >= 0 s from the start")
        out.append(v)
    if not out:
        raise InputError("--at: no time given")
    return out


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("avoid review's plots need matplotlib: pip install "
                         "'radar-avoid[plot]'") from None
    return plt


def _waterfall_columns(tr: RadarTrack, n_bins: int):
    """(times [s], dB columns [n, bins]) of the frames of ``n_bins`` bins, max-pooled in time to
    at most WATERFALL_MAX_COLUMNS."""
    keep = [i for i, p in enumerate(tr.profiles) if p.size == n_bins]
    t = np.asarray(tr.t_s)[keep]
    P = np.vstack([tr.profiles[i] for i in keep]).astype(np.float64)
    peak = P.max(axis=1, keepdims=True)
    peak[~(peak > 0)] = 1.0
    db = 20.0 * np.log10(np.maximum(P / peak, 1e-12))
    k = int(math.ceil(len(t) / WATERFALL_MAX_COLUMNS))
    if k > 1:
        n = len(t) // k * k
        rest_t, rest_db = t[n:], db[n:]
        t = np.concatenate([t[:n].reshape(-1, k).mean(axis=1),
                            rest_t.mean(keepdims=True) if rest_t.size else []])
        db = np.vstack([db[:n].reshape(-1, k, n_bins).max(axis=1)]
                       + ([rest_db.max(axis=0, keepdims=True)] if rest_db.size else []))
    return t, db


def _mesh_with_gaps(t: np.ndarray, db: np.ndarray):
    """x edges and columns for pcolormesh; gaps > 3 median periods become empty columns."""
    if t.size == 1:
        return np.array([t[0] - 0.05, t[0] + 0.05]), db
    dt = np.diff(t)
    med = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 0.1
    edges = [t[0] - med / 2]
    cols = []
    blank = np.full(db.shape[1], np.nan)
    for i in range(t.size):
        cols.append(db[i])
        if i + 1 < t.size:
            gap = t[i + 1] - t[i]
            if gap > 3 * med:
                edges.append(t[i] + med / 2)
                cols.append(blank)
                edges.append(t[i + 1] - med / 2)
            else:
                edges.append((t[i] + t[i + 1]) / 2)
        else:
            edges.append(t[i] + med / 2)
    return np.asarray(edges), np.vstack(cols)


def plot_waterfall(flight: Flight, path) -> None:
    plt = _plt()
    tracks = [tr for _, tr in sorted(flight.radars.items()) if tr.profiles]
    fig, axes = plt.subplots(len(tracks), 1, figsize=(10, 4.2 * len(tracks)), dpi=100,
                             squeeze=False)
    try:
        for ax, tr in zip(axes[:, 0], tracks):
            n_bins = Counter(p.size for p in tr.profiles).most_common(1)[0][0]
            if n_bins == 0:
                ax.axis("off")
                ax.text(0.5, 0.5, f"radar {tr.radar_id}: frames without a profile",
                        ha="center", transform=ax.transAxes)
                continue
            rng = tr.range_m if tr.range_m is not None and tr.range_m.size == n_bins \
                else np.arange(n_bins, dtype=float)
            step = float(rng[1] - rng[0]) if rng.size > 1 else 1.0
            y_edges = np.concatenate([rng - step / 2, [rng[-1] + step / 2]])
            t, db = _waterfall_columns(tr, n_bins)
            x_edges, cols = _mesh_with_gaps(t, db)
            mesh = ax.pcolormesh(x_edges, y_edges, np.ma.masked_invalid(cols.T), shading="flat",
                                 cmap="viridis", vmin=WATERFALL_FLOOR_DB, vmax=0.0,
                                 rasterized=True)
            cb = fig.colorbar(mesh, ax=ax, pad=0.01)
            cb.set_label("dB re frame max")
            if tr.det_ranges:
                seq_t = dict(zip(tr.seq, tr.t_s))
                xs = np.concatenate([np.full(r.size, seq_t.get(s, ts))
                                     for s, ts, r in zip(tr.det_seq, tr.det_t_s, tr.det_ranges)])
                ys = np.concatenate(tr.det_ranges)
                if xs.size > WATERFALL_MAX_MARKERS:
                    pick = np.linspace(0, xs.size - 1, WATERFALL_MAX_MARKERS).astype(int)
                    xs, ys = xs[pick], ys[pick]
                spec = ", ".join(tr.detectors) or "detections"
                ax.scatter(xs, ys, s=5, marker="o", facecolors="none", edgecolors="#ff3030",
                           linewidths=0.6, alpha=0.8, label=f"detections ({spec})")
                ax.legend(loc="upper right", fontsize="small", framealpha=0.8)
            ax.set_ylim(y_edges[0], y_edges[-1])
            ax.set_xlim(x_edges[0], x_edges[-1])
            ax.set_xlabel("time [s from start]")
            ax.set_ylabel("range [m]")
            ax.set_title(f"Range-time waterfall, radar {tr.radar_id} ({len(tr.seq)} frames)")
        fig.tight_layout()
        fig.savefig(os.fspath(path), format="png")
    finally:
        plt.close(fig)


def _shade_stale(ax, flight: Flight, summary: dict) -> None:
    end = flight.duration_s
    first = True
    for p in summary["stale"]["periods"]:
        ax.axvspan(p["start_s"], p["end_s"] if p["end_s"] is not None else end, color="#d62728",
                   alpha=0.18, lw=0, label="stale (STATUSTEXT)" if first else None)
        first = False
    first = True
    for g in summary["stale"]["obstacle_distance_gaps"]:
        ax.axvspan(g["start_s"], g["end_s"], facecolor="none", edgecolor="#ff7f0e", hatch="//",
                   lw=0, label=f"no OBSTACLE_DISTANCE > {OD_GAP_S * 1e3:.0f} ms" if first else None)
        first = False


def plot_nearest(flight: Flight, summary: dict, path) -> None:
    plt = _plt()
    t, near = nearest_series(flight)
    fig, ax = plt.subplots(figsize=(10, 4), dpi=100)
    try:
        _shade_stale(ax, flight, summary)
        if t.size:
            ax.plot(t, near, lw=1.2, color="#1f77b4", label="nearest obstacle (min of sectors)")
        n = summary["nearest_obstacle"]
        if n["min_m"] is not None:
            ax.plot([n["t_s"]], [n["min_m"]], "v", color="#d62728", ms=8,
                    label=f"min {n['min_m']:.2f} m at {n['t_s']:.2f} s")
        ax.set_xlim(0, max(flight.duration_s, 1e-3))
        ax.set_ylim(bottom=0)
        if not np.isfinite(near).any():
            ax.set_ylim(0, 1)
            ax.text(0.5, 0.5, "no obstacle in any map", transform=ax.transAxes, ha="center")
        ax.set_xlabel("time [s from start]")
        ax.set_ylabel("distance [m]")
        ax.set_title(f"Nearest obstacle over time ({n['maps']} maps; gaps: no obstacle)")
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best", fontsize="small")
        fig.tight_layout()
        fig.savefig(os.fspath(path), format="png")
    finally:
        plt.close(fig)


def default_at(flight: Flight, n: int = 4) -> list[float]:
    """``n`` evenly spaced times over the span of the maps (or the flight)."""
    if flight.map_t_s:
        a, b = flight.map_t_s[0], flight.map_t_s[-1]
    else:
        a, b = 0.0, flight.duration_s
    return [float(v) for v in np.linspace(a, b, n)]


def _map_at(flight: Flight, t: float) -> int:
    """Index of the last map at or before ``t`` (the first map when ``t`` precedes all)."""
    i = int(np.searchsorted(np.asarray(flight.map_t_s), t, side="right")) - 1
    return max(i, 0)


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first index, length) of every run of True in ``mask``."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return edges[::2], edges[1::2] - edges[::2]


def plot_sectors(flight: Flight, at: list[float], path) -> None:
    plt = _plt()
    n = len(at)
    ncols = min(n, 4)
    nrows = int(math.ceil(n / ncols))
    fig = plt.figure(figsize=(max(4.2 * ncols, 8.4), 4.6 * nrows + 0.6), dpi=100)
    fig.set_layout_engine(None)
    try:
        inc, offset, max_range = flight.map_layout
        if not flight.maps:
            ax = fig.add_subplot(1, 1, 1)
            ax.axis("off")
            ax.text(0.5, 0.5, "no ObstacleMap in the log", ha="center", transform=ax.transAxes)
        else:
            idx = [_map_at(flight, t) for t in at]
            shown = np.concatenate([flight.maps[i][np.isfinite(flight.maps[i])] for i in idx])
            r_max = max_range if math.isfinite(max_range) and max_range > 0 else 20.0
            if shown.size:  # zoom onto the obstacles shown (a far one keeps the full range)
                r_max = min(r_max, max(2.0, float(np.ceil(shown.max() * 1.15))))
            for k, t in enumerate(at):
                ax = fig.add_subplot(nrows, ncols, k + 1, projection="polar")
                ax.set_theta_zero_location("N")
                ax.set_theta_direction(-1)
                i = idx[k]
                d = flight.maps[i]
                theta = offset + inc * np.arange(d.size)
                free = np.isposinf(d)
                unseen = np.isnan(d)
                obst = np.isfinite(d)
                for mask, colour in ((unseen, "#b0b0b0"), (free, "#c9efc9")):
                    starts, widths = _runs(mask)  # one wedge per run of sectors: fast
                    ax.bar(theta[0] + (starts - 0.5) * inc, np.full(starts.size, r_max),
                           width=widths * inc, bottom=0, align="edge", color=colour,
                           alpha=0.7, edgecolor="none")
                ax.bar(theta[obst], np.minimum(d[obst], r_max), width=inc, bottom=0,
                       color="#d62728", alpha=0.85, edgecolor="#7f0000", lw=0.4)
                ax.scatter(theta[obst], np.minimum(d[obst], r_max), s=6, color="#7f0000",
                           zorder=3)
                ax.set_ylim(0, r_max)
                ax.set_rlabel_position(135)
                ax.tick_params(labelsize=8)
                ax.set_xticks(np.deg2rad(np.arange(0, 360, 45)))
                ax.set_xticklabels(["nose", "45", "90 R", "135", "tail", "225", "270 L", "315"])
                near = f", nearest {d[obst].min():.2f} m" if obst.any() else ""
                ax.set_title(f"t = {flight.map_t_s[i]:.2f} s (map seq {flight.map_seq[i]}){near}"
                             if flight.map_seq else f"t = {flight.map_t_s[i]:.2f} s{near}",
                             fontsize=10, pad=14)
            from matplotlib.patches import Patch

            handles = [Patch(color="#d62728", label="obstacle: bar to its distance"),
                       Patch(color="#c9efc9", label="seen and free (inf)"),
                       Patch(color="#b0b0b0", label="not seen (nan)")]
            fig.legend(handles=handles, loc="lower center", ncol=3, fontsize="small",
                       frameon=False)
            fig.suptitle(f"Sector map (body frame, from above; 0 = nose, clockwise; "
                         f"radius 0-{r_max:.0f} m)", fontsize=11)
        height = 4.6 * nrows + 0.6
        fig.subplots_adjust(left=0.04, right=0.96, bottom=0.55 / height, top=1 - 1.0 / height,
                            wspace=0.35, hspace=0.3)  # tight_layout is slow on polar axes
        fig.savefig(os.fspath(path), format="png")
    finally:
        plt.close(fig)


def plot_latency(flight: Flight, summary: dict, path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    try:
        tracks = [tr for _, tr in sorted(flight.radars.items()) if tr.latency_ms]
        if not tracks:
            ax.axis("off")
            ax.text(0.5, 0.5, "no FrameTiming in the log", ha="center", transform=ax.transAxes)
        else:
            allv = np.concatenate([np.asarray(tr.latency_ms) for tr in tracks])
            hi = float(np.percentile(allv, 99.5)) * 1.2 if allv.size > 20 else float(allv.max())
            hi = max(hi, float(np.percentile(allv, 50)) * 2, 1e-3)
            bins = np.linspace(0, hi, 60)
            for tr in tracks:
                v = np.asarray(tr.latency_ms)
                ax.hist(np.clip(v, 0, hi), bins=bins, alpha=0.7,
                        label=f"radar {tr.radar_id} ({v.size} frames)")
            lat = summary["latency_ms"]
            for key, style in (("p50", "-"), ("p99", "--")):
                ax.axvline(min(lat[key], hi), color="k", ls=style, lw=1,
                           label=f"{key} {lat[key]:.2f} ms")
            n_over = int(np.count_nonzero(allv > hi))
            if n_over:
                ax.plot([], [], " ", label=f"{n_over} frame(s) > {hi:.2f} ms in the last bin "
                                           f"(max {lat['max']:.2f} ms)")
            ax.set_xlabel("latency, frame arrival to MAVLink sent [ms]")
            ax.set_ylabel("frames")
            ax.set_title("Per-frame latency")
            ax.grid(True, alpha=0.4)
            ax.set_ylim(top=ax.get_ylim()[1] * 1.5)  # headroom: the legend above the bars
            ax.legend(loc="upper right", fontsize="small")
        fig.tight_layout()
        fig.savefig(os.fspath(path), format="png")
    finally:
        plt.close(fig)


def plot_review(flight: Flight, summary: dict, out_dir, at: list[float] | None = None,
                roc: dict | None = None) -> list[Path]:
    """Draw the review PNGs into ``out_dir`` (created); the paths written.

    ``at``: times [s from the start] of the sector maps (default: 4 evenly spaced);
    `InputError` when one lies after the end of the flight.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    if at is None:
        at = default_at(flight)
    for t in at:
        if t > flight.duration_s + 1e-9:
            raise InputError(f"--at {t:g} s is after the end of the log "
                             f"({flight.duration_s:.2f} s)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create --out {out}: {exc.strerror or exc}") from None
    written = []

    def dest(name):
        p = out / name
        written.append(p)
        return p

    plot_waterfall(flight, dest("waterfall.png"))
    plot_nearest(flight, summary, dest("nearest.png"))
    plot_sectors(flight, at, dest("sectors.png"))
    plot_latency(flight, summary, dest("latency.png"))
    if roc is not None:
        from replay.roc import plot_roc

        plot_roc(roc, dest("roc.png"),
                 title=f"ROC of the log, radar {roc.get('radar_id')}: {roc['frames']} labelled "
                       f"frames, tolerance {roc['tolerance']} bins")
    return written


# --------------------------------------------------------------------------- labels


def load_labels(path) -> list | dict:
    """A reviewer's labels file: ``.npy`` (one 1-D integer array of bins per frame, in log
    order: the dataset format) -> list of int tuples; ``.json`` ({"seq": [bins]}) -> dict of
    int seq to int tuple. `DatasetError` when it is unreadable or malformed."""
    p = Path(path)
    if not p.is_file():
        raise DatasetError(f"--label {p}: no such file")
    if p.suffix.lower() == ".json":
        try:
            doc = json.loads(p.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DatasetError(f"--label {p}: bad JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise DatasetError(f"--label {p}: JSON must map frame seq (string) to a list of "
                               f"bins, got {type(doc).__name__}")
        out = {}
        for k, v in doc.items():
            try:
                seq = int(k, 10)
                if seq < 0:
                    raise ValueError
            except (ValueError, TypeError):
                raise DatasetError(f"--label {p}: key {k!r} is not a frame seq") from None
            out[seq] = _bins_of(v, f"--label {p}: frame seq {k}")
        return out
    if p.suffix.lower() == ".npy":
        try:
            arr = np.load(p, allow_pickle=True)
        except (OSError, ValueError, EOFError) as exc:
            raise DatasetError(f"--label {p}: not a readable .npy array ({exc})") from None
        if arr.ndim == 0 or (arr.ndim != 1 and arr.dtype == object) or arr.ndim > 2:
            raise DatasetError(f"--label {p}: must hold one array of bins per frame, got "
                               f"shape {arr.shape}")
        return [_bins_of(v, f"--label {p}: frame {i}") for i, v in enumerate(arr)]
    raise DatasetError(f"--label {p}: give a .npy (one bin array per frame) or a .json "
                       f"({{seq: [bins]}}) file")


def _bins_of(value, where: str) -> tuple[int, ...]:
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise DatasetError(f"{where}: bins must be a list of integers, got {value!r}")
    a = np.asarray(value)
    if a.ndim != 1:
        raise DatasetError(f"{where}: bins must be a 1-D list of integers, got shape {a.shape}")
    if a.size == 0:
        return ()
    if a.dtype == object or a.dtype.kind not in "iuf" or a.dtype.kind == "b":
        if not all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in a):
            raise DatasetError(f"{where}: bins must be integers, got {a[:5].tolist()!r}")
        a = a.astype(np.int64)
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise DatasetError(f"{where}: bins must be integers, got {a[:5].tolist()!r}")
    return tuple(int(x) for x in a)


@dataclass
class _FrameRef:
    radar_id: str
    seq: int
    t_sample_ns: int
    t_publish_ns: int
    bins: int


def add_labels(log_path, labels_path, out_path) -> dict:
    """Copy a log into ``out_path`` with a reviewer's labels (`load_labels`).

    Every record is copied: the header, schemas, channels, every message in file order with
    its log and publish times and sequence (payload bytes untouched), metadata and
    attachments. Labels channels already in the log are left out; one Labels message
    (``source="reviewer"``, the frame's seq and times) is written on
    ``avoid/radar/<id>/labels`` right after each labelled frame: every frame for a ``.npy``,
    the frames whose seq the ``.json`` names.

    Returns
    -------
    dict
        ``{"frames", "labelled", "dropped_labels_messages", "out"}``.

    Raises
    ------
    LogError, DatasetError
        An unreadable log or output; a label count that differs from the frames, a bin
        outside ``0..bins-1``, a JSON seq that is no frame of the log.
    """
    from mcap.exceptions import McapError
    from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    from avoid.frames import Labels
    from replay.logger import COMPRESSION
    from avoid import topics, wire

    src, dst = Path(log_path), Path(out_path)
    if dst.exists():
        raise LogError(f"--out {dst}: exists; give a new file for the labelled log")
    if dst.resolve() == src.resolve():
        raise LogError(f"--out {dst}: is the input log")
    with open_log(src) as lg:
        frame_topics = set(lg.topics_of("RadarFrame"))
        labels_topics = set(lg.topics_of("Labels"))
        if not frame_topics:
            raise LogError(f"{src}: no RadarFrame channel: nothing to label")
    # the frames in the order of the file's records: the order the copy below writes them
    frames: list[_FrameRef] = []
    channel_topics: dict[int, str] = {}
    with open(src, "rb") as inp:
        try:
            for rec in StreamReader(inp, validate_crcs=True).records:
                if isinstance(rec, Channel):
                    channel_topics.setdefault(rec.id, rec.topic)
                elif isinstance(rec, Message) and channel_topics.get(rec.channel_id) in \
                        frame_topics:
                    topic = channel_topics[rec.channel_id]
                    pb = wire.PROTO["RadarFrame"]()
                    try:
                        pb.ParseFromString(rec.data)
                    except Exception:
                        raise LogError(f"{src}: {topic}: a RadarFrame payload does not "
                                       f"parse") from None
                    frames.append(_FrameRef(pb.radar_id or _topic_radar(topic), int(pb.seq),
                                            int(pb.t_sample_ns), int(pb.t_publish_ns),
                                            len(pb.profile)))
        except (McapError, ValueError, KeyError, EOFError) as exc:
            raise LogError(f"{src}: corrupt MCAP data ({type(exc).__name__}: {exc})") from None
    if not frames:
        raise LogError(f"{src}: the RadarFrame channel holds no frame: nothing to label")
    given = load_labels(labels_path)
    per_frame: list[tuple[int, ...] | None]
    if isinstance(given, list):
        if len(given) != len(frames):
            raise DatasetError(f"--label {labels_path}: {len(given)} label arrays for the "
                               f"{len(frames)} frames of the log")
        per_frame = list(given)
    else:
        seqs = {f.seq for f in frames}
        unknown = sorted(set(given) - seqs)
        if unknown:
            raise DatasetError(f"--label {labels_path}: seq {unknown[0]} is not a frame of the "
                               f"log (frames {min(seqs)}..{max(seqs)})")
        per_frame = [given.get(f.seq) for f in frames]
    for i, (f, lab) in enumerate(zip(frames, per_frame)):
        if lab:
            bad = [b for b in lab if b < 0 or b >= f.bins]
            if bad:
                raise DatasetError(f"--label {labels_path}: frame {i} (seq {f.seq}): bin "
                                   f"{bad[0]} is outside 0..{f.bins - 1}")

    tmp = dst.with_name(dst.name + ".part")
    report = {"frames": len(frames), "labelled": 0, "dropped_labels_messages": 0,
              "out": str(dst)}
    try:
        fh = open(tmp, "xb")
    except FileExistsError:
        raise LogError(f"--out {dst}: {tmp} exists (another avoid review --label?)") from None
    except OSError as exc:
        raise LogError(f"--out {dst}: cannot write ({exc.strerror or exc})") from None
    try:
        with fh, open(src, "rb") as inp:
            writer = None
            schema_map: dict[int, int] = {}
            schema_by_name: dict[str, int] = {}
            channel_map: dict[int, int] = {}
            skipped_channels: set[int] = set()
            frame_channels: set[int] = set()
            label_channels: dict[str, int] = {}
            k = 0  # frames seen

            def start(profile="", library="radar_avoid review --label"):
                nonlocal writer
                writer = Writer(fh, chunk_size=128 * 1024, compression=COMPRESSION)
                writer.start(profile=profile, library=library)

            def labels_channel(radar_id: str) -> int:
                cid = label_channels.get(radar_id)
                if cid is None:
                    name = wire.schema_name("Labels")
                    sid = schema_by_name.get(name)
                    if sid is None:
                        sid = writer.register_schema(name, "protobuf", wire.FILE_DESCRIPTOR_SET)
                        schema_by_name[name] = sid
                    cid = writer.register_channel(topics.key("labels", radar_id), "protobuf",
                                                  sid)
                    label_channels[radar_id] = cid
                return cid

            try:
                for rec in StreamReader(inp, validate_crcs=True).records:
                    if isinstance(rec, Header):
                        start(rec.profile, rec.library)
                        continue
                    if writer is None:
                        start()
                    if isinstance(rec, Schema):
                        if rec.id not in schema_map:
                            sid = writer.register_schema(rec.name, rec.encoding, rec.data)
                            schema_map[rec.id] = sid
                            schema_by_name.setdefault(rec.name, sid)
                    elif isinstance(rec, Channel):
                        if rec.id in channel_map or rec.id in skipped_channels:
                            continue
                        if rec.topic in labels_topics:
                            skipped_channels.add(rec.id)
                            continue
                        channel_map[rec.id] = writer.register_channel(
                            rec.topic, rec.message_encoding, schema_map.get(rec.schema_id, 0),
                            dict(rec.metadata))
                        if rec.topic in frame_topics:
                            frame_channels.add(rec.id)
                    elif isinstance(rec, Message):
                        if rec.channel_id in skipped_channels:
                            report["dropped_labels_messages"] += 1
                            continue
                        cid = channel_map.get(rec.channel_id)
                        if cid is None:
                            raise LogError(f"{src}: a message of undeclared channel "
                                           f"{rec.channel_id}")
                        writer.add_message(cid, log_time=rec.log_time, data=rec.data,
                                           publish_time=rec.publish_time, sequence=rec.sequence)
                        if rec.channel_id in frame_channels:
                            f, lab = frames[k], per_frame[k]
                            k += 1
                            if lab is not None:
                                _, payload = wire.encode(Labels(f.radar_id, f.seq, f.t_sample_ns,
                                                                f.t_publish_ns, tuple(lab),
                                                                "reviewer"))
                                writer.add_message(labels_channel(f.radar_id),
                                                   log_time=rec.log_time, data=payload,
                                                   publish_time=rec.publish_time,
                                                   sequence=f.seq & 0xFFFFFFFF)
                                report["labelled"] += 1
                    elif isinstance(rec, Metadata):
                        writer.add_metadata(rec.name, dict(rec.metadata))
                    elif isinstance(rec, Attachment):
                        writer.add_attachment(create_time=rec.create_time,
                                              log_time=rec.log_time, name=rec.name,
                                              media_type=rec.media_type, data=rec.data)
                    # chunk indexes, statistics, footer...: the writer makes its own
            except (McapError, ValueError, KeyError, EOFError) as exc:
                raise LogError(f"{src}: corrupt MCAP data while copying "
                               f"({type(exc).__name__}: {exc})") from None
            if k != len(frames):
                raise LogError(f"{src}: read {k} frames while copying, {len(frames)} before")
            writer.finish()
        os.replace(tmp, dst)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return report


# --------------------------------------------------------------------------- CLI


def _default_out(first: Path) -> Path:
    return first.parent / f"{first.stem}-review"


def run_cli(args) -> int:
    """``avoid review``: summary + plots, ``--recover`` or ``--label`` (see the module doc)."""
    logs = list(getattr(args, "logs", None) or [])
    out = getattr(args, "out", None)
    if args.recover and args.label:
        raise InputError("give --recover or --label, not both")
    if args.recover:
        if logs:
            raise InputError("--recover BAD.mcap takes no other LOG argument")
        if not out:
            raise InputError("--recover needs --out GOOD.mcap (a new file)")
        return _recover_cli(args.recover, out)
    if args.label:
        if len(logs) != 1:
            raise InputError(f"--label needs exactly one LOG.mcap, got {len(logs)}")
        if not out:
            raise InputError("--label needs --out LABELED.mcap (a new file)")
        rep = add_labels(logs[0], args.label, out)
        dropped = (f"; replaced {rep['dropped_labels_messages']} Labels messages of the log"
                   if rep["dropped_labels_messages"] else "")
        print(f"wrote {out}: {rep['labelled']} of {rep['frames']} frames labelled "
              f"(source reviewer){dropped}")
        return 0
    if not logs:
        raise LogError("no log files given (avoid review LOG.mcap [LOG2.mcap ...])")
    at = parse_at(args.at)
    paths = expand_paths(logs)
    progress = _review_progress("reading")
    try:
        flight = read_flight(logs, progress=progress)  # a directory: unfinished files skipped
    finally:
        _finish(progress)
    roc, roc_error = _roc_or_error(flight)
    summary = summary_of(flight, roc, roc_error=roc_error)
    out_dir = Path(out) if out else _default_out(paths[0])
    written = plot_review(flight, summary, out_dir, at, roc)
    print(format_summary(summary))
    if args.json:
        try:
            Path(args.json).write_text(to_json(summary))
        except OSError as exc:
            raise InputError(f"cannot write --json {args.json}: {exc.strerror or exc}") from None
    print(f"plots in {out_dir}/: " + ", ".join(p.name for p in written)
          + (f"; summary JSON in {args.json}" if args.json else ""))
    return 0


def _recover_cli(bad, good) -> int:
    from replay.reader import recover

    try:
        big = Path(bad).stat().st_size >= PROGRESS_MIN_BYTES
    except OSError:
        big = False  # recover says what is wrong with the file
    progress = _review_progress("recovering") if big else None
    try:
        rep = recover(bad, good, progress=progress)
    finally:
        _finish(progress)
    why = f"reading stopped at: {rep.error}" if rep.error else "the file was complete"
    skipped = (f"; skipped {rep.skipped_records} damaged record(s), {rep.skipped_bytes} "
               f"bytes (first at {rep.first_skip})" if rep.skipped_records else "")
    print(f"recovered {good}: {rep.messages} messages kept ({rep.chunks} chunks, "
          f"{rep.attachments} attachment(s), {rep.metadata} metadata record(s)); dropped "
          f"{rep.dropped_tail_bytes} bytes of damaged tail; {why}{skipped}")
    return 0
