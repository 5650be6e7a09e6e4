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
