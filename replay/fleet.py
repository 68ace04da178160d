"""The fleet engine: a job's tasks over many logs, in this process or on the workers of a
Dask cluster, their results gathered in the order of the logs whatever the order they finish
in, so that a reduction over them is the serial one.

`SerialEngine` runs the tasks one after the other; `DaskEngine` on a `distributed.LocalCluster`
of this machine (single-threaded worker processes, everything on 127.0.0.1, the dashboard on a
free port) or on the scheduler at an address (``tcp://host:8786``). `engine_of` is ``--dask [SCHEDULER]``. The jobs:

- ``avoid roc LOG... | DIR [--dask]``: `replay.roc.evaluate_logs` (ROC in parts,
  `avoid.roc_parts`);
- ``avoid review DIR --each [--dask]``: `replay.review.review_table`, a summary per flight;
- ``avoid replay DIR --each [--dask]``: `replay.replay.replay_table`, a regression per flight.

`fleet_files` finds a folder's logs with its subdirectories; `merged_distinct` merges sorted
runs on disk without holding them; `log_names` names the logs of a table.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from avoid.errors import InputError
from replay.reader import expand_paths

__all__ = ["DaskEngine", "SerialEngine", "engine_of", "fleet_files", "log_names", "merged_distinct"]


# ----------------------------------------------------------------------------- engines


class SerialEngine:
    """Tasks one after the other in this process."""

    name = "serial"
    workers = 1

    def each(self, fn, items, *args, on_result, progress=None) -> None:
        """``on_result(index, fn(item, *args))`` for every item, as each finishes."""
        for i, item in enumerate(items):
            on_result(i, fn(item, *args))
            if progress is not None:
                progress(i + 1, len(items))

    def map(self, fn, items, *args, progress=None) -> list:
        """``[fn(item, *args) for item in items]``, in the items' order."""
        out: list = [None] * len(items)

        def put(i, result):
            out[i] = result

        self.each(fn, items, *args, on_result=put, progress=progress)
        return out

    def run_on_workers(self, fn, *args) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_TRIM = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"


class DaskEngine(SerialEngine):
    """Tasks on a Dask cluster: ``address`` None starts a `distributed.LocalCluster` of
    ``workers`` single-threaded processes on this machine; else the scheduler at ``address``
    (``tcp://host:8786``), `InputError` when it cannot be reached within ``timeout_s``. One
    task per item. An item goes back to the worker that last ran it (where it is still in
    memory: `replay.roc` keeps a log's scores between passes), or to any other when that one
    is gone or busy."""

    name = "dask"

    def __init__(
        self, address: str | None = None, workers: int | None = None, timeout_s: float = 5.0
    ):
        try:
            import dask  # (optional: the fleet extra)
            from distributed import Client, LocalCluster  # (optional: the fleet extra)
        except ImportError:
            raise InputError(
                "--dask needs Dask's distributed scheduler: pip install 'radar-avoid[fleet]'"
            ) from None
        self._cluster = None
        try:
            if address is None:
                n = int(workers or os.cpu_count() or 1)
                # Dask's nannies set MALLOC_TRIM_THRESHOLD_=65536 in their workers, which makes
                # the log reader's allocations about 1.6x slower here (measured: 0.118 s
                # against 0.075 s a 1,142-frame log); the workers keep glibc's own
                with dask.config.set({_TRIM: None}):
                    self._cluster = LocalCluster(
                        n_workers=n,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address="127.0.0.1:0",  # its HTTP server on a free loopback port
                        host="127.0.0.1",
                        silence_logs=40,
                    )
                self.client = Client(self._cluster)
            else:
                self.client = Client(address, timeout=f"{float(timeout_s)}s")
        except OSError as exc:
            if self._cluster is not None:
                self._cluster.close()
            raise InputError(
                f"--dask {address or 'local'}: cannot reach the scheduler: {exc}"
            ) from None
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        self._home: dict = {}  # item -> the address of the worker that last ran it

    def each(self, fn, items, *args, on_result, progress=None) -> None:
        from distributed import as_completed  # (optional: the fleet extra)

        items = list(items)
        by_home: dict = {}
        for i, item in enumerate(items):
            by_home.setdefault(self._home.get(item), []).append(i)
        futures, index = [], {}
        for home, picks in by_home.items():
            where = {} if home is None else {"workers": [home], "allow_other_workers": True}
            batch = self.client.map(
                _at_worker,
                [fn] * len(picks),
                [items[i] for i in picks],
                *[[a] * len(picks) for a in args],
                pure=False,
                **where,
            )
            futures += batch
            index.update((f.key, i) for f, i in zip(batch, picks))
        # with_results: the results come back as the tasks end, not one request each
        done_futures = as_completed(futures, with_results=True, raise_errors=True)
        for done, (future, (worker, result)) in enumerate(done_futures, start=1):
            i = index[future.key]
            self._home[items[i]] = worker
            on_result(i, result)  # a task's error was raised above
            future.release()
            if progress is not None:
                progress(done, len(futures))

    def run_on_workers(self, fn, *args) -> None:
        self.client.run(fn, *args)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def _at_worker(fn, item, *args):
    """A Dask task: (the address of the worker it ran on, ``fn(item, *args)``)."""
    from distributed import get_worker  # (optional: the fleet extra)

    return get_worker().address, fn(item, *args)


