"""`make lint` is ruff check and ruff format --check, and `make test` runs it before pytest;
ruff is pinned in requirements.lock.txt, so a fresh clone has it."""

from __future__ import annotations

import subprocess

from helpers import REPO


def test_make_test_lints_before_pytest():
    out = subprocess.run(["make", "-n", "test"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    lint = next(i for i, line in enumerate(lines) if 'ruff" check .' in line and "format --check ." in line)
    tests = next(i for i, line in enumerate(lines) if "-m pytest tests" in line)
    assert lint < tests, out


def test_ruff_is_pinned():
    pins = (REPO / "requirements.lock.txt").read_text().splitlines()
    assert any(line.startswith("ruff==") for line in pins)
