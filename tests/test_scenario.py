"""Scenario files: the paper's one-muscle-at-a-time sweep and explicit sequences."""

import numpy as np
import pytest
from helpers import ARMS, CONFIG

from cctm_model import ArmModel, ConfigError
from cctm_sim_driver.scenario import load_scenario, scenario_from_dict


def test_shipped_scenarios_load_for_every_arm():
    for arm_file in sorted(ARMS.glob("*.yaml")):
        arm = ArmModel.from_yaml(arm_file)
        for path in sorted((CONFIG / "scenarios").glob("*.yaml")):
            sc = load_scenario(path, arm)
            assert sc.steps
            for step in sc.steps:
                assert step.pressures.shape == (arm.n_actuators,)
                assert np.all(step.pressures >= 0) and np.all(step.pressures <= arm.pressure_limits[1])


def test_sweep_is_one_muscle_at_a_time_in_equal_steps(helical_arm):
    sc = load_scenario(CONFIG / "scenarios" / "sweep.yaml", helical_arm)
    assert len(sc.steps) == 3 * 6 and sc.duration == pytest.approx(36.0)
    p = np.array([s.pressures for s in sc.steps])
    assert np.all(np.count_nonzero(p, axis=1) <= 1)
    np.testing.assert_allclose(p[:6, 0], np.linspace(0, 380e3, 6))
    np.testing.assert_allclose(p[6:12, 1], np.linspace(0, 380e3, 6))
    assert sc.steps[7].label == "m2 76 kPa"


def test_sequence(helical_arm):
    sc = scenario_from_dict(
        {"sequence": [{"hold": 1.5, "pressures": {"m2": 2e5}}, {"pressures": {}}]}, helical_arm
    )
    np.testing.assert_allclose(sc.steps[0].pressures, [0, 2e5, 0])
    assert sc.steps[0].hold == 1.5 and sc.steps[1].hold == 2.0


@pytest.mark.parametrize(
    "d, field, problem",
    [
        ({"sequence": [{"pressures": {"m9": 1.0}}]}, "sequence[0].pressures.m9", "unknown actuator"),
        ({"sequence": [{"pressures": {"m1": 5e5}}]}, "sequence[0].pressures.m1", "gauge pressure in"),
        ({"sequence": [{"hold": -1, "pressures": {}}]}, "sequence[0].hold", "positive"),
        ({"sequence": []}, "sequence", "non-empty"),
        ({"one_at_a_time": {"steps": 0}}, "one_at_a_time.steps", "1..1000"),
        ({"one_at_a_time": {"muscles": ["x"]}}, "one_at_a_time.muscles", "actuators of"),
        ({"one_at_a_time": {}, "sequence": []}, "scenario", "exactly one"),
        ({"loop": True, "sequence": []}, "loop", "unknown key"),
    ],
)
def test_bad_scenarios(helical_arm, d, field, problem):
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(d, helical_arm, "s.yaml")
    assert "s.yaml" in str(err.value) and field in str(err.value) and problem in str(err.value)