def engine_of(dask, workers: int | None = None) -> SerialEngine:
    """The engine of ``--dask``: None (not given) serial, "local" a LocalCluster, else an
    address."""
    if dask is None:
        return SerialEngine()
    return DaskEngine(None if dask == "local" else str(dask), workers)


# ----------------------------------------------------------------------------- review, replay


def log_names(rows: list[dict]) -> list[str]:
    """The rows' logs as paths relative to the folder they share (the table's first column)."""
    paths = [os.path.abspath(r["log"]) for r in rows]
    if len(paths) < 2:
        return [Path(p).name for p in paths]
    root = os.path.commonpath([os.path.dirname(p) for p in paths])
    return [os.path.relpath(p, root) for p in paths]


def merged_distinct(runs: list[Path], ranks_of, chunk: int = 1 << 16):
    """The distinct values of ascending, unique runs (``.npy`` files, memory-mapped) merged,
    without holding them: (their number D, and the values at the ranks ``ranks_of(D)``, e.g.
    `avoid.roc_parts.filler_ranks`).

    Two streaming passes over a k-way merge in chunks (memory: k chunks)."""
    arrays = [np.load(p, mmap_mode="r") for p in runs]
    arrays = [a for a in arrays if a.size]

    def chunks():
        pos = [0] * len(arrays)
        while True:
            live = [i for i, a in enumerate(arrays) if pos[i] < a.size]
            if not live:
                return
            # the smallest of the live runs' chunk ends: every value up to it is in this step
            pivot = min(arrays[i][min(pos[i] + chunk, arrays[i].size) - 1] for i in live)
            parts = []
            for i in live:
                stop = int(np.searchsorted(arrays[i], pivot, side="right"))
                parts.append(np.asarray(arrays[i][pos[i] : stop]))
                pos[i] = stop
            yield np.unique(np.concatenate(parts))

    total = sum(c.size for c in chunks())
    if total == 0:
        return 0, np.zeros(0)
    want = np.asarray(ranks_of(total), dtype=np.int64)
    picked, seen = [], 0
    for c in chunks():
        inside = want[(want >= seen) & (want < seen + c.size)]
        picked.append(c[inside - seen])
        seen += c.size
    return total, np.concatenate(picked)


def fleet_files(paths) -> list[str]:
    """The logs of a fleet job: files as given, directories searched with their
    subdirectories for ``*.mcap`` (a folder of flights)."""
    return [str(p) for p in expand_paths(paths, recursive=True)]
