"""The MAVLink dialect used by the link layer (MAVLink 2, ``common``), imported once.

Importing ``companion.link`` sets ``MAVLINK20=1`` first; this module asserts it so a
stray import order cannot give a v1 dialect.
"""

from __future__ import annotations

import os

import companion.link  # noqa: F401  (sets MAVLINK20 before pymavlink loads)

assert os.environ.get("MAVLINK20") == "1"

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = ["mavlink"]
