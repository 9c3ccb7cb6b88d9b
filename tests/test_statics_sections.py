"""The loaded equilibrium of a multi-section arm (issue 20, item 4): sections in series, the
wrench carried through each rigid link (moved by the link's transform, less the link's
weight), one solve_loaded for any arm. Checked against an independent solution of the same
balance law: scipy DOP853 section by section, the link applied between them, a root on the
base wrench."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from helpers import ARMS
from scipy.integrate import solve_ivp
from scipy.optimize import root

from cctm_model import ArmModel, ConfigError
from cctm_model.lie.se3 import skew

PRESSURES = np.array([100e3, 50e3, 0.0, 0.0, 80e3, 120e3])
GRAVITY = np.array([0.0, 0.0, -9.81])


def two_sections(link_mass=0.0, mass=0.3, tip_mass=0.05) -> ArmModel:
    d = yaml.safe_load((ARMS / "two_section_spatial.yaml").read_text())
    d["sections"][1]["link_mass"] = link_mass
    d["mass"], d["tip_mass"] = mass, tip_mass
    return ArmModel.from_dict(d, base_dir=ARMS)


def reference(arm, pressures, gravity, tip_wrench, W0_guess, num):
    """Node poses (S * num, 4, 4) of the balance law integrated with DOP853 (rtol 1e-11)
    section by section: R' = R hat(w), p' = R v, n' = -w x n - R^T (M / S) g, m' = -w x m
    - v x n, xi = A_k^+ W / k_a + xi0_k; across link L = (R_L, t_L): R <- R R_L, p <- p + R
    t_L, n <- R_L^T n, m <- R_L^T (m - t_L x n), then n -= R^T m_link g; the base wrench
    a root of W(tip) = W_tip + [R^T m_tip g, 0]."""
    S = arm.n_sections
    twists = arm.section_twists(pressures)
    laws = [
        (np.linalg.pinv(sec.model.A) / sec.model.spec.muscle.axial_stiffness, twists[k])
        for k, sec in enumerate(arm.sections)
    ]
    Mg = arm.spec.mass / S * gravity
    s = np.linspace(0.0, 1.0, num)

    def rhs(pinv, xi0):
        def f(_, y):
            R, W = y[:9].reshape(3, 3), y[12:]
            xi = pinv @ W + xi0
            v, w, n, m = xi[:3], xi[3:], W[:3], W[3:]
            return np.concatenate(
                [(R @ skew(w)).ravel(), R @ v, -np.cross(w, n) - R.T @ Mg, -np.cross(w, m) - np.cross(v, n)]
            )

        return f

    def shoot(W0):
        L0 = arm.links[0]
        y = np.concatenate([L0[:3, :3].ravel(), L0[:3, 3], W0])
        nodes = []
        for k, (pinv, xi0) in enumerate(laws):
            if k:
                L = arm.links[k]
                R, p, n, m = y[:9].reshape(3, 3), y[9:12], y[12:15], y[15:]
                Rb = R @ L[:3, :3]
                n_b = L[:3, :3].T @ n - Rb.T @ (arm.spec.chain[k].link_mass * gravity)
                m_b = L[:3, :3].T @ (m - np.cross(L[:3, 3], n))
                y = np.concatenate([Rb.ravel(), p + R @ L[:3, 3], n_b, m_b])
            out = solve_ivp(rhs(pinv, xi0), (0.0, 1.0), y, method="DOP853", t_eval=s, rtol=1e-11, atol=1e-13)
            nodes.append(out.y.T)
            y = out.y[:, -1]
        return np.concatenate(nodes)

    def tip_condition(W0):
        y = shoot(W0)[-1]
        R = y[:9].reshape(3, 3)
        return y[12:] - tip_wrench - np.concatenate([R.T @ (arm.spec.tip_mass * gravity), np.zeros(3)])

    found = root(tip_condition, W0_guess, method="hybr", options={"xtol": 1e-13})
    assert found.success, found.message
    y = shoot(found.x)
    poses = np.tile(np.eye(4), (y.shape[0], 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = y[:, :9].reshape(-1, 3, 3), y[:, 9:12]
    return poses


def test_unloaded_sections_are_the_chain_of_constant_twists():
    arm = two_sections(mass=0.0, tip_mass=0.0)
    sol = arm.solve_loaded(PRESSURES, num=20)
    assert sol.converged and sol.sections == 2 and sol.poses.shape == (40, 4, 4)
    expected = arm.section_backbone_poses(PRESSURES, 20)  # (S, num, 4, 4)
    np.testing.assert_allclose(sol.poses, expected.reshape(-1, 4, 4), atol=1e-12)
    np.testing.assert_allclose(sol.section_bases, expected[:, 0], atol=1e-12)
    np.testing.assert_allclose(sol.s[[0, 19, 20, 39]], [0.0, 1.0, 1.0, 2.0])
    np.testing.assert_allclose(np.abs(sol.wrenches).max(), 0.0, atol=1e-12)


@pytest.mark.parametrize("link_mass", [0.0, 0.08])
def test_loaded_sections_agree_with_an_independent_shooting_solution(link_mass):
    arm = two_sections(link_mass=link_mass)
    tip = np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.01])
    sol = arm.solve_loaded(PRESSURES, gravity=GRAVITY, tip_wrench=tip)
    assert sol.converged, sol.message
    ref = reference(arm, PRESSURES, GRAVITY, tip, sol.wrenches[0], 50)
    unloaded = arm.section_backbone_poses(PRESSURES, 50).reshape(-1, 4, 4)
    assert np.abs(sol.poses[:, :3, 3] - unloaded[:, :3, 3]).max() > 0.05  # the loads matter
    np.testing.assert_allclose(sol.poses[:, :3, 3], ref[:, :3, 3], atol=1e-5)
    np.testing.assert_allclose(sol.poses[:, :3, :3], ref[:, :3, :3], atol=1e-5)
    # the base carries all the weight: the arm's, the link's and the tip mass's, and the tip force
    weight = (arm.spec.mass + link_mass + arm.spec.tip_mass) * GRAVITY
    np.testing.assert_allclose(sol.wrenches[0, :3], weight + sol.tip_pose[:3, :3] @ tip[:3], atol=1e-6)


def test_the_link_mass_is_a_point_load_at_the_next_base():
    light, heavy = two_sections(0.0), two_sections(0.2)
    a = light.solve_loaded(PRESSURES, gravity=GRAVITY)
    b = heavy.solve_loaded(PRESSURES, gravity=GRAVITY)
    assert a.converged and b.converged
    # the wrench jumps by the link's weight across the second section's base (nodes 49 -> 50)
    Rb = b.section_bases[1][:3, :3]
    L = heavy.links[1]
    carried = L[:3, :3].T @ b.wrenches[49, :3]
    np.testing.assert_allclose(carried - b.wrenches[50, :3], Rb.T @ (0.2 * GRAVITY), atol=1e-9)
    assert b.tip_pose[2, 3] < a.tip_pose[2, 3] - 1e-3  # it sags more


def test_warm_start_continuation_and_poses_at_for_sections():
    arm = two_sections(mass=0.6, tip_mass=0.1)  # the 0.8 m arm droops by most of its length
    sol = arm.solve_loaded(PRESSURES, gravity=GRAVITY)
    assert sol.converged, sol.message
    direct = arm.solve_loaded(PRESSURES, gravity=GRAVITY, max_load_steps=0)
    if not direct.converged:
        assert "load stepping" in sol.message
    warm = arm.solve_loaded(PRESSURES, gravity=1.02 * GRAVITY, initial=sol)
    cold = arm.solve_loaded(PRESSURES, gravity=1.02 * GRAVITY)
    assert warm.converged and cold.converged and warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.poses, cold.poses, rtol=0, atol=1e-8)  # both to the tolerance
    # poses_at: the whole-arm s, an integer s the section's base after its link
    np.testing.assert_allclose(sol.poses_at([0.0, 1.0, 2.0]), sol.poses[[0, 50, 99]], atol=1e-12)
    mid = sol.poses_at([1.5])[0]
    assert np.linalg.norm(mid[:3, 3] - sol.poses[74, :3, 3]) < 0.02
    with pytest.raises(ValueError, match=r"\[0, 2\]"):
        sol.poses_at([2.5])
    with pytest.raises(ValueError, match="single-section"):
        arm.solve_loaded(PRESSURES, gravity=GRAVITY, scheme="midpoint")


def test_a_bad_link_mass_is_a_config_error():
    d = yaml.safe_load((ARMS / "two_section_spatial.yaml").read_text())
    d["sections"][1]["link_mass"] = -0.1
    with pytest.raises(ConfigError, match="link_mass"):
        ArmModel.from_dict(d, base_dir=ARMS)
