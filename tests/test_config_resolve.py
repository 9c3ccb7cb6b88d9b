"""Configs are installed (share/cctm_model/config) and named three ways: a path, a
package-relative package://cctm_model/config/arms/<arm>.yaml, or a bare arm name; every tool's
--arm and the nodes' arm_config go through config.resolve_config, from any working directory.
A bad config makes each tool and node exit 2 with "file: field: problem" and no traceback."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from helpers import ARMS, CONFIG, REPO
from ros_harness import executable, next_domain_id, popen, ros_env

from cctm_model import ArmModel, ConfigError
from cctm_model.config import installed_configs, load_muscle, package_share, resolve_config

SHARE = package_share("cctm_model")
PKG_HELICAL = "package://cctm_model/config/arms/helical_50mm.yaml"
BAD_NAME = (
    "name: bad\nmuscle: package://cctm_model/config/muscle.yaml\n"
    'actuators:\n  - {name: "m\u00fc", radius: 0.02, angle: 0.0}\n'
)


def test_make_build_installs_config_with_its_layout():
    files = sorted(p.relative_to(CONFIG) for p in CONFIG.rglob("*") if p.is_file())
    assert files and (SHARE / "config" / "arms" / "helical_50mm.yaml").is_file()
    for rel in files:
        assert (SHARE / "config" / rel).read_bytes() == (CONFIG / rel).read_bytes(), rel
    assert installed_configs("arm") == sorted(p.stem for p in ARMS.glob("*.yaml"))
    assert "muscle" in installed_configs("muscle")


@pytest.mark.parametrize("ref", ["helical_50mm", PKG_HELICAL])
def test_bare_names_and_package_paths_work_from_any_directory(tmp_path, monkeypatch, ref):
    monkeypatch.chdir(tmp_path)
    arm = ArmModel.from_yaml(ref)
    assert arm.name == "helical_50mm"
    assert arm.spec.source == str(SHARE / "config" / "arms" / "helical_50mm.yaml")
    # Its muscle: ../muscle.yaml, relative to the installed arm file.
    assert os.path.samefile(arm.spec.muscle.source, SHARE / "config" / "muscle.yaml")
    ref_arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    assert (arm.A == ref_arm.A).all() and arm.actuator_names == ref_arm.actuator_names


def test_a_muscle_by_name_and_an_arm_whose_muscle_is_a_package_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert load_muscle("muscle").source == str(SHARE / "config" / "muscle.yaml")
    arm = tmp_path / "arm.yaml"
    arm.write_text(
        "name: a\nmuscle: package://cctm_model/config/muscle.yaml\nactuators:\n"
        "  - {name: m1, radius: 0.02, angle: 0.0}\n  - {name: m2, radius: 0.02, angle: 3.14}\n"
    )
    assert ArmModel.from_yaml(arm).spec.muscle.source == str(SHARE / "config" / "muscle.yaml")
    assert ArmModel.from_yaml(ARMS / "spatial_50mm.yaml").with_muscle("muscle").spec.muscle.source == str(
        SHARE / "config" / "muscle.yaml"
    )


def test_a_path_stays_a_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "helical_50mm").write_text(
        "not used"
    )  # a file of that exact name wins over the installed arm
    assert resolve_config("helical_50mm") == Path("helical_50mm")
    assert resolve_config("config/arms/helical_50mm.yaml") == Path("config/arms/helical_50mm.yaml")
    assert resolve_config(Path("spatial_50mm")) == Path("spatial_50mm")  # a Path is never a name
    assert resolve_config("m.yaml", "muscle", base_dir="/x") == Path("/x/m.yaml")
    with pytest.raises(ConfigError, match="cannot be read"):
        ArmModel.from_yaml("config/arms/helical_50mm.yaml")  # relative to this directory, where it is not


BAD_REFS = [
    (
        "helical_5mm",
        "no file of this name and no installed arm config 'helical_5mm' in",
        "(installed: helical_50mm, planar_102mm",
    ),
    (
        "package://no_such_pkg/config/arms/a.yaml",
        "ROS package 'no_such_pkg' is not installed",
        "AMENT_PREFIX_PATH",
    ),
    ("package://cctm_model/config/arms/nope.yaml", "nope.yaml does not exist", str(SHARE)),
    ("package://cctm_model", "must be package://<package>/<path inside its share directory>", ""),
    ("package:///config/arms/a.yaml", "must be package://<package>/<path inside its share directory>", ""),
]


@pytest.mark.parametrize("ref, problem, more", BAD_REFS, ids=[b[0] for b in BAD_REFS])
def test_unresolvable_references_name_the_reference(ref, problem, more):
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(ref)
    assert (err.value.source, err.value.field) == (ref, "<file>")
    assert (
        str(err.value).startswith(f"{ref}: <file>: ")
        and problem in err.value.problem
        and more in err.value.problem
    ), err.value


def test_an_unresolvable_muscle_reference_names_the_arm_file_and_field(tmp_path):
    arm = tmp_path / "arm.yaml"
    arm.write_text(
        "name: a\nmuscle: package://no_such_pkg/muscle.yaml\n"
        "actuators:\n  - {name: m1, radius: 0.02, angle: 0.0}\n"
    )
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(arm)
    assert (err.value.source, err.value.field) == (str(arm), "muscle") and "no_such_pkg" in err.value.problem


def test_without_the_ament_index_a_name_says_what_is_missing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    with pytest.raises(
        ConfigError,
        match=(
            r"^helical_50mm: <file>: no file of this name, and no installed arm config: "
            r".*AMENT_PREFIX_PATH is not set"
        ),
    ):
        ArmModel.from_yaml("helical_50mm")
    assert installed_configs("arm") == []
    assert ArmModel.from_yaml(ARMS / "helical_50mm.yaml").name == "helical_50mm"  # paths need no index


def test_bringup_gives_its_children_the_resolved_file(tmp_path, monkeypatch):
    from cctm_sim_driver.bringup import Suite

    monkeypatch.chdir(tmp_path)
    for ref in ("helical_50mm", PKG_HELICAL):
        suite = Suite(ref)
        assert suite.arm_config == SHARE / "config" / "arms" / "helical_50mm.yaml"
        assert f"arm_config:={suite.arm_config}" in suite.children[0].cmd


def test_cctm_eval_finds_the_arm_a_sample_bag_names_from_another_directory(tmp_path, monkeypatch):
    """The sample bags name config/arms/<arm>.yaml (recorded at the repository root)."""
    from cctm_model.bag.evaluate import StepOptions, read_bag_steps

    monkeypatch.chdir(tmp_path)
    m = read_bag_steps(REPO / "bags" / "planar_50mm_sweep", None, options=StepOptions(progress=False))
    assert m.arm.spec.source == str(SHARE / "config" / "arms" / "planar_50mm.yaml")


# ---------------------------------------------------------------- tools and nodes, exit 2


def run(cmd, cwd, timeout=180):
    return subprocess.run(
        cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=ros_env(next_domain_id())
    )


def test_tools_take_bare_names_from_another_directory(tmp_path):
    res = run([executable("cctm_model", "cctm-sweep"), "--steps", "1", "helical_50mm", PKG_HELICAL], tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("arm helical_50mm (3 muscles)") == 2
    res = run(
        [executable("cctm_model", "cctm-sweep"), "--steps", "1"], tmp_path
    )  # no ./config: the installed arms
    shipped = len(list((REPO / "config" / "arms").glob("*.yaml")))
    assert res.returncode == 0 and res.stdout.count("\narm ") + res.stdout.startswith("arm ") == shipped, (
        res.stderr
    )
    res = run(
        [
            executable("cctm_model", "cctm-eval"),
            str(REPO / "bags" / "planar_50mm_sweep"),
            "--arm",
            "planar_50mm",
            "-o",
            str(tmp_path / "report"),
            "--no-plots",
            "--no-progress",
        ],
        tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "report" / "summary.csv").is_file()


@pytest.fixture
def bad_arm(tmp_path):
    path = tmp_path / "bad_arm.yaml"
    path.write_text(BAD_NAME, encoding="utf-8")
    return path


def test_every_tool_exits_2_on_a_bad_config(tmp_path, bad_arm):
    expected = f"{bad_arm}: actuators[0].name: must be a ROS name token"
    bag = str(REPO / "bags" / "helical_50mm_sweep")
    commands = [
        [executable("cctm_model", "cctm-sweep"), str(bad_arm)],
        [
            executable("cctm_model", "cctm-eval"),
            bag,
            "--arm",
            str(bad_arm),
            "-o",
            str(tmp_path / "r"),
            "--no-plots",
            "--no-progress",
        ],
        [
            executable("cctm_model", "cctm-calibrate"),
            bag,
            "--arm",
            str(bad_arm),
            "-o",
            str(tmp_path / "m.yaml"),
            "--no-progress",
        ],
        [
            executable("cctm_model", "cctm-bag"),
            "record",
            "-o",
            str(tmp_path / "bag"),
            "--arm-config",
            str(bad_arm),
            "--duration",
            "1",
        ],
        [executable("cctm_sim_driver", "bringup"), "--arm", str(bad_arm), "--log-dir", str(tmp_path / "log")],
    ]
    for cmd in commands:
        res = run(cmd, tmp_path)
        assert res.returncode == 2 and expected in res.stderr and "Traceback" not in res.stderr, (
            cmd,
            res.stderr,
        )
    res = run([executable("cctm_model", "cctm-eval"), bag, "--arm", "helical_5mm", "--no-plots"], tmp_path)
    assert res.returncode == 2 and "helical_5mm: <file>: no file of this name" in res.stderr, res.stderr
    assert not (tmp_path / "bag").exists() and not (tmp_path / "m.yaml").exists()


def _start_node(name, arm_config, cwd, log):
    with open(log, "w") as fh:
        return popen(
            [executable("cctm_model", name), "--ros-args", "-p", f"arm_config:={arm_config}"],
            cwd=cwd,
            env=ros_env(next_domain_id()),
            stdout=fh,
            stderr=subprocess.STDOUT,
        )


@pytest.mark.parametrize("ref", ["helical_50mm", PKG_HELICAL])
def test_model_node_started_elsewhere_loads_an_installed_arm(tmp_path, ref):
    log = tmp_path / "model_node.log"
    proc = _start_node("model_node", ref, tmp_path, log)
    try:
        deadline = time.monotonic() + 60
        while (
            "arm 'helical_50mm' from" not in log.read_text()
            and proc.poll() is None
            and time.monotonic() < deadline
        ):
            time.sleep(0.1)
        assert proc.poll() is None, log.read_text()
        assert f"arm 'helical_50mm' from {ref}: actuators m1, m2, m3" in log.read_text()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        rc = proc.wait(30)
    assert rc == 0, log.read_text()


@pytest.mark.parametrize("node", ["model_node", "inverse_node"])
def test_a_node_given_a_bad_config_exits_2_naming_file_and_field(tmp_path, bad_arm, node):
    log = tmp_path / f"{node}.log"
    proc = _start_node(node, bad_arm, tmp_path, log)
    try:
        rc = proc.wait(60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = log.read_text()
    assert (
        rc == 2
        and f"{bad_arm}: actuators[0].name: must be a ROS name token" in text
        and "Traceback" not in text
    ), text
