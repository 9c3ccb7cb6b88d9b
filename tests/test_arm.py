"""The single-section ArmModel's methods (cctm_model.arm.single_section): how a rank-deficient
direction is named, ArmModel.from_dict's source name and base folder, pressure_problems' default
tolerance and its upper bound, the defaults and ``s`` of the pose methods (against the same poses
built by hand with scipy.linalg.expm), the Jacobians' inputs (anything real_array reads, as the
forward model), the arguments the inverse methods and fit_tags pass on, and with_masses' checks.
(docs/mutation.md, section model.)"""

import re
import warnings

import numpy as np
import pytest
import scipy.linalg
from helpers import ARMS, hat, linear_muscle
from scipy.spatial.transform import Rotation

from cctm_model import ArmModel, RankDeficiencyWarning
from cctm_model.arm.single_section import _describe_direction
from cctm_model.config import ConfigError
from cctm_model.estimation import tag_fit as fitting
from cctm_model.estimation.tag_fit import FitError
from cctm_model.inverse import twist as inverse

P = np.array([50e3, 120e3, 200e3])


def expm_pose(s, xi):
    return scipy.linalg.expm(s * hat(np.asarray(xi, dtype=float)))


# ------------------------------------------------------------ unconstrained directions


@pytest.mark.parametrize(
    "vec, text",
    [
        ([0.0, 0.0, 0.0, 0.0, 0.0, -3.0], "wz"),  # one component: its name alone
        ([0.0, 2.0, 0.0, 0.0, 0.0, 1.0], "1 vy + 0.5 wz"),  # scaled by the largest entry
        ([0.0, -2.0, 0.0, 0.0, 1.0, 0.0], "1 vy - 0.5 wy"),  # a negative largest entry: the signs flip
        ([0.5, -1.0, 0.0, 0.0, 0.0, 0.0], "- 0.5 vx + 1 vy"),  # a leading minus is kept
        ([0.25, 1.0, 0.0, 0.0, 0.0, 0.0], "0.25 vx + 1 vy"),  # only a leading '+ ' is dropped
        ([1.0, 1e-9, 0.0, 0.0, 0.0, 0.0], "vx"),  # entries up to 1e-9 of the largest are zero
        ([1.0, 2e-9, 0.0, 0.0, 0.0, 0.0], "1 vx + 2e-09 vy"),
    ],
)
def test_an_unconstrained_direction_is_named_by_its_components(vec, text):
    assert _describe_direction(np.array(vec)) == text


# --------------------------------------------------------------------------- from_dict


def test_from_dict_errors_name_the_dict_and_muscle_paths_are_relative_to_base_dir(tmp_path):
    with pytest.raises(ConfigError, match=r"^<dict>: actuators: must be a non-empty list"):
        ArmModel.from_dict({"name": "x", "muscle": linear_muscle(), "actuators": []})
    folder = tmp_path / "muscles"
    folder.mkdir()
    (folder / "mine.yaml").write_text((ARMS.parent / "muscle.yaml").read_text())
    arm = {
        "name": "x",
        "muscle": "mine.yaml",
        "actuators": [
            {"name": "a", "radius": 0.02, "angle": 0.0},
            {"name": "b", "radius": 0.02, "angle": 3.0},
        ],
    }
    model = ArmModel.from_dict(arm, base_dir=folder)
    assert model.spec.muscle.name == ArmModel.from_yaml(ARMS / "spatial_50mm.yaml").spec.muscle.name
    with pytest.raises(
        ConfigError,
        match="^<dict>: muscle: file '" + re.escape(str(tmp_path / "mine.yaml")) + "' does not exist",
    ):
        ArmModel.from_dict(arm, base_dir=tmp_path)


# ------------------------------------------------------------------ pressure_problems


