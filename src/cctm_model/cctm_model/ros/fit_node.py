"""fit_node: tag detections -> the measured twist of the arm, live.

Subscribes ``camera/tags`` (cctm_msgs/TagObservations: tag ids and poses in header.frame_id,
a camera's frame for a detector) and, for every capture, fits the constant twist whose
tags (the arm YAML's tag layout) best match the detections (``ArmModel.fit_tags``, robust to
outliers). Publishes ``measured/twist`` (TwistStamped), ``measured/state`` (EquilibriumState
of the fitted twist; its pressures and free lengths are empty: a fit knows neither) and
``measured/backbone`` (PoseArray, ``num_samples`` poses), stamped with the capture's stamp,
and /diagnostics: tags seen, RMS residual, outliers.

Poses in ``base_frame_id`` (default ``<ns>/arm_base``) are fitted as they are; any other frame
is mapped to the arm base by ``camera_to_base`` when it is set (a calibrated extrinsic), else
by the layout's base tag.
"""

from __future__ import annotations

import warnings

import numpy as np
from geometry_msgs.msg import PoseArray, TwistStamped
from rclpy.node import Node

from cctm_msgs.msg import EquilibriumState, TagObservations

from .. import topics
from ..arm.equilibrium import ArmEquilibrium
from ..estimation.tag_fit import FitError
from ..lie.se3 import pose_from_xyz_rpy
from . import diagnostics as diag
from . import params
from .convert import fill_equilibrium_state, matrix_from_pose, poses_from_matrices, twist_to_msg
from .runtime import StartupError, run_node


