"""estimate_base_transform on a rig as hard as a real one: the arm's shape is NOT a constant
twist (the loaded equilibrium of a stiffer arm, hysteresis between up and down trials), the
tags and muscles are mounted off, the base tag's mount is rotated about the arm axis, tags
drop out, are occluded for whole steps and come with outlier bursts.

What the estimate is judged against: the camera -> base transform of the frame the layout's
base tag defines, T_ref = C^-1 T_true for a base mount off by C (the base mount itself is the
geometry calibration's to find, cctm-calibrate --fit base_mount). A noiseless base-tag average
is exactly T_ref.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cctm_model import ArmModel
from cctm_model.config import spec_with_geometry
from cctm_model.estimation.extrinsic import MAX_STANDARD_ERRORS, estimate_base_transform, transform_change
from cctm_model.lie.se3 import se3_exp, se3_inverse, so3_exp
from cctm_model.statics.loaded import interpolate_poses

BASE_MOUNT = np.array([0.25, 0.0, 0.0, 0.002, -0.001, 0.003])
CAMERA = se3_exp(np.array([0.2, 0.05, -0.9, 0.1, -0.2, 0.3]))  # camera -> base (true)


def hard_rig(arm: ArmModel, rng) -> ArmModel:
    """The truth: stiffer bending, some torsion, muscles clamped ~2 deg off, tags ~2 deg and
    1 mm off, the base tag's mount rotated 0.25 rad about the arm axis and a few mm off."""
    errors = {
        m.id: np.concatenate([rng.normal(0, 0.001, 3), rng.normal(0, 0.035, 3)]) for m in arm.tags.markers
    }
    spec = spec_with_geometry(
        arm.spec, actuator_angles=rng.normal(0, 0.035, arm.n_actuators), tag_mount_errors=errors,
        base_mount=BASE_MOUNT,
    )  # fmt: skip
    return ArmModel(spec).with_stiffness(bending=1.4e-4, torsion=2e-5)


