"""Logging to stderr: the journal under systemd, a terminal otherwise.

Under systemd (``JOURNAL_STREAM`` set) each line starts with its syslog priority
``<N>`` (the journal reads it; SyslogLevelPrefix is on by default) and carries no
timestamp, which the journal adds; on a terminal lines carry a UTC timestamp.
"""

from __future__ import annotations

import logging
import os
import sys
import time

_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3,
             logging.CRITICAL: 2}


class _JournalFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        prio = _PRIORITY.get(record.levelno, 6)
        return f"<{prio}>{super().format(record)}"


def setup_logging(level: str = "info") -> logging.Logger:
    """Configure the ``companion`` logger once (again: only the level changes)."""
    logger = logging.getLogger("companion")
    logger.setLevel(getattr(logging, level.upper(), logging.INFO))
    if not any(getattr(h, "_companion", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler._companion = True  # type: ignore[attr-defined]
        if os.environ.get("JOURNAL_STREAM"):
            handler.setFormatter(_JournalFormatter("%(message)s"))
        else:
            fmt = logging.Formatter("%(asctime)s.%(msecs)03dZ %(levelname)s %(message)s",
                                    "%Y-%m-%dT%H:%M:%S")
            fmt.converter = time.gmtime
            handler.setFormatter(fmt)
        logger.addHandler(handler)
        logger.propagate = False
    return logger
