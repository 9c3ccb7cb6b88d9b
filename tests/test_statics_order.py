"""The order and accuracy of solve_loaded's schemes (issue 20: a fourth-order scheme, <= 1e-5 m at the
default num on every shipped arm), against an independent solution of the same balance law.

The reference integrates R' = R hat(w), p' = R v, n' = -w x n - R^T M g, m' = -w x m - v x n with
xi = A^+ W / k_a + xi0 from the base with scipy's DOP853 (rtol 1e-11, atol 1e-13) and finds the base
wrench by a root of the tip condition W(1) = W_tip + [R(1)^T m_tip g, 0] (W_tip in the tip frame),
from the rigid unloaded arm's balance; it uses only arm.A, the axial stiffness, the unloaded twist and
the masses, none of cctm's solver code. Checked here:

- the default scheme ("rkmk4") is fourth order: each halving of the step divides the largest node
  position (and rotation) error by 12 to 20 (about 16), where the midpoint scheme's divides it by 3
  to 5 (about 4);
- at the default num = 50 the positions of all nodes agree with the reference to 1e-5 m and their
  rotations to 1e-5 rad on each of the six shipped single-section arms, under gravity across the arm,
  a bent arm under gravity and a tip wrench, and gravity along the arm (hanging and standing);
- the exact reduction kept: with no load the nodes are the unloaded model's poses to 1e-12.

The other exact reduction, a pure tip moment about the bending axis that keeps the strain constant,
is tests/test_statics.py::test_pure_tip_moment_gives_the_closed_form_constant_strain (the default
scheme, the closed form's strains, wrenches and poses to 1e-9); not repeated here.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.optimize import root

from cctm_model import ArmModel

ARM_NAMES = [p.stem for p in ARM_FILES]
MASS, TIP_MASS = 0.3, 0.05  # [kg]

# name: (pressures [Pa] (the first n for an arm of n muscles), gravity [m/s^2] in the base frame,
# tip wrench [N, N m] in the tip frame or None). Every shipped arm's backbone is along base +x.
CASES = {
    "gravity_across": ([150e3, 20e3, 60e3], [0.0, 9.81, 0.0], None),
    "bent_with_tip_wrench": ([250e3, 0.0, 100e3], [0.0, 0.0, -9.81], [0.0, 0.2, 0.0, 0.0, 0.0, 0.01]),
    "hanging": ([120e3, 60e3, 90e3], [9.81, 0.0, 0.0], None),  # gravity from base to tip
    "standing": ([120e3, 60e3, 90e3], [-9.81, 0.0, 0.0], None),  # gravity from tip to base
}


@functools.lru_cache(maxsize=None)
def loaded_arm(name: str) -> ArmModel:
    return ArmModel.from_yaml(ARMS / f"{name}.yaml").with_masses(mass=MASS, tip_mass=TIP_MASS)


def load_case(arm: ArmModel, case: str):
    pressures, gravity, tip_wrench = CASES[case]
    return pressures[: arm.n_actuators], np.array(gravity), tip_wrench


def balance_rhs(pinv_over_ka: np.ndarray, xi0: np.ndarray, weight: np.ndarray):
    """The balance law's right-hand side for y = [R (row major), p, n, m] (18,), in Python floats
    (a few times cheaper than numpy on 3-vectors): R' = R hat(w), p' = R v, n' = -w x n - R^T M g,
    m' = -w x m - v x n, with xi = [v, w] = A^+ W / k_a + xi0 and ``weight`` M g (3,) [N]."""
    P, x0 = pinv_over_ka.tolist(), xi0.tolist()
    gx, gy, gz = weight.tolist()

    def rhs(_, y):
        r00, r01, r02, r10, r11, r12, r20, r21, r22, _px, _py, _pz, n0, n1, n2, m0, m1, m2 = y.tolist()
        W = (n0, n1, n2, m0, m1, m2)
        v0, v1, v2, w0, w1, w2 = (x0[i] + sum(P[i][j] * W[j] for j in range(6)) for i in range(6))
        f0 = r00 * gx + r10 * gy + r20 * gz  # R^T M g
        f1 = r01 * gx + r11 * gy + r21 * gz
        f2 = r02 * gx + r12 * gy + r22 * gz
        return np.array(
            [
                # R hat(w), row by row
                r01 * w2 - r02 * w1,
                r02 * w0 - r00 * w2,
                r00 * w1 - r01 * w0,
                r11 * w2 - r12 * w1,
                r12 * w0 - r10 * w2,
                r10 * w1 - r11 * w0,
                r21 * w2 - r22 * w1,
                r22 * w0 - r20 * w2,
                r20 * w1 - r21 * w0,
                # R v
                r00 * v0 + r01 * v1 + r02 * v2,
                r10 * v0 + r11 * v1 + r12 * v2,
                r20 * v0 + r21 * v1 + r22 * v2,
                # -w x n - R^T M g
                -(w1 * n2 - w2 * n1) - f0,
                -(w2 * n0 - w0 * n2) - f1,
                -(w0 * n1 - w1 * n0) - f2,
                # -w x m - v x n
                -(w1 * m2 - w2 * m1) - (v1 * n2 - v2 * n1),
                -(w2 * m0 - w0 * m2) - (v2 * n0 - v0 * n2),
                -(w0 * m1 - w1 * m0) - (v0 * n1 - v1 * n0),
            ]
        )

    return rhs


