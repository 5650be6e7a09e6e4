"""Output paths checked before a run, so that a long run's result is not lost at its end
to a typo in ``--json`` or ``--plot``."""

from __future__ import annotations

import os
from pathlib import Path


def output_file_problem(path: str | Path) -> str | None:
    """Why a file cannot be written at ``path`` (a one-line message), or None."""
    p = Path(path)
    if p.is_dir():
        return f"{p}: is a directory"
    parent = p.parent
    if not parent.is_dir():
        return f"{p}: {parent} is not a directory"
    if not os.access(parent, os.W_OK):
        return f"{p}: {parent} is not writable"
    return None
