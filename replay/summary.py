"""The summary of a flight for `avoid review`: `summary_of` a `replay.flight.Flight`,
`summarize` log files, `format_summary` (the printed text) and `to_json`.

Stale periods are read from the STATUSTEXT packets the bridge sent (their text,
`mavlink.bridge.STALE_TEXT` / `FRESH_TEXT`, decoded with pymavlink); gaps of more than
`OD_GAP_S` between OBSTACLE_DISTANCE sends while frames kept arriving are reported beside
them, as a cross-check that needs no STATUSTEXT. When the log holds labels, `roc_of` scores
them (P_D at the P_FA levels of `avoid roc`).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from avoid import detectors
from avoid.errors import InputError
from avoid.roc import evaluate
from mavlink.bridge import FRESH_TEXT, STALE_TEXT
from replay.flight import Flight, RadarTrack, read_flight

__all__ = [
    "BASELINE_SPEC",
    "OD_GAP_S",
    "format_summary",
    "nearest_series",
    "od_gaps",
    "roc_of",
    "stale_periods",
    "summarize",
    "summary_of",
    "to_json",
]

BASELINE_SPEC = "os:k=0.7"  # the ROC baseline scored beside the log's own detector(s)
OD_GAP_S = 0.3  # an OBSTACLE_DISTANCE gap longer than this while frames arrive is reported
ROC_TOLERANCE = 5  # bins, as `avoid roc`
ROC_MAX_FRAMES = 5000  # labelled frames scored at most (evenly spaced beyond)


def _percentiles(values) -> dict | None:
    a = np.asarray(values, np.float64)
    if a.size == 0:
        return None
    p50, p90, p99 = np.percentile(a, [50, 90, 99])
    return {
        "p50": float(p50),
        "p90": float(p90),
        "p99": float(p99),
        "max": float(a.max()),
        "frames": int(a.size),
    }


def _frame_rate(tr: RadarTrack) -> float | None:
    if len(tr.seq) < 2:
        return None
    span = (tr.t_sample_ns[-1] - tr.t_sample_ns[0]) / 1e9
    if span <= 0:
        span = tr.t_s[-1] - tr.t_s[0]
    return (len(tr.seq) - 1) / span if span > 0 else None


def _logged_rate(tr: RadarTrack) -> float | None:
    """The rate the frames were logged at (their log times), the rate actually delivered."""
    if len(tr.t_s) < 2 or tr.t_s[-1] <= tr.t_s[0]:
        return None
    return (len(tr.t_s) - 1) / (tr.t_s[-1] - tr.t_s[0])


def _rate_text(stamped_hz: float | None, logged_hz: float | None) -> str:
    """The logged (delivered) rate, with the stamps' rate beside it when they differ by more
    than 5 % (a source that could not keep up with its own clock, a replay at another speed)."""
    if logged_hz is None or stamped_hz is None:
        return f"{_f(logged_hz if stamped_hz is None else stamped_hz, '.1f')} Hz"
    if abs(logged_hz - stamped_hz) <= 0.05 * stamped_hz:
        return f"{logged_hz:.1f} Hz"
    return f"{logged_hz:.1f} Hz as logged ({stamped_hz:.1f} Hz on the radar's stamps)"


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
                out.append(
                    {
                        "start_s": float(a),
                        "end_s": float(b),
                        "duration_s": float(b - a),
                        "frames_inside": int(inside),
                    }
                )
    return out


def _roc_track(flight: Flight) -> RadarTrack | None:
    tracks = [tr for tr in flight.radars.values() if tr.labels and tr.seq]
    return max(tracks, key=lambda tr: len(tr.labels)) if tracks else None


def flown_threshold(flight: Flight) -> tuple[str, float] | None:
    """(detector spec, threshold) the service flew with, from the log's effective config (its
    threshold resolved at start), or None when the log has no config or no finite threshold."""
    if not flight.config_toml:
        return None
    try:
        section = tomllib.loads(flight.config_toml).get("detector", {})
        spec, threshold = detectors.parse_spec(section["spec"]).text, float(section["threshold"])
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError, InputError):
        return None
    return (spec, threshold) if math.isfinite(threshold) else None


def roc_of(
    flight: Flight, extra_specs: Iterable[str] = (BASELINE_SPEC,), tolerance: int = ROC_TOLERANCE
) -> dict | None:
    """`avoid.roc.evaluate` of the labelled frames of the radar with the most labels, for the
    log's detector spec(s) and ``extra_specs``; None without labels.

    Profiles and labels are matched by frame seq; frames without a Labels message are left
    out (unlabelled, not "no obstacle"); only frames of the most common profile length count;
    more than `ROC_MAX_FRAMES` labelled frames are thinned to that many, evenly spaced.
    Adds ``"radar_id"`` and ``"labelled_frames"`` (before thinning) to the result.
    """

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
        except Exception:  # noqa: BLE001 (a spec of another version: skip it, score the rest)
            continue
        if text not in specs:
            specs.append(text)
    if not specs:
        return None
    flown = flown_threshold(flight)
    result = evaluate(
        np.vstack(rows),
        labs,
        specs,
        tolerance,
        operating=[flown[1] if flown and flown[0] == s else None for s in specs],
    )
    result["radar_id"] = tr.radar_id
    result["labelled_frames"] = labelled
    return result


def summary_of(flight: Flight, roc: dict | None = None, *, roc_error: str | None = None) -> dict:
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
            "logged_rate_hz": _logged_rate(tr),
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
        nearest = {
            "min_m": float(near[i]),
            "t_s": float(t[i]),
            "maps": int(near.size),
            "maps_without_obstacle": int(np.count_nonzero(np.isnan(near))),
        }
    else:
        nearest = {
            "min_m": None,
            "t_s": None,
            "maps": int(near.size),
            "maps_without_obstacle": int(near.size),
        }
    sources = Counter()
    for tr in flight.radars.values():
        sources.update(tr.label_sources)
    labelled = sum(r["labelled_frames"] for r in radars.values())
    warnings = [
        f"{tt:.1f} s {lvl}: {txt}"
        for tt, lvl, txt in flight.status_lines
        if lvl not in ("info", "debug", "")
    ]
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
        "statustext": [
            {"t_s": tt, "severity": sev, "text": txt} for tt, sev, txt in flight.statustext
        ],
        "stale": {
            "method": "STATUSTEXT stale/fresh packets in avoid/mavlink/tx",
            "periods": stale_periods(flight),
            "obstacle_distance_gaps": od_gaps(flight),
            "gap_threshold_s": OD_GAP_S,
        },
        "labels": {"frames_labelled": labelled, "frames": frames, "sources": dict(sources)},
        "status": {
            "lines": len(flight.status_lines),
            "last": flight.status_lines[-1][2] if flight.status_lines else None,
            "warnings": warnings[:20],
        },
        "vehicle_states": flight.vehicle_states,
        "radars": radars,
        "roc": None,
        "roc_error": roc_error,
    }
    if roc is not None:
        out["roc"] = {
            "radar_id": roc.get("radar_id"),
            "frames": roc["frames"],
            "labelled_frames": roc.get("labelled_frames", roc["frames"]),
            "bins": roc["bins"],
            "tolerance": roc["tolerance"],
            "detectors": [
                {
                    "spec": d["spec"],
                    "pd_at_pfa": d["pd_at_pfa"],
                    **({"operating_point": d["operating_point"]} if "operating_point" in d else {}),
                }
                for d in roc["detectors"]
            ],
        }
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
    name = Path(files[0]).name + (f" (+{more} more file{'s' if more > 1 else ''})" if more else "")
    lines = [
        f"flight   {name}: {_f(s['duration_s'], '.1f')} s, {s['messages']} messages, "
        f"software {s['software_version'] or '?'}"
    ]
    radar_bits = []
    for rid, r in s["radars"].items():
        radar_bits.append(
            f"{rid}: {r['frames']} frames at "
            f"{_rate_text(r['frame_rate_hz'], r.get('logged_rate_hz'))}, "
            f"{r['dropped_frames']} dropped ({r['frame_seq_gaps']} gap(s)), "
            f"{r['bins']} bins"
        )
    src = f" [{s['radar_source']}]" if s.get("radar_source") else ""
    lines.append("radar    " + "; ".join(radar_bits) + src)
    lines.append(f"detector {', '.join(s['detectors']) or '?'}")
    dpf = s["detections_per_frame"]
    if dpf:
        lines.append(f"detections per frame: mean {dpf['mean']:.1f}, max {dpf['max']}")
    lat = s["latency_ms"]
    if lat:
        lines.append(
            f"latency  p50 {lat['p50']:.2f} ms, p90 {lat['p90']:.2f} ms, "
            f"p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms ({lat['frames']} frames)"
        )
    else:
        lines.append("latency  - (no FrameTiming)")
    n = s["nearest_obstacle"]
    if n["min_m"] is not None:
        lines.append(
            f"nearest  {n['min_m']:.2f} m at {n['t_s']:.2f} s ({n['maps']} maps, "
            f"{n['maps_without_obstacle']} without an obstacle)"
        )
    else:
        lines.append(f"nearest  no obstacle in {n['maps']} maps")
    sent = s["mavlink_sent"]
    lines.append(
        "mavlink  "
        + (
            ", ".join(f"{k} {v}" for k, v in sorted(sent.items(), key=lambda kv: -kv[1]))
            or "nothing sent"
        )
    )
    st = s["stale"]
    per = st["periods"]
    per_txt = ", ".join(f"{p['start_s']:.2f}-{_f(p['end_s'], '.2f', 'end')} s" for p in per)
    lines.append(f"stale    {len(per)} period(s) by STATUSTEXT" + (f": {per_txt}" if per else ""))
    gaps = st["obstacle_distance_gaps"]
    if gaps:
        gap_txt = ", ".join(f"{g['start_s']:.2f}-{g['end_s']:.2f} s" for g in gaps[:6])
        more = f" (+{len(gaps) - 6})" if len(gaps) > 6 else ""
        limit_ms = st["gap_threshold_s"] * 1e3
        lines.append(
            f"         {len(gaps)} OBSTACLE_DISTANCE gap(s) > {limit_ms:.0f} ms while "
            f"frames arrived: {gap_txt}{more}"
        )
    bad = {t: g for t, g in s["sequence_gaps"].items() if g["gaps"] or g["backwards"]}
    if bad:
        for k, (t, g) in enumerate(bad.items()):
            lines.append(
                ("seq gaps " if k == 0 else " " * 9)
                + f"{t}: {g['gaps']} gap(s), {g['missing']} missing"
                + (f", went back {g['backwards']} time(s)" if g["backwards"] else "")
            )
    else:
        lines.append(f"seq gaps none ({len(s['sequence_gaps'])} topics)")
    lab = s["labels"]
    if lab["frames_labelled"]:
        srcs = ", ".join(f"{k} {v}" for k, v in lab["sources"].items())
        lines.append(f"labels   {lab['frames_labelled']} of {lab['frames']} frames ({srcs})")
    else:
        lines.append("labels   none")
    if s["status"]["warnings"]:
        lines.append(
            f"status   {len(s['status']['warnings'])} warning(s), first: "
            f"{s['status']['warnings'][0]}"
        )
    roc = s.get("roc")
    if s.get("roc_error"):
        lines.append(f"ROC      not scored: {s['roc_error']}")
    if roc:
        levels = list(roc["detectors"][0]["pd_at_pfa"]) if roc["detectors"] else []
        width = max(len(d["spec"]) for d in roc["detectors"])
        thinned = (
            f" (evenly spaced of {roc['labelled_frames']})"
            if roc["labelled_frames"] > roc["frames"]
            else ""
        )
        lines.append(
            f"ROC      radar {roc['radar_id']}, {roc['frames']} labelled frames"
            f"{thinned}, tolerance {roc['tolerance']} bins; P_D at P_FA <= " + " / ".join(levels)
        )
        for d in roc["detectors"]:
            vals = "  ".join(_f(v, ".3f") for v in d["pd_at_pfa"].values())
            lines.append(f"         {d['spec']:<{width}}  {vals}")
            op = d.get("operating_point")
            if op:
                lines.append(
                    f"         {'':<{width}}  as flown (threshold {op['threshold']:.4g}): "
                    f"P_D {op['pd']:.3f} at P_FA {op['pfa']:.2g}"
                )
    return "\n".join(lines)
