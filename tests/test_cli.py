"""The console scripts exist and list their subcommands."""

from __future__ import annotations

import subprocess
import sys

import pytest

from companion import __version__


@pytest.mark.parametrize(
    ("script", "subcommands"),
    [
        ("companion", ["run", "replay", "tune", "check-config"]),
        ("sitl-replay", ["simulate", "send", "evaluate", "gpws", "demo"]),
    ],
)
def test_help_lists_every_subcommand(script: str, subcommands: list[str]) -> None:
    out = subprocess.run([script, "--help"], capture_output=True, text=True, check=True).stdout
    for name in subcommands:
        assert name in out, f"{script} --help does not list {name}"


@pytest.mark.parametrize("script", ["companion", "sitl-replay"])
def test_version_is_the_package_version(script: str) -> None:
    out = subprocess.run([script, "--version"], capture_output=True, text=True, check=True).stdout
    assert __version__ in out


def test_unknown_subcommand_is_a_usage_error_without_traceback() -> None:
    proc = subprocess.run([sys.executable, "-m", "companion.service.cli", "fly"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "invalid choice" in proc.stderr


def test_ctrl_c_outside_a_stopping_loop_exits_130_saying_so(tmp_path, monkeypatch,
                                                             capsys) -> None:
    from companion.service.subcommands import make_main

    (tmp_path / "slow_start.py").write_text(
        '"""A subcommand interrupted while it starts."""\n'
        "def add_arguments(parser):\n    pass\n\n"
        "def main(args):\n    raise KeyboardInterrupt\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    main = make_main("tool", "a tool", {"start": ("slow_start", "starts slowly")})
    assert main(["start"]) == 130
    assert capsys.readouterr().err == "tool start: interrupted\n"


def _tool(tmp_path, module_text: str) -> subprocess.CompletedProcess:
    """A command made by make_main whose one subcommand's module is ``module_text``,
    run as a real process (its signals are real)."""
    (tmp_path / "starting.py").write_text(module_text)
    # SIGINT as an interactive start has it: a parent started in the background by a
    # script (``cmd &``) passes it on ignored, and Python then leaves it ignored
    code = ("import signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from companion.service.subcommands import make_main\n"
            "main = make_main('tool', 'a tool', {'start': ('starting', 'starts')})\n"
            "sys.exit(main(['start']))\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, env={**__import__("os").environ,
                                           "PYTHONPATH": str(tmp_path)})


def test_signals_while_a_subcommand_loads_are_held_for_a_module_that_takes_them(
        tmp_path) -> None:
    """The daemon's case: a SIGHUP (or SIGTERM) while numpy and scipy load used to kill
    the process, which systemd counts as a clean exit (the service stayed down). They
    stay held until the module has handlers of its own: none lands in between."""
    proc = _tool(tmp_path, (
        '"""Takes its start-up signals."""\n'
        "import os, signal\n"
        "TAKES_HELD_SIGNALS = True\n"
        "os.kill(os.getpid(), signal.SIGHUP)\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "os.kill(os.getpid(), signal.SIGHUP)\n"
        "def add_arguments(parser):\n    pass\n\n"
        "def main(args):\n"
        "    from companion.service.subcommands import take_held_signals\n"
        "    os.kill(os.getpid(), signal.SIGINT)  # before it has handlers of its own\n"
        "    print(' '.join(signal.Signals(s).name for s in take_held_signals()))\n"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("\n")[0] == "SIGHUP SIGTERM SIGINT"


@pytest.mark.parametrize(("signum", "returncode", "stderr"), [
    (2, 130, "tool start: interrupted\n"),  # SIGINT: the KeyboardInterrupt, caught as ever
    (15, -15, ""),  # SIGTERM: the default action, once the module has loaded
])
def test_signals_while_any_other_subcommand_loads_act_as_always_once_it_has_loaded(
        tmp_path, signum: int, returncode: int, stderr: str) -> None:
    proc = _tool(tmp_path, (
        '"""Leaves its signals to Python."""\n'
        "import os, sys\n"
        f"os.kill(os.getpid(), {signum})\n"
        "print('loaded', flush=True)\n"
        "def add_arguments(parser):\n    pass\n\n"
        "def main(args):\n    print('ran')\n"))
    assert proc.returncode == returncode, proc.stderr
    assert proc.stdout == "loaded\n" and proc.stderr == stderr
