"""Review a flight log: summary, plots, recovery of a broken log, reviewer labels (`avoid review`).

``avoid review LOG... [--out DIR] [--at T,...] [--json OUT]``
    `replay.summary.summarize` one flight (one or more rotated MCAP files, in order), print
    `replay.summary.format_summary` and draw `replay.review_plots.plot_review`'s PNGs into
    ``--out`` (default ``<first log stem>-review/`` next to the first log): ``waterfall.png``,
    ``nearest.png``, ``sectors.png``, ``latency.png`` and, when the log holds labels,
    ``roc.png``.
``avoid review --recover BAD.mcap --out GOOD.mcap``
    `replay.reader.recover` a truncated log (a power cut, a killed logger).
``avoid review LOG.mcap --label LABELS --out LABELED.mcap``
    `replay.relabel.add_labels`: copy the log with a reviewer's labels channel per radar.

This module is the CLI glue; the reading is `replay.flight`, the summary `replay.summary`, the
plots `replay.review_plots` and the labels `replay.relabel`.
"""

from __future__ import annotations

from pathlib import Path

from avoid.errors import InputError
from replay.flight import read_flight
from replay.progress import job_progress
from replay.reader import LogError, expand_paths, recover
from replay.relabel import add_labels
from replay.review_plots import parse_at, plot_review
from replay.summary import _roc_or_error, format_summary, summary_of, to_json

__all__ = ["run_cli"]


def _default_out(first: Path) -> Path:
    return first.parent / f"{first.stem}-review"


def run_cli(args) -> int:
    """``avoid review``: summary + plots, ``--recover`` or ``--label`` (see the module doc)."""
    logs = list(getattr(args, "logs", None) or [])
    out = getattr(args, "out", None)
    force = bool(getattr(args, "force", False))
    if args.recover and args.label:
        raise InputError("give --recover or --label, not both")
    if args.recover:
        if logs:
            raise InputError("--recover BAD.mcap takes no other LOG argument")
        if not out:
            raise InputError("--recover needs --out GOOD.mcap (a new file)")
        return _recover_cli(args.recover, out, force)
    if args.label:
        if len(logs) != 1:
            raise InputError(f"--label needs exactly one LOG.mcap, got {len(logs)}")
        if not out:
            raise InputError("--label needs --out LABELED.mcap (a new file)")
        rep = add_labels(logs[0], args.label, out, overwrite=force)
        dropped = (
            f"; replaced {rep['dropped_labels_messages']} Labels messages of the log"
            if rep["dropped_labels_messages"]
            else ""
        )
        print(
            f"wrote {out}: {rep['labelled']} of {rep['frames']} frames labelled "
            f"(source reviewer){dropped}"
        )
        return 0
    if not logs:
        raise LogError("no log files given (avoid review LOG.mcap [LOG2.mcap ...])")
    at = parse_at(args.at)
    paths = expand_paths(logs)
    with job_progress("review: reading", unit="message") as progress:
        flight = read_flight(logs, progress=progress)  # a directory: unfinished files skipped
    roc, roc_error = _roc_or_error(flight)
    summary = summary_of(flight, roc, roc_error=roc_error)
    out_dir = Path(out) if out else _default_out(paths[0])
    written = plot_review(flight, summary, out_dir, at, roc)
    print(format_summary(summary))
    if args.json:
        try:
            Path(args.json).write_text(to_json(summary))
        except OSError as exc:
            raise InputError(f"cannot write --json {args.json}: {exc.strerror or exc}") from None
    print(
        f"plots in {out_dir}/: "
        + ", ".join(p.name for p in written)
        + (f"; summary JSON in {args.json}" if args.json else "")
    )
    return 0


def _recover_cli(bad, good, force: bool = False) -> int:
    with job_progress("review: recovering", unit="B", byte_sizes=True) as progress:
        rep = recover(bad, good, progress=progress, overwrite=force)
    why = f"reading stopped at: {rep.error}" if rep.error else "the file was complete"
    skipped = (
        f"; skipped {rep.skipped_records} damaged record(s), {rep.skipped_bytes} "
        f"bytes (first at {rep.first_skip})"
        if rep.skipped_records
        else ""
    )
    print(
        f"recovered {good}: {rep.messages} messages kept ({rep.chunks} chunks, "
        f"{rep.attachments} attachment(s), {rep.metadata} metadata record(s)); dropped "
        f"{rep.dropped_tail_bytes} bytes of damaged tail; {why}{skipped}"
    )
    return 0
