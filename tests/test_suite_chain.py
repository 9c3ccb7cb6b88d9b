"""The nodes chained over DDS, each in its own process: setpoints -> regulator_sim ->
model_node, and desired twist -> inverse_node -> regulator_sim -> model_node."""

import numpy as np
from helpers import ARMS
from ros_harness import wait_until
from sensor_msgs.msg import FluidPressure

from cctm_model.ros.convert import twist_from_msg, twist_to_msg
from cctm_model.topics import STANDARD_ATMOSPHERE, stamp_to_ns
from cctm_msgs.msg import EquilibriumState

ARM_FILE = ARMS / "spatial_50mm.yaml"


def start_chain(procs, *nodes, regulator_params=None):
    started = [
        procs.start(
            "cctm_sim_driver", "regulator_sim", {"arm_config": str(ARM_FILE), **(regulator_params or {})}
        )
    ]
    started.append(procs.start("cctm_model", "model_node", {"arm_config": str(ARM_FILE)}))
    for node in nodes:
        started.append(procs.start("cctm_model", node, {"arm_config": str(ARM_FILE)}))
    return started


def test_setpoints_through_regulator_sim_to_model_node(spatial_arm, ros):  # noqa: F811
    procs, probe = ros
    start_chain(procs)
    reported = {
        a: {} for a in spatial_arm.actuator_names
    }  # actuator -> {stamp: absolute Pa} as the regulators reported

    def keep(a):
        return lambda msg: reported[a].__setitem__(stamp_to_ns(msg.header.stamp), msg.fluid_pressure)

    for a in spatial_arm.actuator_names:
        probe.node.create_subscription(FluidPressure, f"regulators/{a}/pressure", keep(a), 200)
    states = probe.collect(EquilibriumState, "equilibrium/state", qos=200)
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/setpoint") for a in spatial_arm.actuator_names]
    target = np.array([250e3, 40e3, 120e3])

    def command():
        for pub, p in zip(pubs, target):
            pub.publish(FluidPressure(fluid_pressure=float(p) + STANDARD_ATMOSPHERE))
        return states and np.allclose(states[-1].pressures, target, atol=3e3)

    wait_until(command, 30, "the regulators to reach the setpoints")
    n_before = len(states)
    wait_until(lambda: len(states) > n_before + 20, 10, "more equilibrium states")
    checked = 0
    with probe.lock:
        recent = list(states[-20:])
    for st in recent:
        stamp = stamp_to_ns(st.header.stamp)
        # the pressures the model used are the regulators' reports (newest one carries the stamp)
        used = [r for r in reported.values() if stamp in r]
        assert used, "output stamp is not one of the reported stamps"
        gauge = np.array(st.pressures)
        for a, p in zip(spatial_arm.actuator_names, gauge):
            values = np.array(list(reported[a].values())) - STANDARD_ATMOSPHERE
            assert np.min(np.abs(values - p)) == 0.0, a  # bit for bit one of the reports
        np.testing.assert_allclose(
            twist_from_msg(st.twist), spatial_arm.equilibrium_twist(gauge), rtol=0, atol=1e-9
        )
        checked += 1
    assert checked == 20


def test_desired_twist_through_inverse_node_reaches_the_arm(spatial_arm, ros):  # noqa: F811
    from geometry_msgs.msg import TwistStamped

    procs, probe = ros
    start_chain(procs, "inverse_node", regulator_params={"noise_stddev": 0.0})
    setpoints = {
        a: probe.collect(FluidPressure, f"regulators/{a}/setpoint", qos=500)
        for a in spatial_arm.actuator_names
    }
    states = probe.collect(EquilibriumState, "equilibrium/state", qos=200)
    pub = probe.publisher(TwistStamped, "desired_twist")
    wanted_p = np.array([300e3, 0.0, 150e3])
    desired = spatial_arm.equilibrium_twist(wanted_p)

    def request():
        pub.publish(TwistStamped(twist=twist_to_msg(desired)))
        return states and np.allclose(states[-1].pressures, wanted_p, atol=10.0)  # regulators settled

    wait_until(request, 30, "the arm to reach the desired twist")
    np.testing.assert_allclose(twist_from_msg(states[-1].twist), desired, atol=1e-4)  # 10 Pa ~ 3e-5 rad
    # an absurd request: the regulators are commanded only inside the limits
    # (waits on the setpoints that answer them, so the check below sees them)
    absurd = np.array([5.0, -3.0, 2.0, 40.0, -80.0, 1e9])
    answer = spatial_arm.solve_pressures(absurd).pressures
    lo, hi = spatial_arm.pressure_limits
    assert np.any((answer == lo) | (answer == hi))  # the closest the arm gets is at a limit

    def absurd_answered():
        pub.publish(TwistStamped(twist=twist_to_msg(absurd)))
        return all(
            setpoints[a] and abs(setpoints[a][-1].fluid_pressure - STANDARD_ATMOSPHERE - p) < 1.0
            for a, p in zip(spatial_arm.actuator_names, answer)
        )

    wait_until(absurd_answered, 30, "inverse_node to answer the absurd request")
    for a in spatial_arm.actuator_names:
        gauge = np.array([m.fluid_pressure for m in list(setpoints[a])]) - STANDARD_ATMOSPHERE
        assert np.all(gauge >= lo) and np.all(gauge <= hi), a
    wait_until(
        lambda: states and np.allclose(states[-1].pressures, answer, atol=10.0),
        30,
        "the arm at the clamped answer",
    )
