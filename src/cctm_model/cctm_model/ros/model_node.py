"""model_node: measured regulator pressures -> the arm's unloaded equilibrium.

Subscribes ``regulators/<actuator>/pressure`` (sensor_msgs/FluidPressure, ABSOLUTE Pa) and
publishes, for every consistent set of pressures, ``equilibrium/twist`` (TwistStamped),
``equilibrium/backbone`` (PoseArray, ``num_samples`` poses from s=0 to s=1),
``equilibrium/state`` (cctm_msgs/EquilibriumState) and ``equilibrium/markers`` (MarkerArray),
all stamped with the newest input stamp used. A set is consistent when every actuator's
latest pressure is finite, inside the muscle's range (within ``pressure_tolerance``) and not
older than ``stale_timeout``; with ``publish_rate`` 0 each actuator must also have sent a new
message since the last publication. With ``sync_tolerance`` > 0 the header stamps of the set
must also lie within that window (regulators sampled together, as regulator_sim stamps them);
0 takes the latest sample of each actuator whatever its stamp. Anything else is reported on
/diagnostics and nothing is published until good data returns.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseArray, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from cctm_msgs.msg import EquilibriumState

from . import diagnostics as diag
from . import params
from .convert import STANDARD_ATMOSPHERE, gauge_from_absolute, ns_to_stamp, poses_from_matrices, stamp_to_ns, twist_to_msg
from .markers import arm_markers

NODE_NAME = "model_node"


class _Input:
    """Latest sample of one actuator's pressure (plain floats: the callback stays cheap)."""

    __slots__ = ("name", "absolute", "stamp_ns", "received_ns", "count", "fresh")

    def __init__(self, name: str):
        self.name = name
        self.absolute = math.nan  # [Pa]
        self.stamp_ns = 0  # header stamp of the latest message [ns]
        self.received_ns = 0  # node-clock time it arrived [ns]
        self.count = 0  # messages received
        self.fresh = False  # received since the last publication


class _Check:
    """Verdict on one actuator's latest sample."""

    __slots__ = ("level", "short", "message", "gauge", "age")

    def __init__(self, level: int, short: str, message: str, gauge: float = math.nan, age: float = math.nan):
        self.level, self.short, self.message, self.gauge, self.age = level, short, message, gauge, age