def rigid_base_wrench(xi0, weight, tip_weight, tip_wrench) -> np.ndarray:
    """The base wrench that balances the loads on the rigid unloaded arm g(s) = expm(s hat(xi0)): in
    the base frame n(0) = R1 f_tip + m_tip g + M g, m(0) = R1 l_tip + p1 x (R1 f_tip + m_tip g) +
    int p(s) ds x M g (the reference root's first guess)."""
    twist = np.zeros((4, 4))
    v, w = xi0[:3], xi0[3:]
    twist[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    twist[:3, 3] = v
    s = np.linspace(0.0, 1.0, 101)
    p = np.array([expm(t * twist)[:3, 3] for t in s])
    tip = expm(twist)
    tip_force = tip[:3, :3] @ tip_wrench[:3] + tip_weight
    n = tip_force + weight
    m = (
        tip[:3, :3] @ tip_wrench[3:]
        + np.cross(tip[:3, 3], tip_force)
        + np.cross(np.trapezoid(p, s, axis=0), weight)
    )
    return np.concatenate([n, m])


@functools.lru_cache(maxsize=None)
def reference(arm_name: str, case: str):
    """The DOP853 shooting solution of (arm, case): a function of s (k,) giving the poses (k, 4, 4)
    (DOP853's dense output on the converged shot), and the largest tip-condition residual [N, N m]."""
    arm = loaded_arm(arm_name)
    pressures, gravity, tip_wrench = load_case(arm, case)
    tip_wrench = np.zeros(6) if tip_wrench is None else np.asarray(tip_wrench, dtype=float)
    pinv = np.linalg.pinv(arm.A) / arm.spec.muscle.axial_stiffness
    xi0 = np.asarray(arm.equilibrium_twist(pressures), dtype=float)
    weight, tip_weight = arm.spec.mass * gravity, arm.spec.tip_mass * gravity
    rhs = balance_rhs(pinv, xi0, weight)
    base = np.concatenate([np.eye(3).ravel(), np.zeros(3)])

    def shoot(W0, dense=False):
        return solve_ivp(
            rhs,
            (0.0, 1.0),
            np.concatenate([base, W0]),
            method="DOP853",
            rtol=1e-11,
            atol=1e-13,
            dense_output=dense,
        )

    def tip_condition(W0):
        y = shoot(W0).y[:, -1]
        return y[12:] - tip_wrench - np.concatenate([y[:9].reshape(3, 3).T @ tip_weight, np.zeros(3)])

    guess = rigid_base_wrench(xi0, weight, tip_weight, tip_wrench)
    found = root(tip_condition, guess, method="hybr", options={"xtol": 1e-13})
    residual = float(np.max(np.abs(tip_condition(found.x))))
    dense = shoot(found.x, dense=True).sol

    def poses_at(s):
        y = dense(np.asarray(s, dtype=float))
        out = np.tile(np.eye(4), (y.shape[1], 1, 1))
        out[:, :3, :3] = y[:9].T.reshape(-1, 3, 3)
        out[:, :3, 3] = y[9:12].T
        return out

    return poses_at, residual


def position_errors(a, b) -> np.ndarray:
    """|p_a - p_b| [m] of two (k, 4, 4) pose arrays."""
    return np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)


