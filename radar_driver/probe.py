"""``avoid probe SOURCE``: read a few frames from any source and show that the radar works."""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from radar_driver.source import SourceError, make_source, range_gates


def probe(spec: str, n_frames: int = 10, timeout_s: float = 5.0):
    """Open ``spec``, read up to ``n_frames`` frames; return (source, frames, status,
    arrival times of the frames as read here [s since the reading began, after the open]).

    Raises `SourceError` when the spec is bad, the source cannot be opened, or no frame at all
    arrives within ``timeout_s`` (the message carries the source's status; the exception's
    ``status`` is its `as_dict`, or None when it never opened).
    """
    if n_frames < 1:
        raise SourceError(f"--frames must be >= 1, got {n_frames}")
    src = make_source(spec)
    frames, arrivals = [], []
    try:
        with src:
            began = time.monotonic()
            deadline = began + timeout_s
            while len(frames) < n_frames and not src.exhausted:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                frame = src.read_frame(min(left, 1.0))
                if frame is not None:
                    frames.append(frame)
                    arrivals.append(time.monotonic() - began)
                    deadline = time.monotonic() + timeout_s  # each frame restarts the wait
            status = src.status
    except SourceError as exc:
        exc.status = None
        raise
    if not frames:
        detail = f" ({status.last_error})" if status.last_error else ""
        exc = SourceError(
            f"{spec}: no frame within {timeout_s:g} s, status {status.state.value}{detail}"
        )
        exc.status = status.as_dict()
        raise exc
    return src, frames, status, arrivals


def _rate(times_s, what: str) -> str:
    dt = np.diff(times_s)
    period = float(np.median(dt))
    if period <= 0:
        return f"- ({what}: the frames share one time stamp)"
    return (
        f"{1.0 / period:.2f} Hz {what} over {len(times_s)} frames (period "
        f"{period * 1e3:.1f} ms, jitter {np.std(dt) * 1e3:.1f} ms)"
    )


def _delivered(arrivals_s, stamped_hz: float | None) -> str:
    """The rate the frames came at here: frames over the wall time of the reading (from its
    start, after the open, to the last frame), and how it compares with the stamps' rate."""
    n, wall = len(arrivals_s), float(arrivals_s[-1])
    if wall <= 0:
        return f"- ({n} frames at once)"
    rate = n / wall
    text = f"{rate:.2f} Hz as read here: {n} frames in {wall:.2f} s"
    if stamped_hz and abs(rate - stamped_hz) > 0.05 * stamped_hz:
        text += f", {rate / stamped_hz:.2g} x the rate on the radar's clock"
    return text


def summary(spec: str, frames, status, arrivals_s=None) -> str:
    """What `avoid probe` prints: the frame rate on the radar's own stamps and, with
    ``arrivals_s`` (s since the reading began), the rate the frames were actually delivered
    at here (`_delivered`)."""
    cfg = frames[0].config
    lines = [f"source      {spec}", f"status      {status.state.value}"]
    stamps_s = np.array([f.t_sample_ns for f in frames]) / 1e9
    if len(frames) > 1:
        lines.append("frame rate  " + _rate(stamps_s, "on the radar's clock"))
    else:
        lines.append("frame rate  - (one frame)")
    if arrivals_s is not None and len(arrivals_s):
        period = float(np.median(np.diff(stamps_s))) if len(frames) > 1 else 0.0
        stamped_hz = 1.0 / period if period > 0 else None
        lines.append("delivered   " + _delivered(arrivals_s, stamped_hz))
    bins = frames[0].bins
    lines.append(
        f"range bins  {frames[0].profile.size} x {cfg.range_resolution_m * 100:.2f} cm "
        f"= 0 .. {cfg.range_resolution_m * (frames[0].profile.size - 1):.2f} m"
    )
    lines.append(
        f"antennas    {cfg.n_rx} RX x {cfg.n_tx} TX"
        + (
            f", per-antenna bins {bins.shape[0]} x {bins.shape[1]}"
            if bins is not None
            else ", no per-antenna bins"
        )
    )
    gates = range_gates(spec)
    lines.append(
        f"range gates {gates.describe(cfg.range_resolution_m, frames[0].profile.size)}"
        f": {gates.why} (radar.gate_near_bins, radar.gate_far_bins)"
    )
    last = np.asarray(frames[-1].profile)
    peak = int(np.argmax(last))
    lines.append(
        f"strongest   bin {peak} ({peak * cfg.range_resolution_m:.2f} m) in the last frame"
    )
    inside = last[gates.near_bins : last.size - gates.far_bins]
    if (gates.near_bins or gates.far_bins) and inside.size:
        top = gates.near_bins + int(np.argmax(inside))
        if top != peak:
            lines.append(
                f"            bin {top} ({top * cfg.range_resolution_m:.2f} m) "
                "between the range gates"
            )
    c = status.as_dict()
    lines.append(
        "counters    "
        + ", ".join(f"{k} {v}" for k, v in c.items() if k not in ("state", "last_error"))
    )
    if status.last_error:
        lines.append(f"last error  {status.last_error}")
    return "\n".join(lines)


def to_json(frames, status, spec: str | None = None) -> dict:
    out = {"status": status.as_dict(), "frames": []}
    if spec is not None:
        gates = range_gates(spec)
        out["range_gates"] = {"near_bins": gates.near_bins, "far_bins": gates.far_bins}
    for f in frames:
        item = {
            "seq": int(f.seq),
            "t_sample_ns": int(f.t_sample_ns),
            "profile": [float(v) for v in f.profile],
        }
        if f.bins is not None:
            item["bins_re"] = np.real(f.bins).astype(float).tolist()
            item["bins_im"] = np.imag(f.bins).astype(float).tolist()
        out["frames"].append(item)
    return out


def _write_json(path: str, doc: dict) -> None:
    try:
        with open(path, "w") as fh:
            json.dump(doc, fh)
    except OSError as exc:
        raise SourceError(f"cannot write --json {path}: {exc.strerror or exc}") from None


def run_cli(args) -> int:
    try:
        _, frames, status, arrivals = probe(args.source, args.frames, args.timeout)
    except SourceError as exc:
        if args.json:  # the failure too, for a script that asked for JSON
            _write_json(
                args.json, {"error": str(exc), "status": getattr(exc, "status", None), "frames": []}
            )
        raise
    print(summary(args.source, frames, status, arrivals))
    if args.json:
        _write_json(args.json, to_json(frames, status, args.source))
        print(f"wrote {len(frames)} frames to {args.json}", file=sys.stderr)
    return 0
