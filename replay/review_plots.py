"""The PNGs of `avoid review` (`plot_review`): ``waterfall.png``, ``nearest.png``,
``sectors.png``, ``latency.png`` and, when the log holds labels, ``roc.png``.

Times on every plot are seconds of log time from the first message of the flight; ``--at``
(`parse_at`) picks the times of the sector maps.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from pathlib import Path

import numpy as np

from avoid.errors import InputError
from replay.flight import Flight, RadarTrack
from replay.plotting import legend_below, pyplot
from replay.roc import plot_roc
from replay.summary import OD_GAP_S, nearest_series

__all__ = [
    "parse_at",
    "plot_review",
]

WATERFALL_MAX_COLUMNS = 1500  # longer flights are max-pooled in time to this many columns
WATERFALL_MAX_MARKERS = 60_000  # detections drawn at most (evenly thinned beyond)
WATERFALL_FLOOR_DB = -40.0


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
            raise InputError(
                f"--at: {part!r} is not a time in seconds (give T[,T...], e.g. --at 1.5,3)"
            ) from None
        if not math.isfinite(v) or v < 0:
            raise InputError(f"--at: {part} must be a finite time >= 0 s from the start")
        out.append(v)
    if not out:
        raise InputError("--at: no time given")
    return out


def _plt():
    return pyplot("avoid review's plots need")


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
        t = np.concatenate(
            [t[:n].reshape(-1, k).mean(axis=1), rest_t.mean(keepdims=True) if rest_t.size else []]
        )
        db = np.vstack(
            [db[:n].reshape(-1, k, n_bins).max(axis=1)]
            + ([rest_db.max(axis=0, keepdims=True)] if rest_db.size else [])
        )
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
    fig, axes = plt.subplots(
        len(tracks), 1, figsize=(10, 4.2 * len(tracks)), dpi=100, squeeze=False
    )
    try:
        for ax, tr in zip(axes[:, 0], tracks):
            n_bins = Counter(p.size for p in tr.profiles).most_common(1)[0][0]
            if n_bins == 0:
                ax.axis("off")
                ax.text(
                    0.5,
                    0.5,
                    f"radar {tr.radar_id}: frames without a profile",
                    ha="center",
                    transform=ax.transAxes,
                )
                continue
            rng = (
                tr.range_m
                if tr.range_m is not None and tr.range_m.size == n_bins
                else np.arange(n_bins, dtype=float)
            )
            step = float(rng[1] - rng[0]) if rng.size > 1 else 1.0
            y_edges = np.concatenate([rng - step / 2, [rng[-1] + step / 2]])
            t, db = _waterfall_columns(tr, n_bins)
            x_edges, cols = _mesh_with_gaps(t, db)
            mesh = ax.pcolormesh(
                x_edges,
                y_edges,
                np.ma.masked_invalid(cols.T),
                shading="flat",
                cmap="viridis",
                vmin=WATERFALL_FLOOR_DB,
                vmax=0.0,
                rasterized=True,
            )
            cb = fig.colorbar(mesh, ax=ax, pad=0.01)
            cb.set_label("dB re frame max")
            if tr.det_ranges:
                seq_t = dict(zip(tr.seq, tr.t_s))
                xs = np.concatenate(
                    [
                        np.full(r.size, seq_t.get(s, ts))
                        for s, ts, r in zip(tr.det_seq, tr.det_t_s, tr.det_ranges)
                    ]
                )
                ys = np.concatenate(tr.det_ranges)
                if xs.size > WATERFALL_MAX_MARKERS:
                    pick = np.linspace(0, xs.size - 1, WATERFALL_MAX_MARKERS).astype(int)
                    xs, ys = xs[pick], ys[pick]
                spec = ", ".join(tr.detectors) or "detections"
                ax.scatter(  # filled red with a white rim: legible on every colour of the map
                    xs,
                    ys,
                    s=16,
                    marker="o",
                    facecolors="#ff1f1f",
                    edgecolors="white",
                    linewidths=0.5,
                    alpha=0.95,
                    zorder=3,
                    label=f"detections ({spec})",
                )
                legend_below(ax)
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
        ax.axvspan(
            p["start_s"],
            p["end_s"] if p["end_s"] is not None else end,
            color="#d62728",
            alpha=0.18,
            lw=0,
            label="stale (STATUSTEXT)" if first else None,
        )
        first = False
    first = True
    for g in summary["stale"]["obstacle_distance_gaps"]:
        ax.axvspan(
            g["start_s"],
            g["end_s"],
            facecolor="none",
            edgecolor="#ff7f0e",
            hatch="//",
            lw=0,
            label=f"no OBSTACLE_DISTANCE > {OD_GAP_S * 1e3:.0f} ms" if first else None,
        )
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
            ax.plot(
                [n["t_s"]],
                [n["min_m"]],
                "v",
                color="#d62728",
                ms=8,
                label=f"min {n['min_m']:.2f} m at {n['t_s']:.2f} s",
            )
        ax.set_xlim(0, max(flight.duration_s, 1e-3))
        ax.set_ylim(bottom=0)
        if not np.isfinite(near).any():
            ax.set_ylim(0, 1)
            ax.text(0.5, 0.5, "no obstacle in any map", transform=ax.transAxes, ha="center")
        ax.set_xlabel("time [s from start]")
        ax.set_ylabel("distance [m]")
        ax.set_title(f"Nearest obstacle over time ({n['maps']} maps; gaps: no obstacle)")
        ax.grid(True, alpha=0.4)
        legend_below(ax, ncol=3)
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
    from matplotlib.ticker import FuncFormatter  # (optional: the plot extra)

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
            for k in range(len(at)):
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
                    ax.bar(
                        theta[0] + (starts - 0.5) * inc,
                        np.full(starts.size, r_max),
                        width=widths * inc,
                        bottom=0,
                        align="edge",
                        color=colour,
                        alpha=0.7,
                        edgecolor="none",
                    )
                ax.bar(
                    theta[obst],
                    np.minimum(d[obst], r_max),
                    width=inc,
                    bottom=0,
                    color="#d62728",
                    alpha=0.85,
                    edgecolor="#7f0000",
                    lw=0.4,
                )
                ax.scatter(theta[obst], np.minimum(d[obst], r_max), s=6, color="#7f0000", zorder=3)
                ax.set_ylim(0, r_max)
                ax.yaxis.set_major_formatter(FuncFormatter(lambda r, _: f"{r:g} m"))
                ax.set_rlabel_position(135)
                ax.tick_params(labelsize=8)
                ax.set_xticks(np.deg2rad(np.arange(0, 360, 45)))
                ax.set_xticklabels(["nose", "45", "90 R", "135", "tail", "225", "270 L", "315"])
                near = f", nearest {d[obst].min():.2f} m" if obst.any() else ""
                ax.set_title(
                    f"t = {flight.map_t_s[i]:.2f} s (map seq {flight.map_seq[i]}){near}"
                    if flight.map_seq
                    else f"t = {flight.map_t_s[i]:.2f} s{near}",
                    fontsize=10,
                    pad=14,
                )
            from matplotlib.patches import Patch  # (optional: the plot extra)

            handles = [
                Patch(color="#d62728", label="obstacle: bar to its distance"),
                Patch(color="#c9efc9", label="seen and free (inf)"),
                Patch(color="#b0b0b0", label="not seen (nan)"),
            ]
            fig.legend(handles=handles, loc="lower center", ncol=3, fontsize="small", frameon=False)
            fig.suptitle(
                f"Sector map (body frame, from above; 0 = nose, clockwise; radius 0-{r_max:.0f} m)",
                fontsize=11,
            )
        height = 4.6 * nrows + 0.6
        fig.subplots_adjust(
            left=0.04,
            right=0.96,
            bottom=0.55 / height,
            top=1 - 1.0 / height,
            wspace=0.35,
            hspace=0.3,
        )  # tight_layout is slow on polar axes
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
                ax.hist(
                    np.clip(v, 0, hi),
                    bins=bins,
                    alpha=0.7,
                    label=f"radar {tr.radar_id} ({v.size} frames)",
                )
            lat = summary["latency_ms"]
            for key, style in (("p50", "-"), ("p99", "--")):
                ax.axvline(
                    min(lat[key], hi), color="k", ls=style, lw=1, label=f"{key} {lat[key]:.2f} ms"
                )
            n_over = int(np.count_nonzero(allv > hi))
            if n_over:
                ax.plot(
                    [],
                    [],
                    " ",
                    label=f"{n_over} frame(s) > {hi:.2f} ms in the last bin "
                    f"(max {lat['max']:.2f} ms)",
                )
            ax.set_xlabel("latency, frame arrival to MAVLink sent [ms]")
            ax.set_ylabel("frames")
            ax.set_title("Per-frame latency")
            ax.grid(True, alpha=0.4)
            legend_below(ax, ncol=2)
        fig.tight_layout()
        fig.savefig(os.fspath(path), format="png")
    finally:
        plt.close(fig)


def plot_review(
    flight: Flight, summary: dict, out_dir, at: list[float] | None = None, roc: dict | None = None
) -> list[Path]:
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
            raise InputError(
                f"--at {t:g} s is after the end of the log ({flight.duration_s:.2f} s)"
            )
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
        plot_roc(
            roc,
            dest("roc.png"),
            title=f"ROC of the log, radar {roc.get('radar_id')}: {roc['frames']} labelled "
            f"frames, tolerance {roc['tolerance']} bins",
        )
    return written
