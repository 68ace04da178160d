"""A reviewer's labels added to a flight log (``avoid review LOG.mcap --label LABELS --out
LABELED.mcap``): `load_labels` reads the file, `add_labels` copies the log with them.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from avoid import topics, wire
from avoid.errors import DatasetError
from avoid.frames import Labels
from radar_driver.sim.dataset import load_npy
from replay.flight import _topic_radar
from replay.logger import COMPRESSION
from replay.reader import LogError, RecordCopy, open_log, parse_frame

__all__ = [
    "add_labels",
    "load_labels",
]


def load_labels(path) -> list | dict:
    """A reviewer's labels file: ``.npy`` (one 1-D integer array of bins per frame, in log
    order: the dataset format) -> list of int tuples; ``.json`` ({"seq": [bins]}) -> dict of
    int seq to int tuple. `DatasetError` when it is unreadable or malformed."""
    p = Path(path)
    if p.is_dir():
        raise DatasetError(f"--label {p}: is a directory, not a labels file")
    if not p.is_file():
        raise DatasetError(f"--label {p}: no such file")
    if p.suffix.lower() == ".json":
        try:
            doc = json.loads(p.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DatasetError(f"--label {p}: bad JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise DatasetError(
                f"--label {p}: JSON must map frame seq (string) to a list of "
                f"bins, got {type(doc).__name__}"
            )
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
        arr = load_npy(p, "--label")
        if arr.ndim == 0 or (arr.ndim != 1 and arr.dtype == object) or arr.ndim > 2:
            raise DatasetError(
                f"--label {p}: must hold one array of bins per frame, got shape {arr.shape}"
            )
        return [_bins_of(v, f"--label {p}: frame {i}") for i, v in enumerate(arr)]
    raise DatasetError(
        f"--label {p}: give a .npy (one bin array per frame) or a .json ({{seq: [bins]}}) file"
    )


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


def add_labels(log_path, labels_path, out_path, *, overwrite: bool = False) -> dict:
    """Copy a log into ``out_path`` with a reviewer's labels (`load_labels`).

    Every record is copied: the header, schemas, channels, every message in file order with
    its log and publish times and sequence (payload bytes untouched), metadata and
    attachments. Labels channels already in the log are left out; one Labels message
    (``source="reviewer"``, the frame's seq and times) is written on
    ``avoid/radar/<id>/labels`` right after each labelled frame: every frame for a ``.npy``,
    the frames whose seq the ``.json`` names. The copy is written beside ``out_path`` and
    renamed to it when complete; an existing ``out_path`` is refused unless ``overwrite``
    (``--force``).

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

    src, dst = Path(log_path), Path(out_path)
    if dst.resolve() == src.resolve():
        raise LogError(f"--out {dst}: is the input log")
    if dst.exists() and not overwrite:
        raise LogError(f"--out {dst}: exists; give a new file for the labelled log")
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
                elif (
                    isinstance(rec, Message) and channel_topics.get(rec.channel_id) in frame_topics
                ):
                    topic = channel_topics[rec.channel_id]
                    pb = parse_frame(rec.data, f"{src}: {topic}")
                    frames.append(
                        _FrameRef(
                            pb.radar_id or _topic_radar(topic),
                            int(pb.seq),
                            int(pb.t_sample_ns),
                            int(pb.t_publish_ns),
                            len(pb.profile),
                        )
                    )
        except (McapError, ValueError, KeyError, EOFError) as exc:
            raise LogError(f"{src}: corrupt MCAP data ({type(exc).__name__}: {exc})") from None
    if not frames:
        raise LogError(f"{src}: the RadarFrame channel holds no frame: nothing to label")
    given = load_labels(labels_path)
    per_frame: list[tuple[int, ...] | None]
    if isinstance(given, list):
        if len(given) != len(frames):
            raise DatasetError(
                f"--label {labels_path}: {len(given)} label arrays for the "
                f"{len(frames)} frames of the log"
            )
        per_frame = list(given)
    else:
        seqs = {f.seq for f in frames}
        unknown = sorted(set(given) - seqs)
        if unknown:
            raise DatasetError(
                f"--label {labels_path}: seq {unknown[0]} is not a frame of the "
                f"log (frames {min(seqs)}..{max(seqs)})"
            )
        per_frame = [given.get(f.seq) for f in frames]
    for i, (f, lab) in enumerate(zip(frames, per_frame)):
        if lab:
            bad = [b for b in lab if b < 0 or b >= f.bins]
            if bad:
                raise DatasetError(
                    f"--label {labels_path}: frame {i} (seq {f.seq}): bin "
                    f"{bad[0]} is outside 0..{f.bins - 1}"
                )

    tmp = dst.with_name(dst.name + ".part")
    report = {"frames": len(frames), "labelled": 0, "dropped_labels_messages": 0, "out": str(dst)}
    try:
        fh = open(tmp, "xb")
    except FileExistsError:
        raise LogError(f"--out {dst}: {tmp} exists (another avoid review --label?)") from None
    except OSError as exc:
        raise LogError(f"--out {dst}: cannot write ({exc.strerror or exc})") from None
    try:
        with fh, open(src, "rb") as inp:
            copy: RecordCopy | None = None
            skipped_channels: set[int] = set()
            frame_channels: set[int] = set()
            label_channels: dict[str, int] = {}
            k = 0  # frames seen

            def start(profile="", library="radar_avoid review --label"):
                nonlocal copy
                copy = RecordCopy.start(
                    fh, profile=profile, library=library, compression=COMPRESSION
                )

            def labels_channel(radar_id: str) -> int:
                cid = label_channels.get(radar_id)
                if cid is None:
                    name = wire.schema_name("Labels")
                    sid = copy.schema_names.get(name)
                    if sid is None:
                        sid = copy.writer.register_schema(
                            name, "protobuf", wire.FILE_DESCRIPTOR_SET
                        )
                        copy.schema_names[name] = sid
                    cid = copy.writer.register_channel(
                        topics.key("labels", radar_id), "protobuf", sid
                    )
                    label_channels[radar_id] = cid
                return cid

            try:
                for rec in StreamReader(inp, validate_crcs=True).records:
                    if isinstance(rec, Header):
                        start(rec.profile, rec.library)
                        continue
                    if copy is None:
                        start()
                    if isinstance(rec, Schema):
                        copy.schema(rec)
                    elif isinstance(rec, Channel):
                        if rec.id in skipped_channels:
                            continue
                        if rec.topic in labels_topics:  # the old labels: replaced below
                            skipped_channels.add(rec.id)
                            continue
                        copy.channel(rec)
                        if rec.topic in frame_topics:
                            frame_channels.add(rec.id)
                    elif isinstance(rec, Message):
                        if rec.channel_id in skipped_channels:
                            report["dropped_labels_messages"] += 1
                            continue
                        if not copy.message(rec):
                            raise LogError(
                                f"{src}: a message of undeclared channel {rec.channel_id}"
                            )
                        if rec.channel_id in frame_channels:
                            f, lab = frames[k], per_frame[k]
                            k += 1
                            if lab is not None:
                                _, payload = wire.encode(
                                    Labels(
                                        f.radar_id,
                                        f.seq,
                                        f.t_sample_ns,
                                        f.t_publish_ns,
                                        tuple(lab),
                                        "reviewer",
                                    )
                                )
                                copy.writer.add_message(
                                    labels_channel(f.radar_id),
                                    log_time=rec.log_time,
                                    data=payload,
                                    publish_time=rec.publish_time,
                                    sequence=f.seq & 0xFFFFFFFF,
                                )
                                report["labelled"] += 1
                    elif isinstance(rec, Metadata):
                        copy.metadata(rec)
                    elif isinstance(rec, Attachment):
                        copy.attachment(rec)
                    # chunk indexes, statistics, footer...: the writer makes its own
            except (McapError, ValueError, KeyError, EOFError) as exc:
                raise LogError(
                    f"{src}: corrupt MCAP data while copying ({type(exc).__name__}: {exc})"
                ) from None
            if k != len(frames):
                raise LogError(f"{src}: read {k} frames while copying, {len(frames)} before")
            copy.writer.finish()
        os.replace(tmp, dst)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return report