def test_pressure_problems_default_tolerance_is_zero_and_the_upper_limit_counts(spatial_arm):
    lo, hi = spatial_arm.pressure_limits
    assert spatial_arm.pressure_problems([lo, 1e5, hi]) == []  # the limits themselves are fine
    assert spatial_arm.pressure_problems([lo, 1e5, hi + 0.5]) == [
        f"m3: pressure {hi + 0.5:.6g} Pa outside [{lo:.6g}, {hi:.6g}] Pa"
    ]
    assert spatial_arm.pressure_problems([lo - 0.5, 1e5, hi])[0].startswith("m1: pressure")
    # within the tolerance above the upper limit: accepted; beyond it: not
    assert spatial_arm.pressure_problems([lo, 1e5, hi + 50.0], tolerance=100.0) == []
    assert len(spatial_arm.pressure_problems([lo, 1e5, hi + 150.0], tolerance=100.0)) == 1
    # any shape holding n values is read as the n pressures
    assert spatial_arm.pressure_problems([[lo, 1e5, hi]]) == []
    assert spatial_arm.pressure_problems(np.full((3, 1), 1e5)) == []


# ------------------------------------------------------------------------------ poses


def test_pose_methods_default_to_20_samples_and_take_s(spatial_arm):
    xi = spatial_arm.equilibrium_twist(P)
    s = np.array([0.0, 0.3, 1.0])
    want = np.array([expm_pose(k, xi) for k in s])
    offsets = [a.transform[:3, 3] for a in spatial_arm.spec.actuators]

    lines = spatial_arm.actuator_centerlines(xi)
    assert lines.shape == (3, 20, 3)
    lines = spatial_arm.actuator_centerlines(xi, s=s)
    assert lines.shape == (3, 3, 3)
    for i, r in enumerate(offsets):
        np.testing.assert_allclose(lines[i], want[:, :3, :3] @ r + want[:, :3, 3], atol=1e-12)

    for method in (spatial_arm.section_backbone_poses, spatial_arm.backbone_poses_for_pressures):
        default = method(P)
        assert default.shape[-3:] == (20, 4, 4)
        np.testing.assert_allclose(default.reshape(20, 4, 4)[7], expm_pose(7 / 19, xi), atol=1e-12)
        at_s = method(P, s=s)
        np.testing.assert_allclose(at_s.reshape(3, 4, 4), want, atol=1e-12)
    assert spatial_arm.section_backbone_poses(P).shape == (1, 20, 4, 4)
    assert spatial_arm.backbone_poses_for_pressures(P).shape == (20, 4, 4)


# -------------------------------------------------------------------------- Jacobians


def test_jacobians_read_pressures_as_the_forward_model_does(spatial_arm):
    """Numbers written as strings are pressures to real_array (as for equilibrium_twist)."""
    text = [f"{x:g}" for x in P]
    np.testing.assert_array_equal(spatial_arm.equilibrium_twist(text), spatial_arm.equilibrium_twist(P))
    np.testing.assert_array_equal(spatial_arm.twist_jacobian(text), spatial_arm.twist_jacobian(P))
    np.testing.assert_array_equal(spatial_arm.tip_jacobian(text), spatial_arm.tip_jacobian(P))
    np.testing.assert_array_equal(
        spatial_arm.backbone_jacobian(text, 0.5), spatial_arm.backbone_jacobian(P, 0.5)
    )
    np.testing.assert_array_equal(
        spatial_arm.backbone_jacobian(P, ["0.5", "1"]), spatial_arm.backbone_jacobian(P, [0.5, 1.0])
    )


def test_the_twist_jacobian_is_the_finite_difference_of_the_twist(spatial_arm):
    h = 1.0  # [Pa]
    fd = np.stack(
        [
            (spatial_arm.equilibrium_twist(P + h * e) - spatial_arm.equilibrium_twist(P - h * e)) / (2 * h)
            for e in np.eye(3)
        ],
        axis=1,
    )
    np.testing.assert_allclose(spatial_arm.twist_jacobian(list(P)), fd, rtol=1e-6, atol=1e-14)


# ---------------------------------------------------------------------------- inverse