def rotation_errors(a, b) -> np.ndarray:
    """The angle [rad] of R_a^T R_b for two (k, 4, 4) pose arrays (atan2 of the rotation's sine and
    cosine, accurate for small angles where arccos of the trace is not)."""
    D = np.swapaxes(a[:, :3, :3], -1, -2) @ b[:, :3, :3]
    sine = np.linalg.norm(
        np.stack([D[:, 2, 1] - D[:, 1, 2], D[:, 0, 2] - D[:, 2, 0], D[:, 1, 0] - D[:, 0, 1]], -1), axis=1
    )
    cosine = np.trace(D, axis1=-2, axis2=-1) - 1.0
    return np.arctan2(sine, cosine)  # both doubled


def solve(arm_name: str, case: str, **kwargs):
    arm = loaded_arm(arm_name)
    pressures, gravity, tip_wrench = load_case(arm, case)
    sol = arm.solve_loaded(pressures, gravity=gravity, tip_wrench=tip_wrench, **kwargs)
    assert sol.converged, sol.message
    return sol


NUMS = [11, 21, 41, 81]  # the nodes of num = 11 are nodes of all: s = j / 10


@pytest.mark.parametrize("scheme, low, high", [("rkmk4", 12.0, 20.0), ("midpoint", 3.0, 5.0)])
def test_each_halving_of_the_step_divides_the_error_by_2_to_the_order(scheme, low, high):
    """The helical arm under gravity across it (the tip moves about 0.13 m): the largest position
    and rotation errors over the shared nodes s = 0, 0.1, ..., 1 at num = 11, 21, 41, 81 (measured:
    rkmk4 3.4e-4 m at num = 11 to 7.7e-8 m at 81, ratios 16.7, 16.3, 16.2; midpoint 4.3, 4.1, 4.1)."""
    arm_name, case = "helical_50mm", "gravity_across"
    poses_at, residual = reference(arm_name, case)
    assert residual < 1e-11  # [N, N m]
    shared = np.linspace(0.0, 1.0, 11)
    ref = poses_at(shared)
    arm = loaded_arm(arm_name)
    pressures = load_case(arm, case)[0]
    moved = np.linalg.norm(ref[-1, :3, 3] - arm.tip_pose(arm.equilibrium_twist(pressures))[:3, 3])
    assert 0.05 < moved < 0.2  # a large load, not the unloaded arm

    errors = []  # (position [m], rotation [rad]) at each num
    for num in NUMS:
        sol = solve(arm_name, case, num=num, scheme=scheme)
        nodes = sol.poses[:: (num - 1) // 10]
        np.testing.assert_allclose(sol.s[:: (num - 1) // 10], shared, atol=1e-15)
        errors.append([np.max(position_errors(nodes, ref)), np.max(rotation_errors(nodes, ref))])
    errors = np.array(errors)
    ratios = errors[:-1] / errors[1:]
    assert np.all((low <= ratios) & (ratios <= high)), (errors, ratios)


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_default_nodes_agree_with_the_reference_to_1e_5(arm_name, case):
    poses_at, residual = reference(arm_name, case)
    assert residual < 1e-11  # [N, N m]
    sol = solve(arm_name, case)
    assert sol.poses.shape == (50, 4, 4)
    ref = poses_at(sol.s)
    assert np.max(position_errors(sol.poses, ref)) <= 1e-5
    assert np.max(rotation_errors(sol.poses, ref)) <= 1e-5


@pytest.mark.parametrize("scheme", ["rkmk4", "midpoint"])
@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_no_load_is_the_unloaded_model_to_rounding(arm_name, scheme):
    """Masses but no gravity and no tip wrench: the unloaded arm's constant strain, which both
    schemes integrate exactly."""
    arm = loaded_arm(arm_name)
    pressures = CASES["bent_with_tip_wrench"][0][: arm.n_actuators]
    for num in (11, 50):
        sol = arm.solve_loaded(pressures, num=num, scheme=scheme)
        assert sol.converged, sol.message
        np.testing.assert_allclose(
            sol.poses, arm.backbone_poses(arm.equilibrium_twist(pressures), num), atol=1e-12
        )
        np.testing.assert_allclose(sol.wrenches, 0.0, atol=1e-12)
