"""The ROS 2 parameters files bringup passes to its nodes: a file's overlay for one arm, and
the check that none of its keys meant for a suite node misses that node (rcl's key rules)."""

from __future__ import annotations

import re
from pathlib import Path

from cctm_model import ConfigError

from .scenario import read_yaml

__all__ = ["arm_params_files", "check_params_file", "node_key_matches"]


def arm_params_files(params_file: Path | None, arm_config: Path) -> list[Path]:
    """``params_file`` and, when it exists, its overlay for this arm, <dir>/<stem>/<arm>.yaml
    (e.g. config/sim_realistic/helical_50mm.yaml): settings that only fit one arm, such as one
    length scatter per muscle. The overlay comes second, so its values win."""
    if not params_file:
        return []
    overlay = params_file.parent / params_file.stem / f"{arm_config.stem}.yaml"
    return [params_file] + ([overlay] if overlay.is_file() else [])


def node_key_matches(key: str, fqn: str) -> bool:
    """Whether a parameters file's node key applies to the node ``fqn`` (e.g. /arm1/camera_sim),
    by rcl's rules: a key without a leading / is under the root namespace ("camera_sim" is
    "/camera_sim" only), ``*`` is one name and ``/**`` any number of them ("/**/camera_sim"
    is camera_sim in every namespace)."""
    key = key if key.startswith("/") else "/" + key
    pattern = "".join(
        "(/[^/]+)*" if part == "/**" else "/[^/]+" if part == "/*" else re.escape(part)
        for part in re.split(r"(/\*\*|/\*(?![^/]))", key)
        if part
    )
    return re.fullmatch(pattern, fqn) is not None


def check_params_file(path: Path, namespace: str, node_names: list[str]) -> None:
    """ConfigError for a parameters file that would be silently ignored in part: a key meant
    for one of the suite's nodes (it ends in that node's name) that does not match the node
    where it runs, as a bare ``camera_sim:`` under ``--namespace /arm1``. Keys for other nodes
    may be for other programs and are left alone."""
    data = read_yaml(path, "file", "{} ({})")
    if not isinstance(data, dict):
        raise ConfigError(
            str(path), "file", "is not a ROS 2 parameters file (a mapping of node names to ros__parameters)"
        )
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    for key in data:
        name = str(key).rstrip("/").rpartition("/")[2]
        if name in node_names and not node_key_matches(str(key), f"{ns}/{name}"):
            raise ConfigError(
                str(path),
                str(key),
                f"does not match the node {ns}/{name} (namespace {ns or '/'}), so its "
                f"parameters would be ignored: write '/**/{name}' to match {name} in any namespace",
            )
