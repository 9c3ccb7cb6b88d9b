"""model_node: measured regulator pressures -> the arm's unloaded equilibrium.

Subscribes ``regulators/<actuator>/pressure`` (sensor_msgs/FluidPressure, ABSOLUTE Pa). For
every consistent pressure set (the rules are cctm_model.policy.pressure_set's) it publishes
``equilibrium/twist`` (TwistStamped) and ``equilibrium/state`` (cctm_msgs/EquilibriumState);
``equilibrium/backbone`` (PoseArray, ``num_samples`` poses from s=0 to s=1),
``equilibrium/markers`` (MarkerArray) and ``equilibrium/tip`` (PoseStamped, the state's tip
pose) follow at most at ``visualization_rate`` with the latest set, as viewers need no more
(the rule is cctm_model.policy.rate_limit's); they are
latched (reliable, transient local, depth 1), so a viewer that joins late gets the last shape
at once. Every output is stamped with the newest input stamp used and is in ``frame_id``
(default ``<ns>/arm_base``, topics.arm_base_frame). Bad inputs are reported on
/diagnostics and nothing computed from them is published. With a non-zero ``gravity`` the
equilibrium is the loaded one (cctm_model.arm.EquilibriumTracker: set up once per load, each
set's solve started from the previous set's; it keeps up with 1 kHz, bench/RESULTS.md); a set
whose loaded solve fails is not published, and the diagnostics count it.

(Over 400 lines: one node's parameters, their checks on set, its outputs and its diagnostics;
the model is the core's.)
"""

from __future__ import annotations

from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from cctm_msgs.msg import EquilibriumState

from .. import topics
from ..arm.equilibrium import ArmEquilibrium, EquilibriumTracker
from ..errors import SolverError
from ..policy.pressure_set import Level, PressureSet, PressureSetAssembler
from ..policy.rate_limit import RateLimiter
from . import diagnostics as diag
from . import params
from .convert import fill_equilibrium_state, ns_to_stamp, poses_from_matrices, twist_to_msg
from .markers import arm_markers
from .runtime import run_node, set_timer_rate

