"""Command lines made of subcommands, each in its own module, imported on demand.

A subcommand module provides ``add_arguments(parser)`` and ``main(args) -> int``;
its docstring is the subcommand's description. Only the chosen subcommand's
module is imported, so ``--help`` stays fast and one subcommand's heavy
dependencies (JSBSim, matplotlib) never load for another.
Exit status: 0 success, 1 runtime failure, 2 bad usage, bad input or bad config.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable

from companion import __version__


def make_main(
    prog: str, description: str, table: dict[str, tuple[str, str]]
) -> Callable[[list[str] | None], int]:
    """Return a ``main(argv)`` for a command whose subcommands are ``table``:
    name -> (module path, one-line help)."""

    def main(argv: list[str] | None = None) -> int:
        parser = argparse.ArgumentParser(prog=prog, description=description)
        parser.add_argument("--version", action="version", version=f"{prog} {__version__}")
        sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
        parsers = {name: sub.add_parser(name, help=help_text, add_help=False)
                   for name, (_, help_text) in table.items()}
        known, _ = parser.parse_known_args(argv)
        chosen = known.command
        module = importlib.import_module(table[chosen][0])
        sp = parsers[chosen]
        sp.description = module.__doc__
        sp.add_argument("-h", "--help", action="help", help="show this help message and exit")
        module.add_arguments(sp)
        args = parser.parse_args(argv)
        try:
            return int(module.main(args) or 0)
        except KeyboardInterrupt:
            return 130

    return main
