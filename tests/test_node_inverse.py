"""inverse_node over real DDS: the probe asks the solve_pressures service, sends desired
twists, plays the regulators (listens to the setpoint topics) and sets parameters."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from helpers import ARMS
from ros_harness import wait_until
from sensor_msgs.msg import FluidPressure

from cctm_model.ros.convert import twist_from_msg, twist_to_msg
from cctm_model.topics import STANDARD_ATMOSPHERE, stamp_to_ns
from cctm_msgs.srv import SolvePressures

ARM_FILE = ARMS / "helical_50mm.yaml"
ATM = STANDARD_ATMOSPHERE
OK, WARN, ERROR = 0, 1, 2
STARTUP = 30.0
WAIT = 30.0  # [s] generous: every wait is for a condition, and returns as soon as it holds


@pytest.fixture
def names(helical_arm):
    """The arm's actuator names, in its order (m1, m2, m3)."""
    return helical_arm.actuator_names


# --------------------------------------------------------------------------- helpers


def start_inverse(procs, params=None):
    p = {"arm_config": str(ARM_FILE)}
    p.update(params or {})
    return procs.start("cctm_model", "inverse_node", p)


def assert_clean_stop(procs, proc):
    assert procs.stop(proc) == 0, procs.log_of(proc)
    assert "Traceback" not in procs.log_of(proc)


def level(st) -> int:
    return st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)


def solver_status(diags, after=0):
    for arr in reversed(diags[after:]):
        for st in arr.status:
            if st.name == "inverse_node: solver":
                return st
    return None


def wait_solver(diags, lvl, *words, after=0):
    deadline = time.monotonic() + WAIT
    while True:
        st = solver_status(diags, after)
        if st is not None and level(st) == lvl and all(w in st.message for w in words):
            return st
        if time.monotonic() > deadline:
            last = None if st is None else (level(st), st.message)
            pytest.fail(f"solver status never reached {lvl} {words}; last: {last}")
        time.sleep(0.02)


def send_until(pub, msg, done, what: str, period: float = 0.5):
    """Publish ``msg`` every ``period`` s until ``done()``; return its value.

    The probe seeing the node's subscription (pub.get_subscription_count()) does not mean the
    node's subscription has matched the probe's publisher (discovery runs both ways and on a
    loaded machine takes seconds), and what is published before that is lost. So a first
    message is sent again until its effect is seen: only for messages that mean the same the
    second time (the same target).
    """
    deadline = time.monotonic() + STARTUP
    while True:
        pub.publish(msg)
        t_end = time.monotonic() + period
        while time.monotonic() < t_end:
            value = done()
            if value:
                return value
            time.sleep(0.02)
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {STARTUP:.0f} s sending until {what}")


def request(xi, weights=()):
    req = SolvePressures.Request()
    req.desired_twist = twist_to_msg(np.asarray(xi, dtype=float))
    req.weights = [float(w) for w in weights]
    return req


def desired(xi) -> TwistStamped:
    msg = TwistStamped(twist=twist_to_msg(np.asarray(xi, dtype=float)))
    msg.header.stamp.sec = 1
    return msg


class Setpoints:
    """The regulators' side: every setpoint message per actuator, in arrival order."""

    def __init__(self, probe, names):
        self.names = list(names)
        self.msgs = {
            a: probe.collect(FluidPressure, f"regulators/{a}/setpoint", qos=1000) for a in self.names
        }
        self.probe = probe

    def wait_connected(self):
        wait_until(
            lambda: all(self.probe.node.count_publishers(f"regulators/{a}/setpoint") > 0 for a in self.names),
            STARTUP,
            "inverse_node setpoint publishers",
        )

    def count(self) -> int:
        return min(len(m) for m in self.msgs.values())

    def gauge(self, start=0) -> np.ndarray:
        """(k, n) gauge pressures of the messages from index ``start`` on (absolute - ATM)."""
        k = self.count()
        return np.array(
            [[m.fluid_pressure - ATM for m in self.msgs[a][start:k]] for a in self.names]
        ).T.reshape(-1, len(self.names))

    def latest(self) -> np.ndarray:
        return np.array([self.msgs[a][-1].fluid_pressure - ATM for a in self.names])

    def all_messages(self):
        return [(a, m) for a in self.names for m in list(self.msgs[a])]


def at(sp: Setpoints, gauge, atol=1.0):
    """A predicate: the newest setpoints equal ``gauge`` [Pa]."""
    gauge = np.asarray(gauge, dtype=float)
    return lambda: sp.count() > 0 and np.allclose(sp.latest(), gauge, rtol=0, atol=atol)