def test_solve_pressures_loaded_passes_tolerance_and_num_on():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    gravity = (-9.81, 0.0, 0.0)
    xi = arm.equilibrium_twist(np.array([60e3, 140e3, 90e3]))  # 0.027 off under gravity

    def same(a, b):
        np.testing.assert_array_equal(a.pressures, b.pressures)
        assert (a.residual, a.feasible, a.message) == (b.residual, b.feasible, b.message)

    coarse = arm.solve_pressures_loaded(xi, gravity=gravity, tolerance=0.1, num=12)
    same(coarse, inverse.solve_pressures_loaded(arm, xi, gravity=gravity, tolerance=0.1, num=12))
    assert coarse.feasible  # within 0.1
    # each of the two changes the answer, so a method that dropped one would be seen
    assert not inverse.solve_pressures_loaded(arm, xi, gravity=gravity, tolerance=1e-6, num=12).feasible
    other = inverse.solve_pressures_loaded(arm, xi, gravity=gravity, tolerance=0.1, num=5)
    assert np.max(np.abs(other.pressures - coarse.pressures)) > 100.0  # 4 steps vs 11


def test_solve_pressures_for_pose_default_orientation_tolerance_is_a_microradian(spatial_arm):
    """A target reached in position, 0.5 rad off about the tip's x axis (no muscle twists the
    spatial arm): with a tiny weight on that error the position is met to ~1e-13 m; the
    orientation error of 0.5 rad still counts (its weight is > 0), so not reached."""
    T = spatial_arm.tip_pose_for_pressures(P)
    T[:3, :3] = T[:3, :3] @ Rotation.from_rotvec([0.5, 0.0, 0.0]).as_matrix()
    weights = [1, 1, 1, 1e-6, 0, 0]
    sol = spatial_arm.solve_pressures_for_pose(T, weights=weights)
    assert sol.position_error < 1e-9 and sol.orientation_error == pytest.approx(0.5, abs=1e-6)
    assert not sol.feasible and sol.message.startswith("target not reachable")
    assert spatial_arm.solve_pressures_for_pose(T, weights=weights, orientation_tolerance=0.6).feasible


# ------------------------------------------------------------------------- with_masses


def test_with_masses_sets_each_mass_and_checks_it():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    both = arm.with_masses(mass=0.25, tip_mass=0.5)
    assert (both.spec.mass, both.spec.tip_mass) == (0.25, 0.5)
    only_mass = arm.with_masses(mass=0.5)
    assert (only_mass.spec.mass, only_mass.spec.tip_mass) == (0.5, arm.spec.tip_mass)
    zero = arm.with_masses(mass=0.0, tip_mass=0.0)  # zero is a mass
    assert (zero.spec.mass, zero.spec.tip_mass) == (0.0, 0.0)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=re.escape(f"mass must be finite and >= 0 kg, got {bad!r}")):
            arm.with_masses(mass=bad)
        with pytest.raises(ValueError, match=re.escape(f"tip_mass must be finite and >= 0 kg, got {bad!r}")):
            arm.with_masses(tip_mass=bad)


def test_arc_samples_and_the_default_backbone(spatial_arm):
    np.testing.assert_array_equal(ArmModel.arc_samples(5), [0.0, 0.25, 0.5, 0.75, 1.0])
    samples = spatial_arm.arc_samples(3.0)  # a whole number of any type
    np.testing.assert_array_equal(samples, [0.0, 0.5, 1.0])
    samples[0] = 7.0  # a copy of its own, not the shared read-only one
    np.testing.assert_array_equal(ArmModel.arc_samples(3), [0.0, 0.5, 1.0])
    xi = spatial_arm.equilibrium_twist(P)
    poses = spatial_arm.backbone_poses(xi)
    assert poses.shape == (20, 4, 4)
    np.testing.assert_allclose(poses[5], expm_pose(5 / 19, xi), atol=1e-12)


def test_solve_pressures_passes_the_tolerance_on(spatial_arm):
    """A twist 0.01 rad/unit s beyond the reach in wx (no muscle twists the spatial arm)."""
    xi = spatial_arm.equilibrium_twist(P)
    xi[3] += 0.01
    assert not spatial_arm.solve_pressures(xi).feasible
    loose = spatial_arm.solve_pressures(xi, tolerance=0.1)
    assert loose.feasible and loose.residual == pytest.approx(0.01, rel=1e-6)


