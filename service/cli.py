"""CLI glue of `avoid run` and `avoid node`: config layers, logging, the runner."""

from __future__ import annotations

import logging
import os
import shlex
import sys

# The per-frame products are tiny: BLAS threads only add wake-up latency (milliseconds) to the
# safety path. Set before numpy is imported by the runner; an explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from service.config import load_config  # noqa: E402 (after the BLAS settings, before numpy)


def _config(args):
    overrides = list(args.set)
    for flag, key in (
        ("source", "radar.source"),
        ("mavlink", "mavlink.url"),
        ("detector", "detector.spec"),
        ("foxglove", "foxglove.enabled"),
    ):
        value = getattr(args, flag, None)
        if value is not None:  # given, even empty: `--mavlink ''` is refused, not ignored
            overrides.append((f"--{flag} {shlex.quote(value)}", f"{key}={value}"))
    return load_config(args.config, os.environ, overrides)


def _logging() -> None:
    # under systemd (JOURNAL_STREAM set) the journal adds the time; a priority prefix instead
    journal = "JOURNAL_STREAM" in os.environ
    fmt = (
        "<%(levelno)s>%(name)s: %(message)s"
        if journal
        else "%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.basicConfig(level=logging.INFO, format=fmt, stream=sys.stderr)


def run_cli(args) -> int:
    _logging()  # first: a dropped detector.threshold is a WARNING of the config loader
    cfg = _config(args)  # before the runner's imports (~0.2 s): a bad config is refused at once
    from service.runner import (
        run,  # (after the config is read: a bad one exits 2 before the pipeline's imports)
    )

    stats = run(cfg, duration_s=args.duration)
    print("\n".join(stats.summary()), file=sys.stderr)
    return 0


def node_cli(args) -> int:
    _logging()
    cfg = _config(args)
    from service.runner import (
        run_node,  # (after the config is read: a bad one exits 2 before the pipeline's imports)
    )

    return run_node(args.name, cfg, duration_s=args.duration)