def settled_on(sp: Setpoints, gauge, atol=1.0):
    """Wait for the newest setpoints to equal ``gauge`` [Pa]."""
    return wait_until(at(sp, gauge, atol), WAIT, f"setpoints at {np.asarray(gauge)}")


def command_first(arm, sp: Setpoints, pub, gauge):
    """Command ``gauge`` [Pa] (a reachable target) as the first request on desired_twist, sent
    until its setpoints arrive; then check that every setpoint received so far is that
    command's, stamped after it was first sent: the positive control of "nothing was
    commanded before" (a setpoint published earlier, or with other values, fails it)."""
    gauge = np.asarray(gauge, dtype=float)
    t_sent = time.time_ns()
    send_until(pub, desired(arm.equilibrium_twist(gauge)), at(sp, gauge), f"setpoints at {gauge}")
    t_got = time.time_ns()
    for a, m in sp.all_messages():
        assert t_sent <= stamp_to_ns(m.header.stamp) <= t_got, (
            a,
            m.header.stamp,
        )  # stamped now, not before, not copied
        assert abs(m.fluid_pressure - ATM - gauge[sp.names.index(a)]) <= 1.0, (a, m.fluid_pressure - ATM)


def wait_sent_after(sp: Setpoints, t_ns: int, what: str):
    """Wait until every actuator has a setpoint stamped after ``t_ns`` (the node's clock is the
    host's): what the node published after an event the probe saw happen before ``t_ns``."""
    wait_until(
        lambda: all(any(stamp_to_ns(m.header.stamp) > t_ns for m in list(sp.msgs[a])) for a in sp.names),
        WAIT,
        f"setpoints sent after {what}",
    )


def check_limits(sp: Setpoints, p_min, p_max, since_ns=0):
    """Every setpoint stamped after since_ns is inside [p_min, p_max] gauge (absolute on the wire)."""
    n = 0
    for a, m in sp.all_messages():
        if stamp_to_ns(m.header.stamp) <= since_ns:
            continue
        n += 1
        assert m.header.frame_id == a and m.variance == 0.0
        assert p_min + ATM - 1e-6 <= m.fluid_pressure <= p_max + ATM + 1e-6, (a, m.fluid_pressure - ATM)
    return n


# ----------------------------------------------------------------------------- tests


def test_service_round_trip_for_reachable_twists(ros, helical_arm, names):
    lo, hi = helical_arm.pressure_limits
    procs, probe = ros
    proc = start_inverse(procs)
    sp = Setpoints(probe, names)
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    rng = np.random.default_rng(3)
    for p_true in rng.uniform(lo, hi, size=(6, 3)):
        xi = helical_arm.equilibrium_twist(p_true)
        res = probe.call(SolvePressures, "solve_pressures", request(xi), timeout=STARTUP)
        assert res.feasible, res.message
        assert list(res.actuator_names) == names
        np.testing.assert_allclose(res.pressures, p_true, rtol=0, atol=1.0)
        np.testing.assert_allclose(twist_from_msg(res.achieved_twist), xi, rtol=0, atol=1e-9)
        assert res.residual < 1e-9
    # A weighted request for a reachable twist stays exact (that the weights reach the
    # solver is checked on an unreachable twist, test_weights_tolerance_and_atmosphere_...).
    res = probe.call(SolvePressures, "solve_pressures", request(xi, [1, 1, 1, 0.5, 2, 2]))
    assert res.feasible and np.allclose(res.pressures, p_true, atol=1.0)
    wait_solver(diags, OK, "feasible")
    # A query commands nothing: the first setpoints are those of a command sent afterwards.
    sp.wait_connected()
    command_first(helical_arm, sp, probe.publisher(TwistStamped, "desired_twist"), [100e3, 320e3, 30e3])
    assert_clean_stop(procs, proc)


