"""Progress of a long job on the terminal (``avoid sim dataset``, ``roc``, ``replay``,
``review``, ``locate``)."""

from __future__ import annotations

import sys


def tty_progress(what: str):
    """A ``show(done, total)`` that redraws ``<what> NN%`` on stderr, or None when stderr is not
    a terminal (no progress lines in logs and pipes). ``show.finish()`` ends the line when the
    work stops short of 100 %."""
    if not sys.stderr.isatty():
        return None
    state = {"last": -1, "open": False}

    def show(done: int, total: int) -> None:
        pct = int(100 * done / total) if total else 100
        if pct != state["last"]:
            state["last"] = pct
            state["open"] = done < total
            end = "" if state["open"] else "\n"
            print(f"\r{what} {pct:3d}%", end=end, file=sys.stderr, flush=True)

    def finish() -> None:
        if state["open"]:
            state["open"] = False
            print(file=sys.stderr, flush=True)

    show.finish = finish
    return show
