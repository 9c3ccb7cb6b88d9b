"""The loaded equilibrium (cctm_model.statics.loaded) against PyElastica (a dev dependency): the same
arm as a Cosserat rod built by bench/elastica_rod.py, time-stepped to rest under the same
loads. Our tip at num = 50 must be within 1 % of the arm's length of PyElastica's rest tip
(extrapolated from 50 and 100 elements; the 100-element rod alone is within 0.6 %).
The benchmark with times is bench/bench_vs_pyelastica.py."""

import sys
import warnings

import numpy as np
import pytest
from helpers import ARMS, REPO

pytest.importorskip("elastica")
sys.path.insert(0, str(REPO / "bench"))
import elastica_rod  # noqa: E402

from cctm_model import ArmModel  # noqa: E402

CASES = elastica_rod.load_cases(ARMS)
TOLERANCE = 0.01  # of the arm's length


@pytest.fixture(scope="module")
def references():
    """PyElastica's rest tips, once per case (the rods take a few seconds each)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numba / pyelastica deprecation chatter
        return {
            name: elastica_rod.reference_tip(arm, p, gravity=g, tip_wrench=w, n_elements=50)
            for name, (arm, p, g, w) in CASES.items()
        }


def with_axial_stiffness(arm, factor):
    import dataclasses

    muscle = dataclasses.replace(arm.spec.muscle, axial_stiffness=factor * arm.spec.muscle.axial_stiffness)
    return ArmModel(dataclasses.replace(arm.spec, muscle=muscle))


@pytest.mark.parametrize("name", list(CASES))
def test_tip_agrees_with_pyelastica(name, references):
    arm, p, g, w = CASES[name]
    ref = references[name]
    assert ref.converged, (ref.coarse.steps, ref.coarse.max_speed, ref.fine.steps, ref.fine.max_speed)
    L = float(np.linalg.norm(arm.equilibrium_twist(p)[:3]))
    unloaded = arm.tip_pose(arm.equilibrium_twist(p))[:3, 3]
    assert np.linalg.norm(ref.tip - unloaded) > 0.1 * L  # the loads do move the tip
    assert (
        ref.error < TOLERANCE * L
    )  # PyElastica's own (first-order) error at 100 elements; extrapolated, far less
    assert ref.fine.max_strain < 0.005  # its n / e, m / e^3 factors stay within 1.5 % of ours

    sol = arm.solve_loaded(p, gravity=g, tip_wrench=w, num=50)
    assert sol.converged, sol.message
    assert np.linalg.norm(sol.tip_pose[:3, 3] - ref.tip) < TOLERANCE * L

    # The comparison can fail: the same arm with its muscles' axial stiffness halved (half
    # the bending stiffness EI = k_a S L) is far off.
    soft = with_axial_stiffness(arm, 0.5).solve_loaded(p, gravity=g, tip_wrench=w, num=50)
    assert soft.converged, soft.message
    assert np.linalg.norm(soft.tip_pose[:3, 3] - ref.tip) > 3 * TOLERANCE * L
