#!/usr/bin/env python3
"""Write the parameter tables of docs/nodes.md from the nodes' own ParameterDescriptors.

Each node (model_node, inverse_node, fit_node, regulator_sim, camera_sim) is constructed in
this process with rclpy and a shipped arm, never spun, and every parameter it declared is
read back: name, type, default, range or constraints, read-only, description. The table of a
node replaces the text between

    <!-- BEGIN GENERATED PARAMETERS: <node> -->
    <!-- END GENERATED PARAMETERS: <node> -->

in docs/nodes.md; the hand-written text around the markers stays. The descriptors are the one
source: nothing restates them by hand.

    tools/run_in_env.sh python tools/gen_nodes_doc.py            # rewrite the tables (make docs)
    tools/run_in_env.sh python tools/gen_nodes_doc.py --check    # exit 1 naming stale tables

The nodes join a DDS domain while they exist, so the script uses a domain of its own
(--domain-id, default 231: outside the test harness's 1..101) and loopback discovery.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "nodes.md"
#: The arm every node is started with: it has a tag layout (fit_node needs one; camera_sim
#: then reports the layout's tags), so arm-dependent defaults and descriptions are its.
ARM = "config/arms/helical_50mm.yaml"
#: (node name, module, class); the source tree's modules, so the tables follow the code here.
NODES = (
    ("model_node", "cctm_model.ros.model_node", "ModelNode"),
    ("inverse_node", "cctm_model.ros.inverse_node", "InverseNode"),
    ("fit_node", "cctm_model.ros.fit_node", "FitNode"),
    ("regulator_sim", "cctm_sim_driver.regulator_sim", "RegulatorSim"),
    ("camera_sim", "cctm_sim_driver.camera_sim", "CameraSim"),
)
#: Parameters every rclpy node declares by itself (not ours to document per node).
RCLPY_OWN = ("use_sim_time", "start_type_description_service")
#: Parameters given to the node here rather than left at their default.
REQUIRED = ("arm_config",)
DEFAULT_DOMAIN_ID = 231

BEGIN = "<!-- BEGIN GENERATED PARAMETERS: {} -->"
END = "<!-- END GENERATED PARAMETERS: {} -->"


def _type_names() -> dict[int, str]:
    from rcl_interfaces.msg import ParameterType as T

    return {
        T.PARAMETER_BOOL: "bool",
        T.PARAMETER_INTEGER: "int",
        T.PARAMETER_DOUBLE: "double",
        T.PARAMETER_STRING: "string",
        T.PARAMETER_BYTE_ARRAY: "byte[]",
        T.PARAMETER_BOOL_ARRAY: "bool[]",
        T.PARAMETER_INTEGER_ARRAY: "int[]",
        T.PARAMETER_DOUBLE_ARRAY: "double[]",
        T.PARAMETER_STRING_ARRAY: "string[]",
    }


def _number(x) -> str:
    """A number as a reader types it: 101325, 0.5, 1e-06, 3.14159 (6 significant digits)."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if math.isfinite(x) and x == int(x) and abs(x) < 1e9:
        return str(int(x))
    return f"{x:.6g}"


def _value(v) -> str:
    if isinstance(v, str):
        return f'`"{v}"`' if v == "" else f"`{v}`"
    if isinstance(v, (list, tuple)) or hasattr(v, "tolist"):
        items = list(v)
        return (
            "`[" + ", ".join(_value(x).strip("`") if isinstance(x, str) else _number(x) for x in items) + "]`"
        )
    return f"`{_number(v)}`"


def _range(desc) -> str:
    parts = []
    for r in desc.floating_point_range:
        step = f", step {_number(r.step)}" if r.step else ""
        parts.append(f"[{_number(r.from_value)}, {_number(r.to_value)}{step}]")
    for r in desc.integer_range:
        step = f", step {r.step}" if r.step not in (0, 1) else ""
        parts.append(f"[{r.from_value}, {r.to_value}{step}]")
    if desc.additional_constraints:
        parts.append(_text(desc.additional_constraints))
    return "; ".join(parts)


def _text(s: str) -> str:
    """Prose for a Markdown table cell: | would end the cell, <ns> would be taken for HTML."""
    s = " ".join(s.split())
    for ch in "\\|<>*":
        s = s.replace(ch, "\\" + ch)
    return s