def step_medians(arm, truth, rng, *, steps=12, captures=20, noise=0.01, angle_noise=0.02, hysteresis=0.004):
    """Per steady step (one muscle up then down: two trials of each level) the median pose of
    each tag seen in the camera frame, as cctm-eval gives them to the estimator."""
    up = np.linspace(0, 380e3, steps // 2)
    levels = np.concatenate([up, up[::-1]])
    T_cam = se3_inverse(CAMERA)
    out = []
    for k, p in enumerate(levels):
        rising = k < steps // 2
        P = np.array([p, 0.0, 0.0])
        lengths = truth.free_lengths(P) + (hysteresis / 2 if rising else -hysteresis / 2)
        sol = truth.solve_loaded(lengths=lengths, gravity=[9.81, 0.0, 0.0], num=50)
        assert sol.converged
        s = np.array([m.s for m in truth.tags.markers])
        G = T_cam @ interpolate_poses(sol.poses, s) @ truth.tag_mounts  # (K, 4, 4) in the camera
        occluded = rng.random(len(s)) < 0.1  # hidden for the whole step
        burst = int(rng.integers(len(s))) if rng.random() < 0.3 else None
        burst_shift = rng.normal(size=3)
        burst_shift *= 0.1 / np.linalg.norm(burst_shift)
        seen = {j: [] for j in range(len(s))}
        for c in range(captures):
            for j in range(len(s)):
                if occluded[j] or rng.random() < 0.1:
                    continue
                g = G[j].copy()
                g[:3, :3] = g[:3, :3] @ so3_exp(rng.normal(0, angle_noise, 3))
                g[:3, 3] += rng.normal(0, noise, 3)
                if j == burst and c < 5:
                    g[:3, 3] += burst_shift
                elif rng.random() < 0.02:
                    u = rng.normal(size=3)
                    g[:3, 3] += 0.1 * u / np.linalg.norm(u)
                seen[j].append(g)
        ids, poses = [], []
        for j, gs in seen.items():
            if len(gs) < 3:
                continue
            gs = np.array(gs)
            pos = gs[:, :3, 3]
            near = np.linalg.norm(pos - np.median(pos, axis=0), axis=1) <= 0.05
            m = np.eye(4)
            m[:3, 3] = np.median(pos[near], axis=0)
            u, _, vt = np.linalg.svd(gs[near, :3, :3].mean(axis=0))
            m[:3, :3] = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
            ids.append(truth.tags.markers[j].id)
            poses.append(m)
        out.append((ids, np.array(poses)))
    return out


def reference_of(arm, truth):
    """T_ref: the frame the nominal base mount defines, g_nominal g_true^-1 T_true."""
    k = arm.tags.index(arm.tags.base)
    return arm.tag_mounts[k] @ se3_inverse(truth.tag_mounts[k]) @ CAMERA


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_the_refined_transform_is_never_worse_than_the_base_tag_average(helical_arm, seed):
    rng = np.random.default_rng(seed)
    truth = hard_rig(helical_arm, rng)
    captures = step_medians(helical_arm, truth, rng)
    est = estimate_base_transform(helical_arm, captures)
    reference = reference_of(helical_arm, truth)
    t_avg, r_avg = transform_change(est.average, reference)
    t_est, r_est = transform_change(est.transform, reference)
    assert t_est <= t_avg + 1e-12 and r_est <= r_avg + 1e-12, est.summary()
    # within 2 mm / 0.2 deg of the reference (1 cm tag noise, 12 steps)
    assert t_est < 0.002 and r_est < math.radians(0.2), est.summary()
    # it says what it did: converged, and kept or not with the reason
    assert est.iterations > 0 and est.status
    assert est.note.startswith("refined") == est.kept
    assert est.candidate is not None and est.summary().count("mm") >= 3


def test_a_refinement_pulled_by_the_model_error_is_refused(helical_arm):
    """The arm hangs under a heavy load the constant twists cannot follow, and the base tag
    is seen in every step with little noise: the joint fit drags T towards the model error,
    beyond the base tag's own uncertainty, and the average is kept, saying so."""
    rng = np.random.default_rng(11)
    truth = hard_rig(helical_arm, rng).with_masses(mass=1.2)
    captures = step_medians(helical_arm, truth, rng, noise=0.001, angle_noise=0.002)
    est = estimate_base_transform(helical_arm, captures)
    reference = reference_of(helical_arm, truth)
    dt, dr = est.change
    assert not est.kept
    np.testing.assert_array_equal(est.transform, est.average)
    assert "standard errors" in est.note or "cross-validated" in est.note, est.note
    assert dt > 0 or dr > 0
    t_avg, r_avg = transform_change(est.average, reference)
    t_cand, r_cand = transform_change(est.candidate, reference)
    assert t_cand > t_avg or r_cand > r_avg  # the candidate was indeed worse
    assert MAX_STANDARD_ERRORS == 3.0


def test_outlier_sightings_are_rejected_and_named(helical_arm):
    """Raw captures (no medians) of a constant-twist arm, one tag 10 cm off in two of them:
    the joint fit names those sightings and ends where the clean captures put it."""
    rng = np.random.default_rng(21)
    twists = helical_arm.equilibrium_twist(rng.uniform(0, 380e3, (8, 3)))
    T_cam = se3_inverse(CAMERA)
    captures = []
    for c, xi in enumerate(twists):
        G = T_cam @ helical_arm.tag_poses(xi)
        G[:, :3, 3] += rng.normal(0, 0.002, (len(G), 3))
        if c in (2, 5):
            G[3, :3, 3] += np.array([0.1, 0.0, 0.0])  # tag 9
        captures.append((helical_arm.tags.ids, G))
    est = estimate_base_transform(helical_arm, captures)
    assert set(est.outliers) == {(2, 9), (5, 9)}
    clean = estimate_base_transform(
        helical_arm,
        [
            (ids[:3] + ids[4:], G[[0, 1, 2, 4, 5, 6, 7]]) if c in (2, 5) else (ids, G)
            for c, (ids, G) in enumerate(captures)
        ],
    )
    np.testing.assert_allclose(est.transform, clean.transform, atol=1e-9)
