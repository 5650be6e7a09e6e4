"""The ``sitl-replay`` command line."""

from __future__ import annotations

import sys

from companion.service.subcommands import make_main

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("sitl_replay.simulate",
                 "fly JSBSim's F-16 through a maneuver; write .tlog and truth"),
    "send": ("sitl_replay.send",
             "play a .tlog onto a MAVLink link in real time and record the replies"),
    "evaluate": ("sitl_replay.evaluate",
                 "score a prediction log against the truth, per horizon and phase"),
    "gpws": ("sitl_replay.gpws_suite",
             "run the ground-proximity scenario suite and print its table"),
    "demo": ("sitl_replay.demo",
             "the README's main job: simulate, stream through the service, score"),
}

main = make_main(
    "sitl-replay",
    "Simulated F-16 streams for companion: simulate, replay over UDP, evaluate.",
    SUBCOMMANDS,
)

if __name__ == "__main__":
    sys.exit(main())
