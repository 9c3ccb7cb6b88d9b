"""Pressure scenarios: sequences of held gauge-pressure steps (pure Python, no rclpy).

Three forms of config/scenarios/*.yaml:

    name: sweep                # the paper's experiment: one muscle at a time, 0 -> p_max
    one_at_a_time: {steps: 5, hold: 2.0, muscles: [m1, m2]}   # muscles optional (default all)

    name: custom
    sequence:                  # gauge Pa; actuators not named stay at 0
      - {hold: 2.0, pressures: {m1: 100000.0}}
      - {hold: 2.0, pressures: {m1: 200000.0, m2: 50000.0}}

    name: reach
    targets:                   # tip positions in the arm base frame [m], driven through
      - {hold: 3.0, position: [0.40, 0.05, 0.02]}    # inverse_node's desired_position
      - {hold: 3.0, position: [0.38, -0.08, 0.10]}

A target step carries its position and the pressures the unloaded model solves for it
(``ArmModel.solve_pressures_for_pose``, position only): bringup sends the position to
inverse_node, which commands the regulators; an out-of-reach position is allowed (the arm
goes to the closest reachable tip; the label says how far that is when over 1 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from cctm_model import ArmModel, ConfigError

__all__ = ["Step", "Scenario", "load_scenario", "scenario_from_dict"]

# A target whose closest reachable tip is farther than this [m] is labelled out of reach.
_OUT_OF_REACH = 1e-3


@dataclass(frozen=True)
class Step:
    pressures: np.ndarray  # (n,) gauge [Pa], one per actuator of the arm
    hold: float  # [s]
    label: str  # e.g. "m1 228 kPa"
    target: np.ndarray | None = None  # (3,) tip position [m] in the arm base frame (targets form)


@dataclass(frozen=True)
class Scenario:
    name: str
    steps: tuple[Step, ...]

    @property
    def duration(self) -> float:
        """Total commanded time [s]."""
        return float(sum(s.hold for s in self.steps))


def _hold(value, source, field) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ConfigError(source, field, f"must be a positive number of seconds, got {value!r}")
    return float(value)


def scenario_from_dict(d, arm: ArmModel, source: str = "<dict>") -> Scenario:
    """Validate a scenario mapping against ``arm`` (actuator names, pressure limits)."""
    if not isinstance(d, dict):
        raise ConfigError(source, "scenario", "must be a mapping")
    unknown = set(d) - {"name", "description", "one_at_a_time", "sequence", "targets"}
    if unknown:
        raise ConfigError(
            source,
            sorted(unknown)[0],
            "unknown key (allowed: name, description, one_at_a_time, sequence, targets)",
        )
    if sum(k in d for k in ("one_at_a_time", "sequence", "targets")) != 1:
        raise ConfigError(source, "scenario", "give exactly one of one_at_a_time, sequence or targets")
    name = str(d.get("name", Path(source).stem))
    if "one_at_a_time" in d:
        steps = _one_at_a_time_steps(d["one_at_a_time"], arm, source)
    elif "targets" in d:
        steps = _target_steps(d["targets"], arm, source)
    else:
        steps = _sequence_steps(d["sequence"], arm, source)
    return Scenario(name, tuple(steps))


def _one_at_a_time_steps(spec, arm: ArmModel, source: str) -> list[Step]:
    """The paper's sweep: each muscle in turn from p_min to p_max in ``steps`` steps, the
    others at p_min."""
    names = arm.actuator_names
    p_min, p_max = arm.pressure_limits
    if not isinstance(spec, dict):
        raise ConfigError(source, "one_at_a_time", "must be a mapping {steps, hold[, muscles]}")
    unknown = set(spec) - {"steps", "hold", "muscles"}
    if unknown:
        raise ConfigError(
            source, f"one_at_a_time.{sorted(unknown)[0]}", "unknown key (allowed: steps, hold, muscles)"
        )
    n_steps = spec.get("steps", 5)
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or not 1 <= n_steps <= 1000:
        raise ConfigError(source, "one_at_a_time.steps", f"must be an integer in 1..1000, got {n_steps!r}")
    hold = _hold(spec.get("hold", 2.0), source, "one_at_a_time.hold")
    muscles = spec.get("muscles", names)
    if not isinstance(muscles, list) or not muscles or any(m not in names for m in muscles):
        raise ConfigError(
            source,
            "one_at_a_time.muscles",
            f"must be a non-empty list of actuators of {arm.name} ({', '.join(names)}), got {muscles!r}",
        )
    steps = []
    for m in muscles:
        i = names.index(m)
        for level in np.linspace(p_min, p_max, n_steps + 1):
            p = np.full(len(names), p_min)
            p[i] = level
            steps.append(Step(p, hold, f"{m} {level / 1e3:.0f} kPa"))
    return steps


def _sequence_steps(seq, arm: ArmModel, source: str) -> list[Step]:
    """Steps of given pressures, the actuators not named at p_min."""
    names = arm.actuator_names
    if not isinstance(seq, list) or not seq:
        raise ConfigError(source, "sequence", "must be a non-empty list of {hold, pressures}")
    steps = []
    for k, item in enumerate(seq):
        field = f"sequence[{k}]"
        if not isinstance(item, dict) or set(item) - {"hold", "pressures"} or "pressures" not in item:
            raise ConfigError(source, field, "must be a mapping {hold: s, pressures: {actuator: Pa}}")
        hold = _hold(item.get("hold", 2.0), source, f"{field}.hold")
        pressures = item["pressures"]
        p = _step_pressures(pressures, arm, source, field)
        label = " ".join(f"{a} {p[names.index(a)] / 1e3:.0f} kPa" for a in pressures) or "all 0 kPa"
        steps.append(Step(p, hold, label))
    return steps


def _step_pressures(pressures, arm: ArmModel, source: str, field: str) -> np.ndarray:
    """(n,) gauge pressures [Pa] of a sequence step's {actuator: Pa}, p_min where not named."""
    names = arm.actuator_names
    p_min, p_max = arm.pressure_limits
    if not isinstance(pressures, dict):
        raise ConfigError(source, f"{field}.pressures", "must map actuator names to gauge pressures [Pa]")
    p = np.full(len(names), p_min)
    for a, value in pressures.items():
        if a not in names:
            raise ConfigError(
                source,
                f"{field}.pressures.{a}",
                f"unknown actuator (arm {arm.name} has {', '.join(names)})",
            )
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (p_min <= value <= p_max):
            raise ConfigError(
                source,
                f"{field}.pressures.{a}",
                f"must be a gauge pressure in [{p_min:.6g}, {p_max:.6g}] Pa, got {value!r}",
            )
        p[names.index(a)] = float(value)
    return p


