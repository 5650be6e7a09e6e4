"""Command lines made of subcommands, each in its own module, imported on demand.

A subcommand module provides ``add_arguments(parser)`` and ``main(args) -> int``;
its docstring is the subcommand's description. Only the chosen subcommand's
module is imported, so ``--help`` stays fast and one subcommand's heavy
dependencies (JSBSim, matplotlib) never load for another.
Exit status: 0 success, 1 runtime failure, 2 bad usage, bad input or bad config,
130 interrupted (Ctrl-C), 141 output pipe closed by its reader.

Loading a subcommand's module (numpy, scipy, pymavlink) takes half a second and more.
A SIGTERM, SIGINT or SIGHUP in that time is held (``hold_signals``): a module that
handles them itself (``TAKES_HELD_SIGNALS``, the daemon) gets them with
``take_held_signals()``; for any other the signal is raised again once it has loaded,
with the handling it always had. Unheld, a SIGHUP then killed the daemon, and systemd
counts death by SIGHUP as a clean exit: the service stayed down.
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
        previous = hold_signals()  # first: the sooner, the smaller the window before it
        try:
            return _main(argv, previous)
        except BaseException:
            release_signals(previous)
            raise

    def _main(argv: list[str] | None, previous: dict | None) -> int:
        parser = argparse.ArgumentParser(prog=prog, description=description)
        parser.add_argument("--version", action="version", version=f"{prog} {__version__}")
        sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
        parsers = {name: sub.add_parser(name, help=help_text, add_help=False)
                   for name, (_, help_text) in table.items()}
        known, _ = parser.parse_known_args(argv)
        chosen = known.command
        try:
            module = importlib.import_module(table[chosen][0])
            # a module that takes them keeps them noted until it has handlers of its own
            # (put back here, a SIGHUP in between killed the daemon)
            if not getattr(module, "TAKES_HELD_SIGNALS", False):
                release_signals(previous)
                for signum in take_held_signals():
                    signal.raise_signal(signum)
            sp = parsers[chosen]
            sp.description = module.__doc__
            sp.add_argument("-h", "--help", action="help",
                            help="show this help message and exit")
            module.add_arguments(sp)
            args = parser.parse_args(argv)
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


HELD_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
_held: list[int] = []  # held by hold_signals, in the order they came, until taken


def hold_signals() -> dict | None:
    """From now on SIGTERM, SIGINT and SIGHUP are only noted (``_held``), until
    ``release_signals`` puts back the handlers returned here, or the caller installs its
    own. From the main thread only (elsewhere None: signals are not ours to handle)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return {s: signal.signal(s, lambda signum, _frame: _held.append(signum))
            for s in HELD_SIGNALS}


def release_signals(previous: dict | None) -> None:
    """The handlers ``hold_signals`` replaced, back (what it held stays in ``_held``)."""
    for s, handler in (previous or {}).items():
        signal.signal(s, handler)


def take_held_signals() -> list[int]:
    """The signals ``hold_signals`` held, each once, oldest first; forgotten after."""
    taken = list(dict.fromkeys(_held))
    _held.clear()
    return taken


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
