"""Output paths checked before a run, so that a long run's result is not lost at its end
to a typo in ``--json`` or ``--plot``; the JSON reports written there."""

from __future__ import annotations

import json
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


def write_json(path: str | Path, data) -> str | None:
    """``data`` as indented JSON at ``path``; None, or why it could not be written."""
    try:
        Path(path).write_text(json.dumps(data, indent=1) + "\n")
    except OSError as exc:
        return f"{path}: {exc.strerror or exc}"
    return None
