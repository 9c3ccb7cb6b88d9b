"""inverse_node: desired twist -> regulator setpoints inside the pressure limits.

Service ``solve_pressures`` (cctm_msgs/srv/SolvePressures) answers a query and commands
nothing. Topic ``desired_twist`` (TwistStamped) sets the target: the node solves it and
publishes ``regulators/<actuator>/setpoint`` (FluidPressure, ABSOLUTE Pa = gauge +
atmospheric_pressure) every 1/setpoint_rate s, moving towards the target no faster than
max_slew_rate, and keeps publishing the held target so regulators that start later get it.
Every setpoint is inside [pressure_min, pressure_max] (gauge), also after a limit changes.
Tip targets: topics ``desired_pose`` (PoseStamped) and ``desired_position`` (PointStamped),
in the arm's base frame (header.frame_id must equal the ``frame_id`` parameter; anything else
is refused), become setpoints the same way (cctm_model.inverse.pose.solve_pressures_for_pose,
warm-started from the held target); service ``solve_pose`` (cctm_msgs/srv/SolvePose) answers
a tip target without moving the arm. Tip targets are for the unloaded model: with the
loaded model in use they are refused.
With ``use_loaded_model`` and a non-zero ``gravity`` the targets are tips of the loaded arm
(cctm_model.inverse.solve_pressures_loaded), else of the paper's unloaded model.

The node is wiring: the ramp policy is cctm_model.policy.setpoint_ramp.SetpointRamp, the request
checks are the core's (solve_pressures and cctm_model.inverse.check_weights). Its ~480 lines
are one node's: 15 declared parameters, two services and three request topics, each answered
with diagnostics.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure

from cctm_msgs.srv import SolvePose, SolvePressures

from ..inverse.twist import check_weights
from ..policy.setpoint_ramp import SetpointRamp, check_limits
from ..topics import (
    DESIRED_POSE,
    DESIRED_POSITION,
    DESIRED_TWIST,
    SETPOINT,
    SOLVE_POSE,
    SOLVE_PRESSURES,
    STANDARD_ATMOSPHERE,
    arm_base_frame,
    frame_id_problem,
)
from . import diagnostics as diag
from . import params
from .convert import fluid_pressure, matrix_from_pose, pose_from_matrix, twist_from_msg, twist_to_msg
from .runtime import StartupError, run_node, set_timer_rate


class InverseNode(Node):
    NODE_NAME = "inverse_node"

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self._arm = arm = params.declare_arm(self)
        lo, hi = arm.pressure_limits
        self._range = (lo, hi)
        p_min, p_max, slew = self._declare_limit_parameters(lo, hi)
        setpoint_topics = self._declare_solver_parameters(arm)
        gravity, tip_mass, load_validators = self._declare_target_parameters(arm)
        inside = self._inside_range
        validators = {
            "pressure_min": inside,
            "pressure_max": inside,
            "default_weights": lambda w: params.reason(check_weights, w),
            "frame_id": frame_id_problem,
            **load_validators,
        }
        params.check_values(self, validators)
        self._set_load(gravity, tip_mass)
        try:
            # The held target and the setpoints in force [Pa gauge]: the ramp keeps every
            # setpoint inside the limits.
            self._ramp = SetpointRamp(arm.n_actuators, (p_min, p_max), slew)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        setpoint_topics = params.regulator_topics(arm, SETPOINT, setpoint_topics, "setpoint_topics")

        self._create_interfaces(setpoint_topics)
        params.install_validators(self, validators, self._on_params)
        # Both limits may come in one atomic set: compare the new values with each other.
        params.install_joint_check(
            self,
            ("pressure_min", "pressure_max"),
            lambda v: params.reason(check_limits, v["pressure_min"], v["pressure_max"]),
            "limits",
        )
        self._diag.update(self._outcome[0])
        self.get_logger().info(
            f"setpoints on {', '.join(p.topic_name for p in self._pubs)} in [{p_min:.0f}, {p_max:.0f}] Pa "
            "gauge"
        )

    def _declare_limit_parameters(self, lo: float, hi: float) -> tuple[float, float, float]:
        """Atmosphere, the setpoint limits [Pa gauge] inside the muscle's range, the slew rate."""
        self._atm = params.declare(
            self,
            "atmospheric_pressure",
            STANDARD_ATMOSPHERE,
            "Ambient pressure [Pa] added to the gauge solution (setpoints are absolute).",
            range_=(50e3, 120e3),
        )
        p_min = params.declare(
            self,
            "pressure_min",
            float(lo),
            f"Lowest gauge setpoint [Pa], inside the muscle's range [{lo:.0f}, {hi:.0f}] Pa, < pressure_max.",
            range_=(lo, hi),
        )
        p_max = params.declare(
            self,
            "pressure_max",
            float(hi),
            f"Highest gauge setpoint [Pa], inside the muscle's range [{lo:.0f}, {hi:.0f}] Pa, > "
            "pressure_min.",
            range_=(lo, hi),
        )
        slew = params.declare(
            self,
            "max_slew_rate",
            0.0,
            "Fastest setpoint change [Pa/s]; 0 = jump to the target.",
            range_=(0.0, 1e9),
        )
        return p_min, p_max, slew

    def _declare_solver_parameters(self, arm) -> list[str]:
        """Setpoint rate, feasibility tolerance, default weights; returns the setpoint topics."""
        self._rate = params.declare(
            self,
            "setpoint_rate",
            50.0,
            "Setpoint publication rate [Hz] (held target included).",
            range_=(0.1, 1000.0),
        )
        self._tolerance = params.declare(
            self,
            "feasibility_tolerance",
            1e-6,
            "Weighted twist residual up to which a request counts as reached [m, rad] (weights scaled to a "
            "largest of 1).",
            range_=(0.0, 1e6),
        )
        self._weights = params.declare(
            self,
            "default_weights",
            [1.0] * 6,
            "Weights of [vx vy vz wx wy wz] in the fit when a request gives none (each >= 0, not all 0; "
            "only their ratios matter).",
            array_of=float,
            constraints="6 entries, each >= 0, not all 0",
        )
        setpoint_topics = params.declare(
            self,
            "setpoint_topics",
            [],
            f"Setpoint topic of each actuator ({', '.join(arm.actuator_names)}); empty = "
            "regulators/<actuator>/setpoint.",
            array_of=str,
            read_only=True,
        )
        return setpoint_topics

    def _declare_target_parameters(self, arm):
        """The loaded model, frame and tolerances of tip targets, diagnostics period; returns
        gravity, tip_mass and the load parameters' validators."""
        self._use_loaded = params.declare(
            self,
            "use_loaded_model",
            False,
            "true: a target is the tip of the LOADED arm (gravity on its mass and tip_mass): the pressures "
            "put the loaded tip at exp(twist); false: the paper's unloaded model (the default).",
        )
        gravity, tip_mass, load_validators = params.declare_load(
            self, arm, "used when use_loaded_model is true."
        )
        self._frame_id = params.declare(
            self,
            "frame_id",
            arm_base_frame(self.get_namespace()),
            "The arm's base frame: desired_pose, desired_position and solve_pose targets "
            "must carry it as header.frame_id (anything else is refused); a tf2 frame id. Default "
            "<ns>/arm_base (arm_base in the root namespace), as model_node's.",
        )
        self._position_tolerance = params.declare(
            self,
            "position_tolerance",
            1e-6,
            "Tip position error [m] up to which a tip target counts as reached.",
            range_=(0.0, 10.0),
        )
        self._orientation_tolerance = params.declare(
            self,
            "orientation_tolerance",
            1e-6,
            "Tip orientation error [rad] up to which a pose target counts as reached.",
            range_=(0.0, 3.2),
        )
        self._diag_period = params.declare_diagnostics_period(self)
        return gravity, tip_mass, load_validators

    def _create_interfaces(self, setpoint_topics: list[str]) -> None:
        self._outcome = (diag.OK, "no request yet", {})
        self._pubs = [self.create_publisher(FluidPressure, t, 10) for t in setpoint_topics]
        self._sub = self.create_subscription(TwistStamped, DESIRED_TWIST, self._on_desired, 10)
        self._srv = self.create_service(SolvePressures, SOLVE_PRESSURES, self._on_solve)
        self._pose_sub = self.create_subscription(PoseStamped, DESIRED_POSE, self._on_desired_pose, 10)
        self._position_sub = self.create_subscription(
            PointStamped, DESIRED_POSITION, self._on_desired_position, 10
        )
        self._pose_srv = self.create_service(SolvePose, SOLVE_POSE, self._on_solve_pose)
        self._timer = self.create_timer(1.0 / self._rate, self._on_timer)
        self._diag = diag.DiagnosticsPublisher(self, self._diag_period, self._statuses, self._arm.name)

    # --- parameters ----------------------------------------------------------------------

    def _inside_range(self, v) -> str | None:
        lo, hi = self._range
        # rclpy's own range check accepts values within a relative 1e-6 beyond the ends.
        if not (math.isfinite(v) and lo <= v <= hi):
            return f"{v} Pa is outside the muscle's pressure range [{lo:.0f}, {hi:.0f}] Pa"
        return None

    def _on_params(self, changed: dict) -> None:
        # Called after the set passed rclpy's ranges, the validators and the joint limits
        # check (the ramp's own check_limits), so the ramp's checks pass here too.
        for name, attr in (
            ("atmospheric_pressure", "_atm"),
            ("feasibility_tolerance", "_tolerance"),
            ("default_weights", "_weights"),
            ("position_tolerance", "_position_tolerance"),
            ("orientation_tolerance", "_orientation_tolerance"),
            ("frame_id", "_frame_id"),
        ):
            if name in changed:
                setattr(self, attr, changed[name])
        if "max_slew_rate" in changed:
            self._ramp.max_slew_rate = changed["max_slew_rate"]
        if "pressure_min" in changed or "pressure_max" in changed:
            p_min, p_max = self._ramp.limits
            # The ramp clamps the held target and the current setpoints at once (safety
            # before the slew limit), and the regulators hear it now, not at the next tick.
            self._ramp.limits = (changed.get("pressure_min", p_min), changed.get("pressure_max", p_max))
            p_min, p_max = self._ramp.limits
            self.get_logger().info(f"pressure limits now [{p_min:.0f}, {p_max:.0f}] Pa gauge")
            current = self._ramp.current
            if current is not None:
                self._publish(current)
        if "use_loaded_model" in changed:
            self._use_loaded = changed["use_loaded_model"]
        if "gravity" in changed or "tip_mass" in changed:
            self._set_load(
                changed.get("gravity", self._gravity), changed.get("tip_mass", self._loaded_arm.spec.tip_mass)
            )
        if "setpoint_rate" in changed:
            self._rate = changed["setpoint_rate"]
            set_timer_rate(self._timer, self._rate)
        if "diagnostics_period" in changed:
            self._diag.set_period(changed["diagnostics_period"])

    # --- solving -------------------------------------------------------------------------

    def _set_load(self, gravity, tip_mass: float) -> None:
        self._gravity = [float(g) for g in gravity]
        self._loaded_arm = self._arm.with_masses(tip_mass=tip_mass)

    @property
    def _loaded(self) -> bool:
        """The one place that decides: targets are tips of the loaded arm."""
        return self._use_loaded and any(self._gravity)

    @property
    def _model(self) -> str:
        if self._loaded:
            return f"loaded (gravity {self._gravity} m/s^2, tip_mass {self._loaded_arm.spec.tip_mass:g} kg)"
        return "unloaded"

    def _solve(self, xi, weights):
        """Core solve inside the current limits; the core's ValueError for a bad request (or
        for loads the arm cannot carry)."""
        if self._loaded:
            # Tens of ms (a Gauss-Newton over loaded solves), inside this callback: setpoint
            # ticks wait for it, which the ramp's nominal period makes harmless.
            return self._loaded_arm.solve_pressures_loaded(
                xi,
                gravity=self._gravity,
                weights=weights,
                tolerance=self._tolerance,
                limits=self._ramp.limits,
            )
        return self._arm.solve_pressures(
            xi, weights=weights, tolerance=self._tolerance, limits=self._ramp.limits
        )

    def _record(self, level: int, message: str, values: dict) -> None:
        self._outcome = (level, message, values)
        self._diag.update(level)

    def _on_solve(self, request, response):
        response.actuator_names = list(self._arm.actuator_names)
        xi = twist_from_msg(request.desired_twist)
        weights = list(request.weights) if len(request.weights) else list(self._weights)
        try:
            sol = self._solve(xi, weights)
        except ValueError as exc:
            return self._refused(response, exc, "solve_pressures", "service", residual=math.nan)
        response.pressures = [float(p) for p in sol.pressures]
        response.achieved_twist = twist_to_msg(sol.twist)
        response.residual = float(sol.residual)
        response.feasible = bool(sol.feasible)
        response.message = sol.message
        self._record_solution(sol, "service")
        return response

    def _refused(self, response, exc: ValueError, service: str, source: str, **nan_fields):
        """A service answer for a request the core refused: no pressures, the reason, logged
        and in the diagnostics."""
        response.feasible = False
        response.pressures = []
        for name, value in nan_fields.items():
            setattr(response, name, value)
        response.message = f"refused: {exc}"
        self.get_logger().warning(f"{service} request refused: {exc}")
        self._record(diag.ERROR, f"refused request: {exc}", {"source": source})
        return response

    def _record_solution(self, sol, source: str, errors: dict | None = None) -> None:
        """A solution's outcome in the diagnostics: OK when feasible, else WARN; ``errors``
        the figures it is judged by (default: its residual)."""
        values = {"source": source, **(errors or {"residual": f"{sol.residual:.6g}"})}
        values["pressures [Pa]"] = ", ".join(f"{p:.0f}" for p in sol.pressures)
        if sol.feasible:
            self._record(diag.OK, f"feasible: {sol.message}", values)
        else:
            self._record(diag.WARN, f"infeasible: {sol.message}", values)

    def _on_desired(self, msg: TwistStamped) -> None:
        xi = twist_from_msg(msg.twist)
        try:
            sol = self._solve(xi, list(self._weights))
        except ValueError as exc:
            # The previous target stays held: a bad request changes nothing.
            self.get_logger().warning(f"desired_twist refused, keeping the previous target: {exc}")
            self._record(diag.ERROR, f"refused request: {exc}", {"source": "desired_twist"})
            return
        if not sol.feasible:
            self.get_logger().warning(
                f"desired_twist infeasible (residual {sol.residual:.3g}): {sol.message}"
            )
        self._record_solution(sol, "desired_twist")
        # The first target ramps up from pressure_min (vented muscles), see SetpointRamp.
        self._ramp.set_target(sol.pressures)
        if self._ramp.max_slew_rate == 0:
            self._on_timer()  # a jump needs no tick: the regulators get the target now

    # --- tip targets ---------------------------------------------------------------------

    def _solve_target(self, frame_id: str, target, position_only: bool, weights):
        """Core tip-target solve inside the current limits, warm-started from the held target;
        ValueError for a bad request (wrong frame, loaded model in use, bad target)."""
        if frame_id != self._frame_id:
            raise ValueError(f"target frame_id {frame_id!r} is not the arm's frame {self._frame_id!r}")
        if self._loaded:
            raise ValueError(
                "tip targets are solved with the unloaded model; use_loaded_model is on with a non-zero "
                "gravity"
            )
        return self._arm.solve_pressures_for_pose(
            target,
            position_only=position_only,
            weights=weights,
            limits=self._ramp.limits,
            initial=self._ramp.target,
            position_tolerance=self._position_tolerance,
            orientation_tolerance=self._orientation_tolerance,
        )

    @staticmethod
    def _pose_target(pose, position_only: bool):
        """The (4, 4) target of a geometry_msgs/Pose (a (3,) position when position_only);
        ValueError for a zero or non-finite quaternion of a pose target."""
        p = pose.position
        if position_only:
            return np.array([p.x, p.y, p.z], dtype=float)
        q = np.array(
            [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w], dtype=float
        )
        if not (np.all(np.isfinite(q)) and np.any(q)):
            raise ValueError(f"target orientation must be a finite, non-zero quaternion, got {q.tolist()}")
        return matrix_from_pose(pose)

    def _record_pose_solution(self, sol, source: str) -> None:
        self._record_solution(
            sol,
            source,
            {
                "position error [m]": f"{sol.position_error:.3g}",
                "orientation error [rad]": f"{sol.orientation_error:.3g}",
            },
        )

    def _on_solve_pose(self, request, response):
        response.actuator_names = list(self._arm.actuator_names)
        try:
            target = self._pose_target(request.target.pose, request.position_only)
            sol = self._solve_target(
                request.target.header.frame_id, target, request.position_only, list(request.weights) or None
            )
        except ValueError as exc:
            return self._refused(
                response, exc, "solve_pose", "solve_pose", position_error=math.nan, orientation_error=math.nan
            )
        response.pressures = [float(p) for p in sol.pressures]
        response.reached_pose = pose_from_matrix(sol.tip_pose)
        response.position_error = float(sol.position_error)
        response.orientation_error = float(sol.orientation_error)
        response.feasible = bool(sol.feasible)
        response.message = sol.message
        self._record_pose_solution(sol, "solve_pose")
        return response

    def _on_desired_pose(self, msg: PoseStamped) -> None:
        self._drive_to_target(
            DESIRED_POSE, msg.header.frame_id, lambda: self._pose_target(msg.pose, False), False
        )

    def _on_desired_position(self, msg: PointStamped) -> None:
        point = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=float)
        self._drive_to_target(DESIRED_POSITION, msg.header.frame_id, lambda: point, True)

    def _drive_to_target(self, source: str, frame_id: str, target_of, position_only: bool) -> None:
        try:
            sol = self._solve_target(frame_id, target_of(), position_only, None)
        except ValueError as exc:
            # The previous target stays held: a bad request changes nothing.
            self.get_logger().warning(f"{source} refused, keeping the previous target: {exc}")
            self._record(diag.ERROR, f"refused request: {exc}", {"source": source})
            return
        if not sol.feasible:
            self.get_logger().warning(f"{source} infeasible: {sol.message}")
        self._record_pose_solution(sol, source)
        self._ramp.set_target(sol.pressures)  # the same ramp, limits and slew as desired_twist
        if self._ramp.max_slew_rate == 0:
            self._on_timer()

    # --- setpoints -----------------------------------------------------------------------

    def _on_timer(self) -> None:
        # The nominal period, not the measured time since the last tick: successive setpoints
        # then differ by at most max_slew_rate / setpoint_rate, however late a tick comes.
        # A measured dt would turn a late tick into a larger pressure step, the shock the
        # slew limit is there to prevent. rcl schedules ticks on the period grid and skips
        # missed ones, so on average the ramp is no faster than max_slew_rate; late ticks
        # only delay it.
        current = self._ramp.step(1.0 / self._rate)
        if current is not None:  # None: nothing commanded yet
            self._publish(current)

    def _publish(self, gauge: np.ndarray) -> None:
        stamp = self.get_clock().now().to_msg()
        for name, pub, g in zip(self._arm.actuator_names, self._pubs, gauge):
            pub.publish(fluid_pressure(g, self._atm, stamp, name))

    # --- diagnostics ---------------------------------------------------------------------

    def _statuses(self) -> list:
        level, message, values = self._outcome
        values = dict(values)
        p_min, p_max = self._ramp.limits
        values["limits [Pa]"] = f"[{p_min:.0f}, {p_max:.0f}]"
        values["model"] = self._model
        target, current = self._ramp.target, self._ramp.current
        if target is not None:
            values["target [Pa]"] = ", ".join(f"{p:.0f}" for p in target)
            values["setpoint [Pa]"] = ", ".join(f"{p:.0f}" for p in current)
        return [self._diag.status("solver", level, message, values)]


def main(args=None) -> int:
    return run_node(InverseNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
