"""The files and directories a command was told to write (``--out``, ``--json``, ``--plot``):
checked before any work starts, so that minutes of work never end on a path that cannot be
written, and an existing output is never overwritten unless ``--force`` says so.

`avoid.cli` checks every output option of a command with `check_output` before it runs the
command; a command's default-named outputs (the service's timestamped logs, the review's
``<log>-review/`` beside the log) are not given by the user and not checked here.
"""

from __future__ import annotations

import os
from pathlib import Path

from avoid.errors import InputError

__all__ = ["check_output", "nearest_existing"]


def nearest_existing(path) -> Path:
    """``path`` itself when it exists, else its closest existing ancestor (``.`` at worst)."""
    p = Path(path)
    for candidate in (p, *p.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def check_output(path, force: bool, flag: str, kind: str = "file", inputs=()) -> Path:
    """Refuse an output path that the command could not write, or would overwrite.

    Parameters
    ----------
    path : str or Path
        The path the user gave.
    force : bool
        ``--force``: an existing output may be overwritten.
    flag : str
        The option, for the message (``--json``).
    kind : {"file", "dir"}
        A file goes into an existing, writable directory; a directory is made with its missing
        parents under the closest existing one, which must be writable.
    inputs : iterable of path
        The command's input files and directories: an output that is one of them is refused,
        ``force`` or not.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        One line naming the option and the path: an empty path, a file where a directory is
        wanted or the other way round (even with ``force``: a file is never replaced by a
        directory), one of the ``inputs``, an existing file or non-empty directory without ``force``, a parent that
        is missing, not a directory or not writable.
    """
    if not str(path).strip():
        raise InputError(f"{flag}: empty path")
    p = Path(path)
    where = f"{flag} {p}"
    if p.exists() and any(Path(i).exists() and p.samefile(i) for i in inputs):
        raise InputError(f"{where}: is also an input of the command")
    if kind == "dir":
        if p.exists() and not p.is_dir():
            raise InputError(f"{where}: exists and is not a directory")
        if p.is_dir() and any(p.iterdir()) and not force:
            raise InputError(f"{where}: exists and is not empty (--force to overwrite)")
        parent = nearest_existing(p)
        if not parent.is_dir():
            raise InputError(f"{where}: {parent} is not a directory")
    elif kind == "file":
        if p.is_dir():
            raise InputError(f"{where}: is a directory, not a file")
        if p.exists() and not force:
            raise InputError(f"{where}: exists (--force to overwrite)")
        parent = p.parent
        if not parent.is_dir():
            what = "is not a directory" if parent.exists() else "does not exist"
            raise InputError(f"{where}: directory {parent} {what}")
    else:
        raise ValueError(f"kind must be 'file' or 'dir', got {kind!r}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{where}: directory {parent} is not writable")
    return p