# ------------------------------------------------------------- free lengths, checks


def test_pressures_all_out_of_range_are_refused_as_one_out_of_range(spatial_arm):
    """Not only a bad one among good ones: every pressure bad (the single-capture fast path
    must not extrapolate l(p) beyond the characterised range)."""
    lo, hi = spatial_arm.pressure_limits
    for bad in ([hi + 1.0] * 3, [lo - 1.0] * 3, [np.nan] * 3):
        with pytest.raises(ValueError, match="m1, m2, m3"):
            spatial_arm.free_lengths(bad)
        with pytest.raises(ValueError, match="m1, m2, m3"):
            spatial_arm.equilibrium_twist(np.array(bad))


def test_input_errors_name_the_input_and_every_bad_actuator(spatial_arm):
    with pytest.raises(ValueError, match=re.escape("pressures must have shape (3,) or (N, 3), got (2,)")):
        spatial_arm.free_lengths([1e5, 1e5])
    with pytest.raises(ValueError, match=re.escape("lengths must have shape (3,) or (N, 3), got (4,)")):
        spatial_arm.twist_from_lengths([0.4] * 4)
    with pytest.raises(ValueError, match="^" + re.escape("lengths not finite for actuator(s) m1, m3") + "$"):
        spatial_arm.twist_from_lengths([np.nan, 0.4, np.inf])
    with pytest.raises(
        ValueError, match="^" + re.escape("pressures not finite for actuator(s) m2, m3") + "$"
    ):
        spatial_arm.free_lengths([[1e5, 1e5, 1e5], [1e5, np.nan, -np.inf]])
    lo, hi = spatial_arm.pressure_limits  # a pressure at a limit is in range, and not named
    with pytest.raises(
        ValueError, match=re.escape(f"pressures outside [{lo:.6g}, {hi:.6g}] Pa for actuator(s) m1") + "$"
    ):
        spatial_arm.free_lengths([[hi + 1.0, 1e5, hi], [lo, 1e5, hi]])


# --------------------------------------------------- the rank test and the pseudo-inverse


