"""``avoid roc``: the inputs (flight logs, ``--dataset``, ``--profiles``/``--labels``), the
table, the JSON and the plot of ROC scoring; the metric itself (section V-B of Safa et al. 2021:
matching, the threshold sweep, P_D and P_FA) is `avoid.roc`.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
import threading
import uuid
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avoid import detectors, wire, wire_kernel
from avoid import roc_parts as rp
from avoid.detectors.thresholds import ThresholdError, calibrated_threshold
from avoid.errors import DatasetError, InputError
from avoid.roc import (
    check_labels,
    checked_flat_labels,
    evaluate,
    obstacle_counts,
    obstacle_points,
    pd_at_false_per_frame,
    pd_at_pfa,
)
from radar_driver.sim.dataset import load_dataset, load_npy
from replay.fleet import SerialEngine, engine_of, fleet_files, merged_distinct
from replay.plotting import legend_below, pyplot
from replay.progress import job_progress
from replay.reader import (
    LogError,
    ReadBuffers,
    expand_paths,
    open_log,
    parse_frame,
    require_topics,
)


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


@dataclass(frozen=True)
class LogFrames:
    """What one log gives ``avoid roc`` before the logs are joined (`read_log_frames`):
    picklable, it holds no other log, so logs can be read apart and joined later
    (`join_log_frames`) with the same result as reading them together.

    Attributes
    ----------
    path : str
    frame_keys : list of (radar, seq, t_sample_ns)
        Every RadarFrame of the log, in file order.
    profiles : numpy.ndarray or list of numpy.ndarray
        Their profiles, float32 [frames, bins] (a list of 1-D arrays when they differ in size).
    label_keys : list of (radar, seq, t_sample_ns)
        Every Labels message, in file order.
    label_bins : numpy.ndarray
        int64, their bins concatenated; message i holds ``label_bins[label_offsets[i]:
        label_offsets[i + 1]]``, as logged (not sorted).
    label_offsets : numpy.ndarray
        int64 [len(label_keys) + 1].
    """

    path: str
    frame_keys: list
    profiles: object
    label_keys: list
    label_bins: np.ndarray
    label_offsets: np.ndarray

    @property
    def frames_read(self) -> int:
        return len(self.frame_keys)


#: the buffers of the last log read by this thread (`replay.reader.ReadBuffers`), kept up to
#: this size for the next one: new buffers of many megabytes cost more in page faults than
#: reading into them does
SCRATCH_BYTES = 256 << 20
_SCRATCH = threading.local()


def read_log_frames(path) -> LogFrames:
    """The RadarFrame profiles and the Labels of one log (`LogFrames`), in file order.

    Only the chunks of those channels are read, a window of them at a time (whatever the size
    of the log), decompressed into one buffer and walked in C (`replay.reader.FlightLog.
    span_windows`); of each message only its keys, its profile
    and its bins are read, from the payloads' bytes where they lie, all the log's at once
    (`avoid.wire_kernel.scan_spans`: the field walk in C, else numpy's, the same results); a
    payload not in the plain form is parsed by protobuf, which also judges a corrupt one.
    `LogError` for an unreadable log, a payload that does not parse, or a log without a
    RadarFrame or a labels channel.
    """
    with open_log(path) as log:
        frame_topics = require_topics(log, "RadarFrame", "avoid roc")
        labels_topics = {t.rsplit("/", 1)[0] + "/labels" for t in frame_topics}
        if not labels_topics & set(log.topics):
            raise LogError(
                f"{path}: no labels channel (avoid/radar/<id>/labels); add "
                "labels with: avoid review LOG --label LABELS --out LABELED.mcap"
            )
        topics = frame_topics + sorted(labels_topics & set(log.topics))
        buffers = getattr(_SCRATCH, "buffers", None) or ReadBuffers()
        _SCRATCH.buffers = None  # not shared while in use
        frames, labels = [], []
        for spans in log.span_windows(topics, buffers):  # what a window gives is copied out
            frame_ids = [cid for cid, topic in spans.topic_of.items() if topic in frame_topics]
            is_frame = np.isin(spans.channel, frame_ids)
            frames.append(_frames_of(path, spans, np.flatnonzero(is_frame)))
            labels.append(_labels_of(spans, np.flatnonzero(~is_frame)))
    if buffers.nbytes <= SCRATCH_BYTES:
        _SCRATCH.buffers = buffers  # nothing read from them outlives this call
    frame_keys, profiles = _joined_frames(frames)
    label_keys, label_bins, label_offsets = _joined_labels(labels)
    return LogFrames(str(path), frame_keys, profiles, label_keys, label_bins, label_offsets)


def _joined_frames(windows: list) -> tuple[list, object]:
    """The keys and profiles of `_frames_of` of a log's windows, one after the other."""
    if len(windows) == 1:
        return windows[0]
    keys = [k for w_keys, _ in windows for k in w_keys]
    arrays = [p for _, p in windows if len(p)]
    if not arrays:
        return keys, np.zeros((0, 0), dtype=np.float32)
    if all(isinstance(p, np.ndarray) for p in arrays) and len({p.shape[1] for p in arrays}) == 1:
        return keys, np.concatenate(arrays)
    return keys, [np.asarray(row) for p in arrays for row in p]


def _joined_labels(windows: list) -> tuple[list, np.ndarray, np.ndarray]:
    """The keys, bins and offsets of `_labels_of` of a log's windows, one after the other."""
    if len(windows) == 1:
        return windows[0]
    keys = [k for w_keys, _, _ in windows for k in w_keys]
    bins = np.concatenate([b for _, b, _ in windows])
    shifts = np.cumsum([0] + [o[-1] for _, _, o in windows[:-1]])
    offsets = np.concatenate([[0]] + [o[1:] + shift for (_, _, o), shift in zip(windows, shifts)])
    return keys, bins, offsets.astype(np.int64)


def _keys(radars: list, fields, ok) -> list:
    """(radar, seq, t_sample_ns) of every message, None where the scan gave up."""
    seq_present, seq, _ = fields[2]
    t_present, stamp, _ = fields[3]
    seqs = np.where(seq_present, seq, 0).tolist()
    stamps = np.where(t_present, stamp, 0).tolist()
    return [(r, q, t) if good else None for r, q, t, good in zip(radars, seqs, stamps, ok.tolist())]


def _messages(spans, rows: np.ndarray) -> tuple[list, list, np.ndarray, np.ndarray]:
    """(channel ids, radars, begins, ends) of the messages ``rows`` of `PayloadSpans`
    ``spans``."""
    radar_of = {cid: topic.rsplit("/", 2)[-2] for cid, topic in spans.topic_of.items()}
    channels = spans.channel[rows].tolist()
    return channels, [radar_of[c] for c in channels], spans.start[rows], spans.stop[rows]


def _scanned(spans, rows: np.ndarray, message_type: str, number: int):
    """The messages ``rows`` of ``spans``, of ``message_type``, scanned from their bytes
    (`avoid.wire_kernel.scan_spans`): (their channels, radars, payload begins and ends, ok,
    keys (None where the scan gave up), and the byte range of field ``number`` in
    ``spans.data``, empty where it is absent)."""
    channels, radars, begins, ends = _messages(spans, rows)
    ok, fields = wire_kernel.scan_spans(message_type, spans.data, begins, ends)
    present, start, stop = fields[number]
    start = begins + np.where(present, start, 0)
    stop = begins + np.where(present, stop, 0)
    return channels, radars, begins, ends, ok, _keys(radars, fields, ok), start, stop


def _frames_of(path, spans, rows: np.ndarray) -> tuple[list, object]:
    """The keys and the profiles (float32 [frames, bins], or a list when they differ in
    size) of a log's RadarFrame payloads, the messages ``rows`` of ``spans``."""
    channels, radars, begins, ends, ok, keys, start, stop = _scanned(spans, rows, "RadarFrame", 6)
    bad = np.flatnonzero(~ok).tolist()
    if not bad:
        flat, sizes = wire_kernel.gather(spans.data, start, stop), stop - start
    else:
        view = memoryview(spans.data)
        raw = [view[a:b] for a, b in zip(start.tolist(), stop.tolist())]
        for i in bad:
            payload = bytes(view[begins[i] : ends[i]])
            pb = parse_frame(payload, f"{path}: {spans.topic_of[channels[i]]}")
            keys[i] = (radars[i], pb.seq, pb.t_sample_ns)
            raw[i] = np.array(pb.profile, np.float32).tobytes()
        flat = np.frombuffer(b"".join(raw), dtype=np.uint8)
        sizes = np.fromiter(map(len, raw), dtype=np.int64, count=len(raw))
    if not keys:
        return keys, np.zeros((0, 0), dtype=np.float32)
    values = np.frombuffer(flat, dtype="<f4")
    if (sizes == sizes[0]).all():
        return keys, values.reshape(len(keys), -1).astype(np.float32)  # native, writable
    bounds = np.cumsum(sizes // 4)[:-1].tolist()
    return keys, [part.astype(np.float32) for part in np.split(values, bounds)]


def _labels_of(spans, rows: np.ndarray) -> tuple[list, np.ndarray, np.ndarray]:
    """The keys of a log's Labels payloads, the messages ``rows`` of ``spans``, and their
    bins, concatenated, with offsets: the packed fields decoded together
    (`avoid.wire.packed_varints`); a message the scan gave up on, or all of them when the
    packed bytes do not decode or hold a value past uint32, decoded by protobuf
    (`avoid.wire.decode`), which names a corrupt one."""
    _, radars, begins, ends, _, keys, start, stop = _scanned(spans, rows, "Labels", 5)
    joined = wire_kernel.gather(spans.data, start, stop)
    decoded = wire_kernel.packed_varints_joined(joined, stop - start)

    def payload(i: int) -> bytes:
        return bytes(memoryview(spans.data)[begins[i] : ends[i]])

    return (keys, *_label_bins(keys, radars, payload, decoded))


def _label_bins(keys: list, radars: list, payload, decoded) -> tuple[np.ndarray, np.ndarray]:
    """The bins of `_labels_of`, and its keys filled where the scan gave up (None): from
    ``decoded`` (`avoid.wire.packed_varints` of the messages' bins), else from protobuf of
    ``payload(i)``, the bytes of message i."""
    if decoded is not None and (decoded[0].size == 0 or int(decoded[0].max()) < 1 << 32):
        values, offsets = decoded[0].astype(np.int64), decoded[1]
        if all(k is not None for k in keys):
            return values, offsets
        parts = [values[offsets[i] : offsets[i + 1]] for i in range(len(keys))]
    else:
        parts = [None] * len(keys)
    for i, key in enumerate(keys):
        if key is None or parts[i] is None:
            lab = wire.decode("Labels", payload(i))
            parts[i] = np.asarray(lab.bins, np.int64)
            keys[i] = (radars[i], lab.seq, lab.t_sample_ns)
    counts = np.fromiter((x.size for x in parts), dtype=np.int64, count=len(parts))
    offsets = np.zeros(len(parts) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    values = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
    return values, offsets


def _labelled_rows(parts) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The join of `join_log_frames`: for every Labels message that has a frame, in the
    order of the labels over the parts, the frame's part and row (int64 arrays), the
    messages' bins joined and how many each holds; and the frames read."""
    where: dict = {}  # key -> (part, row): the last frame read wins
    for i, part in enumerate(parts):
        where.update(zip(part.frame_keys, ((i, row) for row in range(len(part.frame_keys)))))
    picked, flats, sizes = [], [], []
    for part in parts:
        at = [where.get(key) for key in part.label_keys]
        found = np.fromiter((a is not None for a in at), dtype=bool, count=len(at))
        held = np.diff(part.label_offsets)
        picked += [a for a in at if a is not None]
        flats.append(part.label_bins[np.repeat(found, held)])
        sizes.append(held[found])
    frames_read = sum(p.frames_read for p in parts)
    if not picked:
        raise LogError(f"no labelled frames in {len(parts)} log(s) ({frames_read} frames read)")
    where_of = np.array(picked, dtype=np.int64)
    return where_of[:, 0], where_of[:, 1], np.concatenate(flats), np.concatenate(sizes), frames_read


def _gather(arrays: list, part_of: np.ndarray, row_of: np.ndarray) -> np.ndarray:
    """The rows (``part_of[k]``, ``row_of[k]``) of per-part [frames, bins] arrays (or lists
    of 1-D arrays), stacked; `LogError` when they differ in size."""
    if all(isinstance(a, np.ndarray) for a in arrays) and (
        len({a.shape[1] for a in arrays if a.shape[0]}) == 1
    ):
        base = np.cumsum([0] + [a.shape[0] for a in arrays])
        stacked = [a for a in arrays if a.shape[0]]
        return (stacked[0] if len(stacked) == 1 else np.concatenate(stacked))[
            base[part_of] + row_of
        ]
    rows_list = [
        np.asarray(arrays[i][r]).reshape(-1) for i, r in zip(part_of.tolist(), row_of.tolist())
    ]
    sizes = {r.size for r in rows_list}
    if len(sizes) > 1:
        raise LogError(
            f"frames of different sizes ({sorted(sizes)} bins) cannot be scored "
            "together; give logs of one radar configuration"
        )
    return np.stack(rows_list)


def join_log_frames(parts) -> tuple[np.ndarray, list[np.ndarray], dict]:
    """The labelled frames of several logs' `LogFrames`, in the order of their labels.

    A frame is scored when a Labels message has its key (radar, ``seq``, ``t_sample_ns``) in
    any of the logs (a rotation may fall between a frame and its labels); of frames with one
    key, the last read counts. Returns what `load_log_inputs` returns, less ``logs``.
    """
    parts = list(parts)
    part_of, row_of, flat, sizes, frames_read = _labelled_rows(parts)
    profiles = _gather([p.profiles for p in parts], part_of, row_of)
    labs = checked_flat_labels(flat, sizes, profiles.shape[1])
    if labs is None:  # a bin out of range: the per-frame checks name it
        labs = np.split(flat, np.cumsum(sizes)[:-1])
    return (
        profiles,
        check_labels(labs, *profiles.shape),
        {"frames_read": frames_read, "frames_labelled": int(part_of.size)},
    )


@dataclass(frozen=True)
class LogContribution:
    """One log's part of ``avoid roc`` over many logs (`log_contribution`): its frames and
    labels (`LogFrames`) and, per detector spec, the scores of every frame it holds, float64
    [frames, bins] (a detector scores each frame on its own, so a frame's scores do not
    depend on the other logs). Picklable."""

    frames: LogFrames
    scores: dict


def log_contribution(path, specs) -> LogContribution:
    """Read one log and score its frames with every spec: what the reduction over many logs
    (`join_contributions`, then `avoid.roc.evaluate` with ``scores``) needs of it, computed
    without any other log (a worker's task)."""
    frames = read_log_frames(path)
    scores = {}
    for spec in specs:
        parsed = detectors.parse_spec(spec)
        if isinstance(frames.profiles, np.ndarray):
            scores[parsed.text] = detectors.score(frames.profiles, parsed)
        else:  # frames of several sizes: each frame on its own
            scores[parsed.text] = [detectors.score(p[None, :], parsed)[0] for p in frames.profiles]
    return LogContribution(frames, scores)


def join_contributions(parts, specs):
    """The inputs of `avoid.roc.evaluate` from the `LogContribution` of every log, in file
    order: profiles, labels, info (as `join_log_frames`) and one scores array per spec (its
    ``scores``), the rows of the same labelled frames."""
    parts = list(parts)
    profiles, labels, info = join_log_frames([p.frames for p in parts])
    part_of, row_of, _, _, _ = _labelled_rows([p.frames for p in parts])
    texts = [detectors.parse_spec(spec).text for spec in specs]
    scores = [_gather([p.scores[t] for p in parts], part_of, row_of) for t in texts]
    return profiles, labels, info, scores


def load_log_inputs(paths, progress=None) -> tuple[np.ndarray, list[np.ndarray], dict]:
    """Profiles and labels of every labelled frame of flight logs, for `evaluate`.

    A frame is scored when its log has a Labels message for it (same radar, ``seq`` and
    ``t_sample_ns``, so that flights whose sequence numbers overlap stay apart):
    the simulator's truth or a reviewer's; frames without one are left out (unlabelled is not
    "no obstacle"). Each log is read on its own (`read_log_frames`: only the keys, the
    profile and the label bins of each message), then they are joined (`join_log_frames`).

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
    parts = []
    for i, path in enumerate(files):
        parts.append(read_log_frames(path))
        if progress is not None:
            progress(i + 1, len(files))
    profiles, labels, info = join_log_frames(parts)
    return profiles, labels, {"logs": len(files), **info}


# ----------------------------------------------------------------------------- in parts


@dataclass(frozen=True)
class RocJob:
    """What a worker needs besides its part: the detector specs (canonical text), the
    tolerance, and the name of the run's cache directory (under the temp directory)."""

    specs: tuple
    tolerance: int
    cache: str


def _cache_path(job: RocJob, part: tuple, spec: str) -> Path:
    stat = [(str(Path(p).resolve()), os.stat(p).st_size, os.stat(p).st_mtime_ns) for p in part]
    key = hashlib.sha1(repr((stat, spec, job.tolerance)).encode()).hexdigest()
    return Path(tempfile.gettempdir()) / job.cache / key


def _read_part(part: tuple):
    """The labelled frames of a part (`join_log_frames`: profiles, labels, info; None, None
    when it has none) and how many of its Labels name a frame it lacks."""
    frames = [read_log_frames(p) for p in part]
    keys = {k for f in frames for k in f.frame_keys}
    found = [k in keys for f in frames for k in f.label_keys]
    dangling = found.count(False)
    if not any(found):  # no labelled frame: the part adds nothing (any other error is raised)
        return None, None, {"frames_read": sum(f.frames_read for f in frames)}, dangling
    profiles, labels, info = join_log_frames(frames)
    return profiles, labels, info, dangling


#: Parts' multisets (`avoid.roc_parts.RocValues`) kept in this process between the passes
#: of a run (least recently used first out, to the run's disk cache on this machine), so that
#: the passes after the first read neither the log nor the disk (a Dask worker is given the
#: parts it ran before, `replay.fleet.DaskEngine`); bounded, so that memory stays flat
#: whatever the number of logs. A part in neither is read and scored again.
_MEMO: OrderedDict = OrderedDict()
MEMO_BYTES = 256 << 20
_memo_bytes = [0]


def _nbytes(values) -> int:
    return 0 if values is None else values.nbytes


_ARRAYS = ("pooled", "far", "hits", "hit_labels")


def _save(path: Path, values) -> None:
    """A part's `RocValues` (None: no labelled frame) into the run's disk cache: a directory
    of raw ``.npy`` files (no zip, no checksum: the run writes and reads them)."""
    if path.exists():
        return
    tmp = path.with_name(f"{path.name}.{uuid.uuid4().hex}")
    tmp.mkdir(parents=True)
    if values is not None:
        np.save(tmp / "sizes.npy", np.array([values.n_frames, values.n_bins, values.n_labelled]))
        for name in _ARRAYS:
            np.save(tmp / f"{name}.npy", getattr(values, name))
    os.replace(tmp, path)


def _load(path: Path):
    if not (path / "sizes.npy").exists():
        return None
    n_frames, n_bins, n_labelled = (int(x) for x in np.load(path / "sizes.npy"))
    arrays = (np.load(path / f"{name}.npy") for name in _ARRAYS)
    return rp.RocValues(n_frames, n_bins, n_labelled, *arrays)


def _remember(path: Path, values) -> None:
    """Keep ``values`` in memory; what falls out goes to the disk cache."""
    _MEMO[str(path)] = (path, values)
    _memo_bytes[0] += _nbytes(values)
    while _memo_bytes[0] > MEMO_BYTES and len(_MEMO) > 1:
        _, (old_path, old) = _MEMO.popitem(last=False)
        _memo_bytes[0] -= _nbytes(old)
        _save(old_path, old)


def _forget(path) -> None:
    """A part's multisets out of this process's memory (not read from the disk to go)."""
    _, values = _MEMO.pop(str(path), (None, None))
    _memo_bytes[0] -= _nbytes(values)


def _scored(part: tuple, job: RocJob, spec: str, read=None, last: bool = False):
    """A part's multisets for ``spec`` (`avoid.roc_parts.RocValues`; None: no labelled
    frame): from this process's memory of the run, from the run's disk cache on this
    machine, or read and scored (and kept, unless it is their ``last`` use)."""
    path = _cache_path(job, part, spec)
    key = str(path)
    if key in _MEMO:
        values = _MEMO[key][1]
        if last:
            _forget(path)
        else:
            _MEMO.move_to_end(key)
        return values
    if path.exists():
        values = _load(path)
    else:
        profiles, labels, _, _ = read if read is not None else _read_part(part)
        values = None
        if profiles is not None:
            scores = detectors.score(profiles, detectors.parse_spec(spec))
            values = rp.roc_values(scores, labels, job.tolerance)
    if not last:
        _remember(path, values)
    return values


#: The info of the parts pass 1 read in this process (`_pass_counts`), by their cache path,
#: so that pass 1 over parts joined after a rotation reads only the parts it joined
_INFO: dict = {}


def _pass_counts(part: tuple, job: RocJob) -> dict:
    """Pass 1 of a part: per spec its `avoid.roc_parts.PartCounts` (None: no labelled frame),
    and its info (frames read and labelled, Labels naming a frame it lacks). A part already
    read in this run, whose multisets are still in memory or in the disk cache, is not
    read again."""
    info_key = str(_cache_path(job, part, "info"))
    paths = [_cache_path(job, part, spec) for spec in job.specs]
    read = None
    if info_key not in _INFO or not all(str(p) in _MEMO or p.exists() for p in paths):
        read = _read_part(part)
        _INFO[info_key] = {"frames_labelled": 0, **read[2], "dangling": read[3]}
    counts = {}
    for spec in job.specs:
        values = _scored(part, job, spec, read)
        counts[spec] = None if values is None else rp.PartCounts.of(values)
    return {"counts": counts, "info": _INFO[info_key]}


def _pass_refine(part: tuple, job: RocJob, requests: dict) -> dict:
    """A refinement pass: per spec the part's `avoid.roc_parts.refine` of ``requests[spec]``."""
    out = {}
    for spec, reqs in requests.items():
        values = _scored(part, job, spec)
        out[spec] = None if values is None else rp.refine(values, reqs)
    return out


def _pass_distinct(part: tuple, job: RocJob, specs: list) -> dict:
    """Per spec the part's distinct finite scores (`choose_thresholds`' filler)."""
    out = {}
    for spec in specs:
        values = _scored(part, job, spec)
        out[spec] = None if values is None else rp.distinct_values(values)
    return out


def _pass_count_at(part: tuple, job: RocJob, thresholds: dict) -> dict:
    """The last pass: per spec the part's `avoid.roc_parts.counts_at` its thresholds (its
    multisets then leave this process's memory)."""
    out = {}
    for spec, t in thresholds.items():
        values = _scored(part, job, spec, last=True)
        out[spec] = None if values is None else rp.counts_at(values, t)
    return out


def _drop_cache(cache: str) -> None:
    """The end of a run: its disk cache and its multisets in this process's memory go."""
    shutil.rmtree(Path(tempfile.gettempdir()) / cache, ignore_errors=True)
    for key in [k for k in _MEMO if cache in k]:
        _forget(key)
    for key in [k for k in _INFO if cache in k]:
        del _INFO[key]


def _join_dangling(parts: list[tuple], infos: list[dict]) -> list[tuple]:
    """Parts whose Labels name frames they lack, joined with the part before them (a
    rotation fell between a frame and its labels)."""
    out: list[tuple] = []
    for part, info in zip(parts, infos):
        if info["dangling"] and out:
            out[-1] = out[-1] + part
        else:
            out.append(part)
    return out


def evaluate_logs(
    paths,
    specs,
    tolerance: int = 5,
    n_points: int = 100,
    operating=None,
    engine=None,
    progress=None,
    level: str = "bin",
) -> tuple[dict, dict]:
    """The ``avoid roc`` document (with ``operating`` points as `evaluate`, at the bin
    level) of the labelled frames of the logs ``paths``, each log scored apart
    (`avoid.roc_parts`) by ``engine`` (`replay.fleet`; serial by default), so that memory
    does not grow with the logs: `evaluate`'s document exactly, at the ``level`` of bins or
    of obstacles (whose counting pass reads each log again: `avoid.roc.obstacle_counts` needs
    its profiles).

    Passes over the logs: read and score (each log's scores cached on its worker's disk for
    the run), a round or two refining the buckets of the order statistics, the distinct
    scores when `choose_thresholds`' filler needs them, and the counts at the thresholds. A
    log whose Labels name frames it lacks is joined with the log before it. Returns (the
    document, info: logs, parts, frames read and labelled); ``progress(done, total, what)``."""
    engine = engine or SerialEngine()
    if level not in ("bin", "obstacle"):
        raise InputError(f"level must be 'bin' or 'obstacle', got {level!r}")
    texts = tuple(detectors.parse_spec(s).text for s in specs)
    if level == "obstacle" and operating is not None and any(a is not None for a in operating):
        raise InputError("operating points are scored at the bin level")
    operating = list(operating) if operating is not None else [None] * len(texts)
    if len(operating) != len(texts):
        raise InputError(f"{len(operating)} operating thresholds for {len(texts)} specs")
    job = RocJob(texts, int(tolerance), f"radar-avoid-roc-{uuid.uuid4().hex}")
    parts = [(p,) for p in fleet_files(paths)]

    def step(what):
        return None if progress is None else (lambda d, t: progress(d, t, what))

    try:
        merged, infos = _count_parts(engine, parts, job, step("reading and scoring"))
        joined = _join_dangling(parts, infos)
        if len(joined) != len(parts):
            parts = joined
            merged, infos = _count_parts(engine, parts, job, step("joining rotated files"))
        for spec in texts:
            if merged[spec] is None:
                raise LogError(f"no labelled frames in {len(parts)} log(s)")
        sketch = {spec: rp.sketches(merged[spec]) for spec in texts}
        thresholds = rp.resolve(
            sketch,
            lambda requests: _gather_refined(
                engine, parts, job, requests, step("order statistics")
            ),
            lambda s: rp.sweep_thresholds(merged[s], sketch[s], n_points),
        )
        short = [s for s in texts if thresholds[s].size < n_points]
        if short:
            _fill(engine, parts, job, short, thresholds, n_points, step("distinct scores"))
        at_of = dict(zip(texts, operating))
        counted_at = {
            s: np.union1d(thresholds[s], [] if at_of[s] is None else [float(at_of[s])])
            for s in texts
        }
        count = _pass_count_at if level == "bin" else _pass_obstacle_count_at
        counted = _add_up(engine, parts, job, counted_at, step("counting"), count)
        out = []
        for spec in texts:
            t_all = counted_at[spec]
            if level == "obstacle":
                out.append(_obstacle_entry(spec, merged[spec], t_all, counted[spec]))
                continue
            points = rp.curve_points(merged[spec], t_all, counted[spec])
            by_t = {p[0]: p for p in points}
            curve = [by_t[float(t)] for t in thresholds[spec]]
            entry = {
                "spec": spec,
                "name": detectors.parse_spec(spec).name,
                "points": [{"threshold": t, "pd": d, "pfa": f} for t, d, f in curve],
                "pd_at_pfa": pd_at_pfa(curve),
            }
            if at_of[spec] is not None:
                t, d, f = by_t[float(at_of[spec])]
                entry["operating_point"] = {"threshold": t, "pd": d, "pfa": f}
            out.append(entry)
    finally:
        _drop_cache(job.cache)
        engine.run_on_workers(_drop_cache, job.cache)
    first = merged[texts[0]]
    doc = {
        "frames": first.n_frames,
        "bins": first.n_bins,
        "tolerance": int(tolerance),
        "detectors": out,
    }
    if level == "obstacle":  # as `evaluate` marks it
        doc["level"] = level
    info = {
        "logs": sum(len(p) for p in parts),
        "parts": len(parts),
        "frames_read": sum(i["frames_read"] for i in infos),
        "frames_labelled": sum(i["frames_labelled"] for i in infos),
    }
    return doc, info


def _count_parts(engine, parts, job, progress, batch: int = 256):
    """Pass 1 over the parts: per spec the merged `PartCounts` (None: no labelled frame in
    any part), merged as the results arrive (``batch`` at a time), and each part's info."""
    merged: dict = {spec: None for spec in job.specs}
    pending: dict = {spec: [] for spec in job.specs}
    infos: list = [None] * len(parts)

    def flush(spec):
        group = pending[spec] + ([merged[spec]] if merged[spec] is not None else [])
        if group:
            merged[spec] = rp.PartCounts.merge(group)
        pending[spec] = []

    def take(i, result):
        infos[i] = result["info"]
        for spec, counts in result["counts"].items():
            if counts is not None:
                pending[spec].append(counts)
                if len(pending[spec]) >= batch:
                    flush(spec)

    engine.each(_pass_counts, parts, job, on_result=take, progress=progress)
    for spec in job.specs:
        flush(spec)
    return merged, infos


def _gather_refined(engine, parts, job, requests: dict, progress, batch: int = 256) -> dict:
    """A refinement pass over the parts, its results added up as they arrive."""
    total: dict = {spec: {} for spec in requests}
    pending: dict = {spec: [] for spec in requests}

    def flush(spec):
        if pending[spec]:
            total[spec] = rp.merge_refined([total[spec], *pending[spec]])
            pending[spec] = []

    def take(_, result):
        for spec, got in result.items():
            if got is not None:
                pending[spec].append(got)
                if len(pending[spec]) >= batch:
                    flush(spec)

    engine.each(_pass_refine, parts, job, requests, on_result=take, progress=progress)
    for spec in requests:
        flush(spec)
    return total


def _add_up(engine, parts, job, thresholds: dict, progress, count=None) -> dict:
    """The counting pass (``count``: `_pass_count_at` by default): per spec the parts'
    counts at ``thresholds`` added up as they arrive."""
    total: dict = {spec: None for spec in thresholds}

    def take(_, result):
        for spec, got in result.items():
            if got is not None:
                total[spec] = rp.add_counts(total[spec], got)

    count = count or _pass_count_at
    engine.each(count, parts, job, thresholds, on_result=take, progress=progress)
    return total


def _pass_obstacle_count_at(part: tuple, job: RocJob, thresholds: dict) -> dict:
    """The last pass at the level of obstacles: per spec the part's `avoid.roc.
    obstacle_counts` at its thresholds (``"false"``: false obstacles, and {L: matched
    labels}), from its log read and scored again."""
    profiles, labels, _, _ = _read_part(part)
    out = {}
    for spec, t in thresholds.items():
        if profiles is None:
            out[spec] = None
            continue
        _forget(_cache_path(job, part, spec))  # its multisets are not needed any more
        scores = detectors.score(profiles, detectors.parse_spec(spec))
        hits, false = obstacle_counts(
            scores, np.asarray(profiles, dtype=np.float64), labels, t, job.tolerance
        )
        out[spec] = {"false": false, **hits}
    return out


def _obstacle_entry(spec: str, counts, thresholds, counted: dict) -> dict:
    """A detector's entry of the obstacle-level document, as `avoid.roc.evaluate` makes it,
    from the merged pass 1 and the parts' `obstacle_counts` added up."""
    if counts.n_labelled == 0:
        raise InputError("no frame has a label: P_D is undefined")
    hits = {n: c for n, c in counted.items() if n != "false"}
    points = obstacle_points(thresholds, hits, counted["false"], counts.n_labelled, counts.n_frames)
    return {
        "spec": spec,
        "name": detectors.parse_spec(spec).name,
        "points": [
            {"threshold": t, "pd": d, "pfa": fpf / counts.n_bins, "false_per_frame": fpf}
            for t, d, fpf in points
        ],
        "pd_at_pfa": pd_at_pfa([(t, d, fpf / counts.n_bins) for t, d, fpf in points]),
        "pd_at_false_per_frame": pd_at_false_per_frame(points),
    }


def _fill(engine, parts, job, specs, thresholds, n_points, progress) -> None:
    """`choose_thresholds`' filler for ``specs``: each part's distinct scores written as a
    sorted run on the driver's disk as they arrive, then merged (`replay.fleet.
    merged_distinct`) with the sweep's low end (the lowest score less one ulp)."""
    with tempfile.TemporaryDirectory(prefix="radar-avoid-distinct-") as tmp:
        runs: dict = {s: [] for s in specs}
        lowest = {s: np.inf for s in specs}

        def keep(index: int, result: dict) -> None:
            for k, spec in enumerate(specs):
                values = result.get(spec)
                if values is not None and values.size:
                    path = Path(tmp) / f"{k}-{index}.npy"
                    np.save(path, values)
                    runs[spec].append(path)
                    lowest[spec] = min(lowest[spec], float(values[0]))

        engine.each(_pass_distinct, parts, job, list(specs), on_result=keep, progress=progress)
        for k, spec in enumerate(specs):
            end = Path(tmp) / f"{k}-end.npy"
            np.save(end, np.array([np.nextafter(lowest[spec], -np.inf)]))
            size, picks = merged_distinct(
                [*runs[spec], end], lambda d: rp.filler_ranks(d, n_points)
            )
            thresholds[spec] = rp.add_filler(thresholds[spec], size, picks)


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
    level = getattr(args, "level", "bin")
    logs = getattr(args, "logs", None) or []
    dask = getattr(args, "dask", None)
    operating = service_thresholds(args.detector) if level == "bin" else None
    if logs:  # in parts: memory flat in the logs; on Dask with --dask
        if args.profiles is not None or args.labels is not None or args.dataset is not None:
            raise InputError("give log files, or --dataset DIR, or --profiles P --labels L")
        with engine_of(dask, getattr(args, "workers", None)) as engine:
            with job_progress(f"roc ({engine.name})", unit="log") as progress:
                result, info = evaluate_logs(
                    logs,
                    args.detector,
                    args.tolerance,
                    operating=operating,
                    engine=engine,
                    progress=progress,
                    level=level,
                )
            workers = f" on {engine.workers} Dask workers" if dask is not None else ""
        print(
            f"{info['frames_labelled']} labelled frames of {info['frames_read']} in "
            f"{info['logs']} log(s){workers}",
            file=sys.stderr,
        )
    else:
        if dask is not None:
            raise InputError("--dask scores flight logs: give LOG.mcap files or folders")
        profiles, labels = load_roc_inputs(args)
        with job_progress("roc") as progress:
            result = evaluate(
                profiles,
                labels,
                args.detector,
                args.tolerance,
                level=level,
                operating=operating,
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
    "LogContribution",
    "LogFrames",
    "format_operating",
    "format_table",
    "join_contributions",
    "join_log_frames",
    "load_log_inputs",
    "load_roc_inputs",
    "log_contribution",
    "plot_roc",
    "read_log_frames",
    "run_cli",
    "service_thresholds",
]
