"""regulator_sim: the node against its topic/parameter contract (setpoint step response, fault
injection, refusals, diagnostics, clean exit). The regulator's dynamics (regulator.py) are
tested in test_regulator.py."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from helpers import ARMS
from ros_harness import wait_until

from cctm_model.topics import stamp_to_ns

HELICAL = ARMS / "helical_50mm.yaml"
ATM = 101325.0
WAIT = 60.0  # [s] generous: these bound waiting on a loaded machine, they measure nothing

# ------------------------------------------------------------------------ integration tests


@pytest.fixture
def p_max(helical_arm):
    """The helical arm's upper pressure limit [Pa gauge], what the regulators are made with."""
    return helical_arm.pressure_limits[1]


def start_regulators(procs, **params):
    return procs.start("cctm_sim_driver", "regulator_sim", {"arm_config": str(HELICAL), **params})


def fluid(pressure: float):
    from sensor_msgs.msg import FluidPressure

    return FluidPressure(fluid_pressure=float(pressure))


def statuses(diags: list, name: str) -> list:
    return [s for msg in list(diags) for s in msg.status if s.name == name]


def latest_status(diags: list, name: str):
    found = statuses(diags, name)
    return found[-1] if found else None


def wait_status(diags, name, level: bytes, contains: str = "", timeout: float = 10.0):
    def ok():
        s = latest_status(diags, name)
        return s is not None and s.level == level and contains in s.message and s

    return wait_until(ok, timeout, f"{name} diagnostics level {level!r} with {contains!r}")


def stop_cleanly(procs, proc):
    assert procs.stop(proc) == 0, procs.log_of(proc)
    assert "Traceback" not in procs.log_of(proc)


def wait_service(probe, name: str, timeout: float = 20.0):
    from rcl_interfaces.srv import SetParameters

    client = probe.client(SetParameters, name)
    assert client.wait_for_service(timeout_sec=timeout), f"service {name} not available"


def wait_subscribed(pub, timeout=15.0):
    wait_until(lambda: pub.get_subscription_count() > 0, timeout, f"a subscriber on {pub.topic_name}")


def stamped_after(msgs: list, since_ns: int) -> list:
    """The readings stamped after ``since_ns``. regulator_sim stamps all regulators of one
    tick alike and runs its parameter callbacks between ticks, so a tick stamped after a
    parameter change was answered (the probe's clock is the node's) ran with it."""
    return [m for m in list(msgs) if stamp_to_ns(m.header.stamp) > since_ns]


def wait_readings(topics: dict, since_ns: int, n: int, names, what: str) -> None:
    wait_until(lambda: all(len(stamped_after(topics[a], since_ns)) >= n for a in names), WAIT, what)


def test_step_response_node(ros):
    from sensor_msgs.msg import FluidPressure

    procs, probe = ros
    tau, sigma, atm, target = 0.2, 300.0, 95000.0, 200e3
    proc = start_regulators(
        procs,
        time_constant=tau,
        max_slew_rate=0.0,
        noise_stddev=sigma,
        atmospheric_pressure=atm,
        rate=100.0,
        seed=5,
    )
    m1 = probe.collect(FluidPressure, "regulators/m1/pressure", qos=200)
    m2 = probe.collect(FluidPressure, "regulators/m2/pressure", qos=200)
    setpoint = probe.publisher(FluidPressure, "regulators/m1/setpoint")
    wait_until(lambda: len(m1) >= 30 and len(m2) >= 30, 20, "pressure readings before the step")
    wait_subscribed(setpoint)
    before = list(m1)
    for msg in before:
        assert msg.header.frame_id == "m1" and msg.variance == sigma**2
        assert abs(msg.fluid_pressure - atm) < 5 * sigma  # at rest: atmospheric, absolute
    setpoint.publish(fluid(atm + target))

    def t(msg):
        return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec

    def risen():
        """Risen, and 100 readings past 8 tau after the step (enough for the noise level to
        show), however long a loaded machine takes to send them."""
        msgs = list(m1)
        rise = next((i for i, m in enumerate(msgs) if m.fluid_pressure - atm > 10 * sigma), None)
        return (
            rise is not None
            and rise > 0
            and sum(t(m) > t(msgs[rise - 1]) + 8 * tau for m in msgs) >= 100
            and (msgs, rise)
        )

    msgs, rise = wait_until(risen, WAIT, "m1 to rise and settle")
    assert rise > 0
    # The step happened between the last reading at rest and the first risen one; the
    # trajectory afterwards must lie between the two first-order responses from those times.
    # The envelope is as narrow as the gap between those two readings (one 10-ms tick
    # normally; wider only if the machine stalled across the step, which loosens the check
    # but cannot fail it): no bound on the gap, that would be a latency.
    t_prev, t_rise = t(msgs[rise - 1]), t(msgs[rise])
    assert t_rise > t_prev
    slack = 5 * sigma
    for m in msgs[rise:]:
        x = m.fluid_pressure - atm
        lo = target * (1 - math.exp(-(t(m) - t_rise) / tau))
        hi = target * (1 - math.exp(-(t(m) - t_prev) / tau))
        assert lo - slack <= x <= hi + slack, (
            f"{x:.0f} Pa at {t(m) - t_prev:.3f} s outside [{lo:.0f}, {hi:.0f}]"
        )
    settled = np.array([m.fluid_pressure - atm for m in msgs if t(m) > t_prev + 8 * tau])
    assert settled.size >= 100
    assert abs(settled.mean() - target) < 100 + 5 * sigma / math.sqrt(settled.size)
    assert settled.std() == pytest.approx(sigma, rel=0.3)
    # The other regulators got no setpoint: still at atmospheric.
    rest = np.array([m.fluid_pressure - atm for m in list(m2)])
    assert abs(rest.mean()) < 5 * sigma / math.sqrt(rest.size) + 1.0 and rest.std() == pytest.approx(
        sigma, rel=0.3
    )
    assert all(m.header.frame_id == "m2" and m.variance == sigma**2 for m in list(m2))
    stop_cleanly(procs, proc)


