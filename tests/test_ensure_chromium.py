"""scripts/ensure_chromium.sh: a no-op when chromium is there; when it cannot be installed, a
warning outside CI and a loud failure under CI=true. The system is never touched: `id`,
`sudo` and `apt-get` are stubs on a private PATH."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "ensure_chromium.sh"
BASH = "/bin/bash"


def _stub(bin_dir: Path, name: str, body: str) -> None:
    p = bin_dir / name
    p.write_text(f"#!{BASH}\n{body}\n")
    p.chmod(0o755)


def _run(tmp_path, chromium, ci=None, uid="1000", apt_rc=None):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    _stub(bin_dir, "id", f"echo {uid}")
    if apt_rc is not None:
        _stub(bin_dir, "apt-get", f"exit {apt_rc}")
    env = {"PATH": str(bin_dir), "CHROMIUM": str(chromium), "HOME": str(tmp_path)}
    if ci is not None:
        env["CI"] = ci
    return subprocess.run([BASH, str(SCRIPT)], env=env, capture_output=True, text=True, timeout=30)


def test_present_chromium_is_a_no_op(tmp_path):
    res = _run(tmp_path, sys.executable, ci="true")  # any executable stands for chromium
    assert res.returncode == 0 and res.stderr == ""


@pytest.mark.parametrize("ci, rc, word", [(None, 0, "warning"), ("false", 0, "warning"), ("true", 1, "ERROR")])
def test_missing_chromium_not_root_no_sudo(tmp_path, ci, rc, word):
    res = _run(tmp_path, tmp_path / "no-chromium", ci=ci)
    assert res.returncode == rc, res.stderr
    assert word in res.stderr and "not root" in res.stderr and "'chromium'" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1  # one line that says why


@pytest.mark.parametrize("ci, rc", [(None, 0), ("true", 1)])
def test_failed_apt_get_is_reported_with_its_exit_status(tmp_path, ci, rc):
    res = _run(tmp_path, tmp_path / "no-chromium", ci=ci, uid="0", apt_rc=100)
    assert res.returncode == rc, res.stderr
    assert "apt-get update failed (exit 100)" in res.stderr
    if ci == "true":
        assert "CI=true" in res.stderr