def describe(node) -> list[dict]:
    """Every parameter ``node`` declared (rclpy's own left out): the required ones first, the
    rest by name, as ``ros2 param list`` shows them (a refactor that only reorders the
    declarations leaves the table as it is)."""
    declared = [n for n in node.list_parameters([], 0).names if n not in RCLPY_OWN]
    names = [n for n in REQUIRED if n in declared] + sorted(n for n in declared if n not in REQUIRED)
    rows = []
    for name, desc in zip(names, node.describe_parameters(names)):
        rows.append(
            {
                "name": name,
                "type": _type_names().get(desc.type, str(desc.type)),
                "default": "required" if name in REQUIRED else _value(node.get_parameter(name).value),
                "range": _range(desc),
                "read_only": desc.read_only,
                "description": _text(desc.description),
            }
        )
    return rows


def table(node_name: str, rows: list[dict]) -> str:
    """The Markdown block between the markers of ``node_name``."""
    lines = [
        BEGIN.format(node_name),
        f"<!-- generated by tools/gen_nodes_doc.py (make docs) from {node_name}'s ParameterDescriptors, "
        f"arm {ARM}; do not edit by hand -->",
        "",
        "| parameter | type | default | range, constraints | read-only | description |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        ro = "yes" if r["read_only"] else ""
        lines.append(
            f"| `{r['name']}` | {r['type']} | {r['default']} | {r['range']} | {ro} | {r['description']} |"
        )
    lines += ["", END.format(node_name)]
    return "\n".join(lines)


def generate() -> dict[str, str]:
    """{node name: its table}, each node constructed with ARM and destroyed again."""
    # The source tree first: the tables document this checkout's code, built or not.
    sys.path[:0] = [str(ROOT / "src" / "cctm_model"), str(ROOT / "src" / "cctm_sim_driver")]
    import rclpy
    from rclpy.parameter import Parameter

    # Warnings only: the nodes' start-up INFO lines would bury the script's own output.
    rclpy.init(args=["--ros-args", "--log-level", "warn"])
    try:
        tables = {}
        for node_name, module, cls in NODES:
            node_class = getattr(importlib.import_module(module), cls)
            node = node_class(
                parameter_overrides=[Parameter("arm_config", value=str(ROOT / ARM))],
                enable_rosout=False,
            )
            try:
                tables[node_name] = table(node_name, describe(node))
            finally:
                node.destroy_node()
        return tables
    finally:
        rclpy.shutdown()


def splice(text: str, tables: dict[str, str]) -> tuple[str, list[str]]:
    """``text`` with each node's block replaced; and the nodes whose block changed.

    A node whose markers are missing (or not in order) is a ValueError naming it.
    """
    stale = []
    for node_name, block in tables.items():
        pattern = re.compile(
            re.escape(BEGIN.format(node_name)) + r".*?" + re.escape(END.format(node_name)), re.S
        )
        found = pattern.search(text)
        if found is None:
            raise ValueError(
                f"{DOC.relative_to(ROOT)}: no {BEGIN.format(node_name)} ... {END.format(node_name)} block"
            )
        if found.group(0) != block:
            stale.append(node_name)
            text = text[: found.start()] + block + text[found.end() :]
    return text, stale


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--check", action="store_true", help="write nothing; exit 1 if a table is out of date"
    )
    parser.add_argument(
        "--domain-id",
        type=int,
        default=DEFAULT_DOMAIN_ID,
        help=f"ROS_DOMAIN_ID of the nodes while they exist (default {DEFAULT_DOMAIN_ID})",
    )
    parser.add_argument("--doc", type=Path, default=DOC, help="the Markdown file (default docs/nodes.md)")
    args = parser.parse_args(argv)
    # Before rclpy.init, which reads them: our own domain, discovery on loopback only.
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)

    text = args.doc.read_text(encoding="utf-8")
    try:
        new_text, stale = splice(text, generate())
    except ValueError as exc:
        print(f"gen_nodes_doc: {exc}", file=sys.stderr)
        return 2
    if args.check:
        if stale:
            print(
                f"{args.doc}: parameter table(s) out of date: {', '.join(stale)} "
                "(regenerate with `make docs`)",
                file=sys.stderr,
            )
            return 1
        print(f"{args.doc}: parameter tables up to date")
        return 0
    if stale:
        args.doc.write_text(new_text, encoding="utf-8")
        print(f"{args.doc}: rewrote the parameter tables of {', '.join(stale)}")
    else:
        print(f"{args.doc}: parameter tables already up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