class ModelNode(Node):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._arm = arm = params.declare_arm(self)
        lo, hi = arm.pressure_limits
        self._limits = (lo, hi)
        n = arm.n_actuators

        topics = params.declare(
            self, "pressure_topics", [],
            f"Measured pressure topic (FluidPressure, absolute Pa) of each actuator, in the arm's order "
            f"({', '.join(arm.actuator_names)}); empty = regulators/<actuator>/pressure.",
            array_of=str, read_only=True,
        )
        self._atm = params.declare(self, "atmospheric_pressure", STANDARD_ATMOSPHERE,
                                   "Ambient pressure [Pa] subtracted from the absolute measurements (gauge = absolute - this).",
                                   range_=(50e3, 120e3))
        self._stale_timeout = params.declare(self, "stale_timeout", 0.5,
                                             "A pressure older than this [s] (by receipt time) is stale.", range_=(0.01, 60.0))
        self._publish_rate = params.declare(self, "publish_rate", 0.0,
                                            "[Hz] 0 = publish each new consistent set; > 0 = publish the latest consistent set at this rate.",
                                            range_=(0.0, 1000.0))
        self._num_samples = params.declare(self, "num_samples", 20, "Backbone poses (and marker points) from s=0 to s=1.",
                                           range_=(2, 1000))
        self._frame_id = params.declare(self, "frame_id", "arm_base", "Frame of the arm base; header.frame_id of every output.",
                                        constraints="non-empty")
        self._tolerance = params.declare(self, "pressure_tolerance", 2000.0,
                                         f"[Pa] gauge values this close outside the muscle's range [{lo:.0f}, {hi:.0f}] Pa are "
                                         "clipped into it (regulator noise); farther out they are errors.", range_=(0.0, 100e3))
        self._sync_tolerance = params.declare(
            self, "sync_tolerance", 0.0,
            "[s] > 0: a set is consistent only when its header stamps lie within this window (samples taken "
            "together); 0 = the latest sample of each actuator, whatever its stamp.", range_=(0.0, 10.0))
        self._diag_period = params.declare(self, "diagnostics_period", 1.0, "Period [s] of /diagnostics (also sent on a level change).",
                                           range_=(0.05, 60.0))
        validators = {"frame_id": lambda v: None if str(v).strip() else "must be a non-empty frame name"}
        params.check_values(self, validators)
        topics = params.regulator_topics(arm, "pressure", topics, "pressure_topics")

        self._inputs = [_Input(a) for a in arm.actuator_names]
        self._levels = [None] * n  # last level logged per actuator
        self._published = 0
        self._unsynchronized = 0  # completed sets refused for their stamp spread
        self._last_publish_ns = None  # node clock [ns] of the last publication of a new set
        self._cached = None  # messages of the last computed set (publish_rate > 0)
        self._pub_twist = self.create_publisher(TwistStamped, "equilibrium/twist", 10)
        self._pub_backbone = self.create_publisher(PoseArray, "equilibrium/backbone", 10)
        self._pub_state = self.create_publisher(EquilibriumState, "equilibrium/state", 10)
        self._pub_markers = self.create_publisher(MarkerArray, "equilibrium/markers", 10)
        self._subs = [
            self.create_subscription(FluidPressure, topic, lambda msg, i=i: self._on_pressure(i, msg), 10)
            for i, topic in enumerate(topics)
        ]
        self._diag = diag.DiagnosticsPublisher(self, self._diag_period, self._statuses)
        self._stale_timer = None
        self._rate_timer = None
        self._make_stale_timer()
        self._make_rate_timer()
        params.install_validators(self, validators, self._on_params)
        self._diag.update(self._level_key(self._evaluate()))
        self.get_logger().info(
            f"listening on {', '.join(s.topic_name for s in self._subs)}; publishing "
            + ("each new consistent set" if self._publish_rate == 0 else f"at {self._publish_rate:g} Hz"))

    # --- parameters ----------------------------------------------------------------------

    def _on_params(self, changed: dict) -> None:
        for name, attr in (("atmospheric_pressure", "_atm"), ("num_samples", "_num_samples"), ("frame_id", "_frame_id"),
                           ("pressure_tolerance", "_tolerance"), ("sync_tolerance", "_sync_tolerance")):
            if name in changed:
                setattr(self, attr, changed[name])
                self._cached = None  # outputs depend on it: recompute
        if "stale_timeout" in changed:
            self._stale_timeout = changed["stale_timeout"]
            self._make_stale_timer()
        if "publish_rate" in changed:
            self._publish_rate = changed["publish_rate"]
            self._make_rate_timer()
        if "diagnostics_period" in changed:
            self._diag_period = changed["diagnostics_period"]
            self._diag.set_period(self._diag_period)

    def _make_stale_timer(self) -> None:
        # Detects staleness even when nothing arrives; a fraction of the timeout for prompt reports.
        if self._stale_timer is not None:
            self.destroy_timer(self._stale_timer)
        self._stale_timer = self.create_timer(min(0.1, max(0.005, self._stale_timeout / 4)), self._on_check_timer)

    def _make_rate_timer(self) -> None:
        if self._rate_timer is not None:
            self.destroy_timer(self._rate_timer)
            self._rate_timer = None
        if self._publish_rate > 0:
            self._rate_timer = self.create_timer(1.0 / self._publish_rate, self._on_rate_timer)

    # --- inputs --------------------------------------------------------------------------

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_pressure(self, i: int, msg: FluidPressure) -> None:
        inp = self._inputs[i]
        inp.absolute = float(msg.fluid_pressure)
        inp.stamp_ns = stamp_to_ns(msg.header.stamp)
        inp.received_ns = self._now_ns()
        inp.count += 1
        inp.fresh = True
        checks = self._evaluate()
        if self._publish_rate == 0 and all(c.level == diag.OK for c in checks) and all(x.fresh for x in self._inputs):
            if self._synchronized():
                self._publish(checks)
            else:
                self._unsynchronized += 1
        self._diag.update(self._level_key(checks))

    def _on_check_timer(self) -> None:
        self._diag.update(self._level_key(self._evaluate()))

    def _on_rate_timer(self) -> None:
        checks = self._evaluate()
        if all(c.level == diag.OK for c in checks):
            if self._synchronized():
                self._publish(checks)
            elif self._cached is not None:  # the last consistent set, until the stamps line up again
                self._unsynchronized += 1
                self._publish_cached()
        self._diag.update(self._level_key(checks))

    def _stamp_spread(self) -> float:
        """[s] newest minus oldest header stamp of the actuators' latest samples."""
        stamps = [inp.stamp_ns for inp in self._inputs]
        return (max(stamps) - min(stamps)) * 1e-9

    def _synchronized(self) -> bool:
        return self._sync_tolerance <= 0 or self._stamp_spread() <= self._sync_tolerance

    def _sync_check(self, checks: list[_Check]) -> _Check:
        """WARN when good inputs have not formed a synchronized set for stale_timeout."""
        if self._sync_tolerance <= 0 or not all(c.level == diag.OK for c in checks):
            return _Check(diag.OK, "ok", "")
        since = self._last_publish_ns if self._last_publish_ns is not None else min(inp.received_ns for inp in self._inputs)
        waited = (self._now_ns() - since) * 1e-9
        if waited <= self._stale_timeout:
            return _Check(diag.OK, "ok", "")
        return _Check(diag.WARN, "unsynchronized",
                      f"inputs not synchronized: stamps spread {self._stamp_spread():.4f} s > sync_tolerance "
                      f"{self._sync_tolerance:g} s (no consistent set for {waited:.2f} s)")

    def _check(self, inp: _Input, now_ns: int) -> _Check:
        if inp.count == 0:
            return _Check(diag.WARN, "no data yet", "no data yet")
        age = (now_ns - inp.received_ns) * 1e-9
        if age > self._stale_timeout:
            return _Check(diag.ERROR, "stale", f"stale: no pressure for {age:.2f} s (stale_timeout {self._stale_timeout:g} s)", age=age)
        x = inp.absolute
        if not math.isfinite(x):
            return _Check(diag.ERROR, f"pressure is {x}", f"pressure is {x}", age=age)
        lo, hi = self._limits
        gauge = gauge_from_absolute(x, self._atm)
        if gauge < lo - self._tolerance or gauge > hi + self._tolerance:
            return _Check(diag.ERROR, "out of range",
                          f"gauge pressure {gauge:.0f} Pa outside [{lo:.0f}, {hi:.0f}] Pa (absolute {x:.0f} Pa)", age=age)
        gauge = min(max(gauge, lo), hi)  # regulator noise around the ends of the range
        return _Check(diag.OK, "ok", f"gauge pressure {gauge:.0f} Pa", gauge=gauge, age=age)

    def _evaluate(self) -> list[_Check]:
        """Check every actuator now; log the ones whose level changed."""
        now = self._now_ns()
        checks = [self._check(inp, now) for inp in self._inputs]
        for k, c in enumerate(checks):
            if c.level != self._levels[k]:
                if self._levels[k] is not None or c.level != diag.WARN:  # the start-up WARN is expected
                    # One call site per severity: rclpy refuses a call site whose severity changes.
                    text = f"{self._inputs[k].name}: {c.message}"
                    if c.level == diag.OK:
                        self.get_logger().info(text)
                    elif c.level == diag.WARN:
                        self.get_logger().warning(text)
                    else:
                        self.get_logger().error(text)
                self._levels[k] = c.level
        return checks

    def _level_key(self, checks: list[_Check]) -> tuple:
        sync = self._sync_check(checks)
        return tuple((c.level, c.short) for c in checks) + ((sync.level, sync.short),)

    # --- outputs -------------------------------------------------------------------------

    def _publish(self, checks: list[_Check]) -> None:
        """Compute from the checked (good) samples and publish all four outputs."""
        fresh = any(inp.fresh for inp in self._inputs)
        if fresh or self._cached is None:
            gauges = np.array([c.gauge for c in checks])
            stamp_ns = max(inp.stamp_ns for inp in self._inputs)
            try:
                self._cached = self._compute(gauges, stamp_ns)
            except ValueError as exc:  # cannot happen for checked inputs; never publish if it does
                self.get_logger().error(f"equilibrium not computed: {exc}")
                self._cached = None
                return
            for inp in self._inputs:
                inp.fresh = False
            self._last_publish_ns = self._now_ns()
        self._publish_cached()

    def _publish_cached(self) -> None:
        twist, backbone, state, markers = self._cached
        self._pub_twist.publish(twist)
        self._pub_backbone.publish(backbone)
        self._pub_state.publish(state)
        self._pub_markers.publish(markers)
        self._published += 1

    def _compute(self, gauges: np.ndarray, stamp_ns: int):
        arm = self._arm
        lengths = arm.free_lengths(gauges)
        xi = arm.twist_from_lengths(lengths)
        if not np.all(np.isfinite(xi)):
            raise ValueError(f"non-finite twist {xi.tolist()}")
        poses = arm.backbone_poses(xi, self._num_samples)
        shape = arm.shape(xi)
        lines = arm.actuator_centerlines(xi, self._num_samples)
        header = Header(stamp=ns_to_stamp(stamp_ns), frame_id=self._frame_id)
        twist = TwistStamped(header=header, twist=twist_to_msg(xi))
        backbone = PoseArray(header=header, poses=poses_from_matrices(poses))
        state = EquilibriumState(
            header=header,
            twist=twist.twist,
            actuator_names=list(arm.actuator_names),
            pressures=[float(p) for p in gauges],
            free_lengths=[float(x) for x in lengths],
            arc_length=float(shape.arc_length),
            curvature=float(shape.curvature),
            bending_plane_angle=float(shape.bending_plane_angle),
            torsion=float(shape.torsion),
            helix_radius=float(shape.helix_radius),
            helix_pitch=float(shape.helix_pitch),
            tip_pose=backbone.poses[-1],  # s = 1 exactly (linspace ends at 1)
        )
        markers = arm_markers(header, poses[:, :3, 3], lines)
        return twist, backbone, state, markers

    # --- diagnostics ---------------------------------------------------------------------

    def _statuses(self) -> list:
        checks = self._evaluate()
        name = self.get_name()
        out = []
        for inp, c, sub in zip(self._inputs, checks, self._subs):
            values = {"topic": sub.topic_name, "messages": inp.count}
            if inp.count:
                values["absolute pressure [Pa]"] = f"{inp.absolute:.1f}"
                values["age [s]"] = f"{c.age:.3f}"
            out.append(diag.status(f"{name}: {inp.name}", c.level, c.message, self._arm.name, values))
        bad = [f"{inp.name} {c.short}" for inp, c in zip(self._inputs, checks) if c.level != diag.OK]
        sync = self._sync_check(checks)
        level = max([c.level for c in checks] + [sync.level])
        message = "not publishing: " + ", ".join(bad) if bad else sync.message or "publishing"
        values = {"published": self._published, "frame_id": self._frame_id}
        if self._sync_tolerance > 0:
            values.update({"stamp spread [s]": f"{self._stamp_spread():.4f}", "sync_tolerance [s]": f"{self._sync_tolerance:g}",
                           "unsynchronized sets skipped": self._unsynchronized})
        out.append(diag.status(f"{name}: equilibrium", level, message, self._arm.name, values))
        return out


def main(args=None) -> int:
    return params.run_node(ModelNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