def test_a_response_the_middleware_drops_is_held_resent_then_given_up(ros, helical_arm):
    """Fast DDS drops a response when the server has not discovered the caller's response
    reader within 100 ms (what a loaded machine does to a just-created client). A caller whose
    reader can never match (it asks TRANSIENT_LOCAL of the VOLATILE response writer) makes
    that drop happen on every attempt: the node holds the response, retries, gives up after
    GIVE_UP_AFTER with an error in its log, and serves other callers. (The retry schedule, and
    that a held response does not stall the executor, are tested on an injected clock in
    test_ros_services.py; here only the outcome, whatever the machine's speed.)"""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from cctm_model.ros.services import GIVE_UP_AFTER

    procs, probe = ros
    hi = helical_arm.pressure_limits[1]
    proc = start_inverse(procs)
    xi = helical_arm.equilibrium_twist([0.5 * hi, 0.0, 0.2 * hi])
    assert probe.call(SolvePressures, "solve_pressures", request(xi), timeout=STARTUP).feasible
    unmatched = QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    deaf = probe.node.create_client(SolvePressures, "solve_pressures", qos_profile=unmatched)
    never = deaf.call_async(request(xi))
    wait_until(lambda: "holding the response" in procs.log_of(proc), WAIT, "the dropped response held")
    # Another caller is answered (while the response is held, on any machine but one so loaded
    # that this call takes GIVE_UP_AFTER).
    res = probe.call(SolvePressures, "solve_pressures", request(xi), timeout=WAIT)
    assert res.feasible
    wait_until(lambda: "response dropped after" in procs.log_of(proc), GIVE_UP_AFTER + WAIT, "giving up")
    log = procs.log_of(proc)
    assert "response reader was never discovered" in log and "failed to send response" not in log
    assert not never.done()
    assert probe.call(SolvePressures, "solve_pressures", request(xi), timeout=WAIT).feasible
    assert_clean_stop(procs, proc)


def test_service_unreachable_absurd_and_bad_requests(ros, helical_arm):
    lo, hi = helical_arm.pressure_limits
    procs, probe = ros
    proc = start_inverse(procs)
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    rng = np.random.default_rng(4)
    absurd = [
        np.full(6, 1e12),
        np.full(6, -1e12),
        np.array([0, 0, 0, 0, 0, 50.0]),
        np.array([2.0, 0, 0, 0, 0, 0]),
        np.array([0.01, 0, 0, 0, 0, 0]),
    ] + list(rng.normal(size=(5, 6)) * 10.0 ** rng.uniform(-1, 12, (5, 1)))
    for xi in absurd:
        res = probe.call(SolvePressures, "solve_pressures", request(xi), timeout=STARTUP)
        assert not res.feasible, (xi, res.message)
        p = np.asarray(res.pressures)
        assert p.shape == (3,) and np.all((p >= lo) & (p <= hi)), p
        achieved = twist_from_msg(res.achieved_twist)
        np.testing.assert_allclose(achieved, helical_arm.equilibrium_twist(p), atol=1e-9)
        # The closest reachable twist: what the core finds, with its residual.
        core = helical_arm.solve_pressures(xi)
        np.testing.assert_allclose(p, core.pressures, atol=1.0)
        assert res.residual == pytest.approx(np.linalg.norm(achieved - xi), rel=1e-9)
        assert res.residual > 1e-6 and "not reachable" in res.message
    wait_solver(diags, WARN, "infeasible", "residual")

    bad = [
        (request([math.nan, 0, 0, 0, 0, 0]), "finite"),
        (request([0.4, 0, 0, math.inf, 0, 0]), "finite"),
        (request([0.4, 0, 0, 0, 0, 0], [1, 1, 1]), "6 entries"),
        (request([0.4, 0, 0, 0, 0, 0], [1, 1, 1, 1, -1, 1]), ">= 0"),
        (request([0.4, 0, 0, 0, 0, 0], [0] * 6), "at least one weight"),
    ]
    for req, words in bad:
        res = probe.call(SolvePressures, "solve_pressures", req)
        assert not res.feasible and list(res.pressures) == [], res
        assert "refused" in res.message and words in res.message, res.message
    wait_solver(diags, ERROR, "refused request")
    assert "request refused" in procs.log_of(proc)
    assert_clean_stop(procs, proc)