class FitNode(Node):
    NODE_NAME = "fit_node"

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self._arm = arm = params.declare_arm(self)
        if arm.tags is None:
            raise StartupError(
                f"arm {arm.name!r} has no tag layout: add a 'tags:' section to its YAML (see the README)"
            )
        self._base_frame = params.declare(
            self,
            "base_frame_id",
            topics.arm_base_frame(self.get_namespace()),
            "Frame of the arm base: detections in it are fitted as they are; frame_id of the outputs. "
            "Default <ns>/arm_base (arm_base in the root namespace), as model_node's frame_id and "
            "camera_sim's frame_id.",
            constraints="a tf2 frame id: non-empty, no leading '/'",
        )
        extrinsic = params.declare(
            self,
            "camera_to_base",
            [],
            "Known camera -> arm base transform [x y z roll pitch yaw] (m, rad; the camera frame's pose "
            "in the base frame); empty = align every capture by the layout's base tag.",
            array_of=float,
            constraints="0 or 6 values",
        )
        self._orientations = params.declare(
            self, "use_orientations", False, "Fit the tag orientations too (positions only: the paper's fit)."
        )
        self._robust = params.declare(
            self, "robust", True, "Robust loss, and tags far off the fit rejected as outliers."
        )
        self._num_samples = params.declare(
            self, "num_samples", 20, "Poses of measured/backbone from s=0 to s=1.", range_=(2, 1000)
        )
        self._rms_warn = params.declare(
            self,
            "rms_warning",
            0.02,
            "[m] RMS tag residual above which the fit is reported as a WARN.",
            range_=(0.0, 10.0),
        )
        diag_period = params.declare_diagnostics_period(self)
        validators = {
            "camera_to_base": lambda v: params.reason(pose_from_xyz_rpy, v) if len(v) else None,
            "base_frame_id": topics.frame_id_problem,
        }
        params.check_values(self, validators)
        self._extrinsic = pose_from_xyz_rpy(extrinsic) if len(extrinsic) else None

        self._xi = np.zeros(6)  # the last fitted twist: the next fit's start
        self._xi[0] = float(np.mean(arm.contraction.length_range))
        self._fits = self._failures = 0
        self._outcome = (diag.WARN, "no capture yet", {})
        self._pub_twist = self.create_publisher(TwistStamped, topics.MEASURED_TWIST, 10)
        self._pub_state = self.create_publisher(EquilibriumState, topics.MEASURED_STATE, 10)
        self._pub_backbone = self.create_publisher(PoseArray, topics.MEASURED_BACKBONE, 10)
        self._sub = self.create_subscription(TagObservations, topics.CAMERA_TAGS, self._on_tags, 10)
        self._diag = diag.DiagnosticsPublisher(self, diag_period, self._statuses, arm.name)
        params.install_validators(self, validators, self._on_params)
        self._diag.update(self._outcome[0])
        self.get_logger().info(
            f"fitting {len(arm.tags.ids)} tags of arm {arm.name!r} on {self._sub.topic_name}; "
            + (
                "camera frame by the given camera_to_base"
                if self._extrinsic is not None
                else f"camera frame by base tag {arm.tags.base}"
                if arm.tags.base is not None
                else "poses expected in the base frame"
            )
        )

    def _on_params(self, changed: dict) -> None:
        if "camera_to_base" in changed:
            values = changed["camera_to_base"]
            self._extrinsic = pose_from_xyz_rpy(values) if len(values) else None
        for name, attr in (
            ("base_frame_id", "_base_frame"),
            ("use_orientations", "_orientations"),
            ("robust", "_robust"),
            ("num_samples", "_num_samples"),
            ("rms_warning", "_rms_warn"),
        ):
            if name in changed:
                setattr(self, attr, changed[name])
        if "diagnostics_period" in changed:
            self._diag.set_period(changed["diagnostics_period"])

    # --- fitting -------------------------------------------------------------------------

    def _on_tags(self, msg: TagObservations) -> None:
        ids = [int(i) for i in msg.tag_ids]
        if len(ids) != len(msg.poses):
            self._fail(f"malformed capture: {len(ids)} tag ids but {len(msg.poses)} poses")
            return
        poses = np.array([matrix_from_pose(p) for p in msg.poses]).reshape(-1, 4, 4)
        in_base = msg.header.frame_id == self._base_frame
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                fit = self._arm.fit_tags(
                    ids,
                    poses,
                    frame="base" if in_base else "camera",
                    base_transform=None if in_base else self._extrinsic,
                    xi0=self._xi,
                    orientations=self._orientations,
                    robust=self._robust,
                )
            except (FitError, ValueError) as exc:
                self._fail(f"no fit: {exc}")
                return
        for w in caught:
            self.get_logger().warning(str(w.message), throttle_duration_sec=5.0)
        self._xi = np.asarray(fit.twist, dtype=float)
        self._fits += 1
        self._publish(msg.header.stamp, fit)
        used = len(ids) - len(fit.outliers)
        values = {
            "tags seen": f"{len(ids)} of {len(self._arm.tags.ids)}",
            "tags used": used,
            "rms residual [m]": f"{fit.rms:.4f}",
            "outliers": ", ".join(map(str, fit.outliers)) or "none",
            "fits": self._fits,
            "failed captures": self._failures,
        }
        if fit.rms > self._rms_warn:
            self._record(
                diag.WARN,
                f"fit RMS {fit.rms * 1e3:.1f} mm above rms_warning {self._rms_warn * 1e3:.1f} mm",
                values,
            )
        elif fit.outliers:
            self._record(diag.OK, f"fitted, outliers rejected: {values['outliers']}", values)
        else:
            self._record(diag.OK, f"fitted {used} tags, RMS {fit.rms * 1e3:.1f} mm", values)

    def _fail(self, message: str) -> None:
        self._failures += 1
        self.get_logger().warning(message, throttle_duration_sec=2.0)
        self._record(diag.ERROR, message, {"fits": self._fits, "failed captures": self._failures})

    def _record(self, level: int, message: str, values: dict) -> None:
        self._outcome = (level, message, values)
        self._diag.update(level)

    def _publish(self, stamp, fit) -> None:
        eq = ArmEquilibrium.of_twist(self._arm, self._xi, self._num_samples)
        twist = TwistStamped()
        twist.header.stamp, twist.header.frame_id = stamp, self._base_frame
        twist.twist = twist_to_msg(eq.twist)
        backbone = PoseArray(header=twist.header, poses=poses_from_matrices(eq.poses))
        state = EquilibriumState(
            actuator_names=list(self._arm.actuator_names), section_names=[s.name for s in self._arm.sections]
        )
        fill_equilibrium_state(state, eq, twist.header, twist.twist)
        backbone.poses[-1] = state.tip_pose  # s = 1 exactly, as in the state
        self._pub_twist.publish(twist)
        self._pub_state.publish(state)
        self._pub_backbone.publish(backbone)

    def _statuses(self) -> list:
        level, message, values = self._outcome
        return [self._diag.status("fit", level, message, dict(values))]


def main(args=None) -> int:
    return run_node(FitNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
