"""The one-way import graph, read from the source: no module of cctm_model outside
cctm_model/ros/ imports ROS (rclpy, rcl_interfaces, rosidl_*, builtin_interfaces) or
cctm_model.ros, at module level or inside a function; and no module imports from a layer
above its own (LAYERS). Nothing is imported to check it."""

from __future__ import annotations

import ast

import pytest
from helpers import REPO

PACKAGE = REPO / "src" / "cctm_model" / "cctm_model"
CORE_FILES = sorted(p for p in PACKAGE.rglob("*.py") if p.relative_to(PACKAGE).parts[0] != "ros")


def forbidden(module: str) -> bool:
    top = module.split(".")[0]
    return (
        top in ("rclpy", "rcl_interfaces", "builtin_interfaces")
        or top.startswith("rosidl_")
        or module == "cctm_model.ros"
        or module.startswith("cctm_model.ros.")
    )


def imported_modules(source: str, package: str) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``source``, a module of ``package``
    (relative imports resolved from it), including importlib.import_module / __import__
    of a constant name. ``from pkg import name`` also counts pkg.name (it may be a module)."""
    parts = package.split(".")
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = parts[: len(parts) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            out.append((node.lineno, module))
            out += [(node.lineno, f"{module}.{alias.name}") for alias in node.names]
        elif (
            isinstance(node, ast.Call)
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("import_module", "__import__"):
                out.append((node.lineno, node.args[0].value))
    return out


def package_of(path) -> str:
    return ".".join(["cctm_model", *path.parent.relative_to(PACKAGE).parts])


def test_the_core_files_are_found():
    names = {p.relative_to(PACKAGE).as_posix() for p in CORE_FILES}
    assert {"arm/single_section.py", "topics.py", "bag/reader.py", "bag/evaluate.py"} <= names
    assert not any(n.startswith("ros/") for n in names)


@pytest.mark.parametrize("path", CORE_FILES, ids=lambda p: p.relative_to(PACKAGE).as_posix())
def test_core_module_imports_no_ros(path):
    bad = [
        f"line {line}: {module}"
        for line, module in imported_modules(path.read_text(), package_of(path))
        if forbidden(module)
    ]
    assert not bad, f"{path.relative_to(REPO)} imports ROS or cctm_model.ros: {', '.join(bad)}"


@pytest.mark.parametrize(
    "source",
    [
        "import rclpy",
        "import rclpy.node as n",
        "from rcl_interfaces.msg import Parameter",
        "from rosidl_runtime_py import convert",
        "from builtin_interfaces.msg import Time",
        "from cctm_model.ros import params",
        "from ..ros.bag import cli",
        "from .. import ros",
        "def f():\n    import rclpy",
        "importlib.import_module('rclpy')",
    ],
)
def test_the_check_catches(source):
    assert any(forbidden(m) for _, m in imported_modules(source, "cctm_model.bag"))


@pytest.mark.parametrize(
    "source",
    [
        "import numpy",
        "from ..topics import resolve_name",
        "from . import reader",
        "import ament_index_python",
    ],
)
def test_the_check_lets_through(source):
    assert not any(forbidden(m) for _, m in imported_modules(source, "cctm_model.bag"))


#: cctm_model's layers from the bottom: a module imports only from its own layer or one below.
#: The package's own __init__ (the public API) and _moved (the old paths) stand above them all.
LAYERS = (
    ("arrays", "compiled", "errors", "topics"),
    ("lie",),
    ("kinematics",),
    ("config",),
    ("statics",),
    ("inverse",),
    ("estimation",),
    ("arm",),
    ("policy",),
    ("calibration",),
    ("bag",),
    ("cli",),
    ("ros",),
)
LEVEL = {name: level for level, names in enumerate(LAYERS) for name in names}
ALL_FILES = sorted(PACKAGE.rglob("*.py"))


def layer_of(module: str) -> int | None:
    """The layer of an absolute cctm_model module name; None for the package itself and its
    facade modules, and for anything outside cctm_model."""
    parts = module.split(".")
    if parts[0] != "cctm_model" or len(parts) < 2:
        return None
    return LEVEL.get(parts[1].removesuffix(".py"))


def upward_imports(path) -> list[str]:
    rel = path.relative_to(PACKAGE)
    own = LEVEL.get(rel.parts[0].removesuffix(".py"))
    if own is None:
        return []
    out = []
    for line, module in imported_modules(path.read_text(), package_of(path)):
        level = layer_of(module)
        if level is not None and level > own:
            out.append(f"line {line}: {module} ({LAYERS[level][0]} is above {LAYERS[own][0]})")
    return sorted(set(out))


def test_every_module_has_a_layer():
    tops = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in ALL_FILES}
    assert tops - set(LEVEL) == {"__init__", "_moved"}


@pytest.mark.parametrize("path", ALL_FILES, ids=lambda p: p.relative_to(PACKAGE).as_posix())
def test_no_import_runs_up_a_layer(path):
    bad = upward_imports(path)
    assert not bad, f"{path.relative_to(REPO)} imports from a layer above its own: {'; '.join(bad)}"


def test_the_layer_check_catches(tmp_path, monkeypatch):
    fake = PACKAGE / "kinematics" / "muscle.py"
    monkeypatch.setattr(type(fake), "read_text", lambda self, *a, **k: "from ..arm import ArmModel\n")
    assert upward_imports(fake) == [
        "line 1: cctm_model.arm (arm is above kinematics)",
        "line 1: cctm_model.arm.ArmModel (arm is above kinematics)",
    ]
