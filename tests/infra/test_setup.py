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
    out = subprocess.run(
        ["bash", str(REPO / "tools" / "setup_venv.sh")], env=env, capture_output=True, text=True, timeout=120
    )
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
    out = subprocess.run(
        ["bash", str(REPO / "tools" / "setup_venv.sh")], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 1
    assert "is not CPython 3.11" in out.stderr
    assert not (tmp_path / "venv").exists()  # nothing created


# ------------------------------------------------- imports against package.xml dependencies

import ast  # noqa: E402
import importlib.metadata  # noqa: E402
import xml.etree.ElementTree as ET  # noqa: E402

#: Python distributions -> their rosdep keys (ros/rosdistro rosdep/python.yaml).
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "PyYAML": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "rosbags": "python3-rosbags-pip",
    "numba": "python3-numba",
}
#: Distributions without a rosdep key that come with a declared one (checked below against
#: its installed requirements): the mcap chunk codecs are rosbags' own dependencies.
VIA = {"lz4": "rosbags", "backports.zstd": "rosbags"}
#: Standard library of a newer Python (tried first, the backport is the fallback).
NEWER_STDLIB = {"compression"}  # compression.zstd, Python >= 3.14
#: Declared dependencies no Python import shows.
NOT_IMPORTED = {"cctm_msgs": {"rosidl_default_runtime"}}


def _imports(package_dir: Path) -> dict[str, set[str]]:
    """Top-level module -> the files importing it (absolute imports only), every .py of a package."""
    out: dict[str, set[str]] = {}
    for path in package_dir.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif (
                isinstance(node, ast.Call)
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and isinstance(node.args[0].value, str)
            ):
                f = node.func
                if (f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")) in (
                    "import_module",
                    "__import__",
                ):
                    names = [node.args[0].value]
            for name in names:
                if name.startswith("."):  # import_module(".x", __package__): the package's own
                    continue
                out.setdefault(name.split(".")[0], set()).add(path.relative_to(REPO).as_posix())
    return out


def _declared(package: str) -> set[str]:
    root = ET.parse(REPO / "src" / package / "package.xml").getroot()
    return {e.text.strip() for tag in ("depend", "exec_depend") for e in root.iter(tag)}


def _is_ros_package(name: str) -> bool:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        get_package_share_directory(name)
    except PackageNotFoundError:
        return False
    return True


def required_keys(package: str) -> dict[str, set[str]]:
    """rosdep key -> the files whose imports need it, for the Python package ``package``."""
    distributions = importlib.metadata.packages_distributions()
    need: dict[str, set[str]] = {}
    for module, files in _imports(REPO / "src" / package / package).items():
        if (
            module == package
            or module in sys.stdlib_module_names
            or module in NEWER_STDLIB
            or module == "__future__"
        ):
            continue
        if _is_ros_package(module):
            key = module
        else:
            dists = [d for d in distributions.get(module, []) if not d.startswith("ros-")]
            assert dists, (
                f"{module} (imported by {sorted(files)}) is neither a ROS package nor an installed "
                "distribution"
            )
            dist = dists[0]
            key = ROSDEP_KEYS.get(dist) or ROSDEP_KEYS.get(VIA.get(dist, ""))
            assert key, (
                f"no rosdep key known for distribution {dist} (module {module}, imported by "
                f"{sorted(files)}): add it to ROSDEP_KEYS"
            )
        need.setdefault(key, set()).update(files)
    return need


@pytest.mark.parametrize("package", ["cctm_model", "cctm_sim_driver"])
def test_every_import_is_a_declared_runtime_dependency(package):
    need, declared = required_keys(package), _declared(package)
    missing = {k: sorted(v) for k, v in need.items() if k not in declared}
    assert not missing, f"src/{package}/package.xml lacks <exec_depend> for {missing}"
    unused = declared - set(need) - NOT_IMPORTED.get(package, set())
    assert not unused, (
        f"src/{package}/package.xml declares {sorted(unused)}, which nothing in src/{package} imports"
    )


def test_the_codecs_come_with_rosbags():
    required = {
        r.split(";")[0].split(">")[0].split("=")[0].split("<")[0].strip().lower()
        for r in importlib.metadata.requires("rosbags") or []
    }
    for dist, via in VIA.items():
        assert via == "rosbags" and dist.lower() in required, (dist, sorted(required))


def test_the_message_package_depends_on_every_package_its_fields_use():
    used = set()
    for path in (REPO / "src" / "cctm_msgs").glob("*/*.[ms][rs][gv]"):
        for line in path.read_text().splitlines():
            field = line.split("#")[0].split()
            if field and "/" in field[0]:
                used.add(field[0].split("/")[0])
    assert used == {"std_msgs", "geometry_msgs"}, used
    assert used <= _declared("cctm_msgs")
    cmake = (REPO / "src" / "cctm_msgs" / "CMakeLists.txt").read_text()
    assert all(f"find_package({p} REQUIRED)" in cmake for p in used)


def test_the_dependency_check_catches_a_missing_one(monkeypatch):
    """The check itself: with python3-tqdm left out of the declared set, it fails."""
    real = _declared("cctm_model")
    monkeypatch.setattr(sys.modules[__name__], "_declared", lambda p: real - {"python3-tqdm"})
    with pytest.raises(AssertionError, match="python3-tqdm"):
        test_every_import_is_a_declared_runtime_dependency("cctm_model")