def near_planar_arm(z, scale=1.0):
    """Three actuators, m1 lifted ``z`` [m] out of the plane of the others and the backbone,
    no bending stiffness: the stiffness of the tilt about y (wy) is of order z^2, and D has a
    component of order z along it. ``scale`` multiplies the whole stiffness matrix K."""
    muscle = linear_muscle(bending=0.0, shear=10.0 * scale)
    muscle["stiffness"]["axial"] = scale
    actuators = [
        {"name": "m1", "xyz": [0, 0.02, z]},
        {"name": "m2", "xyz": [0, -0.02, 0]},
        {"name": "m3", "xyz": [0, 0, 0]},
    ]
    return ArmModel.from_dict({"name": "near_planar", "muscle": muscle, "actuators": actuators})


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
@pytest.mark.parametrize("z, null", [(3e-5, True), (4e-4, False)])
def test_a_direction_at_most_1e_10_of_the_stiffest_is_unconstrained_at_any_stiffness_scale(z, null, scale):
    """wy's eigenvalue is 5e-12 (z = 30 um) and 9e-10 (z = 0.4 mm) of the largest at every
    scale of K, so the first is cut and the second kept, whatever the scale; the twist map is
    A^+ D with numpy's SVD pseudo-inverse at the same relative cut-off (A^+ D does not depend
    on the scale of K)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        arm = near_planar_arm(z, scale)
    assert bool(arm.unconstrained_directions) is null
    assert [w.category for w in caught] == ([RankDeficiencyWarning] if null else [])
    want = np.linalg.pinv(arm.A, rtol=1e-10) @ arm.D
    if null:  # the cut direction: D's part along it (~1e-5) is dropped, not amplified
        np.testing.assert_allclose(arm.twist_map, want, rtol=0, atol=1e-9)
        assert np.max(np.abs(arm.twist_map)) < 30.0
    else:  # cond(A) ~ 1e9: numpy's SVD agrees to ~1e-7 relative
        np.testing.assert_allclose(arm.twist_map, want, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(arm.twist_map, near_planar_arm(z).twist_map, rtol=1e-5, atol=1e-9)
        assert np.max(np.abs(arm.twist_map)) > 1e3  # the soft tilt is kept


def test_an_exactly_singular_arm_warns_once_with_the_rank_and_every_free_direction():
    """Planar, no shear, no bending, no torsion: vy, vz, wx and wy have no stiffness at all
    (eigenvalues exactly 0): one RankDeficiencyWarning, nothing else (no division by zero)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        arm = planar_arm_without(shear=0.0)
    assert [w.category for w in caught] == [RankDeficiencyWarning]
    assert str(caught[0].message) == (
        "arm 'planar': A is rank deficient (rank 2 of 6); unconstrained direction(s) vy, vz, wx, wy are "
        "set to zero by the pseudo-inverse"
    )
    xi = arm.twist_from_lengths([0.40, 0.42])
    assert xi[0] == pytest.approx(0.41, rel=1e-12) and np.all(xi[1:5] == 0.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert planar_arm_without(shear=10.0).unconstrained_directions == ["wy"]
    assert str(caught[0].message).startswith(
        "arm 'planar': A is rank deficient (rank 5 of 6); unconstrained direction(s) wy are"
    )


def planar_arm_without(shear):
    muscle = linear_muscle(bending=0.0, shear=shear, torsion=0.0)
    return ArmModel.from_dict(
        {
            "name": "planar",
            "muscle": muscle,
            "actuators": [{"name": "m1", "xyz": [0, 0.0254, 0]}, {"name": "m2", "xyz": [0, -0.0254, 0]}],
        }
    )


def test_the_model_matrices_are_read_only():
    """A, D, the twist map and the tag mounts are shared by every call: nobody may edit them."""
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    for name in ("A", "D", "twist_map", "tag_mounts"):
        matrix = getattr(arm, name)
        assert not matrix.flags.writeable, name
        with pytest.raises(ValueError, match="read-only"):
            matrix[0, 0] = 1.0


# ------------------------------------------------------------------------- fit_tags


def test_fit_tags_passes_xi0_robust_and_the_options_on():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    xi = arm.equilibrium_twist([90e3, 150e3, 60e3])
    layout = arm.spec.tags
    rows = [j for j, m in enumerate(layout.markers) if m.s > 0]
    ids = [layout.markers[j].id for j in rows]
    poses = np.array([scipy.linalg.expm(layout.markers[j].s * hat(xi)) @ arm.tag_mounts[j] for j in rows])
    poses[2, :3, 3] += 0.1  # one tag 10 cm off: robust fitting drops it, plain fitting is pulled
    args = (ids, poses)
    robust = arm.fit_tags(*args, frame="base")
    assert robust.outliers == (ids[2],)
    np.testing.assert_allclose(robust.twist, xi, atol=1e-10)
    plain = arm.fit_tags(*args, frame="base", robust=False)
    assert plain.outliers == () and np.max(np.abs(plain.twist - xi)) > 0.1
    # xi0 reaches the fit: it is checked there
    with pytest.raises(FitError, match="xi0 must be 6 finite numbers"):
        arm.fit_tags(*args, frame="base", xi0=[0, 0, 0, 0, 0, np.nan])
    # and it is where blind directions go back to: with blind_ratio 1 all but the best-seen one are blind
    xi0 = xi + 0.01
    fit = arm.fit_tags(*args, frame="base", xi0=xi0, blind_ratio=1.0)
    assert fit.blind_directions.shape == (5, 6)
    np.testing.assert_allclose(fit.blind_directions @ fit.twist, fit.blind_directions @ xi0, atol=1e-12)
    same = fitting.fit_tags(arm, *args, frame="base", xi0=xi0, blind_ratio=1.0)
    np.testing.assert_array_equal(fit.twist, same.twist)