def test_each_tick_sends_every_regulator_its_own_reading_and_follows_parameter_changes(ros):
    """regulator_sim fills one message per regulator again each tick (none is built per
    tick): each keeps its own frame, every reading of one tick has the tick's stamp, and a
    change of noise_stddev or atmospheric_pressure shows in the next ticks' variance and
    absolute pressure."""
    from sensor_msgs.msg import FluidPressure

    procs, probe = ros
    names = ("m1", "m2", "m3")
    proc = start_regulators(procs, rate=100.0, noise_stddev=300.0, seed=3)
    topics = {a: probe.collect(FluidPressure, f"regulators/{a}/pressure", qos=200) for a in names}
    wait_until(lambda: all(len(v) >= 20 for v in topics.values()), WAIT, "readings of every regulator")
    for a in names:
        assert all(m.header.frame_id == a and m.variance == 300.0**2 for m in list(topics[a]))
    result = probe.set_parameters("regulator_sim", {"noise_stddev": 50.0, "atmospheric_pressure": 90000.0})[0]
    assert result.successful, result.reason
    since = time.time_ns()
    wait_readings(topics, since, 30, names, "30 readings of every regulator after the change")
    after = {a: stamped_after(topics[a], since) for a in names}
    for a in names:
        assert all(m.header.frame_id == a and m.variance == 50.0**2 for m in after[a]), a
        assert all(abs(m.fluid_pressure - 90000.0) < 5 * 50.0 for m in after[a]), a
        assert len({m.fluid_pressure for m in after[a]}) > 1, f"{a}: the same reading again"
    # One stamp per tick for all regulators: the ticks heard by all three agree.
    stamps = [{stamp_to_ns(m.header.stamp) for m in after[a]} for a in names]
    common = stamps[0] & stamps[1] & stamps[2]
    assert len(common) >= 20, f"only {len(common)} ticks stamped alike"
    stop_cleanly(procs, proc)


def test_a_rate_change_reaches_the_tick_timer(ros):
    """rate set at runtime retimes the tick (regulator_sim runs on the events executor, whose
    timers must see the new period): the median spacing of the stamps, which late ticks on a
    loaded machine move little, is within a factor 2 of 1 / rate before and after."""
    from sensor_msgs.msg import FluidPressure

    procs, probe = ros
    proc = start_regulators(procs, rate=20.0)
    m1 = probe.collect(FluidPressure, "regulators/m1/pressure", qos=500)

    def spacing(msgs) -> float:
        return float(np.median(np.diff([stamp_to_ns(m.header.stamp) * 1e-9 for m in msgs])))

    wait_until(lambda: len(m1) >= 20, WAIT, "20 readings at 20 Hz")
    assert 0.5 / 20 < spacing(list(m1)) < 2.0 / 20
    result = probe.set_parameters("regulator_sim", {"rate": 200.0})[0]
    assert result.successful, result.reason
    since = time.time_ns()
    wait_until(lambda: len(stamped_after(m1, since)) >= 100, WAIT, "100 readings at 200 Hz")
    assert 0.5 / 200 < spacing(stamped_after(m1, since)) < 2.0 / 200
    stop_cleanly(procs, proc)


