"""Benchmark of the log reader of ``avoid roc``: `replay.roc.read_log_frames` alone, per log.

Times it on each log (best of ``--repeats``, all the logs in one process, us a frame), its
stages (opening the file, the chunks read into one buffer, the frames' keys and profiles, the
labels; each the best of ``--repeats``), and its floor: the decompression (lz4 or zstd, as the
logs have it) of the chunks it reads, alone (into one buffer). Baseline in the same process: the same function with every fast
path off (the chunks decompressed and checked by the mcap library, their records walked in
Python, the summary read by mcap's reader, the fields scanned by numpy: the reader of the
earlier main, the same results by construction); checks that both give the same frames and
labels. The logs are ``--logs`` (files or directories), or made here as ``bench_roc.py``
makes them (``avoid run --source sim:aisle,frames=N,realtime=0``).

    python bench/bench_reader.py [--logs LOG ... | --make-logs 2 --frames-per-log 400]
                                 [--repeats 3]
"""

import _common  # noqa: F401, E402  (before numpy: one BLAS thread, the repo on sys.path)

import argparse  # noqa: E402
import struct  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import lz4.frame  # noqa: E402
import zstandard  # noqa: E402
from bench_roc import make_logs  # noqa: E402

from replay import roc  # noqa: E402
from replay.reader import (  # noqa: E402
    ReadBuffers,
    expand_paths,
    open_log,
    reference_paths,
    require_topics,
)
from replay.roc import read_log_frames  # noqa: E402


def read_all(paths):
    return [read_log_frames(p) for p in paths]


def decompression_alone(paths) -> float:
    """Seconds to decompress the chunks ``read_log_frames`` reads (lz4 or zstd, as the logs
    have them), alone, best of 3."""
    bodies = []
    for p in paths:
        with open_log(p) as log:
            topics = require_topics(log, "RadarFrame", "the bench")
            topics += [t.rsplit("/", 1)[0] + "/labels" for t in topics]
            summary = log._reader.get_summary()
            ids = {c for c, ch in summary.channels.items() if ch.topic in topics}
            for c in summary.chunk_indexes:
                if ids & c.message_index_offsets.keys() and c.compression in ("zstd", "lz4"):
                    log._fh.seek(c.chunk_start_offset + 9)
                    body = log._fh.read(c.chunk_length - 9)
                    n = len(c.compression)
                    (length,) = struct.unpack_from("<Q", body, 32 + n)
                    data = memoryview(body)[40 + n : 40 + n + length]
                    bodies.append((c.compression, data, c.uncompressed_size))
    out = np.empty(max((s for _, _, s in bodies), default=0), dtype=np.uint8)
    dctx = zstandard.ZstdDecompressor()

    def run():
        for compression, data, size in bodies:
            if compression == "zstd":
                reader = dctx.stream_reader(data, read_size=len(data) + 1)
                reader.readinto(memoryview(out)[:size])
            else:
                memoryview(out)[:size] = lz4.frame.decompress(data)

    return _common.best_time(run, 3)


def stages(paths, repeats: int) -> dict:
    """Seconds of each stage of `read_log_frames` over ``paths``, each the best of
    ``repeats``."""
    best: dict[str, float] = {}
    buffers = ReadBuffers()
    for _ in range(repeats):
        took = dict.fromkeys(("open", "chunks", "frames", "labels"), 0.0)
        for path in paths:
            t0 = time.perf_counter()
            with open_log(path) as log:
                t1 = time.perf_counter()
                topics = require_topics(log, "RadarFrame", "the bench")
                frames = set(topics)
                topics += [t.rsplit("/", 1)[0] + "/labels" for t in topics]
                spans = log.spans(topics, buffers)
            t2 = time.perf_counter()
            ids = [c for c, t in spans.topic_of.items() if t in frames]
            is_frame = np.isin(spans.channel, ids)
            roc._frames_of(path, spans, np.flatnonzero(is_frame))
            t3 = time.perf_counter()
            roc._labels_of(spans, np.flatnonzero(~is_frame))
            t4 = time.perf_counter()
            for key, dt in zip(took, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                took[key] += dt
        best = {k: min(best.get(k, v), v) for k, v in took.items()}
    return best


def same(a, b) -> bool:
    return all(
        x.frame_keys == y.frame_keys
        and np.array_equal(x.profiles, y.profiles)
        and x.label_keys == y.label_keys
        and np.array_equal(x.label_bins, y.label_bins)
        and np.array_equal(x.label_offsets, y.label_offsets)
        for x, y in zip(a, b)
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", nargs="+", help="labelled MCAP logs (default: made here)")
    parser.add_argument("--make-logs", type=int, default=2)
    parser.add_argument("--frames-per-log", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.logs:
            paths = expand_paths(args.logs)
        else:
            t0 = time.perf_counter()
            paths = make_logs(Path(tmp), args.make_logs, args.frames_per_log)
            print(f"made {len(paths)} logs in {time.perf_counter() - t0:.1f} s")
        new = read_all(paths)
        with reference_paths():
            old = read_all(paths)
            t_old = _common.best_time(lambda: read_all(paths), max(1, args.repeats // 2))
        t_new = _common.best_time(lambda: read_all(paths), args.repeats)
        n = sum(x.frames_read for x in new)
        t_zstd = decompression_alone(paths)
        t_stages = stages(paths, args.repeats)
    ok = same(new, old)
    print(f"read_log_frames on {len(paths)} log(s), {n} frames (best of {args.repeats})")
    print(f"  reference paths {t_old * 1e6 / n:6.1f} us a frame")
    print(f"  fast paths      {t_new * 1e6 / n:6.1f} us a frame ({t_old / t_new:.1f}x)")
    for key, t in t_stages.items():
        print(f"  stage {key:9} {t * 1e6 / n:6.1f} us a frame")
    print(f"  decompression   {t_zstd * 1e6 / n:6.1f} us a frame (the floor)")
    print(f"  same frames and labels: {'yes' if ok else 'NO'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