def test_topic_requests_drive_setpoints_inside_the_limits(ros, helical_arm, names):
    procs, probe = ros
    p_min, p_max = 40e3, 300e3
    rate = 50.0
    proc = start_inverse(procs, {"pressure_min": p_min, "pressure_max": p_max, "setpoint_rate": rate})
    sp = Setpoints(probe, names)
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    pub = probe.publisher(TwistStamped, "desired_twist")
    sp.wait_connected()
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "inverse_node desired_twist subscription")

    # A reachable request: absolute = gauge + atmospheric, on every actuator's topic, stamped
    # when sent; nothing commanded before it (command_first's positive control).
    p_true = np.array([250e3, 60e3, 180e3])
    command_first(helical_arm, sp, pub, p_true)
    wait_solver(diags, OK, "feasible")
    for a in names:
        m = sp.msgs[a][-1]
        assert m.header.frame_id == a and m.variance == 0.0
    # The held target keeps coming at the setpoint rate (late regulators get it).
    n = sp.count()
    wait_until(lambda: sp.count() >= n + 5, WAIT, "the held target repeated")
    g = sp.gauge(n)  # one count: setpoints keep arriving meanwhile
    np.testing.assert_allclose(g, np.broadcast_to(p_true, g.shape), rtol=0, atol=1.0)

    # A batch of random absurd requests: never outside [p_min, p_max].
    rng = np.random.default_rng(8)
    batch = list(rng.normal(size=(15, 6)) * 10.0 ** rng.uniform(-2, 12, (15, 1))) + [
        np.full(6, 1e12),
        np.full(6, -1e12),
    ]
    last = rng.normal(size=6) * 1e6
    batch.append(last)
    for i, xi in enumerate(batch, start=1):
        pub.publish(desired(xi))  # one at a time: none lost to the subscription's queue
        wait_until(
            lambda: procs.log_of(proc).count("desired_twist infeasible (residual") >= i,
            WAIT,
            f"absurd request {i} handled",
        )
    settled_on(sp, helical_arm.solve_pressures(last, limits=(p_min, p_max)).pressures)
    wait_solver(diags, WARN, "infeasible")
    wait_until(lambda: check_limits(sp, p_min, p_max) > 100, WAIT, "100 setpoints, all inside the limits")
    assert "infeasible (residual" in procs.log_of(proc)

    # NaN: refused, nothing new published; the previous target stays held.
    held = sp.latest()
    mark = sp.count()
    pub.publish(desired([0.4, math.nan, 0, 0, 0, 0]))
    wait_solver(diags, ERROR, "refused request")
    wait_sent_after(sp, time.time_ns(), "the refusal")  # its ERROR status came after the node handled it
    g = sp.gauge(mark)  # one count: setpoints keep arriving meanwhile
    np.testing.assert_allclose(g, np.broadcast_to(held, g.shape), rtol=0, atol=1e-6)
    assert "desired_twist refused" in procs.log_of(proc)
    assert_clean_stop(procs, proc)


def test_slew_rate_limits_every_setpoint_step(ros, helical_arm, names):
    lo, hi = helical_arm.pressure_limits
    procs, probe = ros
    slew, rate = 400e3, 40.0  # at most 10 kPa per message
    proc = start_inverse(procs, {"max_slew_rate": slew, "setpoint_rate": rate})
    sp = Setpoints(probe, names)
    pub = probe.publisher(TwistStamped, "desired_twist")
    sp.wait_connected()
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "inverse_node desired_twist subscription")
    # Both directions connected before the ramps: a first target at the lowest pressure,
    # where the ramp starts (that it does is SetpointRamp's, tests/test_setpoint_ramp.py).
    command_first(helical_arm, sp, pub, np.full(3, lo))

    first = np.array([350e3, 0.0, 200e3])
    second = np.array([0.0, 380e3, 20e3])
    pub.publish(desired(helical_arm.equilibrium_twist(first)))
    settled_on(sp, first)
    pub.publish(desired(helical_arm.equilibrium_twist(second)))
    settled_on(sp, second)
    g = sp.gauge()
    assert len(g) > 2 * 35  # ramps of 350 and 380 kPa at 10 kPa per step
    steps = np.abs(np.diff(g, axis=0))
    assert steps.max() <= slew / rate + 1e-6, (
        steps.max()
    )  # from the lowest pressure on: no jump to the first target
    assert np.all((g >= lo) & (g <= hi))
    assert_clean_stop(procs, proc)


