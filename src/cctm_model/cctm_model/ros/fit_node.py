"""fit_node: tag detections -> the measured twist of the arm, live.

Subscribes ``camera/tags`` (cctm_msgs/TagObservations: tag ids and poses in header.frame_id,
a camera's frame for a detector) and, for every capture, fits the constant twist whose
tags (the arm YAML's tag layout) best match the detections (``ArmModel.fit_tags``, robust to
outliers; capture after capture by cctm_model.estimation.TagTracker: tracked from the last
twist in a few ms, the full multi-start search when that fails a check, ``tracking``).
Publishes ``measured/twist`` (TwistStamped), ``measured/state`` (EquilibriumState of the
fitted twist; its pressures and free lengths are empty: a fit knows neither) and
``measured/backbone`` (PoseArray, ``num_samples`` poses), stamped with the capture's stamp,
and /diagnostics: tags seen, RMS residual, outliers, tracked fits.

Poses in ``base_frame_id`` (default ``<ns>/arm_base``) are fitted as they are; any other frame
is mapped to the arm base by ``camera_to_base`` when it is set (a calibrated extrinsic), else
by the layout's base tag; a capture that lost it, by the camera frame of the last capture that
saw it (the diagnostics say so).

``measurement_timeout`` [s] watches that captures keep coming (the rules are
cctm_model.policy.capture_watch's): every capture received counts, fitted or not. When none
has come for one timeout the status turns WARN ("no capture for X s"), after 3 timeouts
ERROR, and OK again with the next capture; before the first capture it is a WARN "no capture
yet" (from the start, and naming the timeout once it has passed). Each change of that level
is logged once. The one status, ``fit``, carries the worse of the last capture's outcome and
the watch, with both messages; 0 turns the watch off.
"""

from __future__ import annotations

import warnings

import numpy as np
from geometry_msgs.msg import PoseArray, TwistStamped
from rclpy.node import Node

from cctm_msgs.msg import EquilibriumState, TagObservations

