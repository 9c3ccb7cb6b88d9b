"""What both simulated nodes (regulator_sim, camera_sim) share: a node of one arm's every
actuator, and the parameters they declare alike."""

from __future__ import annotations

from rclpy.node import Node

from cctm_model.ros import params
from cctm_model.topics import STANDARD_ATMOSPHERE

INT32_MAX = 2**31 - 1


class ArmSimNode(Node):
    """A simulated device of one arm: the node ``NODE_NAME``, its ``arm`` (``arm_config``, any
    number of sections) and the ``names`` of every actuator."""

    NODE_NAME: str

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.arm = params.declare_arm(self, multi_section=True)
        self.names = self.arm.actuator_names


def declare_seed(node: Node, noise: str) -> int:
    """``seed`` (read-only) of the node's ``noise`` ("sensor", "localisation"); 0: a random seed."""
    return params.declare(
        node,
        "seed",
        0,
        f"Seed of the {noise} noise; 0 = a random seed",
        range_=(0, INT32_MAX),
        read_only=True,
    )


def declare_atmospheric_pressure(node: Node, gauge_side: str) -> float:
    """``atmospheric_pressure`` [Pa]: FluidPressure is absolute, ``gauge_side`` works in gauge
    (the text ends the description)."""
    return params.declare(
        node,
        "atmospheric_pressure",
        STANDARD_ATMOSPHERE,
        f"Ambient pressure [Pa]: FluidPressure is absolute, {gauge_side}",
        range_=(1.0, 1.0e6),
    )