def test_setpoint_rate_and_slew_changes_at_runtime_reach_the_ramp(ros, helical_arm, names):
    """A new setpoint_rate runs at once (a slow old rate does not hold the new timer back);
    a new max_slew_rate bounds the steps by slew / rate from the next target on."""
    procs, probe = ros
    proc = start_inverse(procs, {"setpoint_rate": 0.2})  # the held target once every 5 s
    sp = Setpoints(probe, names)
    pub = probe.publisher(TwistStamped, "desired_twist")
    sp.wait_connected()
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "inverse_node desired_twist subscription")

    first = np.array([300e3, 100e3, 200e3])
    # slew 0: each request sent at once, without waiting for a tick
    command_first(helical_arm, sp, pub, first)
    (res,) = probe.set_parameters("inverse_node", {"setpoint_rate": 50.0}, timeout=WAIT)
    assert res.successful, res.reason
    mark = sp.count()
    # At the old rate, 20 more setpoints would take 100 s.
    wait_until(lambda: sp.count() >= mark + 20, WAIT, "setpoints at the new rate")

    # The new rate and slew reach the ramp: it steps slew / rate per message (the nominal
    # period), so each message of the ramp moves the farthest actuator by exactly 8 kPa; the
    # old rate (0.2 Hz) or the old slew (0, a jump) would move it 280 kPa in one.
    slew, rate = 400e3, 50.0
    (res,) = probe.set_parameters("inverse_node", {"max_slew_rate": slew}, timeout=WAIT)
    assert res.successful, res.reason
    mark = sp.count()
    second = np.array([20e3, 350e3, 200e3])
    pub.publish(desired(helical_arm.equilibrium_twist(second)))
    settled_on(sp, second)
    g = sp.gauge(mark - 1)  # from a setpoint received before the second target was sent: still at the first
    np.testing.assert_allclose(g[0], first, rtol=0, atol=1.0)
    steps = np.abs(np.diff(g, axis=0))
    assert steps.max() <= slew / rate + 1e-6, steps.max()
    moving = steps[:, 0][
        steps[:, 0] > 1.0
    ]  # actuator 0: 300 -> 20 kPa, the farthest (sub-Pa: the solver's last digits)
    assert len(moving) == 35, moving  # 280 kPa down at 8 kPa per message
    np.testing.assert_allclose(moving, slew / rate, rtol=0, atol=1.0)
    assert_clean_stop(procs, proc)


def test_lowering_pressure_max_at_runtime_clamps_setpoints(ros, helical_arm, names):
    lo, hi = helical_arm.pressure_limits
    procs, probe = ros
    proc = start_inverse(procs, {"setpoint_rate": 50.0})
    sp = Setpoints(probe, names)
    pub = probe.publisher(TwistStamped, "desired_twist")
    sp.wait_connected()
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "inverse_node desired_twist subscription")

    high = np.array([370e3, 300e3, 360e3])
    command_first(helical_arm, sp, pub, high)

    (res,) = probe.set_parameters("inverse_node", {"pressure_max": 200e3}, timeout=WAIT)
    assert res.successful, res.reason
    t_set = time.time_ns()
    settled_on(sp, np.minimum(high, 200e3))
    wait_until(
        lambda: check_limits(sp, lo, 200e3, since_ns=t_set) > 10, WAIT, "10 setpoints inside the new limits"
    )
    # New requests are solved inside the new limits, by the service too.
    res = probe.call(SolvePressures, "solve_pressures", request(helical_arm.equilibrium_twist(high)))
    assert not res.feasible and max(res.pressures) <= 200e3 + 1e-6

    refused = [
        ({"pressure_max": 400e3}, "pressure_max"),  # above the muscle's range (rclpy's range check)
        (
            {"pressure_max": hi * (1 + 1e-7)},
            "outside the muscle's pressure range",
        ),  # inside rclpy's 1e-6 edge tolerance
        ({"pressure_min": -1.0}, "pressure_min"),
        ({"pressure_min": 250e3}, "must be below pressure_max"),
        ({"pressure_max": math.nan}, "pressure_max"),
        ({"default_weights": [1.0, 1.0]}, "6 entries"),
        ({"default_weights": [0.0] * 6}, "at least one weight"),
        ({"setpoint_rate": 0.0}, "setpoint_rate"),
        ({"max_slew_rate": -1.0}, "max_slew_rate"),
    ]
    for change, words in refused:
        (res,) = probe.set_parameters("inverse_node", change)
        assert not res.successful, change
        assert words in res.reason, (change, res.reason)

    (res,) = probe.set_parameters("inverse_node", {"pressure_min": 100e3})
    assert res.successful, res.reason
    (res,) = probe.set_parameters("inverse_node", {"pressure_max": 50e3})  # below pressure_min now
    assert not res.successful and "must be below" in res.reason
    t_set = time.time_ns()
    settled_on(sp, np.clip(high, 100e3, 200e3))
    wait_until(
        lambda: check_limits(sp, 100e3, 200e3, since_ns=t_set) > 5, WAIT, "5 setpoints inside [100, 200] kPa"
    )
    assert_clean_stop(procs, proc)


