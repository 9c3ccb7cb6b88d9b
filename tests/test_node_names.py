"""Every node's diagnostics names, hardware ids and default frames, per namespace.

The nodes are built in this process (no DDS traffic needed: a node's statuses and
parameters are there once it is constructed), each arm in its own namespace, as two arms
on one /diagnostics and one viewer would see them.
"""

from __future__ import annotations

import pytest
from helpers import ARMS
from ros_harness import next_domain_id

from cctm_model import topics
from cctm_model.ros.fit_node import FitNode
from cctm_model.ros.inverse_node import InverseNode
from cctm_model.ros.model_node import ModelNode
from cctm_model.ros.runtime import StartupError
from cctm_sim_driver.camera_sim import CameraSim
from cctm_sim_driver.regulator_sim import RegulatorSim

HELICAL = ARMS / "helical_50mm.yaml"
NODE_CLASSES = (ModelNode, InverseNode, FitNode, CameraSim, RegulatorSim)
NAMESPACES = ("/", "/arm1", "/lab/arm2")


@pytest.fixture
def context():
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    nodes = []
    yield ctx, nodes
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=ctx)


def make(context, cls, namespace, **params):
    from rclpy.parameter import Parameter

    ctx, nodes = context
    overrides = [Parameter("arm_config", value=str(HELICAL))] + [
        Parameter(k, value=v) for k, v in params.items()
    ]
    node = cls(context=ctx, namespace=namespace, parameter_overrides=overrides)
    nodes.append(node)
    return node


def test_every_nodes_statuses_carry_its_namespace_and_the_arm(context):
    seen: dict[str, str] = {}  # status name -> namespace
    for ns in NAMESPACES:
        prefix = "" if ns == "/" else ns[1:] + "/"
        for cls in NODE_CLASSES:
            node = make(context, cls, ns)
            statuses = node._statuses()
            assert statuses, cls.NODE_NAME
            for st in statuses:
                assert st.name.startswith(f"{prefix}{cls.NODE_NAME}: "), st.name
                assert st.hardware_id == f"{prefix}helical_50mm", (st.name, st.hardware_id)
                assert st.name not in seen, f"{st.name} of {ns} collides with {seen[st.name]}"
                seen[st.name] = ns
    assert {
        "model_node: equilibrium",
        "arm1/model_node: equilibrium",
        "lab/arm2/regulator_sim: m1",
        "arm1/camera_sim: tags",
        "arm1/fit_node: fit",
        "lab/arm2/inverse_node: solver",
    } <= set(seen)


@pytest.mark.parametrize("ns", NAMESPACES)
def test_default_frames_follow_the_namespace_and_agree_between_nodes(context, ns):
    base = "arm_base" if ns == "/" else f"{ns[1:]}/arm_base"
    assert topics.arm_base_frame(ns) == base
    model = make(context, ModelNode, ns)
    fit = make(context, FitNode, ns)
    camera = make(context, CameraSim, ns)
    inverse = make(context, InverseNode, ns)
    # model_node's outputs, fit_node's measured side, camera_sim's base-frame tags and
    # inverse_node's targets: one frame
    assert model.get_parameter("frame_id").value == base
    assert inverse.get_parameter("frame_id").value == base
    assert fit.get_parameter("base_frame_id").value == base
    assert camera.get_parameter("frame_id").value == base
    assert camera.get_parameter("camera_frame_id").value == ("camera" if ns == "/" else f"{ns[1:]}/camera")
    # and the frame is in the diagnostics, for a user wondering what to type into a viewer
    (eq,) = [st for st in model._statuses() if st.name.endswith(": equilibrium")]
    assert {kv.key: kv.value for kv in eq.values}["frame_id"] == base
    # a tip target stamped in model_node's frame is solved, one in any other frame refused
    tip = model._arm.tip_pose_for_pressures([100e3, 0.0, 0.0])[:3, 3]
    sol = inverse._solve_target(model.get_parameter("frame_id").value, tip, True, None)
    assert sol.position_error < 1e-4
    other = "arm_base" if ns != "/" else "other/arm_base"
    with pytest.raises(ValueError, match="is not the arm's frame"):
        inverse._solve_target(other, tip, True, None)


@pytest.mark.parametrize(
    "cls, param",
    [
        (ModelNode, "frame_id"),
        (InverseNode, "frame_id"),
        (FitNode, "base_frame_id"),
        (CameraSim, "frame_id"),
        (CameraSim, "camera_frame_id"),
    ],
)
@pytest.mark.parametrize(
    "bad, words",
    [
        ("/arm1/arm_base", "must not start with '/'"),
        ("", "must be a non-empty frame name"),
        ("arm base", "must not contain white space"),
    ],
)
def test_a_frame_id_tf2_would_refuse_is_a_startup_error(context, cls, param, bad, words):
    with pytest.raises(StartupError, match=f"{param}: {words}"):
        make(context, cls, "/arm1", **{param: bad})
