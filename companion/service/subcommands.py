"""Command lines made of subcommands, each in its own module, imported on demand.

A subcommand module provides ``add_arguments(parser)`` and ``main(args) -> int``;
its docstring is the subcommand's description. Only the chosen subcommand's
module is imported, so ``--help`` stays fast and one subcommand's heavy
dependencies (JSBSim, matplotlib) never load for another.
Exit status: 0 success, 1 runtime failure, 2 bad usage, bad input or bad config,
130 interrupted (Ctrl-C), 141 output pipe closed by its reader.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator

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
        except KeyboardInterrupt:  # before (or outside) a loop that stops cleanly on it
            print(f"{prog} {chosen}: interrupted", file=sys.stderr)
            return 130
        except BrokenPipeError:
            # stdout closed by the reader (``| head``): stop quietly, as a shell tool does;
            # stdout goes to /dev/null so the interpreter's own flush at exit cannot fail
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 141  # 128 + SIGPIPE, what a shell reports for it

    return main


@contextlib.contextmanager
def interrupt_flag() -> Iterator[threading.Event]:
    """An Event that SIGINT (Ctrl-C) sets while the block runs, for a loop that stops at
    a boundary of its own (a message, a packet) and leaves whole files behind. Installed
    from the main thread only; in another thread the Event is never set by the signal.

    A flag, and not the KeyboardInterrupt raised wherever the signal lands: that one can
    cut a record in two, or be swallowed by a finaliser and the loop go on to the end.
    """
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = signal.signal(signal.SIGINT, lambda _sig, _frame: stop.set())
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)