def test_weights_tolerance_and_atmosphere_reach_the_solver(ros, helical_arm, names):
    """What a request or a parameter says changes the answer: request weights and
    default_weights on a twist that is NOT reachable (for a reachable one any weights give
    the same pressures), feasibility_tolerance on the verdict, atmospheric_pressure on the
    absolute setpoints."""
    atm = 95_000.0
    default = [1.0, 1.0, 1.0, 5.0, 0.2, 0.2]
    procs, probe = ros
    proc = start_inverse(procs, {"atmospheric_pressure": atm, "default_weights": default})
    sp = Setpoints(probe, names)
    xi = helical_arm.equilibrium_twist(np.array([120e3, 200e3, 60e3])) + np.array(
        [0.02, 0.0, 0.0, 0.3, 0.0, 0.0]
    )  # off the reachable set
    answers = {}
    for name, weights in [
        ("stretch", [10.0, 1, 1, 0.1, 1, 1]),
        ("torsion", [0.1, 1, 1, 10.0, 1, 1]),
        ("default", []),
    ]:
        res = probe.call(SolvePressures, "solve_pressures", request(xi, weights), timeout=STARTUP)
        want = helical_arm.solve_pressures(xi, weights=weights or default)
        assert not res.feasible and not want.feasible
        np.testing.assert_allclose(res.pressures, want.pressures, rtol=0, atol=1.0)
        assert res.residual == pytest.approx(want.residual, rel=1e-9)
        answers[name] = np.array(res.pressures)
    unit = helical_arm.solve_pressures(xi).pressures
    assert np.abs(answers["stretch"] - answers["torsion"]).max() > 1e3  # [Pa]: the weights matter here
    assert np.abs(answers["default"] - unit).max() > 1e3  # default_weights, not ones, for an empty request

    # feasibility_tolerance decides the verdict on the same residual.
    (r,) = probe.set_parameters(
        "inverse_node",
        {"feasibility_tolerance": 2.0 * helical_arm.solve_pressures(xi, weights=default).residual},
    )
    assert r.successful, r.reason
    res = probe.call(SolvePressures, "solve_pressures", request(xi))
    assert res.feasible, res.message

    # Setpoints are absolute with the node's atmosphere, not the standard one.
    sp.wait_connected()
    pub = probe.publisher(TwistStamped, "desired_twist")
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "inverse_node desired_twist subscription")
    p_true = np.array([250e3, 60e3, 180e3])
    send_until(
        pub,
        desired(helical_arm.equilibrium_twist(p_true)),
        lambda: (
            sp.count() > 0
            and np.allclose([sp.msgs[a][-1].fluid_pressure for a in names], p_true + atm, atol=1.0)
        ),
        "setpoints at p_true + 95 kPa",
    )
    assert_clean_stop(procs, proc)


def test_use_loaded_model_solves_for_the_loaded_tip(ros, helical_arm):
    """With use_loaded_model and gravity the service answers pressures whose LOADED tip is
    the target (checked by the core's forward loaded solve); switched off at runtime, the
    unloaded answer comes back; bad gravity values are refused."""
    from cctm_model.lie.se3 import se3_log_near

    gravity = [-9.81, 0.0, 0.0]  # the rig hangs down its base x axis
    procs, probe = ros
    proc = start_inverse(procs, {"use_loaded_model": True, "gravity": gravity})
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    p_true = np.array([80e3, 150e3, 220e3])
    sol = helical_arm.solve_loaded(p_true, gravity=gravity)
    xi = se3_log_near(sol.tip_pose, helical_arm.equilibrium_twist(p_true))
    res = probe.call(SolvePressures, "solve_pressures", request(xi), timeout=STARTUP)
    assert res.feasible and "loaded model" in res.message, res.message
    np.testing.assert_allclose(res.pressures, p_true, rtol=0, atol=5.0)
    np.testing.assert_allclose(twist_from_msg(res.achieved_twist), xi, atol=1e-7)
    st = wait_solver(diags, OK, "feasible", "loaded model")
    assert any(kv.key == "model" and kv.value.startswith("loaded") for kv in st.values)

    (r,) = probe.set_parameters("inverse_node", {"use_loaded_model": False})
    assert r.successful, r.reason
    res = probe.call(SolvePressures, "solve_pressures", request(xi))
    unloaded = helical_arm.solve_pressures(xi)
    np.testing.assert_allclose(res.pressures, unloaded.pressures, atol=1.0)
    assert np.abs(unloaded.pressures - p_true).max() > 100.0  # the sag matters: the answers differ

    for change, words in [
        ({"gravity": [0.0, -9.81]}, "3 finite values"),
        ({"gravity": [math.nan, 0.0, 0.0]}, "3 finite values"),
        ({"tip_mass": -1.0}, "tip_mass"),
    ]:
        (r,) = probe.set_parameters("inverse_node", change)
        assert not r.successful and words in r.reason, (change, r.reason)
    assert_clean_stop(procs, proc)