from .. import topics
from ..arm.equilibrium import ArmEquilibrium
from ..estimation.tag_fit import STRAIN_MODELS, FitError
from ..estimation.tracking import TagTracker
from ..estimation.twist_problem import warm_up
from ..lie.se3 import pose_from_xyz_rpy
from ..policy.capture_watch import CaptureWatch, check_timeout
from ..policy.pressure_set import Level
from . import diagnostics as diag
from . import params
from .convert import fill_equilibrium_state, matrix_from_pose, poses_from_matrices, twist_to_msg
from .runtime import StartupError, run_node, set_timer_rate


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
        self._strain = params.declare(
            self,
            "strain_model",
            "constant",
            "The fitted strain: 'constant' (one twist, the paper's) or 'linear' (xi_0 + s xi_1: a loaded "
            "arm, whose strain varies along s; measured/* then carry its mean strain as the twist, and its "
            "own backbone and tip).",
            constraints="constant or linear",
        )
        self._tracking = params.declare(
            self,
            "tracking",
            True,
            "Fit each capture from the last one's twist (one Levenberg-Marquardt run, a few ms); the full "
            "multi-start search only when that fails a check (outlier burst, jump, RMS). false: always the "
            "full search.",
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
        timeout = params.declare(
            self,
            "measurement_timeout",
            1.0,
            "[s] no capture for this long: WARN on /diagnostics, for 3 times as long: ERROR (a camera that "
            "stopped); 0 = not watched.",
            range_=(0.0, 3600.0),
        )
        diag_period = params.declare_diagnostics_period(self)
        validators = {
            "camera_to_base": lambda v: params.reason(pose_from_xyz_rpy, v) if len(v) else None,
            "base_frame_id": topics.frame_id_problem,
            "measurement_timeout": lambda v: params.reason(check_timeout, v),
            "strain_model": lambda v: (
                None if v in STRAIN_MODELS else f"must be one of {', '.join(STRAIN_MODELS)}"
            ),
        }
        params.check_values(self, validators)
        self._extrinsic = pose_from_xyz_rpy(extrinsic) if len(extrinsic) else None

        self._xi = np.zeros(6)  # the last fitted twist (published)
        self._xi[0] = float(np.mean(arm.contraction.length_range))
        warm_up()  # the compiled tag kernel loaded from its cache now, not at the first capture
        self._make_tracker()
        self._fits = self._failures = self._tracked = 0
        self._outcome = (diag.WARN, "no capture yet", {})
        self._watch = CaptureWatch(timeout, self._now_ns())
        self._watch_level = Level.OK  # the level last logged
        self._pub_twist = self.create_publisher(TwistStamped, topics.MEASURED_TWIST, 10)
        self._pub_state = self.create_publisher(EquilibriumState, topics.MEASURED_STATE, 10)
        self._pub_backbone = self.create_publisher(PoseArray, topics.MEASURED_BACKBONE, 10)
        self._sub = self.create_subscription(TagObservations, topics.CAMERA_TAGS, self._on_tags, 10)
        self._diag = diag.DiagnosticsPublisher(self, diag_period, self._statuses, arm.name)
        self._watch_timer = self.create_timer(self._watch_period(timeout), self._report)
        if timeout == 0:
            self._watch_timer.cancel()
        params.install_validators(self, validators, self._on_params)
        self._report()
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
        if "tracking" in changed:
            self._tracking = changed["tracking"]
        if "strain_model" in changed:
            self._strain = changed["strain_model"]
        if changed.keys() & {"camera_to_base", "use_orientations", "robust", "tracking", "strain_model"}:
            self._make_tracker()  # the next capture starts afresh
        if "diagnostics_period" in changed:
            self._diag.set_period(changed["diagnostics_period"])
        if "measurement_timeout" in changed:
            timeout = changed["measurement_timeout"]
            self._watch.timeout = timeout
            set_timer_rate(self._watch_timer, 1.0 / self._watch_period(timeout) if timeout > 0 else 0.0)
            self._report()

    # --- fitting -------------------------------------------------------------------------

    def _make_tracker(self) -> None:
        """The capture-to-capture fit (its last twist and camera frame), set up anew."""
        self._tags = TagTracker(
            self._arm,
            base_transform=self._extrinsic,
            track=self._tracking,
            orientations=self._orientations,
            robust=self._robust,
            strain=self._strain,
        )

    def _on_tags(self, msg: TagObservations) -> None:
        self._watch.captured(self._now_ns())  # the camera is alive, whatever the fit makes of it
        ids = [int(i) for i in msg.tag_ids]
        if len(ids) != len(msg.poses):
            self._fail(f"malformed capture: {len(ids)} tag ids but {len(msg.poses)} poses")
            return
        poses = np.array([matrix_from_pose(p) for p in msg.poses]).reshape(-1, 4, 4)
        in_base = msg.header.frame_id == self._base_frame
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                fit = self._tags.fit(ids, poses, frame="base" if in_base else "camera")
            except (FitError, ValueError) as exc:
                self._fail(f"no fit: {exc}")
                return
        for w in caught:
            self.get_logger().warning(str(w.message), throttle_duration_sec=5.0)
        self._xi = np.asarray(fit.twist, dtype=float)
        self._fits += 1
        self._tracked += fit.tracked
        self._publish(msg.header.stamp, fit)
        used = len(ids) - len(fit.outliers)
        values = {
            "tags seen": f"{len(ids)} of {len(self._arm.tags.ids)}",
            "tags used": used,
            "rms residual [m]": f"{fit.rms:.4f}",
            "outliers": ", ".join(map(str, fit.outliers)) or "none",
            "fits": self._fits,
            "tracked fits": self._tracked,
            "failed captures": self._failures,
        }
        if fit.note:
            values["last capture"] = fit.note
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
        self._report()

    # --- the capture watch -----------------------------------------------------------------

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    @staticmethod
    def _watch_period(timeout: float) -> float:
        return min(0.25, max(0.005, timeout / 4))

    def _report(self) -> None:
        """Log a change of the watch's level once; send /diagnostics when a level changed."""
        check = self._watch.check(self._now_ns())
        if check.level is not self._watch_level:
            logger = self.get_logger()
            # One call site per severity: rclpy refuses a call site whose severity changes.
            if check.level is Level.OK:
                if not (self._watch.enabled and self._watch.captures):
                    logger.info(check.message)
                else:
                    again = "first capture" if self._watch.captures == 1 else "captures again"
                    logger.info(f"{again}: {check.message}")
            elif check.level is Level.WARN:
                logger.warning(check.message)
            else:
                logger.error(check.message)
            self._watch_level = check.level
        self._diag.update((self._outcome[0], check.level))

    def _publish(self, stamp, fit) -> None:
        eq = ArmEquilibrium.of_fit(self._arm, fit, self._num_samples)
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
        values = dict(values)
        check = self._watch.check(self._now_ns())
        if self._watch.enabled:
            age = f"{check.age:.2f}" if self._watch.captures else f"none yet ({check.age:.2f} s since start)"
            values["last capture age [s]"] = age
        values["measurement_timeout [s]"] = f"{self._watch.timeout:g}" if self._watch.enabled else "off"
        if check.level > Level.OK:
            # The worse level wins; the watch's message first, the last capture's after it.
            message = f"{check.message}; last capture: {message}" if self._watch.captures else check.message
            level = max(level, int(check.level))
        return [self._diag.status("fit", level, message, values)]


def main(args=None) -> int:
    return run_node(FitNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
