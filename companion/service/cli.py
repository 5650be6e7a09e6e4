"""The ``companion`` command line."""

from __future__ import annotations

import sys

from companion.service.subcommands import make_main

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "run": ("companion.service.daemon", "run the service on a MAVLink link"),
    "replay": ("companion.service.replay",
               "run the pipeline over a recorded .tlog as fast as possible"),
    "tune": ("companion.service.tune",
             "tune the smoother's process noise from the sensor noise (Eq. 16)"),
    "check-config": ("companion.service.check_config", "validate a config file"),
}

main = make_main(
    "companion",
    "MAVLink companion service: trajectory prediction and ground-proximity warning.",
    SUBCOMMANDS,
)

if __name__ == "__main__":
    sys.exit(main())