def test_bad_start_up_parameters_exit_with_code_2(ros, tmp_path):
    procs, _ = ros
    cases = [
        ({"arm_config": str(tmp_path / "missing.yaml")}, str(tmp_path / "missing.yaml")),
        ({"pressure_min": 300e3, "pressure_max": 200e3}, "must be below pressure_max"),
        ({"pressure_max": 500e3}, "pressure_max"),
        ({"default_weights": [1.0, -1.0, 1.0, 1.0, 1.0, 1.0]}, "default_weights"),
        ({"setpoint_topics": ["a", "b"]}, "setpoint_topics"),
        ({"gravity": [0.0, 9.81]}, "gravity"),
    ]
    for params, words in cases:
        proc = start_inverse(procs, params)
        assert proc.wait(STARTUP) == 2, params
        log = procs.log_of(proc)
        assert words in log and "Traceback" not in log, log


# ------------------------------------------------------------------ tip targets (issue 11)


def pose_request(T, position_only=False, weights=(), frame="arm_base"):
    from geometry_msgs.msg import PoseStamped

    from cctm_model.ros.convert import pose_from_matrix
    from cctm_msgs.srv import SolvePose

    req = SolvePose.Request()
    req.target = PoseStamped(pose=pose_from_matrix(np.asarray(T, dtype=float)))
    req.target.header.frame_id = frame
    req.position_only = position_only
    req.weights = [float(w) for w in weights]
    return req


def test_solve_pose_service_answers_without_moving_the_arm(ros, helical_arm, names):
    from cctm_model.ros.convert import matrix_from_pose
    from cctm_msgs.srv import SolvePose

    procs, probe = ros
    lo, hi = helical_arm.pressure_limits
    proc = start_inverse(procs)
    sp = Setpoints(probe, names)
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    rng = np.random.default_rng(11)
    for p_true in rng.uniform(lo, hi, size=(3, 3)):
        T = helical_arm.tip_pose_for_pressures(p_true)
        res = probe.call(SolvePose, "solve_pose", pose_request(T), timeout=STARTUP)
        assert res.feasible, res.message
        assert list(res.actuator_names) == names
        assert res.position_error <= 1e-6 and res.orientation_error <= 1e-6
        # the reached pose is the tip of the answered pressures (a float32-free round trip)
        np.testing.assert_allclose(
            matrix_from_pose(res.reached_pose),
            helical_arm.tip_pose_for_pressures(np.array(res.pressures)),
            atol=1e-9,
        )
        np.testing.assert_allclose(matrix_from_pose(res.reached_pose)[:3, 3], T[:3, 3], atol=1e-6)
        res = probe.call(SolvePose, "solve_pose", pose_request(T, position_only=True, weights=[1, 1, 1]))
        assert res.feasible and res.position_error <= 1e-6 and math.isnan(res.orientation_error), res.message
    wait_solver(diags, OK, "feasible")
    # out of reach: the closest tip, feasible false, pressures inside the limits
    far = T.copy()
    far[:3, 3] += [0.0, 0.3, 0.3]
    res = probe.call(SolvePose, "solve_pose", pose_request(far, position_only=True))
    assert not res.feasible and "not reachable" in res.message and res.position_error > 0.05
    assert all(lo <= p <= hi for p in res.pressures)
    # another frame, NaN, a zero quaternion: refused with a reason, no pressures
    for req, words in (
        (pose_request(T, frame="camera"), "frame_id"),
        (pose_request(T, frame=""), "frame_id"),
    ):
        res = probe.call(SolvePose, "solve_pose", req)
        assert (
            not res.feasible
            and res.message.startswith("refused")
            and words in res.message
            and len(res.pressures) == 0
        )
    nan = pose_request(T)
    nan.target.pose.position.y = math.nan
    zero = pose_request(T)
    zero.target.pose.orientation.w = zero.target.pose.orientation.x = 0.0
    zero.target.pose.orientation.y = zero.target.pose.orientation.z = 0.0
    for req in (nan, zero):
        res = probe.call(SolvePose, "solve_pose", req)
        assert not res.feasible and res.message.startswith("refused") and len(res.pressures) == 0
        assert math.isnan(res.position_error)
    wait_solver(diags, ERROR, "refused request")
    # Queries command nothing: the first setpoints are those of a command sent afterwards.
    sp.wait_connected()
    command_first(helical_arm, sp, probe.publisher(TwistStamped, "desired_twist"), [100e3, 320e3, 30e3])
    assert_clean_stop(procs, proc)