def test_fault_drop_stops_one_regulator_and_clearing_resumes(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import FluidPressure

    procs, probe = ros
    proc = start_regulators(procs, rate=50.0)
    topics = {
        a: probe.collect(FluidPressure, f"regulators/{a}/pressure", qos=200) for a in ("m1", "m2", "m3")
    }
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    wait_until(lambda: all(len(v) >= 10 for v in topics.values()), 20, "readings of every regulator")
    wait_status(diags, "regulator_sim: m2", DiagnosticStatus.OK)

    result = probe.set_parameters("regulator_sim", {"fault_drop": ["m2"]})[0]
    assert result.successful, result.reason
    since = time.time_ns()  # every tick stamped after this drops m2
    # 20 ticks of m1 and m3: m2's readings of those ticks would have come with them.
    wait_readings(topics, since, 20, ("m1", "m3"), "20 readings of m1 and m3 after the drop")
    assert stamped_after(topics["m2"], since) == [], "m2 still publishing although dropped"
    s = wait_status(diags, "regulator_sim: m2", DiagnosticStatus.WARN, "fault_drop")
    assert latest_status(diags, "regulator_sim: m1").level == DiagnosticStatus.OK
    assert s.hardware_id == "helical_50mm"  # the arm: every node's statuses about it share one id
    assert {kv.key: kv.value for kv in s.values}["actuator"] == "m2"

    result = probe.set_parameters("regulator_sim", {"fault_drop": []}, types={"fault_drop": "STRING_ARRAY"})[
        0
    ]
    assert result.successful, result.reason
    n = len(topics["m2"])
    wait_until(lambda: len(topics["m2"]) >= n + 20, 10, "m2 to publish again")
    wait_status(diags, "regulator_sim: m2", DiagnosticStatus.OK)
    stop_cleanly(procs, proc)


def test_fault_freeze_holds_and_fault_bias_shifts(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import FluidPressure

    procs, probe = ros
    sigma = 300.0
    proc = start_regulators(procs, rate=50.0, time_constant=0.05, noise_stddev=sigma)
    topics = {
        a: probe.collect(FluidPressure, f"regulators/{a}/pressure", qos=200) for a in ("m1", "m2", "m3")
    }
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    sp1 = probe.publisher(FluidPressure, "regulators/m1/setpoint")
    wait_until(lambda: all(len(v) >= 5 for v in topics.values()), 20, "readings of every regulator")
    wait_subscribed(sp1)
    sp1.publish(fluid(ATM + 100e3))
    wait_until(lambda: topics["m1"] and topics["m1"][-1].fluid_pressure > ATM + 98e3, WAIT, "m1 at 100 kPa")

    assert probe.set_parameters("regulator_sim", {"fault_freeze": ["m1"]})[0].successful
    assert probe.set_parameters("regulator_sim", {"fault_bias": [0.0, 5000.0, 0.0]})[0].successful
    since = time.time_ns()  # every tick stamped after this has m1 frozen and m2 biased
    sp1.publish(fluid(ATM + 20e3))  # the state moves, the frozen reading must not

    # The node's own diagnostics show m1's state at 20 kPa: the setpoint got there.
    def state_moved():
        st = latest_status(diags, "regulator_sim: m1")
        return st is not None and float({kv.key: kv.value for kv in st.values}["pressure_pa"]) < ATM + 25e3

    wait_until(state_moved, WAIT, "m1's state at 20 kPa (its diagnostics)")
    moved = time.time_ns()
    wait_readings(
        topics, moved, 20, ("m1", "m2", "m3"), "20 readings of every regulator with m1's state moved"
    )
    frozen = [m.fluid_pressure for m in stamped_after(topics["m1"], since)]
    assert len(set(frozen)) == 1, "frozen reading changed"
    assert frozen[0] > ATM + 95e3
    biased = np.array([m.fluid_pressure - ATM for m in stamped_after(topics["m2"], since)])
    plain = np.array([m.fluid_pressure - ATM for m in stamped_after(topics["m3"], since)])
    assert abs(biased.mean() - 5000.0) < 6 * sigma / math.sqrt(biased.size) + 1.0
    assert abs(plain.mean()) < 6 * sigma / math.sqrt(plain.size) + 1.0
    assert biased.std() > 0.5 * sigma  # bias only shifts; the noise is still there
    wait_status(diags, "regulator_sim: m1", DiagnosticStatus.WARN, "fault_freeze")
    wait_status(diags, "regulator_sim: m2", DiagnosticStatus.WARN, "fault_bias")
    assert latest_status(diags, "regulator_sim: m3").level == DiagnosticStatus.OK

    assert probe.set_parameters(
        "regulator_sim", {"fault_freeze": []}, types={"fault_freeze": "STRING_ARRAY"}
    )[0].successful
    n = len(topics["m1"])
    wait_until(
        lambda: len(topics["m1"]) > n + 5 and abs(topics["m1"][-1].fluid_pressure - ATM - 20e3) < 5 * sigma,
        10,
        "m1 live again at 20 kPa",
    )
    wait_status(diags, "regulator_sim: m1", DiagnosticStatus.OK)
    stop_cleanly(procs, proc)


def test_invalid_parameters_are_refused_with_a_reason(ros):
    from rcl_interfaces.srv import GetParameters

    procs, probe = ros
    proc = start_regulators(procs)
    wait_service(probe, "regulator_sim/set_parameters")
    cases = [
        ({"fault_drop": ["m1", "m9"]}, "m9"),
        ({"fault_freeze": ["muscle_x"]}, "muscle_x"),
        ({"fault_bias": [100.0, 200.0]}, "3"),
        ({"fault_bias": [0.0, float("nan"), 0.0]}, "finite"),
        ({"noise_stddev": -1.0}, "noise_stddev"),
        ({"time_constant": 0.0}, "time_constant"),
        ({"rate": 5000.0}, "rate"),
        ({"fault_drop": [1.0]}, "type"),  # wrong type
    ]
    for change, word in cases:
        result = probe.set_parameters("regulator_sim", change)[0]
        assert not result.successful, f"{change} was accepted"
        assert result.reason and word in result.reason, f"{change}: reason {result.reason!r}"
    req = GetParameters.Request(
        names=["fault_drop", "fault_freeze", "fault_bias", "noise_stddev", "time_constant"]
    )
    values = probe.call(GetParameters, "regulator_sim/get_parameters", req).values
    assert [
        list(values[0].string_array_value),
        list(values[1].string_array_value),
        list(values[2].double_array_value),
    ] == [[], [], []]
    assert values[3].double_value == 300.0 and values[4].double_value == 0.15  # the defaults
    # Valid values are accepted.
    for change in (
        {"fault_bias": [1.0, -2.0, 3.0]},
        {"fault_drop": ["m3"]},
        {"noise_stddev": 0.0},
        {"time_constant": 2.0},
    ):
        result = probe.set_parameters("regulator_sim", change)[0]
        assert result.successful, f"{change}: {result.reason}"
    stop_cleanly(procs, proc)


def test_saturated_and_invalid_setpoints_warn(p_max, ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import FluidPressure

    procs, probe = ros
    sigma = 300.0
    proc = start_regulators(procs, rate=50.0, time_constant=0.05, noise_stddev=sigma)
    m1 = probe.collect(FluidPressure, "regulators/m1/pressure", qos=200)
    m2 = probe.collect(FluidPressure, "regulators/m2/pressure", qos=200)
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    sp1 = probe.publisher(FluidPressure, "regulators/m1/setpoint")
    sp2 = probe.publisher(FluidPressure, "regulators/m2/setpoint")
    wait_subscribed(sp1)
    wait_subscribed(sp2)
    sp1.publish(fluid(ATM + p_max + 150e3))
    sp2.publish(fluid(ATM + 100e3))
    wait_until(lambda: m1 and m1[-1].fluid_pressure > ATM + p_max - 5e3, 10, "m1 at its maximum")
    wait_until(lambda: m2 and abs(m2[-1].fluid_pressure - ATM - 100e3) < 5 * sigma, 10, "m2 at 100 kPa")
    wait_status(diags, "regulator_sim: m1", DiagnosticStatus.WARN, "saturated")
    wait_status(diags, "regulator_sim: m2", DiagnosticStatus.OK)
    n1 = len(m1)
    sp2.publish(fluid(float("nan")))
    wait_status(diags, "regulator_sim: m2", DiagnosticStatus.WARN, "invalid setpoint")
    since = time.time_ns()  # the NaN has been taken: readings stamped after this come after it
    wait_until(lambda: len(stamped_after(m2, since)) >= 20, WAIT, "20 readings of m2 after the NaN setpoint")
    assert all(abs(m.fluid_pressure - ATM - 100e3) < 5 * sigma for m in stamped_after(m2, since)), (
        "NaN setpoint was not ignored"
    )
    assert all(m.fluid_pressure < ATM + p_max + 5 * sigma for m in list(m1)[n1:])
    assert all(math.isfinite(m.fluid_pressure) for m in list(m2))
    sp2.publish(fluid(ATM + 50e3))  # a valid setpoint clears the warning
    wait_status(diags, "regulator_sim: m2", DiagnosticStatus.OK)
    stop_cleanly(procs, proc)


def test_bad_config_exits_2(ros):
    procs, _ = ros
    proc = procs.start("cctm_sim_driver", "regulator_sim", {"arm_config": "/nonexistent/arm.yaml"})
    assert proc.wait(20) == 2
    log = procs.log_of(proc)
    assert "/nonexistent/arm.yaml" in log and "Traceback" not in log
    proc = start_regulators(procs, fault_drop=["nope"])
    assert proc.wait(20) == 2
    assert "nope" in procs.log_of(proc) and "Traceback" not in procs.log_of(proc)
