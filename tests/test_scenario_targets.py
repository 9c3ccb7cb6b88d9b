"""The scenario form ``targets: [{hold, position}, ...]``: tip positions resolved to pressures
by the unloaded model, refused with the file and field when malformed."""

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel, ConfigError
from cctm_sim_driver.demo import target_positions
from cctm_sim_driver.scenario import scenario_from_dict


def test_targets_resolve_to_the_pressures_reaching_them(helical_arm):
    p_true = np.array([[200e3, 0.0, 50e3], [0.0, 300e3, 100e3]])
    tips = helical_arm.tip_pose_for_pressures(p_true)[:, :3, 3]
    sc = scenario_from_dict(
        {"targets": [{"hold": 1.5, "position": tips[0].tolist()}, {"position": tips[1].tolist()}]},
        helical_arm,
    )
    assert [s.hold for s in sc.steps] == [1.5, 2.0]
    for step, tip in zip(sc.steps, tips):
        np.testing.assert_allclose(step.target, tip, atol=0)
        np.testing.assert_allclose(helical_arm.tip_pose_for_pressures(step.pressures)[:3, 3], tip, atol=1e-6)
        assert step.label.startswith("tip ") and "off" not in step.label
    far = scenario_from_dict({"targets": [{"position": [0.0, 0.0, 2.0]}]}, helical_arm).steps[0]
    lo, hi = helical_arm.pressure_limits
    assert np.all((far.pressures >= lo) & (far.pressures <= hi)) and "mm off" in far.label


@pytest.mark.parametrize(
    "d, field, problem",
    [
        ({"targets": []}, "targets", "non-empty"),
        ({"targets": [{"hold": 1.0}]}, "targets[0]", "position"),
        ({"targets": [{"position": [0.1, 0.2]}]}, "targets[0].position", "3 finite numbers"),
        ({"targets": [{"position": [0.1, ".2", 0.0]}]}, "targets[0].position", "3 finite numbers"),
        ({"targets": [{"position": [0.1, float("nan"), 0.0]}]}, "targets[0].position", "3 finite numbers"),
        ({"targets": [{"position": [0.4, 0.0, 0.0], "hold": 0}]}, "targets[0].hold", "positive"),
        ({"targets": [{"position": [0.4, 0.0, 0.0], "pressures": {}}]}, "targets[0]", "mapping"),
        ({"targets": [{"position": [0.4, 0.0, 0.0]}], "sequence": []}, "scenario", "exactly one"),
    ],
)
def test_bad_target_scenarios(helical_arm, d, field, problem):
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(d, helical_arm, "s.yaml")
    assert "s.yaml" in str(err.value) and field in str(err.value) and problem in str(err.value)


@pytest.mark.parametrize("path", sorted(ARMS.glob("*.yaml")), ids=lambda p: p.stem)
def test_the_demo_targets_are_reachable_for_every_arm(path):
    arm = ArmModel.from_yaml(path)
    sc = scenario_from_dict({"targets": [{"position": pos} for pos in target_positions(arm)]}, arm)
    assert len(sc.steps) == min(arm.n_actuators, 3) + 1 and all("off" not in s.label for s in sc.steps)
