"""The only code that knows MAVLink: framing and decoding, time bases, encoding, links.

MAVLink 2 is required (message 332 has no MAVLink 1 form): ``MAVLINK20=1`` is set here,
before any module of this package imports pymavlink, so ``mavutil`` picks the v2.0
dialects whatever the caller imported first.
"""

import os

os.environ["MAVLINK20"] = "1"