def _target_steps(targets, arm: ArmModel, source: str) -> list[Step]:
    if not isinstance(targets, list) or not targets:
        raise ConfigError(source, "targets", "must be a non-empty list of {hold: s, position: [x, y, z]}")
    steps = []
    previous = None
    for k, item in enumerate(targets):
        field = f"targets[{k}]"
        if not isinstance(item, dict) or set(item) - {"hold", "position"} or "position" not in item:
            raise ConfigError(
                source, field, "must be a mapping {hold: s, position: [x, y, z]} (metres, arm base frame)"
            )
        hold = _hold(item.get("hold", 2.0), source, f"{field}.hold")
        pos = item["position"]
        if (
            not isinstance(pos, list)
            or len(pos) != 3
            or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in pos
            )
        ):
            raise ConfigError(
                source, f"{field}.position", f"must be 3 finite numbers [x, y, z] in metres, got {pos!r}"
            )
        position = np.array(pos, dtype=float)
        sol = arm.solve_pressures_for_pose(position, position_only=True, initial=previous)
        previous = sol.pressures
        label = "tip " + ",".join(f"{x:+.3f}" for x in position)
        if sol.position_error > _OUT_OF_REACH:
            label += f" (closest {sol.position_error * 1e3:.0f} mm off)"
        steps.append(Step(sol.pressures, hold, label, position))
    return steps


def load_scenario(path: str | Path, arm: ArmModel) -> Scenario:
    path = Path(path)
    return scenario_from_dict(read_yaml(path), arm, str(path))


def read_yaml(path: Path, field: str = "<file>", detail: str = "{}: {}"):
    """The YAML document in the file ``path``; ConfigError(path, field, ...) for a file that
    cannot be read or is not valid YAML, its message ``detail`` formatted with (what, why)."""
    try:
        return yaml.safe_load(path.read_text())
    except OSError as e:
        raise ConfigError(str(path), field, detail.format("cannot be read", e.strerror or e)) from None
    except yaml.YAMLError as e:
        raise ConfigError(str(path), field, detail.format("is not valid YAML", e)) from None
