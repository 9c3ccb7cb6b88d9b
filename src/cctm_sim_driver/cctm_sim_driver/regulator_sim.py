"""regulator_sim: every pressure regulator of an arm, simulated (dynamics in regulator.py).

Subscribes  regulators/<a>/setpoint  sensor_msgs/FluidPressure  commanded, absolute Pa
Publishes   regulators/<a>/pressure  sensor_msgs/FluidPressure  measured, absolute Pa, at `rate`
            /diagnostics             one status per regulator, "<ns>/<node>: <a>",
                                     hardware_id "<ns>/<arm>"
Fault injection for tests (settable at runtime): fault_drop, fault_freeze, fault_bias.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import FluidPressure

from cctm_model.ros import diagnostics as diag
from cctm_model.ros import params
from cctm_model.ros.runtime import run_node, set_timer_rate
from cctm_model.topics import PRESSURE, SETPOINT, absolute_from_gauge, gauge_from_absolute

from . import sim_params
from .regulator import Regulator

DIAGNOSTICS_PERIOD = 1.0  # [s]


class RegulatorSim(sim_params.ArmSimNode):
    """One node, one simulated regulator per actuator of ``arm_config`` (whatever the sections)."""

    NODE_NAME = "regulator_sim"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p_max = self.arm.actuator_pressure_limits[:, 1].tolist()
        rate, tau, slew, noise = self._declare_dynamics()
        seed = sim_params.declare_seed(self, "sensor")
        self.atmosphere = sim_params.declare_atmospheric_pressure(self, "the regulators work in gauge")
        faults = self._declare_faults()
        validators = {
            "fault_drop": self._check_names,
            "fault_freeze": self._check_names,
            "fault_bias": self._check_bias,
            "max_slew_rate": _finite,
        }
        params.check_values(self, validators)  # start-up overrides

        # Independent noise stream per regulator, reproducible for seed != 0.
        seeds = np.random.SeedSequence(seed if seed else None).spawn(len(self.names))
        self.regulators = {
            a: Regulator(
                top, time_constant=tau, max_slew_rate=slew, noise_stddev=noise, rng=np.random.default_rng(s)
            )
            for a, s, top in zip(self.names, seeds, p_max)
        }
        self.dropped: set[str] = set()
        self._apply_faults(faults)
        self._start_io(rate)
        params.install_validators(self, validators, self._on_parameters)
        self.get_logger().info(
            f"simulating {len(self.names)} regulators of arm {self.arm.name!r} ({', '.join(self.names)}): "
            f"rate {rate:g} Hz, tau {tau:g} s, slew {slew:g} Pa/s, noise {noise:g} Pa, "
            f"range [0, {max(p_max):g}] Pa gauge"
        )

    # --- start-up -------------------------------------------------------------------------

    def _declare_dynamics(self) -> tuple[float, float, float, float]:
        """-> (rate, time_constant, max_slew_rate, noise_stddev) of every regulator."""
        rate = params.declare(
            self, "rate", 100.0, "Publishing and simulation rate [Hz]", range_=(1.0, 1000.0)
        )
        tau = params.declare(
            self,
            "time_constant",
            0.15,
            "First-order lag time constant of every regulator [s]",
            range_=(0.001, 10.0),
        )
        slew = params.declare(
            self,
            "max_slew_rate",
            1.0e6,
            "Largest pressure rate of change [Pa/s]; 0 = no limit",
            range_=(0.0, 1.0e9),
        )
        noise = params.declare(
            self, "noise_stddev", 300.0, "Pressure sensor noise, 1 sigma [Pa]", range_=(0.0, 1.0e5)
        )
        return rate, tau, slew, noise

    def _declare_faults(self) -> dict:
        """The fault_* parameters; -> their start-up values by name."""
        drop = params.declare(
            self, "fault_drop", [], "Fault injection: these regulators stop publishing", array_of=str
        )
        freeze = params.declare(
            self,
            "fault_freeze",
            [],
            "Fault injection: these regulators publish their reading frozen at the moment of freezing",
            array_of=str,
        )
        bias = params.declare(
            self,
            "fault_bias",
            [],
            "Fault injection: [Pa] added to each regulator's reading; empty or one per actuator",
            array_of=float,
        )
        return {"fault_drop": drop, "fault_freeze": freeze, "fault_bias": bias}

    def _start_io(self, rate: float) -> None:
        """The pressure publishers, the setpoint subscriptions, the tick timer, the diagnostics."""
        pressure_topics = params.regulator_topics(self.arm, PRESSURE)
        setpoint_topics = params.regulator_topics(self.arm, SETPOINT)
        self.pubs = {
            a: self.create_publisher(FluidPressure, t, 10) for a, t in zip(self.names, pressure_topics)
        }
        # One reading message per regulator, its frame set once, filled and published again
        # each tick: building a FluidPressure and its Header costs ~6 us, filling one ~1 us
        # (measured on a busy machine), at 3 x 1 kHz. publish() serialises the message before
        # it returns, so the next tick's changes never reach a reading already sent.
        self._readings = []
        for a in self.names:
            msg = FluidPressure()
            msg.header.frame_id = a
            self._readings.append((a, self.regulators[a], self.pubs[a], msg))
        for a, t in zip(self.names, setpoint_topics):
            self.create_subscription(FluidPressure, t, lambda msg, a=a: self._on_setpoint(a, msg), 10)
        self._last_tick = self.get_clock().now()
        self._timer = self.create_timer(1.0 / rate, self._tick)
        self._diag = diag.DiagnosticsPublisher(self, DIAGNOSTICS_PERIOD, self._statuses, self.arm.name)

    # --- parameters -----------------------------------------------------------------------

    def _check_names(self, names) -> str | None:
        unknown = [n for n in names if n not in self.names]
        if unknown:
            return (
                f"unknown actuator(s) {', '.join(map(repr, unknown))} "
                f"(actuators of arm {self.arm.name!r}: {', '.join(self.names)})"
            )
        return None

    def _check_bias(self, bias) -> str | None:
        return params.per_actuator_problem(bias, self.names, requirement="finite [Pa]")

    def _apply_faults(self, changes: dict) -> None:
        if "fault_drop" in changes:
            self.dropped = set(changes["fault_drop"])
        if "fault_freeze" in changes:
            frozen = set(changes["fault_freeze"])
            for a, reg in self.regulators.items():
                reg.freeze(a in frozen)
        if "fault_bias" in changes:
            bias = list(changes["fault_bias"]) or [0.0] * len(self.names)
            for reg, b in zip(self.regulators.values(), bias):
                reg.bias = float(b)

    def _on_parameters(self, changes: dict) -> None:
        for reg in self.regulators.values():
            if "time_constant" in changes:
                reg.time_constant = changes["time_constant"]
            if "max_slew_rate" in changes:
                reg.max_slew_rate = changes["max_slew_rate"]
            if "noise_stddev" in changes:
                reg.noise_stddev = changes["noise_stddev"]
        if "atmospheric_pressure" in changes:
            self.atmosphere = changes["atmospheric_pressure"]
        if "rate" in changes:
            set_timer_rate(self._timer, changes["rate"])
        self._apply_faults(changes)
        if any(k.startswith("fault_") for k in changes):
            self.get_logger().warning(f"faults now: {self._fault_summary() or 'none'}")
            self._diag.publish()  # at once, not at the next period

    def _fault_summary(self) -> str:
        faults = [f"{a}: {', '.join(f)}" for a in self.names if (f := self._faults_of(a))]
        return "; ".join(faults)

    def _faults_of(self, a: str) -> list[str]:
        reg = self.regulators[a]
        faults = []
        if a in self.dropped:
            faults.append("fault_drop (not publishing)")
        if reg.frozen:
            faults.append(f"fault_freeze (reading frozen at {reg.frozen_value + self.atmosphere:.1f} Pa)")
        if reg.bias:
            faults.append(f"fault_bias ({reg.bias:+.1f} Pa)")
        return faults

    # --- data -----------------------------------------------------------------------------

    def _on_setpoint(self, a: str, msg: FluidPressure) -> None:
        reg = self.regulators[a]
        result = reg.set_setpoint(gauge_from_absolute(msg.fluid_pressure, self.atmosphere))
        if not result.accepted:
            self.get_logger().warning(
                f"{a}: ignored setpoint {msg.fluid_pressure!r} Pa (not finite); "
                f"keeping {result.target + self.atmosphere:.1f} Pa",
                throttle_duration_sec=2.0,
            )
        elif result.saturated:
            self.get_logger().warning(
                f"{a}: setpoint {msg.fluid_pressure:.1f} Pa saturated to "
                f"{result.target + self.atmosphere:.1f} Pa (range [0, {reg.p_max:g}] Pa gauge)",
                throttle_duration_sec=2.0,
            )

    def _tick(self) -> None:
        """Advance every regulator to now and publish its reading (absolute Pa, the variance
        of its noise), all stamped alike. The 1 kHz path: no message is built per tick."""
        now = self.get_clock().now()
        dt = (now - self._last_tick).nanoseconds * 1e-9
        self._last_tick = now
        stamp = now.to_msg()
        atmosphere, dropped = self.atmosphere, self.dropped
        for a, reg, pub, msg in self._readings:
            reg.step(dt)
            if a in dropped:
                continue
            msg.header.stamp = stamp
            msg.fluid_pressure = absolute_from_gauge(float(reg.read()), atmosphere)
            msg.variance = float(reg.noise_stddev**2)
            pub.publish(msg)

    # --- diagnostics ----------------------------------------------------------------------

    def _status(self, a: str) -> DiagnosticStatus:
        reg = self.regulators[a]
        problems = self._faults_of(a)
        if reg.saturated:
            requested, target = reg.requested + self.atmosphere, reg.target + self.atmosphere
            problems.append(f"setpoint {requested:.1f} Pa saturated to {target:.1f} Pa")
        if reg.last_invalid is not None:
            keeping = reg.target + self.atmosphere
            problems.append(f"ignored invalid setpoint {reg.last_invalid!r} (keeping {keeping:.1f} Pa)")
        level = diag.WARN if problems else diag.OK
        message = "; ".join(problems) if problems else "tracking setpoint"
        values = {
            "actuator": a,
            "setpoint_pa": f"{reg.target + self.atmosphere:.1f}",
            "pressure_pa": f"{reg.state + self.atmosphere:.1f}",
            "ignored_setpoints": reg.ignored_count,
            "dropped": str(a in self.dropped).lower(),
            "frozen": str(reg.frozen).lower(),
            "bias_pa": f"{reg.bias:.1f}",
        }
        return self._diag.status(a, level, message, values)

    def _statuses(self) -> list[DiagnosticStatus]:
        return [self._status(a) for a in self.names]


def _finite(x) -> str | None:
    return None if math.isfinite(x) else "must be finite"


def main(args=None) -> int:
    # The events executor, as model_node's: its 1 kHz timer costs far less than the
    # single-threaded executor's wait set, rebuilt in Python at every wake-up, and it keeps
    # the rate better on a busy machine. Every entity stays executor-driven.
    return run_node(RegulatorSim, args, executor_class=EventsExecutor)


if __name__ == "__main__":
    sys.exit(main())