def test_desired_pose_and_position_drive_setpoints_inside_the_limits_with_the_slew(ros, helical_arm, names):
    from geometry_msgs.msg import Point, PointStamped, PoseStamped

    from cctm_model.ros.convert import pose_from_matrix

    procs, probe = ros
    p_min, p_max = 40e3, 300e3
    slew, rate = 2e6, 50.0  # at most 40 kPa per message
    proc = start_inverse(
        procs,
        {
            "pressure_min": p_min,
            "pressure_max": p_max,
            "max_slew_rate": slew,
            "setpoint_rate": rate,
            "frame_id": "arm1/arm_base",
        },
    )
    sp = Setpoints(probe, names)
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    pose_pub = probe.publisher(PoseStamped, "desired_pose")
    point_pub = probe.publisher(PointStamped, "desired_position")
    sp.wait_connected()
    twist_pub = probe.publisher(TwistStamped, "desired_twist")
    wait_until(
        lambda: (
            pose_pub.get_subscription_count() > 0
            and point_pub.get_subscription_count() > 0
            and twist_pub.get_subscription_count() > 0
        ),
        STARTUP,
        "inverse_node desired_* subscriptions",
    )
    # The setpoints connected before the ramps: a first target at pressure_min, where the ramp
    # starts (that it does is SetpointRamp's, tests/test_setpoint_ramp.py).
    command_first(helical_arm, sp, twist_pub, np.full(3, p_min))

    def pose_msg(T, frame="arm1/arm_base"):
        msg = PoseStamped(pose=pose_from_matrix(T))
        msg.header.frame_id = frame
        return msg

    def point_msg(x, frame="arm1/arm_base"):
        msg = PointStamped(point=Point(x=float(x[0]), y=float(x[1]), z=float(x[2])))
        msg.header.frame_id = frame
        return msg

    # Each first message on a topic is sent until its setpoints arrive (the same target again).
    first = np.array([250e3, 60e3, 180e3])
    send_until(
        pose_pub,
        pose_msg(helical_arm.tip_pose_for_pressures(first)),
        at(sp, first),
        "the desired_pose setpoints",
    )
    wait_solver(diags, OK, "feasible")
    second = np.array([50e3, 290e3, 100e3])
    send_until(
        point_pub,
        point_msg(helical_arm.tip_pose_for_pressures(second)[:3, 3]),
        at(sp, second),
        "the desired_position setpoints",
    )
    g = sp.gauge()
    assert np.abs(np.diff(g, axis=0)).max() <= slew / rate + 1e-6  # from pressure_min on: ramped, no jump

    # a target outside the limits: the closest reachable inside them, a WARN
    outside = np.array([380e3, 0.0, 0.0])
    point_pub.publish(point_msg(helical_arm.tip_pose_for_pressures(outside)[:3, 3]))
    st = wait_solver(diags, WARN, "infeasible")
    target = [float(x) for x in next(kv.value for kv in st.values if kv.key == "pressures [Pa]").split(",")]
    settled_on(sp, target, atol=1.0)  # the ramp has reached it (the status gives it to 1 Pa)
    # wrong frame, NaN: refused, the previous target stays held
    held, mark = sp.latest(), sp.count()
    point_pub.publish(point_msg([0.3, 0.0, 0.0], frame="arm_base"))
    wait_solver(diags, ERROR, "refused request", "frame_id")
    pose_pub.publish(pose_msg(np.full((4, 4), math.nan)))
    point_pub.publish(point_msg([math.nan, 0.0, 0.0]))
    wait_until(
        lambda: (
            procs.log_of(proc).count("desired_position refused") >= 2
            and "desired_pose refused" in procs.log_of(proc)
        ),
        WAIT,
        "the three refusals handled",
    )
    wait_sent_after(sp, time.time_ns(), "the refusals")
    g = sp.gauge(mark)  # one count: setpoints keep arriving meanwhile
    np.testing.assert_allclose(g, np.broadcast_to(held, g.shape), rtol=0, atol=1e-6)
    assert check_limits(sp, p_min, p_max) > 20
    log = procs.log_of(proc)
    assert "desired_position refused" in log and "desired_pose refused" in log
    assert_clean_stop(procs, proc)
