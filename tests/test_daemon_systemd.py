"""The systemd unit: the lifecycle and hardening the daemon relies on, and
``systemd-analyze verify`` where systemd's tools are installed."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "companion.service"


def _directives() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith(("#", "[")):
            continue
        key, _, value = line.partition("=")
        out.setdefault(key, []).append(value)
    return out


@pytest.mark.parametrize(("key", "value"), [
    ("Type", "notify"), ("Restart", "on-failure"), ("RestartPreventExitStatus", "2"),
    ("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("ProtectHome", "yes"),
    ("PrivateTmp", "yes"), ("DynamicUser", "yes"), ("SupplementaryGroups", "dialout"),
    ("LogsDirectory", "companion"), ("StateDirectory", "companion"),
    ("ExecReload", "/bin/kill -HUP $MAINPID"),
])
def test_unit_sets(key: str, value: str) -> None:
    assert value in _directives().get(key, []), key


def test_a_bad_config_is_not_restarted() -> None:
    # RestartPreventExitStatus= is about the main process only: an ExecStartPre= config
    # check failing with 2 would be restarted (Restart=on-failure) up to the start limit
    d = _directives()
    assert "2" in d["RestartPreventExitStatus"]
    assert all(v.startswith("-") for v in d.get("ExecStartPre", [])), d["ExecStartPre"]


def test_unit_runs_the_daemon_on_the_etc_config_with_a_watchdog() -> None:
    d = _directives()
    assert d["ExecStart"][0].endswith("companion run --config /etc/companion/companion.yaml")
    assert d["WatchdogSec"][0].rstrip("s").isdigit()
    assert any(v.startswith("char-tty") for v in d["DeviceAllow"])


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_analyze_verify_accepts_the_unit(tmp_path: Path) -> None:
    companion = Path(sys.executable).with_name("companion")
    unit = tmp_path / "companion.service"
    unit.write_text(UNIT.read_text().replace("/opt/companion/venv/bin/companion",
                                             str(companion)))
    proc = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "companion.service" not in proc.stderr, proc.stderr
