"""camera_sim: a camera locating fiducial tags on the simulated arm (truth model in truth.py).

Subscribes  regulators/<a>/pressure  sensor_msgs/FluidPressure  measured, absolute Pa
Publishes   camera/tags              cctm_msgs/TagObservations  at `rate`, once every actuator
                                     has a finite measured pressure
            /diagnostics             "<ns>/<node>: tags", hardware_id "<ns>/<arm>"
The arm comes from the truth model (the nominal arm unless truth_* parameters say
otherwise), evaluated at the measured pressures clipped into the muscle's range, once per
frame, each regulator's newest reading taken at the frame (a non-finite one is no reading:
the last finite one stays, and the diagnostics' ignored_pressures counts it): the pressures
go through the muscles' hysteresis (`truth_hysteresis`, sampled at the frame rate), and with
`truth_gravity` the shape is the loaded equilibrium, solved again only when the muscles'
lengths changed (warm-started from the last solution). A loaded solve that does not converge
publishes nothing for that frame (the shape is unknown) and turns the diagnostics to ERROR
with the solver's reason until a solve converges again. A change of a truth_* parameter
starts a new truth arm, without hysteresis history.

An arm with a tag layout (``tags:`` in its file) is seen as a real rig's detector sees it:
the layout's tags, in the camera frame (`camera_frame_id`, camera at `camera_pose` in the
arm base frame), arc_positions empty, some tags missing (`dropout_probability`, the base tag
included) and a few outliers (`outlier_probability`, `outlier_distance`); a capture in
which every tag is missing is published empty. Faults that last come on top: tags occluded
for stretches of `occlusion_duration` (a fraction `occlusion_probability` of the time) and
bursts of outliers (`outlier_burst_probability` per capture, one tag displaced by one
vector of length `outlier_distance` for `outlier_burst_duration`), truth.TagFaults. The
truth rig can be mounted off its drawing (`truth_base_mount_error`, `truth_tag_mount_error`,
`truth_tag_offset_error`, `truth_actuator_angle_error`: truth.arm_with_rig_errors, the
random errors drawn from the seed, the same for every truth the parameters make).
The layout fixes the tags: `tag_ids` and `tag_arc_positions` then read the layout's, and
any other value is refused.
An arm without a layout gets tags on its backbone at `tag_arc_positions` with `tag_ids`, in
the arm base frame (`frame_id`); the camera_pose, dropout and outlier settings do not apply.

(Over 400 lines: one simulated device, its capture model and its diagnostics; its parameters
are in camera_params.)
"""

from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.experimental import EventsExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure

from cctm_model.lie.se3 import pose_from_xyz_rpy
from cctm_model.ros import diagnostics as diag
from cctm_model.ros import params
from cctm_model.ros.convert import poses_from_matrices
from cctm_model.ros.runtime import StartupError, run_node, set_timer_rate
from cctm_model.topics import CAMERA_TAGS, PRESSURE, camera_frame, frame_id_problem, gauge_from_absolute
from cctm_msgs.msg import TagObservations

from . import camera_params, sim_params
from .camera_params import (
    DEFAULT_CAMERA_POSE,
    FAULT_PARAMETERS,
    LAYOUT_DEFAULTS,
    MAX_GRAVITY,
    MAX_HYSTERESIS,
    TRUTH_PARAMETERS,
    check_arc_positions,
    check_base_mount,
    check_bending,
    check_camera_pose,
    check_gravity,
    plain,
)
from .sim_params import INT32_MAX
from .truth import TagFaults, TruthModel, capture_tags, sample_tags

__all__ = ["CameraSim", "DEFAULT_CAMERA_POSE", "DIAGNOSTICS_PERIOD", "MAX_GRAVITY", "MAX_HYSTERESIS", "main"]

DIAGNOSTICS_PERIOD = 1.0  # [s]


