"""Progress of a long job on the terminal (``avoid sim dataset``, ``roc``, ``replay``,
``review``, ``locate``, ``make thresholds``): one tqdm bar on stderr with the count, the rate
and the time left, drawn only when stderr is a terminal (nothing in logs, pipes and tests).

The jobs themselves take a plain callback ``progress(done, total)`` (the pure core, which
imports nothing of this layer, takes the same callable): `job_progress` is that callable.
"""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["DELAY_S", "JobProgress", "job_progress"]

DELAY_S = 1.0  # a job that ends sooner draws nothing


class JobProgress:
    """``show(done, total[, what])``: moves the bar to ``done`` of ``total`` (``what``, when
    given, is shown after the numbers: the phase or the item at work). ``close()`` ends the
    line; a ``with`` block closes it, also on an error."""

    def __init__(self, what: str, unit: str, file, *, byte_sizes: bool = False):
        self._bar = tqdm(
            desc=what,
            unit=unit,
            file=file,
            disable=not _is_terminal(file),
            delay=DELAY_S,
            mininterval=0.2,
            miniters=1,  # the jobs call per block: redraw on time alone, as the rate changes
            dynamic_ncols=True,
            unit_scale=byte_sizes,
            unit_divisor=1024 if byte_sizes else 1000,
        )

    def __call__(self, done: int, total: int, what: str | None = None) -> None:
        bar = self._bar
        if bar.disable:
            return
        if bar.total != total:
            bar.total = total
        if what is not None:
            bar.set_postfix_str(what, refresh=False)
        bar.update(done - bar.n)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> JobProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _is_terminal(stream) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def job_progress(what: str, unit: str = "frame", *, byte_sizes: bool = False) -> JobProgress:
    """The progress bar of one job on stderr, e.g. ``roc: scoring 12000/100200 frame
    [00:03<00:21, 3950 frame/s]``; a no-op when stderr is not a terminal.

    ``byte_sizes``: the counts are bytes, shown as KB, MB (``--recover``)."""
    return JobProgress(what, unit, sys.stderr, byte_sizes=byte_sizes)
