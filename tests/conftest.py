"""Fixtures shared by the tests."""

from __future__ import annotations

import logging
from collections.abc import Iterator

import pytest


@pytest.fixture
def companion_log() -> Iterator[list[str]]:
    """The messages the ``companion`` logger emits during the test, at INFO and above.
    Not pytest's caplog: once a command has run in-process, its logger does not propagate
    to the root logger caplog listens on (``companion.service.logsetup``)."""
    messages: list[str] = []
    handler = logging.Handler(logging.INFO)
    handler.emit = lambda record: messages.append(record.getMessage())  # type: ignore[method-assign]
    logger = logging.getLogger("companion")
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        yield messages
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
