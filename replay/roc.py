"""``avoid roc``: the inputs (flight logs, ``--dataset``, ``--profiles``/``--labels``), the
table, the JSON and the plot of ROC scoring; the metric itself (section V-B of Safa et al. 2021:
matching, the threshold sweep, P_D and P_FA) is `avoid.roc`.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from avoid import detectors, wire
from avoid.detectors.thresholds import ThresholdError, calibrated_threshold
from avoid.errors import DatasetError, InputError
from avoid.roc import check_labels, evaluate
from radar_driver.sim.dataset import load_dataset, load_npy
from replay.plotting import legend_below, pyplot
from replay.progress import job_progress
from replay.reader import LogError, expand_paths, open_log, parse_frame, require_topics


def plot_roc(result: dict, path, log_x: bool = False, title: str | None = None) -> None:
    """Draw the ROC curves of an `evaluate` result to a PNG, as the figures of Safa et al. 2021.

    P_D against P_FA, one line with markers per detector, grid; the P_FA axis spans 0..0.02
    (linear) or 1e-4..1 (``log_x``). A detector's ``operating_point`` (the threshold the
    service flies with) is a large star in its colour. The legend sits below the axes, so it
    never covers a curve. matplotlib is imported lazily with the Agg backend; `InputError` when
    it is missing.
    """
    plt = pyplot("--plot needs")
    n = len(result["detectors"])
    fig, ax = plt.subplots(figsize=(6.4, 5.0 + 0.22 * n), dpi=100)
    try:
        markers = "osD^v<>px*h"
        for i, det in enumerate(result["detectors"]):
            pts = sorted(det["points"], key=lambda p: -p["threshold"])
            (line,) = ax.plot(
                [p["pfa"] for p in pts],
                [p["pd"] for p in pts],
                marker=markers[i % 11],
                markersize=3,
                linewidth=1.2,
                label=det["spec"],
            )
            op = det.get("operating_point")
            if op is not None:
                ax.plot(
                    [op["pfa"]],
                    [op["pd"]],
                    marker="*",
                    markersize=15,
                    color=line.get_color(),
                    markeredgecolor="black",
                    linestyle="none",
                    zorder=5,
                    label=f"{det['spec']} as the service flies it (threshold "
                    f"{op['threshold']:.4g}: P_D {op['pd']:.2f}, P_FA {op['pfa']:.2g})",
                )
        if log_x:
            ax.set_xscale("log")
            ax.set_xlim(1e-4, 1.0)
        else:
            ax.set_xlim(0.0, 0.02)
        ax.set_ylim(0.0, 1.02)
        ax.set_xlabel("$P_{FA}$ (false alarms per bin)")
        ax.set_ylabel("$P_D$ (labels detected)")
        ax.set_title(
            title
            or f"ROC, {result['frames']} frames x {result['bins']} bins, "
            f"tolerance {result['tolerance']} bins",
            fontsize=10,
        )
        ax.grid(True, which="both", alpha=0.4)
        legend_below(ax)
        fig.tight_layout()
        fig.savefig(os.fspath(path), format="png")
    finally:
        plt.close(fig)


#: detector.pfa's default: the rate the service's calibrated thresholds mean
SERVICE_PFA = 1e-3


def service_thresholds(specs, noise: str = "exponential") -> list[float | None]:
    """The threshold the service would fly each spec with at `SERVICE_PFA` on ``noise``
    (`avoid.detectors.thresholds.calibrated_threshold`), None for a spec it cannot calibrate."""
    out = []
    for spec in specs:
        try:
            out.append(calibrated_threshold(spec, SERVICE_PFA, noise))
        except ThresholdError:
            out.append(None)
    return out


def format_operating(result: dict, how: str) -> str:
    """One line per detector: P_D and P_FA at its operating point, or why it has none."""
    rows = [f"as the service flies them ({how}):"]
    width = max(len(d["spec"]) for d in result["detectors"])
    for det in result["detectors"]:
        op = det.get("operating_point")
        rows.append(
            f"  {det['spec']:<{width}}  "
            + (
                f"threshold {op['threshold']:.4g}: P_D {op['pd']:.3f} at P_FA {op['pfa']:.2g}"
                if op
                else "no calibrated threshold (give detector.threshold)"
            )
        )
    return "\n".join(rows)


def load_log_inputs(paths, progress=None) -> tuple[np.ndarray, list[np.ndarray], dict]:
    """Profiles and labels of every labelled frame of flight logs, for `evaluate`.

    A frame is scored when its log has a Labels message for it (same radar, ``seq`` and
    ``t_sample_ns``, so that flights whose sequence numbers overlap stay apart):
    the simulator's truth or a reviewer's; frames without one are left out (unlabelled is not
    "no obstacle"). Only the profile of each RadarFrame is decoded.

    Parameters
    ----------
    paths : list of path
        MCAP logs (directories: their ``*.mcap`` files), any number of flights.
    progress : callable(done_files, total_files), optional

    Returns
    -------
    profiles : numpy.ndarray
        float32 [frames, bins].
    labels : list of numpy.ndarray
        Checked bin indexes per frame (`check_labels`).
    info : dict
        ``logs``, ``frames_read``, ``frames_labelled``.

    Raises
    ------
    replay.reader.LogError
        An unreadable log, a log without frames or without any labels, or logs whose frames
        have different numbers of bins.
    """

    files = expand_paths(paths)
    rows: list[np.ndarray] = []
    labs: list[np.ndarray] = []
    frames_read = 0
    profiles_by_key: dict[tuple[str, int, int], np.ndarray] = {}  # (radar, seq, stamp)
    found: list[tuple[tuple[str, int, int], np.ndarray]] = []
    for i, path in enumerate(files):
        with open_log(path) as log:
            frame_topics = require_topics(log, "RadarFrame", "avoid roc")
            labels_topics = {t.rsplit("/", 1)[0] + "/labels" for t in frame_topics}
            if not labels_topics & set(log.topics):
                raise LogError(
                    f"{path}: no labels channel (avoid/radar/<id>/labels); add "
                    "labels with: avoid review LOG --label LABELS --out LABELED.mcap"
                )
            for m in log.messages(frame_topics + sorted(labels_topics & set(log.topics))):
                radar = m.topic.rsplit("/", 2)[-2]
                if m.message_type == "RadarFrame":
                    pb = parse_frame(m.payload, f"{path}: {m.topic}")
                    key = (radar, pb.seq, pb.t_sample_ns)
                    profiles_by_key[key] = np.array(pb.profile, np.float32)
                    frames_read += 1
                else:
                    lab = wire.decode("Labels", m.payload)
                    key = (radar, lab.seq, lab.t_sample_ns)
                    found.append((key, np.asarray(lab.bins, np.int64)))
        if progress is not None:
            progress(i + 1, len(files))
    for k, lab in found:  # over all files: a rotation may fall between a frame and its labels
        profile = profiles_by_key.get(k)
        if profile is not None:
            rows.append(profile)
            labs.append(lab)
    if not rows:
        raise LogError(f"no labelled frames in {len(files)} log(s) ({frames_read} frames read)")
    sizes = {r.size for r in rows}
    if len(sizes) > 1:
        raise LogError(
            f"frames of different sizes ({sorted(sizes)} bins) cannot be scored "
            "together; give logs of one radar configuration"
        )
    profiles = np.stack(rows)
    return (
        profiles,
        check_labels(labs, *profiles.shape),
        {"logs": len(files), "frames_read": frames_read, "frames_labelled": len(rows)},
    )


def load_roc_inputs(args) -> tuple[np.ndarray, list[np.ndarray]]:
    """Profiles and checked labels from logs, ``--profiles/--labels`` or ``--dataset``.

    ``--dataset DIR`` goes through `radar_driver.sim.dataset.load_dataset` (its checks and
    messages); the pair is loaded here with the same checks; logs by `load_log_inputs`.
    """
    pair = (args.profiles is not None, args.labels is not None)
    logs = getattr(args, "logs", None) or []
    if logs:
        if any(pair) or args.dataset is not None:
            raise InputError("give log files, or --dataset DIR, or --profiles P --labels L")

        with job_progress("roc: reading", unit="log") as progress:
            profiles, labels, info = load_log_inputs(logs, progress)
        print(
            f"{info['frames_labelled']} labelled frames of {info['frames_read']} in "
            f"{info['logs']} log(s)",
            file=sys.stderr,
        )
        return profiles, labels
    if args.dataset is not None:
        if any(pair):
            raise InputError("give either --dataset DIR or --profiles P --labels L, not both")

        dataset = load_dataset(args.dataset)
        return dataset.profiles, check_labels(dataset.labels, *dataset.profiles.shape)
    if not all(pair):
        raise InputError("give log files, --profiles P and --labels L together, or --dataset DIR")
    profiles_path, labels_path = Path(args.profiles), Path(args.labels)
    profiles = load_npy(profiles_path, "--profiles")
    labels = load_npy(labels_path, "--labels")
    if profiles.ndim != 2 or profiles.size == 0:
        raise DatasetError(
            f"{profiles_path}: profiles must be a non-empty [frames, bins] array, "
            f"got shape {profiles.shape}"
        )
    if not np.issubdtype(profiles.dtype, np.number) or np.iscomplexobj(profiles):
        raise DatasetError(f"{profiles_path}: profiles must be real numbers, got {profiles.dtype}")
    if labels.ndim == 0:
        raise DatasetError(f"{labels_path}: labels must hold one array per frame")
    try:
        labs = check_labels(labels, *profiles.shape)
    except InputError as exc:
        raise DatasetError(f"{labels_path}: {exc}") from None
    return profiles, labs


def format_table(result: dict) -> str:
    """The human table of ``avoid roc``: one row per spec, P_D at each P_FA level."""
    levels = list(result["detectors"][0]["pd_at_pfa"]) if result["detectors"] else []
    width = max([len("detector")] + [len(d["spec"]) for d in result["detectors"]])
    head = f"{'detector':<{width}}  " + "  ".join(f"PD@PFA<={lv:<7}" for lv in levels)
    rows = [head, "-" * len(head)]
    obstacle = result.get("level") == "obstacle"
    if obstacle:
        fpf = list(result["detectors"][0]["pd_at_false_per_frame"]) if result["detectors"] else []
        rows[0] += "  " + "  ".join(f"PD@false/frame<={lv:<4}" for lv in fpf)
        rows[1] = "-" * len(rows[0])
    for det in result["detectors"]:
        cells = [("-" if v is None else f"{v:.3f}") for v in det["pd_at_pfa"].values()]
        if obstacle:
            cells += [
                ("-" if v is None else f"{v:.3f}") for v in det["pd_at_false_per_frame"].values()
            ]
        widths = [15] * len(det["pd_at_pfa"]) + [20] * (len(cells) - len(det["pd_at_pfa"]))
        rows.append(
            f"{det['spec']:<{width}}  " + "  ".join(f"{c:<{w}}" for c, w in zip(cells, widths))
        )
    what = "obstacles (runs of detected bins -> one per local maximum)" if obstacle else "bins"
    rows.append(
        f"{result['frames']} frames x {result['bins']} bins, tolerance "
        f"{result['tolerance']} bins, scored on {what}; '-' = no threshold reaches "
        "that level"
    )
    return "\n".join(r.rstrip() for r in rows)


def run_cli(args) -> int:
    """``avoid roc``: load, evaluate, print the table, write the JSON and the PNG when asked."""
    for spec in args.detector:
        detectors.parse_spec(spec)  # an unknown detector fails before any file is read
    profiles, labels = load_roc_inputs(args)
    level = getattr(args, "level", "bin")
    with job_progress("roc") as progress:
        result = evaluate(
            profiles,
            labels,
            args.detector,
            args.tolerance,
            level=level,
            operating=service_thresholds(args.detector) if level == "bin" else None,
            progress=progress,
        )
    print(format_table(result))
    if level == "bin":
        print(format_operating(result, f"the calibrated threshold for pfa {SERVICE_PFA:g}"))
    if args.json:
        # the document of DESIGN.md, exactly: the operating points are for the table and plot
        doc = {
            **result,
            "detectors": [
                {k: v for k, v in d.items() if k != "operating_point"} for d in result["detectors"]
            ],
        }
        try:
            Path(args.json).write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        except OSError as exc:
            raise InputError(f"cannot write --json {args.json}: {exc.strerror}") from None
    if args.plot:
        try:
            plot_roc(result, args.plot)
        except OSError as exc:
            raise InputError(f"cannot write --plot {args.plot}: {exc.strerror}") from None
    return 0


__all__ = [
    "format_operating",
    "format_table",
    "load_roc_inputs",
    "plot_roc",
    "run_cli",
    "service_thresholds",
]
