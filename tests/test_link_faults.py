"""Link faults that used to pass unseen, on real sockets on 127.0.0.1: a listen address
that is not ours (a config error, not "another tool on the port")."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from robust_helpers import free_port


def _run(url: str) -> subprocess.CompletedProcess:
    cfg = Path(__file__).resolve().parents[1] / "config" / "f16.yaml"
    return subprocess.run([sys.executable, "-m", "companion.service.cli", "run", "--config",
                           str(cfg), "--link", url], capture_output=True, text=True,
                          timeout=60)


@pytest.mark.slow
@pytest.mark.parametrize(("scheme", "host", "message"), [
    ("udpin", "nonexist.invalid", "nonexist.invalid is not a known host name"),
    ("udpin", "8.8.8.8", "8.8.8.8 is not an address of this machine"),
    ("tcpin", "nonexist.invalid", "nonexist.invalid is not a known host name"),
    ("tcpin", "8.8.8.8", "8.8.8.8 is not an address of this machine"),
])
def test_a_listen_address_that_is_not_ours_is_a_config_error(
        scheme: str, host: str, message: str) -> None:
    port = free_port()
    proc = _run(f"{scheme}:{host}:{port}")
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "another companion" not in proc.stderr and "Traceback" not in proc.stderr
