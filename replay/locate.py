"""`avoid locate`: moving targets out of line of sight, from a floor plan and complex profiles.

Input frames are the complex range bins of one antenna (a dataset's ``bins.npy``, or the
``bins`` of a log's RadarFrames). Our simulator and TI's demos take the range FFT with a Hann
window and the kernel ``exp(+2j pi k n / L)`` of a negative beat tone, so a frame's bins are
the conjugate of the model's windowed columns times a path amplitude: ``z = conj(bins[0])``
goes through `avoid.multipath` with ``RangeModel(window="hann")``. Fixed echoes are removed
by `zero_doppler_reject` over blocks of ``--block`` frames; the noise variance of each frame
is estimated from its bins (`estimate_noise_var`); each frame's T-level map (MPF or SLC) is
compared with the chi-square threshold of its cell (nominal with a windowed source, see
`RangeModel.window`), and its local maxima are reported, strongest first.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from avoid.errors import InputError
from avoid.frames import RadarConfig
from avoid.multipath.detect import (
    build_bases,
    chi2_threshold,
    mpf_statistic,
    resolve_paths,
    slc_statistic,
)
from avoid.multipath.localize import localize
from avoid.multipath.plan import load_plan
from avoid.multipath.raytrace import trace_grid, trace_points
from avoid.multipath.received import RangeModel, estimate_noise_var, zero_doppler_reject
from radar_driver.sim.dataset import config_from_dict, load_dataset
from replay.plotting import legend_below, pyplot
from replay.progress import job_progress
from replay.reader import expand_paths, open_log, require_topics

METHODS = ("mpf", "slc")


def frames_of(args) -> tuple[np.ndarray, object, list | None]:
    """(bins [F, N] complex of antenna 0, RadarConfig, truth per frame or None)."""

    if (args.dataset is None) == (not args.logs):
        raise InputError("give either --dataset DIR or a LOG.mcap")
    if args.dataset is not None:
        ds = load_dataset(args.dataset)
        if ds.bins is None:
            raise InputError(f"{args.dataset}: no bins.npy (complex range bins) to locate from")
        meta = ds.meta or {}
        config = config_from_dict(meta["radar_config"]) if "radar_config" in meta else None
        return ds.bins[:, 0, :], config, meta.get("targets")

    rows, config = [], None
    for path in expand_paths(args.logs):
        with open_log(path) as log:
            for m in log.messages(require_topics(log, "RadarFrame", "avoid locate")[:1]):
                frame = m.decode()
                if frame.bins is None:
                    raise InputError(
                        f"{path}: frames without per-antenna bins (log.bins = "
                        "false?): nothing to locate from"
                    )
                rows.append(frame.bins[0])
                config = frame.config
    if not rows:
        raise InputError("no frames in the log(s)")
    return np.stack(rows), config, None


def locate(
    bins: np.ndarray,
    plan,
    config,
    *,
    method: str = "mpf",
    pfa: float = 1e-3,
    block: int = 8,
    n_peaks: int = 3,
    progress=None,
):
    """Localisations of every frame: a list of `avoid.multipath.localize.Localization`."""

    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    z = np.conj(np.asarray(bins, dtype=np.complex128))
    if z.ndim != 2 or z.shape[0] < 1:
        raise InputError(f"bins must be [frames, range bins], got shape {z.shape}")
    model = RangeModel(z.shape[1], float(config.range_resolution_m), window="hann")
    table = trace_grid(plan)
    bases = build_bases(
        resolve_paths(table, model, max_columns=plan.n_columns),
        memory_budget_mb=plan.memory_budget_mb,
    )
    if block > 1:
        z = zero_doppler_reject(z, block=block)
    statistic = mpf_statistic if method == "mpf" else slc_statistic
    t = statistic(bases, z)  # [F, C]
    out = []
    for i in range(z.shape[0]):
        noise_var = estimate_noise_var(z[i])
        lam = chi2_threshold(bases.n_paths, pfa, noise_var=noise_var)
        out.append(localize(t[i], lam, bases, n_peaks=n_peaks))
        if progress is not None:
            progress(i + 1, z.shape[0])
    return out


def errors_m(locs, truth, plan=None) -> np.ndarray:
    """Distance [m] of each frame's estimate to its nearest true target; nan without one, and
    (with ``plan``) where no target is in the plan's area with a traced path to the radar:
    such a target cannot be located, and its frame would only measure noise."""

    out = np.full(len(locs), np.nan)
    for i, (loc, targets) in enumerate(zip(locs, truth or [])):
        if plan is not None and targets:
            xy = np.array([[t["x_m"], t["y_m"]] for t in targets])
            inside = np.all((xy >= plan.area_min_m) & (xy <= plan.area_max_m), axis=1)
            seen = trace_points(plan, xy).count > 0
            targets = [t for t, ok in zip(targets, inside & seen) if ok]
        if loc.best is not None and targets:
            d = [np.hypot(loc.best.x_m - t["x_m"], loc.best.y_m - t["y_m"]) for t in targets]
            out[i] = min(d)
    return out


def plot(locs, plan, truth, path, frame: int | None = None) -> None:
    """The T-level (ambiguity) map of one frame with walls, radar, estimate and truth."""
    plt = pyplot("--plot needs")

    if frame is None:  # the frame of the clearest detection
        ratios = [
            lc.best.t_level / lc.best.threshold if lc.best is not None else -1.0 for lc in locs
        ]
        frame = int(np.argmax(ratios))
    i = frame
    loc = locs[i]
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.set_facecolor("0.85")
    x0, y0 = plan.area_min_m
    x1, y1 = plan.area_max_m
    im = ax.imshow(
        np.maximum(loc.ambiguity_db, -20),
        origin="lower",
        extent=(x0, x1, y0, y1),
        cmap="viridis",
        vmin=-20,
        vmax=0,
    )
    fig.colorbar(im, ax=ax, label="T level [dB re its max]")
    for w in plan.walls:
        ax.plot([w.start_m[0], w.end_m[0]], [w.start_m[1], w.end_m[1]], "k-", lw=2)
    ax.plot(*plan.radar_xy_m, "r^", ms=10, label="radar")
    if loc.best is not None:
        ax.plot(loc.best.x_m, loc.best.y_m, "mx", ms=12, mew=2, label="estimate")
    if truth and truth[i]:
        ax.plot(
            [t["x_m"] for t in truth[i]],
            [t["y_m"] for t in truth[i]],
            "o",
            mfc="none",
            mec="r",
            ms=12,
            mew=2,
            label="truth",
        )
    ends = np.array([p for w in plan.walls for p in (w.start_m, w.end_m)] + [plan.radar_xy_m])
    ax.set_xlim(min(x0, ends[:, 0].min()) - 0.5, max(x1, ends[:, 0].max()) + 0.5)
    ax.set_ylim(min(y0, ends[:, 1].min()) - 0.5, max(y1, ends[:, 1].max()) + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"frame {i}: {loc.criterion} map, estimate and truth")
    legend_below(ax, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_cli(args) -> int:

    plan = load_plan(args.plan)
    bins, config, truth = frames_of(args)
    config = config or RadarConfig()
    if bins.shape[1] != int(config.n_samples):
        raise InputError(
            f"frames of {bins.shape[1]} bins, but the radar config has {config.n_samples} samples"
        )
    with job_progress("locate") as progress:
        locs = locate(
            bins,
            plan,
            config,
            method=args.method,
            pfa=args.pfa,
            block=args.block,
            n_peaks=args.peaks,
            progress=progress,
        )
    doc = {"method": args.method, "frames": []}
    for i, loc in enumerate(locs):
        dets = [
            {"x_m": p.x_m, "y_m": p.y_m, "t_level": p.t_level, "threshold": p.threshold}
            for p in loc.peaks
        ]
        doc["frames"].append({"frame": i, "detections": dets})
    shown = min(len(locs), 10)
    for entry in doc["frames"][:shown]:
        best = entry["detections"][:1]
        text = (
            f"({best[0]['x_m']:.2f}, {best[0]['y_m']:.2f}) m, T/threshold "
            f"{best[0]['t_level'] / best[0]['threshold']:.2f}"
            if best
            else "no cell"
        )
        print(f"frame {entry['frame']}: {text}")
    if len(locs) > shown:
        print(f"... {len(locs) - shown} more frames (--json OUT has them all)")
    err = errors_m(locs, truth, plan)
    if np.isfinite(err).any():
        ok = err[np.isfinite(err)]
        print(
            f"error to the truth: median {np.median(ok):.2f} m, {np.mean(ok <= 0.75):.0%} "
            f"of {ok.size} frames within 0.75 m (frames whose target is in the area with a "
            f"traced path; {len(locs) - ok.size} others)"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    if args.plot:
        plot(locs, plan, truth, args.plot)
        print(f"T-level map: {args.plot}", file=sys.stderr)
    return 0