#: QoS of the viewers' topics (backbone, markers, tip): the last shape is kept for late joiners.
#: A subscriber asking for TRANSIENT_LOCAL gets it on joining; a VOLATILE one still matches.
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class ModelNode(Node):
    NODE_NAME = "model_node"

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self._arm = arm = params.declare_arm(self, multi_section=True)
        inputs = self._declare_input_parameters(arm)
        self._declare_output_parameters()
        gravity, tip_mass, validators, diag_period = self._declare_load_parameters(arm)
        params.check_values(self, validators)
        pressure_topics = params.regulator_topics(
            arm, topics.PRESSURE, inputs.pop("pressure_topics"), "pressure_topics"
        )
        self._inputs = PressureSetAssembler(
            arm.actuator_names, arm.pressure_limits, every_set=self._publish_rate == 0, **inputs
        )
        self._published = 0
        self._set_load(gravity, tip_mass)
        self._latest: tuple[PressureSet, ArmEquilibrium] | None = None  # the last set computed
        self._viz = RateLimiter(self._visualization_rate)  # when backbone, markers and tip go out
        self._twist_msg = TwistStamped()
        self._state_msg = EquilibriumState(
            actuator_names=list(arm.actuator_names), section_names=[s.name for s in arm.sections]
        )
        self._set_frame_id(self._frame_id)
        self._clock = self.get_clock()

        self._create_interfaces(pressure_topics, inputs["stale_timeout"], diag_period)
        params.install_validators(self, validators, self._on_params)
        self._report(self._inputs.checks(self._now_ns()))
        self.get_logger().info(
            f"listening on {', '.join(s.topic_name for s in self._subs)}; publishing "
            + ("each new consistent set" if self._publish_rate == 0 else f"at {self._publish_rate:g} Hz")
            + (
                f", backbone, markers and tip at {self._visualization_rate:g} Hz"
                if self._visualization_rate
                else ""
            )
            + f", in frame {self._frame_id!r}"
        )

    def _declare_input_parameters(self, arm) -> dict:
        """The pressure inputs' parameters: the PressureSetAssembler's keywords and the topics."""
        lo, hi = arm.pressure_limits
        pressure_topics = params.declare(
            self,
            "pressure_topics",
            [],
            f"Measured pressure topic (FluidPressure, absolute Pa) of each actuator, in the arm's order "
            f"({', '.join(arm.actuator_names)}); empty = regulators/<actuator>/pressure.",
            array_of=str,
            read_only=True,
        )
        atmosphere = params.declare(
            self,
            "atmospheric_pressure",
            topics.STANDARD_ATMOSPHERE,
            "Ambient pressure [Pa] subtracted from the absolute measurements (gauge = absolute - this).",
            range_=(50e3, 120e3),
        )
        stale_timeout = params.declare(
            self,
            "stale_timeout",
            0.5,
            "A pressure older than this [s] (by receipt time) is stale.",
            range_=(0.01, 60.0),
        )
        tolerance = params.declare(
            self,
            "pressure_tolerance",
            2000.0,
            f"[Pa] gauge values this close outside the muscle's range [{lo:.0f}, {hi:.0f}] Pa are "
            "clipped into it (regulator noise); farther out they are errors.",
            range_=(0.0, 100e3),
        )
        sync_tolerance = params.declare(
            self,
            "sync_tolerance",
            0.0,
            "[s] > 0: a set is consistent only when its header stamps lie within this window (samples taken "
            "together); 0 = the latest sample of each actuator, whatever its stamp.",
            range_=(0.0, 10.0),
        )
        return {
            "pressure_topics": pressure_topics,
            "atmosphere": atmosphere,
            "stale_timeout": stale_timeout,
            "tolerance": tolerance,
            "sync_tolerance": sync_tolerance,
        }

    def _declare_output_parameters(self) -> None:
        self._publish_rate = params.declare(
            self,
            "publish_rate",
            0.0,
            "[Hz] 0 = publish each new consistent set; > 0 = publish the latest consistent set at this rate.",
            range_=(0.0, 1000.0),
        )
        self._visualization_rate = params.declare(
            self,
            "visualization_rate",
            30.0,
            "[Hz] rate of equilibrium/backbone, equilibrium/markers and equilibrium/tip (the latest set); 0 "
            "= with every published set.",
            range_=(0.0, 1000.0),
        )
        self._num_samples = params.declare(
            self, "num_samples", 20, "Backbone poses (and marker points) from s=0 to s=1.", range_=(2, 1000)
        )
        self._frame_id = params.declare(
            self,
            "frame_id",
            topics.arm_base_frame(self.get_namespace()),
            "Frame of the arm base; header.frame_id of every output. Default <ns>/arm_base (arm_base in the "
            "root namespace).",
            constraints="a tf2 frame id: non-empty, no leading '/'",
        )

    def _declare_load_parameters(self, arm):
        """gravity, tip_mass, the validators of every checked parameter, diagnostics period."""
        gravity, tip_mass, load_validators = params.declare_load(
            self, arm, "non-zero: publish the loaded equilibrium, zero: the paper's unloaded model."
        )
        diag_period = params.declare_diagnostics_period(self)
        validators = {"frame_id": topics.frame_id_problem, **load_validators}
        if arm.n_sections > 1:  # the loaded model covers single-section arms only
            validators["gravity"] = lambda g: (
                params.gravity_problem(g)
                or (
                    f"must stay zero: arm {arm.name!r} has {arm.n_sections} sections and the loaded model "
                    "covers single-section arms only"
                    if any(g)
                    else None
                )
            )
        return gravity, tip_mass, validators, diag_period

    def _create_interfaces(
        self, pressure_topics: list[str], stale_timeout: float, diag_period: float
    ) -> None:
        self._pub_twist = self.create_publisher(TwistStamped, topics.EQUILIBRIUM_TWIST, 10)
        self._pub_state = self.create_publisher(EquilibriumState, topics.EQUILIBRIUM_STATE, 10)
        self._pub_backbone = self.create_publisher(PoseArray, topics.EQUILIBRIUM_BACKBONE, LATCHED)
        self._pub_markers = self.create_publisher(MarkerArray, topics.EQUILIBRIUM_MARKERS, LATCHED)
        self._pub_tip = self.create_publisher(PoseStamped, topics.EQUILIBRIUM_TIP, LATCHED)
        self._subs = [
            self.create_subscription(FluidPressure, topic, lambda msg, i=i: self._on_pressure(i, msg), 10)
            for i, topic in enumerate(pressure_topics)
        ]
        self._diag = diag.DiagnosticsPublisher(self, diag_period, self._statuses, self._arm.name)
        # Staleness shows even when nothing arrives: check at a fraction of the timeout.
        self._check_timer = self.create_timer(self._check_period(stale_timeout), self._on_check_timer)
        self._rate_timer = self.create_timer(1.0, self._on_rate_timer, autostart=False)
        set_timer_rate(self._rate_timer, self._publish_rate)
        self._viz_timer = self.create_timer(1.0, self._on_viz_timer, autostart=False)
        set_timer_rate(self._viz_timer, self._visualization_rate)

    # --- parameters ----------------------------------------------------------------------

    def _on_params(self, changed: dict) -> None:
        inputs = self._inputs
        for name, attr in (
            ("atmospheric_pressure", "atmosphere"),
            ("pressure_tolerance", "tolerance"),
            ("sync_tolerance", "sync_tolerance"),
            ("stale_timeout", "stale_timeout"),
        ):
            if name in changed:
                setattr(inputs, attr, changed[name])
        if "stale_timeout" in changed:
            set_timer_rate(self._check_timer, 1.0 / self._check_period(changed["stale_timeout"]))
        if "publish_rate" in changed:
            self._publish_rate = changed["publish_rate"]
            inputs.every_set = self._publish_rate == 0
            set_timer_rate(self._rate_timer, self._publish_rate)
        if "visualization_rate" in changed:
            self._visualization_rate = self._viz.rate = changed["visualization_rate"]
            set_timer_rate(self._viz_timer, self._visualization_rate)
            if self._viz.poll(self._now_ns()):  # rate 0: a set held back is shown now
                self._publish_visualization()
        if "num_samples" in changed:
            self._num_samples = changed["num_samples"]
        if "frame_id" in changed:
            self._set_frame_id(changed["frame_id"])
        if "diagnostics_period" in changed:
            self._diag.set_period(changed["diagnostics_period"])
        if changed.keys() & {"gravity", "tip_mass", "num_samples"}:  # the tracker is set up anew
            self._set_load(
                changed.get("gravity", self._gravity), changed.get("tip_mass", self._loaded_arm.spec.tip_mass)
            )
        if changed.keys() & {
            "atmospheric_pressure",
            "pressure_tolerance",
            "num_samples",
            "frame_id",
            "gravity",
            "tip_mass",
        }:
            self._latest = None  # outputs depend on them: the next set is computed afresh

    def _set_load(self, gravity, tip_mass: float) -> None:
        self._gravity = [float(g) for g in gravity]
        self._loaded_arm = self._arm.with_masses(tip_mass=tip_mass)
        self._solver_failures = 0
        self._solver_message = ""
        # set up once per load: each set's loaded solve starts from the previous set's solution
        self._equilibria = EquilibriumTracker(
            self._loaded_arm, gravity=self._gravity if self._is_loaded else None, num=self._num_samples
        )
        if self._is_loaded:
            from ..statics import warm_up  # numba is imported only by a loaded model

            warm_up()  # the compiled solver loaded from its cache now, not at the first set

    @property
    def _is_loaded(self) -> bool:
        return any(self._gravity)

    @staticmethod
    def _check_period(stale_timeout: float) -> float:
        return min(0.1, max(0.005, stale_timeout / 4))

    def _set_frame_id(self, frame_id: str) -> None:
        self._frame_id = frame_id
        self._twist_msg.header.frame_id = frame_id
        self._state_msg.header.frame_id = frame_id

    # --- inputs --------------------------------------------------------------------------

    def _now_ns(self) -> int:
        return self._clock.now().nanoseconds

    def _on_pressure(self, i: int, msg: FluidPressure) -> None:
        ready = self._inputs.add(i, msg.fluid_pressure, topics.stamp_to_ns(msg.header.stamp), self._now_ns())
        if ready is not None:
            self._publish(ready)
        if self._inputs.pending_transitions:
            self._report(self._inputs.checks(self._now_ns()))

    def _on_check_timer(self) -> None:
        self._report(self._inputs.checks(self._now_ns()))

    def _on_rate_timer(self) -> None:
        now = self._now_ns()
        ready = self._inputs.latest(now)
        if ready is not None:
            self._publish(ready)
        self._report(self._inputs.checks(now))

    def _report(self, checks) -> None:
        """Log each actuator's level change once, and send /diagnostics when a level changed."""
        logger = self.get_logger()
        for t in self._inputs.transitions():
            # One call site per severity: rclpy refuses a call site whose severity changes.
            if t.level is Level.OK:
                logger.info(f"{t.actuator}: {t.message}")
            elif t.level is Level.WARN:
                logger.warning(f"{t.actuator}: {t.message}")
            else:
                logger.error(f"{t.actuator}: {t.message}")
        sync = self._inputs.sync_check(self._now_ns(), checks)
        self._diag.update(tuple((c.level, c.short) for c in checks) + ((sync.level, sync.short),))

    # --- outputs -------------------------------------------------------------------------

    def _publish(self, pressure_set: PressureSet) -> None:
        """Twist and state of this set (computed once, republished as they are at a fixed rate)."""
        computed = pressure_set.new or self._latest is None
        if computed:
            try:
                self._compute(pressure_set)
            except ValueError as exc:  # cannot happen for checked inputs; never publish if it does
                self.get_logger().error(f"equilibrium not computed: {exc}", throttle_duration_sec=2.0)
                self._latest = None
                return
        self._pub_twist.publish(self._twist_msg)
        self._pub_state.publish(self._state_msg)
        self._published += 1
        # A new set is offered to the rate limit; at rate 0 a repeat (publish_rate) is shown too.
        show = self._viz.offer(self._now_ns()) if computed else self._visualization_rate == 0
        if show:
            self._publish_visualization()

    def _compute(self, pressure_set: PressureSet) -> None:
        # The core chooses the model (one section or several, loaded or not): arm.equilibrium.
        try:
            # loaded: warm-started from the previous set's solution (a set ~1 ms later is nearby)
            eq = self._equilibria.equilibrium(pressure_set.gauges)
        except SolverError as exc:  # the tracker starts the next set cold
            self._solver_failures += 1
            self._solver_message = str(exc).removeprefix("loaded equilibrium not converged: ")
            raise
        msg = self._twist_msg
        msg.header.stamp = ns_to_stamp(pressure_set.stamp_ns)
        msg.twist = twist_to_msg(eq.twist)
        state = self._state_msg
        state.header.stamp = msg.header.stamp
        fill_equilibrium_state(state, eq, twist=msg.twist)
        self._latest = (pressure_set, eq)

    def _on_viz_timer(self) -> None:
        if self._viz.poll(self._now_ns()):
            self._publish_visualization()

    def _publish_visualization(self) -> None:
        """Backbone poses, markers and tip of the latest computed set."""
        if self._latest is None:
            return
        pressure_set, eq = self._latest
        poses = eq.poses  # through all sections at whole-arm s; each muscle on its own section
        header = Header(stamp=ns_to_stamp(pressure_set.stamp_ns), frame_id=self._frame_id)
        backbone = PoseArray(header=header, poses=poses_from_matrices(poses))
        backbone.poses[-1] = self._state_msg.tip_pose  # s = 1 exactly, as in the state
        self._pub_backbone.publish(backbone)
        self._pub_markers.publish(arm_markers(header, poses[:, :3, 3], eq.centerlines))
        self._pub_tip.publish(PoseStamped(header=header, pose=self._state_msg.tip_pose))

    # --- diagnostics ---------------------------------------------------------------------

    def _statuses(self) -> list:
        now = self._now_ns()
        inputs = self._inputs
        checks = inputs.checks(now)
        out = []
        for k, (c, sub) in enumerate(zip(checks, self._subs)):
            count, absolute = inputs.samples(k)
            values = {"topic": sub.topic_name, "messages": count}
            if count:
                values["absolute pressure [Pa]"] = f"{absolute:.1f}"
                values["age [s]"] = f"{c.age:.3f}"
            out.append(self._diag.status(inputs.actuator_names[k], c.level, c.message, values))
        bad = [f"{a} {c.short}" for a, c in zip(inputs.actuator_names, checks) if c.level]
        sync = inputs.sync_check(now, checks)
        level = max([c.level for c in checks] + [sync.level])
        message = "not publishing: " + ", ".join(bad) if bad else sync.message or "publishing"
        values = {
            "published": self._published,
            "frame_id": self._frame_id,
            "model": f"loaded (gravity {self._gravity} m/s^2)" if self._is_loaded else "unloaded",
        }
        if self._solver_failures:
            values["loaded solves not converged"] = self._solver_failures
            values["last solver message"] = self._solver_message
            if level == Level.OK:
                level, message = (
                    Level.WARN,
                    f"loaded equilibrium not converged for {self._solver_failures} set(s): "
                    f"{self._solver_message}",
                )
        if inputs.sync_tolerance > 0:
            values.update(
                {
                    "stamp spread [s]": f"{inputs.stamp_spread():.4f}",
                    "sync_tolerance [s]": f"{inputs.sync_tolerance:g}",
                    "unsynchronized sets skipped": inputs.unsynchronized,
                }
            )
        out.append(self._diag.status("equilibrium", level, message, values))
        return out


def main(args=None) -> int:
    # Measured (bench/bench_nodes.py, bench/RESULTS.md): at 1000 sets/s both executors keep
    # up on a quiet machine, but the events executor needs less CPU per message, so with one
    # core busy it still answers nearly every set where the single-threaded one falls behind.
    return run_node(ModelNode, args, executor_class=EventsExecutor)


if __name__ == "__main__":
    raise SystemExit(main())
