"""model_node under the input faults of the README's "Limits and failure behaviour" table that
test_node_model does not cover: stamps out of order, duplicated sets, bursts. The probe plays
the regulators; the node runs in its own process."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from ros_harness import wait_until
from sensor_msgs.msg import FluidPressure
from test_node_model import (
    ATM,
    STARTUP,
    WAIT,
    Regulators,
    assert_clean_stop,
    by_stamp,
    stamp_of,
    start_model,
    wait_flowing,
)

from cctm_model.ros.convert import ns_to_stamp, twist_from_msg


@pytest.fixture
def names(helical_arm) -> list[str]:
    """The helical arm's actuator names, in its order (the topics' names)."""
    return helical_arm.actuator_names


def send_set(pubs, gauges, stamp_ns: int) -> None:
    """One pressure set: every actuator's gauge [Pa] (as absolute), all with one stamp."""
    for pub, g in zip(pubs, gauges):
        msg = FluidPressure(fluid_pressure=float(g + ATM), variance=0.0)
        msg.header.stamp = ns_to_stamp(stamp_ns)
        pub.publish(msg)


def test_out_of_order_and_duplicate_sets_are_taken_as_they_come(ros, helical_arm, names):
    """model_node neither reorders nor de-duplicates: each sample is its actuator's latest on
    arrival. A set sent again is published again, with the same stamp; an older set arriving
    after a newer one is published with its older stamp (the output stamp goes back)."""
    procs, probe = ros
    proc = start_model(procs)
    twists = probe.collect(TwistStamped, "equilibrium/twist")
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    wait_flowing(pubs, twists)
    a, b = np.array([100e3, 0.0, 250e3]), np.array([0.0, 300e3, 50e3])
    t_a = time.time_ns()
    t_b = t_a + 10_000_000
    order = [(a, t_a), (b, t_b), (a, t_a), (b, t_b)]  # newer, then the older again, then a duplicate
    for k, (gauges, stamp) in enumerate(order):
        before = len(twists)
        send_set(pubs, gauges, stamp)
        wait_until(
            lambda: any(stamp_of(m) == stamp for m in list(twists)[before:]), WAIT, f"the twist of set {k}"
        )
    got = [stamp_of(m) for m in list(twists) if stamp_of(m) in (t_a, t_b)]
    assert got == [t_a, t_b, t_a, t_b]
    for gauges, stamp in ((a, t_a), (b, t_b)):
        for m in [m for m in list(twists) if stamp_of(m) == stamp]:
            np.testing.assert_allclose(
                twist_from_msg(m.twist), helical_arm.equilibrium_twist(gauges), atol=1e-9
            )
    assert_clean_stop(procs, proc)


def test_a_burst_of_sets_mixes_none_and_answers_the_last(ros, helical_arm, names):
    """A burst (sets back to back, far faster than a regulator, as a backlog arrives after a
    stall): with a sync_tolerance below the sets' spacing in stamp (config/sim_realistic.yaml's
    1 ms, sets 10 ms apart), every twist published is the exact twist of one set sent, in the
    order sent, and the burst's last set is answered. Sets the node's queues (keep last 10 per
    topic) overflow on are dropped, not mixed. (With sync_tolerance 0, or not below the spacing,
    a burst does mix sets: the test then fails.)"""
    procs, probe = ros
    proc = start_model(procs, {"sync_tolerance": 0.001})
    twists = probe.collect(TwistStamped, "equilibrium/twist", qos=1000)
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure", qos=1000) for a in names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    wait_flowing(pubs, twists)
    rng = np.random.default_rng(3)
    lo, hi = helical_arm.pressure_limits
    n = 300
    sets = rng.uniform(lo, hi, size=(n, len(names)))
    t0 = time.time_ns()
    # 10 ms apart in stamp (regulator_sim's default 100 Hz): farther apart than sync_tolerance,
    # so that two sets can be told apart; sent as fast as they go
    stamps = [t0 + k * 10_000_000 for k in range(n)]
    for gauges, stamp in zip(sets, stamps):
        send_set(pubs, gauges, stamp)
    wait_until(lambda: by_stamp(twists, stamps[-1]) is not None, WAIT, "the twist of the burst's last set")
    index = {s: k for k, s in enumerate(stamps)}
    answered = [index[stamp_of(m)] for m in list(twists) if stamp_of(m) in index]
    assert answered == sorted(set(answered)), answered  # in order, once each
    assert answered[-1] == n - 1
    for m in list(twists):
        if stamp_of(m) in index:  # the exact twist of that one set, no actuator from another
            np.testing.assert_allclose(
                twist_from_msg(m.twist), helical_arm.equilibrium_twist(sets[index[stamp_of(m)]]), atol=1e-9
            )
    print(f"burst of {n} sets: {len(answered)} answered")
    assert_clean_stop(procs, proc)


def test_a_restart_mid_stream_on_either_side_resumes_by_itself(ros, helical_arm, names):
    """The regulators keep publishing while model_node is stopped and started again: the new
    node's twists come without anything done on the regulators' side. Then the regulators
    restart (their publishers gone, new ones made, as a restarted regulator process): the same
    node picks them up."""
    procs, probe = ros
    twists = probe.collect(TwistStamped, "equilibrium/twist", qos=500)
    regs = Regulators(probe, names)
    first = start_model(procs)
    regs.wait_matched()
    regs.start()
    try:
        wait_until(lambda: len(twists) >= 5, STARTUP, "twists from the first model_node")
        assert_clean_stop(procs, first)
        n = len(twists)
        second = start_model(procs)
        wait_until(lambda: len(twists) >= n + 5, STARTUP, "twists from the restarted model_node")
        np.testing.assert_allclose(
            twist_from_msg(twists[-1].twist), helical_arm.equilibrium_twist([100e3, 200e3, 50e3]), atol=1e-9
        )
    finally:
        regs.stop()
    for pub in regs.pubs.values():
        probe.node.destroy_publisher(pub)
    n = len(twists)
    regs = Regulators(probe, names, gauge=[0.0, 100e3, 300e3])  # new writers, as from a new process
    regs.wait_matched()
    regs.start()
    try:
        wait_until(
            lambda: (
                len(twists) >= n + 5
                and np.allclose(
                    twist_from_msg(twists[-1].twist),
                    helical_arm.equilibrium_twist([0.0, 100e3, 300e3]),
                    atol=1e-9,
                )
            ),
            STARTUP,
            "twists from the restarted regulators",
        )
    finally:
        regs.stop()
    assert_clean_stop(procs, second)