class CameraSim(sim_params.ArmSimNode):
    NODE_NAME = "camera_sim"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.layout = self.arm.tags
        if self.layout is None and self.arm.n_sections > 1:
            raise StartupError(
                f"arm {self.arm.name!r} has {self.arm.n_sections} sections and no tag layout: "
                "camera_sim needs a tags: section in the file of a multi-section arm"
            )
        rate = params.declare(self, "rate", 30.0, "Camera frame rate [Hz]", range_=(1.0, 1000.0))
        arc, ids = camera_params.declare_tag_parameters(self, self.layout)
        layout_s = None if self.layout is None else [m.s for m in self.layout.markers]
        layout_defaults = {**LAYOUT_DEFAULTS, "camera_frame_id": camera_frame(self.get_namespace())}
        camera_params.declare_frame_parameters(self, layout_defaults["camera_frame_id"])
        camera_params.declare_truth_parameters(self)
        seed = sim_params.declare_seed(self, "localisation")
        self.atmosphere = sim_params.declare_atmospheric_pressure(self, "the model gauge")

        self.rng = np.random.default_rng(seed if seed else None)
        # The rig's mounting errors and its lasting faults draw from streams of their own (the
        # localisation noise stays the same draw by draw); the rig is drawn once per node.
        self.geometry_seed = [seed, 1] if seed else [int(np.random.SeedSequence().entropy), 1]
        self.fault_rng = np.random.default_rng([seed, 2] if seed else None)
        self._check_startup_values(arc, layout_s)  # sets arc_positions
        self.tag_ids = list(ids) or list(range(len(arc)))
        self.camera_pose = pose_from_xyz_rpy(self.get_parameter("camera_pose").value)
        if self.layout is None:
            self._warn_unused_layout_settings(layout_defaults)
        self._start_state()
        self._start_io(rate)
        self._install_checks()
        self._log_start(rate)

    # --- start-up -------------------------------------------------------------------------

    def _check_startup_values(self, arc, layout_s: list[float] | None) -> None:
        """StartupError for a start-up value the node cannot use (the tags, the frames, the
        camera pose); the truth_* values are checked where the truth model is built."""
        if self.layout is not None and list(arc) != layout_s:
            raise StartupError(f"parameter tag_arc_positions: {self._layout_fixed()}")
        # A layout's arc positions were checked at load.
        reason = None if self.layout is not None else check_arc_positions(arc)
        if reason:
            raise StartupError(f"parameter tag_arc_positions: {reason}")
        self.arc_positions = np.asarray(arc, dtype=float)  # _check_ids counts against it
        for name, check in (
            ("tag_ids", self._check_ids),
            ("camera_pose", check_camera_pose),
            ("camera_frame_id", frame_id_problem),
            ("frame_id", frame_id_problem),
        ):
            reason = check(self.get_parameter(name).value)
            if reason:
                raise StartupError(f"parameter {name}: {reason}")

    def _warn_unused_layout_settings(self, layout_defaults: dict) -> None:
        """Warn of the layout-only settings given for an arm without a tag layout."""
        # list(): rclpy may hand an overridden double array back as array.array
        ignored = [
            n for n, default in layout_defaults.items() if plain(self.get_parameter(n).value) != default
        ]
        if ignored:
            self.get_logger().warning(
                f"arm {self.arm.name!r} has no tag layout: {', '.join(ignored)} not used (tags on the "
                "backbone, arm base frame)"
            )

    def _start_state(self) -> None:
        """Counters, the truth model (StartupError for truth_* values that make none) and
        the pressures not heard yet."""
        self.seen_counts = {"last": None, "min": None, "total": 0}
        self.captures_without_base = 0
        self.outlier_count = 0
        truth = self._build_truth({n: self.get_parameter(n).value for n in TRUTH_PARAMETERS})
        if isinstance(truth, str):
            raise StartupError(truth)
        self.truth = truth
        self.faults = None if self.layout is None else TagFaults(self.layout.ids, self.fault_rng)
        self._reset_shape()
        self.solves = 0  # loaded solves, failed ones, frames not published for a failure
        self.solve_failures = 0
        self.skipped = 0
        self.pressures: dict[str, float | None] = {a: None for a in self.names}
        self._heard: dict[str, bytes | None] = {a: None for a in self.names}  # newest, serialised
        self.invalid_count = 0
        self.published = 0

    def _start_io(self, rate: float) -> None:
        """The pressure subscriptions, the tags publisher, the frame timer, the diagnostics."""
        # The camera reads the pressures only when it captures (at `rate`, 30 Hz by default) and
        # when it reports, but they come at up to 1 kHz per regulator: each is kept as heard
        # (raw, serialised bytes: no conversion to a Python message) over the last one, and
        # only the newest is deserialised, when looked at (_take_pressures). Keep last 1: the
        # reader keeps the newest sample only (reliable, as regulator_sim is).
        newest = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
        for a, topic in zip(self.names, params.regulator_topics(self.arm, PRESSURE)):
            self.create_subscription(
                FluidPressure, topic, lambda raw, a=a: self._heard.__setitem__(a, raw), newest, raw=True
            )
        self.tags_pub = self.create_publisher(TagObservations, CAMERA_TAGS, 10)
        self._timer = self.create_timer(1.0 / rate, self._tick)
        self._diag = diag.DiagnosticsPublisher(self, DIAGNOSTICS_PERIOD, self._statuses, self.arm.name)

    def _install_checks(self) -> None:
        """Each parameter alone, then the truth model they make together."""
        params.install_validators(
            self,
            {
                "tag_ids": self._check_ids,
                "camera_pose": check_camera_pose,
                "camera_frame_id": frame_id_problem,
                "frame_id": frame_id_problem,
                "truth_bending_stiffness": check_bending,
                "truth_length_scatter": self._check_scatter,
                "truth_gravity": check_gravity,
                "truth_base_mount_error": check_base_mount,
            },
            self._on_parameters,
        )
        params.install_joint_check(self, TRUTH_PARAMETERS, self._truth_problem)

    def _log_start(self, rate: float) -> None:
        if self.layout is None:
            frame = self.get_parameter("frame_id").value
            s = self.arc_positions.tolist()
            seen = f"{len(self.arc_positions)} backbone tags at s = {s} in frame {frame!r}"
        else:
            frame = self.get_parameter("camera_frame_id").value
            seen = f"tag layout {self.layout.ids} (base tag {self.layout.base}) in frame {frame!r}"
        self.get_logger().info(
            f"camera on arm {self.arm.name!r}: {seen}, rate {rate:g} Hz, truth {self._describe_truth()}"
        )

    # --- parameters -----------------------------------------------------------------------

    def _build_truth(self, values: dict) -> TruthModel | str:
        """The truth model of these truth_* parameter values, or the reason they are invalid."""
        for name, check in (
            ("truth_bending_stiffness", check_bending),
            ("truth_length_scatter", self._check_scatter),
            ("truth_gravity", check_gravity),
            ("truth_base_mount_error", check_base_mount),
        ):
            reason = check(values[name])
            if reason:
                return f"parameter {name}: {reason}"
        bending = values["truth_bending_stiffness"]
        try:
            return TruthModel(
                self.arm,
                bending=None if bending == -1.0 else bending,
                torsion=values["truth_torsion_stiffness"],
                length_scatter=list(values["truth_length_scatter"]),
                gravity=list(values["truth_gravity"]),
                hysteresis=values["truth_hysteresis"],
                load_steps=values["truth_load_steps"],
                base_mount_error=list(values["truth_base_mount_error"]),
                tag_mount_error=values["truth_tag_mount_error"],
                tag_offset_error=values["truth_tag_offset_error"],
                actuator_angle_error=values["truth_actuator_angle_error"],
                geometry_seed=self.geometry_seed,
            )
        except ValueError as e:
            return f"truth model: {e}"

    def _describe_truth(self) -> str:
        if self.truth.is_nominal:
            return "= nominal model"
        extra = []
        if self.truth.is_loaded:
            extra.append(f"loaded by gravity {self.truth.gravity.tolist()} m/s^2")
        if self.truth.hysteresis:
            extra.append(f"hysteresis {self.truth.hysteresis:g} m")
        if self.truth.rig_errors:
            extra.append("rig mounted off its drawing (truth_*_error)")
        return "differs from the nominal model" + (f" ({', '.join(extra)})" if extra else "")

    def _reset_shape(self) -> None:
        """Forget the last shape and warm start (a new truth arm)."""
        self.shape = None  # TruthShape of the last frame, converged or not
        self.warm_wrench = None  # base wrench of the last converged loaded solve [N, N m]

    def _layout_fixed(self) -> str:
        return (
            f"arm {self.arm.name!r} has a tag layout (tags: in its file), which fixes the tags "
            f"(ids {self.layout.ids}); edit the layout instead"
        )

    def _check_ids(self, ids) -> str | None:
        if self.layout is not None and list(ids) != self.layout.ids:
            return self._layout_fixed()
        reason = params.count_problem(ids, self.arc_positions.size, "ids", "tag_arc_positions entry")
        if reason:
            return reason
        if not all(-INT32_MAX - 1 <= i <= INT32_MAX for i in ids):
            return "ids must fit in int32"
        if len(set(ids)) != len(ids):
            return f"ids must be unique, got {list(ids)}"
        return None

    def _check_scatter(self, scatter) -> str | None:
        return params.per_actuator_problem(
            scatter, self.names, lambda s: math.isfinite(s) and s > -1.0, "finite and > -1 (relative scatter)"
        )

    def _truth_problem(self, values: dict) -> str | None:
        """The reason these truth_* values make no truth model, or None."""
        truth = self._build_truth(values)
        return truth if isinstance(truth, str) else None

    def _on_parameters(self, changes: dict) -> None:
        if any(n in changes for n in TRUTH_PARAMETERS):
            self.truth = self._build_truth({n: self.get_parameter(n).value for n in TRUTH_PARAMETERS})
            self._reset_shape()
            self.get_logger().info(f"truth model now {self._describe_truth()}")
        if "tag_ids" in changes:
            self.tag_ids = list(changes["tag_ids"]) or list(range(self.arc_positions.size))
        if "atmospheric_pressure" in changes:
            self.atmosphere = changes["atmospheric_pressure"]
        if "rate" in changes:
            set_timer_rate(self._timer, changes["rate"])
        if "camera_pose" in changes:
            self.camera_pose = pose_from_xyz_rpy(changes["camera_pose"])

    # --- data -----------------------------------------------------------------------------

    def _on_pressure(self, a: str, msg: FluidPressure) -> None:
        gauge = gauge_from_absolute(msg.fluid_pressure, self.atmosphere)
        if not math.isfinite(gauge):
            self.invalid_count += 1
            self.get_logger().warning(
                f"{a}: ignored measured pressure {msg.fluid_pressure!r} Pa (not finite)",
                throttle_duration_sec=2.0,
            )
            return
        self.pressures[a] = gauge

    def _take_pressures(self) -> None:
        """Each regulator's newest reading heard since the last take, if any, into the
        pressures (the executor runs the subscriptions' callbacks and this in one thread)."""
        for a, raw in self._heard.items():
            if raw is not None:
                self._heard[a] = None
                self._on_pressure(a, deserialize_message(raw, FluidPressure))

    def _missing(self) -> list[str]:
        return [a for a, p in self.pressures.items() if p is None]

    def _tick(self) -> None:
        self._take_pressures()
        if self._missing():
            return
        self._update_shape(self.truth.clip_pressures([self.pressures[a] for a in self.names]))
        if not self.shape.converged:
            self.skipped += 1
            return
        pos_sigma = self.get_parameter("position_noise").value
        rot_sigma = self.get_parameter("orientation_noise").value
        msg = TagObservations()
        msg.header.stamp = self.get_clock().now().to_msg()
        if self.layout is None:
            measured, _ = sample_tags(self.shape, self.arc_positions, self.rng, pos_sigma, rot_sigma)
            msg.header.frame_id = self.get_parameter("frame_id").value
            msg.tag_ids = [int(i) for i in self.tag_ids]
            msg.arc_positions = [float(s) for s in self.arc_positions]
        else:
            capture = capture_tags(
                self.truth.arm,
                self.shape,
                self.camera_pose,
                self.rng,
                position_noise=pos_sigma,
                orientation_noise=rot_sigma,
                **{
                    n: self.get_parameter(n).value
                    for n in ("dropout_probability", "outlier_probability", "outlier_distance")
                },
            )
            self.faults.update(
                self.get_clock().now().nanoseconds * 1e-9,
                **{kw: self.get_parameter(n).value for n, kw in FAULT_PARAMETERS.items()},
            )
            capture = self.faults.apply(capture)
            measured = capture.poses
            msg.header.frame_id = self.get_parameter("camera_frame_id").value
            msg.tag_ids = capture.ids.tolist()  # arc_positions stay empty: a detector knows none
            self._count(capture)
        msg.poses = poses_from_matrices(measured)
        msg.position_stddev = [float(pos_sigma)] * len(measured)
        msg.orientation_stddev = [float(rot_sigma)] * len(measured)
        self.tags_pub.publish(msg)
        self.published += 1
        # Every pressure is known from now on (they are never forgotten): say so at once.
        self._diag.update("publishing")

    def _update_shape(self, p: np.ndarray) -> None:
        """The truth arm's shape at the muscles' next lengths for gauge pressures p (n,) [Pa]."""
        lengths = self.truth.lengths(p)
        # The same lengths, the same shape: no solve (steady pressures whose noise stays
        # inside the hysteresis play), and no second try of a solve that failed.
        if self.shape is not None and np.array_equal(lengths, self.shape.lengths):
            return
        self.shape = self.truth.shape(lengths, initial_wrench=self.warm_wrench)
        if not self.truth.is_loaded:
            return
        self.solves += 1
        if self.shape.converged:
            self.warm_wrench = self.shape.base_wrench
            return
        self.solve_failures += 1
        self.get_logger().error(
            f"loaded truth solve failed at pressures {p.tolist()} Pa: {self.shape.message}; "
            "no tags published until a solve converges",
            throttle_duration_sec=2.0,
        )
        self._diag.update("solve failed")

    def _count(self, capture) -> None:
        """Tags seen per capture, captures without the base tag, outliers (diagnostics)."""
        k = int(capture.ids.size)
        c = self.seen_counts
        c["last"], c["min"], c["total"] = k, k if c["min"] is None else min(c["min"], k), c["total"] + k
        if self.layout.base is not None and self.layout.base not in capture.ids:
            self.captures_without_base += 1
        self.outlier_count += int(capture.outliers.sum())

    # --- diagnostics ----------------------------------------------------------------------

    def _statuses(self) -> list[DiagnosticStatus]:
        self._take_pressures()
        missing = self._missing()
        c = self.seen_counts
        if missing:
            level, message = diag.WARN, f"waiting for pressures of {', '.join(missing)}"
        elif self.shape is not None and not self.shape.converged:
            level, message = diag.ERROR, f"loaded truth solve failed, no tags published: {self.shape.message}"
        elif self.layout is None:
            level, message = diag.OK, f"publishing {len(self.arc_positions)} tags"
        elif c["last"] is None:  # every pressure known, first capture not taken yet
            level, message = diag.OK, "publishing tags"
        else:
            level, message = (
                diag.OK,
                f"publishing tags, {c['last']} of {len(self.tag_ids)} seen in the last capture",
            )
        values = {
            "published": self.published,
            "tag_ids": self.tag_ids,
            "arc_positions": self.arc_positions.tolist(),
            "truth": "nominal" if self.truth.is_nominal else "differs from nominal",
            "truth_gravity": self.truth.gravity.tolist(),
            "truth_hysteresis": self.truth.hysteresis,
            "truth_load_steps": self.truth.load_steps,
            "truth_loaded_solves": self.solves,
            "truth_solve_failures": self.solve_failures,
            "captures_skipped": self.skipped,
            "ignored_pressures": self.invalid_count,
        }
        if self.layout is not None:
            values.update(
                {
                    "base_tag": self.layout.base,
                    "tags_seen_last": c["last"],
                    "tags_seen_min": c["min"],
                    "tags_seen_mean": round(c["total"] / self.published, 3) if self.published else None,
                    "captures_without_base_tag": self.captures_without_base,
                    "outliers": self.outlier_count,
                    "tags_occluded_now": len(self.faults.hidden),
                    "occlusions": self.faults.occlusions_started,
                    "outlier_bursts": self.faults.bursts_started,
                }
            )
        return [self._diag.status("tags", level, message, values)]


def main(args=None) -> int:
    # The events executor, as model_node's and regulator_sim's: the pressures' 3 x 1 kHz of
    # callbacks (each only keeps the bytes heard) cost little there, while the single-threaded
    # executor rebuilds its wait set in Python for each (0.43-0.66 against 0.16-0.21 cores with
    # regulator_sim at 1 kHz and config/sim_realistic.yaml, measured on a busy machine).
    return run_node(CameraSim, args, executor_class=EventsExecutor)


if __name__ == "__main__":
    sys.exit(main())
