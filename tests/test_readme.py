"""The README's test command is the one CI runs."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    command = "python -m pytest -q -n 2 --dist loadfile"
    assert command in readme.split("## ")[0], "README's opening must hold the test command"
    assert f"\n{command}\n" in ci


def test_readme_opens_with_the_two_commands() -> None:
    opening = (ROOT / "README.md").read_text().split("## ")[0]
    assert "sitl-replay demo" in opening
    assert opening.count("```sh") == 2
