"""fit_tags(strain="linear"): a strain linear in s, xi_0 + s xi_1, for arms whose strain varies
along s (a loaded arm), and the fit's own poses and tip for both strain models (callers never
extrapolate the twist by hand)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.errors import FitError
from cctm_model.estimation.linear_strain import linear_strain_poses
from cctm_model.estimation.tag_fit import fit_tags, tag_poses
from cctm_model.kinematics.backbone import backbone_poses


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(ARMS / "helical_50mm.yaml")


def layout_s(arm) -> np.ndarray:
    return np.array([m.s for m in arm.tags.markers])


def test_on_a_constant_twist_the_linear_fit_is_the_constant_one(arm):
    xi = arm.equilibrium_twist([120e3, 30e3, 60e3])
    ids = list(arm.tags.ids)
    Q = tag_poses(arm, xi, ids)
    constant = fit_tags(arm, ids, Q, frame="base")
    linear = fit_tags(arm, ids, Q, frame="base", strain="linear")
    assert constant.strain == "constant" and constant.strain_coefficients is None
    assert linear.strain == "linear" and linear.strain_coefficients.shape == (12,)
    np.testing.assert_allclose(linear.strain_coefficients[6:], 0.0, atol=1e-8)
    np.testing.assert_allclose(linear.twist, constant.twist, rtol=0, atol=1e-8)
    np.testing.assert_allclose(linear.tip_pose, constant.tip_pose, rtol=0, atol=1e-8)
    s = np.linspace(0.0, 1.0, 5)
    np.testing.assert_allclose(constant.poses(s), backbone_poses(xi, s), rtol=0, atol=1e-9)
    np.testing.assert_allclose(linear.poses(s), constant.poses(s), rtol=0, atol=1e-8)
    assert linear.covariance.shape == (6, 6)


def test_a_linear_strain_is_recovered_from_its_noiseless_tags(arm):
    xi0 = arm.equilibrium_twist([150e3, 20e3, 60e3])
    x = np.concatenate([xi0, [0.0, 0.01, -0.005, 0.4, -0.3, 0.6]])
    ids = list(arm.tags.ids)
    Q = linear_strain_poses(x, layout_s(arm)) @ arm.tag_mounts
    fit = fit_tags(arm, ids, Q, frame="base", strain="linear", orientations=True, xi0=xi0)
    np.testing.assert_allclose(fit.strain_coefficients, x, rtol=0, atol=1e-7)
    np.testing.assert_allclose(fit.twist, xi0 + 0.5 * x[6:], rtol=0, atol=1e-7)
    np.testing.assert_allclose(fit.tip_pose, linear_strain_poses(x, [1.0])[0], rtol=0, atol=1e-7)


def test_on_the_arm_under_gravity_the_linear_fit_extrapolates_a_better_tip(arm):
    """The loaded equilibrium (hanging along its axis), noiseless tags with orientations: the
    constant twist's tip is millimetres off the true tip; the linear strain's is several
    times closer (not yet the 0.5 mm that issue 21 asks: the loaded strain is not linear in
    s, see its note)."""
    ids = list(arm.tags.ids)
    for p in ([100e3, 50e3, 0.0], [0.0, 150e3, 80e3]):
        truth = arm.solve_loaded(p, gravity=(9.81, 0.0, 0.0))
        Q = truth.poses_at(layout_s(arm)) @ arm.tag_mounts
        constant = fit_tags(arm, ids, Q, frame="base", orientations=True)
        linear = fit_tags(arm, ids, Q, frame="base", orientations=True, strain="linear")
        off_c = np.linalg.norm(constant.tip_pose[:3, 3] - truth.tip_pose[:3, 3])
        off_l = np.linalg.norm(linear.tip_pose[:3, 3] - truth.tip_pose[:3, 3])
        assert off_c > 2e-3 and off_l < 0.3 * off_c and off_l < 1e-3, (off_c, off_l)
        assert linear.rms < 0.25 * constant.rms


def test_on_the_arm_under_gravity_the_linear_fit_is_near_the_best_linear_strain(arm):
    """Why the linear tip stops short of issue 21's 0.5 mm: the loaded strain has a quadratic
    part as large as its linear one, so even the linear strain fitted to the true backbone's
    positions everywhere on the tags' span (s <= 0.855, 200 points, no noise) extrapolates a
    tip over 0.4 mm off. The fit from the 8 tags comes within 1.5x of that bound."""
    from scipy.optimize import least_squares

    ids = list(arm.tags.ids)
    span = np.linspace(0.0, layout_s(arm).max(), 200)
    for p in ([100e3, 50e3, 0.0], [0.0, 150e3, 80e3]):
        truth = arm.solve_loaded(p, gravity=(9.81, 0.0, 0.0))
        Q = truth.poses_at(layout_s(arm)) @ arm.tag_mounts
        fit = fit_tags(arm, ids, Q, frame="base", orientations=True, strain="linear")
        dense = truth.poses_at(span)[:, :3, 3]
        best = least_squares(
            lambda x: (linear_strain_poses(x, span)[:, :3, 3] - dense).ravel(), fit.strain_coefficients
        ).x
        tip = truth.tip_pose[:3, 3]
        bound = np.linalg.norm(linear_strain_poses(best, [1.0])[0, :3, 3] - tip)
        off = np.linalg.norm(fit.tip_pose[:3, 3] - tip)
        assert bound > 0.4e-3 and off < 1.5 * bound, (bound, off)


def test_bad_strain_and_starts_are_refused(arm):
    ids = list(arm.tags.ids)
    Q = tag_poses(arm, arm.equilibrium_twist([0.0, 0.0, 0.0]), ids)
    with pytest.raises(FitError, match="strain must be one of constant, linear"):
        fit_tags(arm, ids, Q, frame="base", strain="quadratic")
    with pytest.raises(FitError, match="xi0 must be 6 finite"):
        fit_tags(arm, ids, Q, frame="base", xi0=np.zeros(12))
    with pytest.raises(FitError, match="xi0 must be 6 or 12 finite"):
        fit_tags(arm, ids, Q, frame="base", strain="linear", xi0=np.zeros(7))
