"""The workspace set-up is idempotent: a second run against a ready venv installs nothing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import REPO

VENV = Path(sys.prefix)
STAMP = VENV / ".cctm-requirements.sha256"


def _snapshot(site: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in site.iterdir()}


@pytest.mark.skipif(not STAMP.is_file(), reason="tests not running in a venv made by tools/setup_venv.sh")
def test_second_setup_run_reinstalls_nothing():
    site = next(VENV.glob("lib/python3.*/site-packages"))
    before_stamp = STAMP.read_text(), STAMP.stat().st_mtime_ns
    before_site = _snapshot(site)
    env = dict(os.environ, CCTM_VENV=str(VENV), PYTHON=str(Path(sys.base_prefix) / "bin" / "python3.11"))
    out = subprocess.run(["bash", str(REPO / "tools" / "setup_venv.sh")], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "venv up to date" in out.stderr, out.stderr
    assert "pip install" not in out.stderr
    assert (STAMP.read_text(), STAMP.stat().st_mtime_ns) == before_stamp
    assert _snapshot(site) == before_site


def test_setup_refuses_a_python_that_is_not_3_11(tmp_path):
    fake = tmp_path / "python3"
    fake.write_text("#!/bin/sh\nexec /bin/false\n")
    fake.chmod(0o755)
    env = dict(os.environ, CCTM_VENV=str(tmp_path / "venv"), PYTHON=str(fake))
    out = subprocess.run(["bash", str(REPO / "tools" / "setup_venv.sh")], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert "is not CPython 3.11" in out.stderr
    assert not (tmp_path / "venv").exists()  # nothing created
