"""The loaded arm as a PyElastica rod: an independent check of cctm_model.statics.loaded (bench/dev
code: the core package never imports pyelastica).

    rest = settle(arm, pressures, gravity=(0, 0, -9.81), tip_wrench=(0, 0.3, 0, 0, 0, 0))
    rest.tip, rest.converged, rest.steps, rest.wall_time

The equivalent rod
------------------
Our law is W = k_a (A xi - D l) with xi per unit s in [0, 1] (loaded.py). PyElastica's rod is
parametrised by its reference arc length s_hat in [0, L] (L the sum of its rest lengths) and
its strains are per unit s_hat: sigma = e Q t - e3 (e the dilatation) and kappa, with the
stresses n = S (sigma - sigma0), m = B (kappa - kappa0) in the director frame. With s = s_hat /
L, v = L (sigma + e3) and w = L kappa, so

    S = k_a L A_vv,    B = k_a L A_ww,    sigma0 = v0 / |v0| - e3,    kappa0 = w0 / L

(v0, w0 the unloaded equilibrium xi* = A^+ D l; the rest lengths are the chords of our
unloaded backbone, L = |v0| (1 - O(1 / n^2))), after the frame permutation below. This
needs A_vw = 0 (PyElastica has no stretch-bend coupling): true for straight muscles whose
offsets sum to zero (the spatial arms; ``coupling`` reports |A_vw| / |A|, 0 to rounding), and
checked by :func:`equivalent_rod`.

Frames. Our body frame has the backbone along e1 (base +x); PyElastica's directors are the
rows d1, d2, d3 of Q with d3 the tangent and d3 x d1 = d2. We take d1 = R e2, d2 = R e3, d3 =
R e1, i.e. Q = P R^T with P = [[0, 1, 0], [0, 0, 1], [1, 0, 0]]: a local vector in PyElastica's
components is P times ours, and S, B above are P A_vv P^T, P A_ww P^T. The lab frame is our
base frame (the rod starts at the origin with R = I).

Loads: gravity on the arm's mass (GravityForces on the node masses of a uniform density
rod, total = arm.spec.mass), the tip mass as a base-frame force on the last node, and the tip
wrench in the tip frame (a follower load, like ours) on the last node / last element. The
tip frame is the last element's director advanced by half an element with the last
curvature (the element director sits at the element's midpoint). The base node and first
element are clamped (OneEndFixedBC).

What differs. PyElastica's rod is the incompressible one of Gazzola et al. (2018): its
internal force is n / e and its couple m / e^3 (e the dilatation), our law has no such
factors; the difference is of the order of the axial strain under load (``max_strain``
reports |e - 1|, about 1e-3 for the loads used). The rod's radius, hence its rotational
inertia, and the damping only shape the way to rest, not the rest itself: the radius makes
the rotational waves slower than the translational ones (which set the time step: the shear
is stiff), times ``inertia_scale`` (9 by default: with the smallest such inertia PyElastica's
rod went unstable close to rest, in its rotations, at both time steps tried, 0.5 and 0.2
of the stability estimate), the damping
is 2 omega1 (critical for the first bending mode). The mass is the arm's (0.1 kg of inertia
only, without gravity on it, for a massless arm).

Discretisation: the tip's error is first order in 1 / n (the clamp fixes the first element
whole); :func:`reference_tip` extrapolates from n and 2n elements.

Statics by dynamics: PositionVerlet with AnalyticalLinearDamper until the largest node speed
and element angular speed fall below ``speed_tol`` [m/s] and ``speed_tol / L`` [rad/s], checked
every ``check_every`` steps, within ``max_steps``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import elastica as ea
import numpy as np
from numba import njit

# Local components: PyElastica's (d1, d2, d3) = P @ ours (e1, e2, e3).
P = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class EquivalentRod:
    """The PyElastica rod of an arm at pressures, with the numbers it was built from.

    rod: the CosseratRod at the unloaded equilibrium (its rest state). length: L [m], the sum
    of its rest lengths. mass [kg]: its total (dynamic) mass. coupling: |A_vw| / |A| of ours,
    which the rod leaves out. omega1 [rad/s]: the first bending mode's estimate (Rayleigh, with
    the tip mass). dt [s]: a stable time step. damping [1/s]: the uniform damping constant."""

    rod: ea.CosseratRod
    length: float
    mass: float
    coupling: float
    omega1: float
    dt: float
    damping: float


def equivalent_rod(
    arm, pressures, *, n_elements: int = 100, cfl: float = 0.5, inertia_scale: float = 9.0
) -> EquivalentRod:
    """Build the PyElastica rod of ``arm`` (an ArmModel) at gauge ``pressures`` [Pa], resting
    at our unloaded equilibrium, with S, B, rest strains from k_a A, xi* (module docstring).
    ValueError when A has stretch-bend coupling the rod cannot represent."""
    n = int(n_elements)
    xi0 = arm.equilibrium_twist(np.asarray(pressures, dtype=float))
    A = np.asarray(arm.A)
    coupling = float(np.abs(A[:3, 3:]).max() / np.abs(A).max())
    if coupling > 1e-9:
        raise ValueError(
            f"arm {arm.name!r}: A couples stretch and bending (|A_vw| / |A| = {coupling:.3g}); "
            "PyElastica's S and B are decoupled"
        )
    k_a = arm.spec.muscle.axial_stiffness

    # Nodes at s = k / n on our unloaded backbone, element directors at the midpoints.
    nodes = arm.backbone_poses(xi0, s=np.linspace(0.0, 1.0, n + 1))
    mids = arm.backbone_poses(xi0, s=(np.arange(n) + 0.5) / n)
    position = np.ascontiguousarray(nodes[:, :3, 3].T)  # (3, n + 1)
    directors = np.einsum("ij,nkj->ikn", P, mids[:, :3, :3])  # Q_n = P R_n^T, (3, 3, n)
    chords = np.linalg.norm(np.diff(position, axis=1), axis=0)
    L = float(chords.sum())

    S = k_a * L * (P @ A[:3, :3] @ P.T)  # [N]
    B = k_a * L * (P @ A[3:, 3:] @ P.T)  # [N m^2]
    M = arm.spec.mass if arm.spec.mass > 0 else 0.1  # a massless arm still needs inertia to move
    mu = M / L  # [kg/m]
    c_trans = np.sqrt(np.linalg.eigvalsh(S).max() / mu)
    # Disk inertia J = mu r^2 diag(1/4, 1/4, 1/2): rotational waves no faster than c_trans,
    # times inertia_scale (PyElastica's rod goes unstable near rest with a small J).
    r = float(np.sqrt(inertia_scale * max(4.0 * B[0, 0], 4.0 * B[1, 1], 2.0 * B[2, 2]) / (mu * c_trans**2)))
    density = M / (np.pi * r * r * L)
    # sigma0 = v0 / |v0| - e3 (0 without shear): the rest lengths are the chords, which sum to
    # L = |v0| (1 - O(1 / n^2)); kappa0 = w0 / L is the discrete curvature of the nodes to O(1 / n^2).
    rest_sigma = np.tile((P @ xi0[:3] / np.linalg.norm(xi0[:3]) - np.array([0.0, 0.0, 1.0]))[:, None], (1, n))
    rest_kappa = np.tile((P @ xi0[3:] / L)[:, None], (1, n - 1))
    rod = ea.CosseratRod.straight_rod(
        n,
        position[:, 0],
        directors[2, :, 0],
        directors[0, :, 0],
        L,
        r,
        density,
        youngs_modulus=1.0,
        shear_modulus=1.0,
        position=position,
        directors=directors,
        rest_sigma=rest_sigma,
        rest_kappa=rest_kappa,
    )
    rod.shear_matrix[:] = S[:, :, None]
    rod.bend_matrix[:] = B[:, :, None]

    EI = k_a * L * min(A[4, 4], A[5, 5])
    omega1 = float(np.sqrt(3.0 * EI / (L**3 * (0.2427 * M + arm.spec.tip_mass))))
    dt = _time_step(S, B, mu, r, c_trans, L / n, cfl)
    return EquivalentRod(rod, L, float(rod.mass.sum()), coupling, omega1, float(dt), 2.0 * omega1)


def _time_step(
    S: np.ndarray, B: np.ndarray, mu: float, r: float, c_trans: float, dx: float, cfl: float
) -> float:
    """``cfl`` times the stability limit 2 / omega_max of an element dx long: the fastest of the
    translational and rotational waves, and of the shear's rotation of the disk inertia."""
    J = mu * r * r * np.array([0.25, 0.25, 0.5])
    c_rot = np.sqrt(np.diag(B) / J).max()
    omega_max = max(2.0 * c_trans / dx, 2.0 * c_rot / dx, np.sqrt(np.diag(S)[:2].max() / J[:2].min()))
    return cfl * 2.0 / omega_max


@njit(cache=True)
def _tip_directors(directors, kappa, rest_lengths):
    """Q at the tip node: the last element's director advanced half an element with the last
    curvature (Q' = -hat(kappa) Q, so Q_tip = exp(hat(theta))^T Q_last, theta = kappa l / 2)."""
    t0 = 0.5 * rest_lengths[-1] * kappa[0, -1]
    t1 = 0.5 * rest_lengths[-1] * kappa[1, -1]
    t2 = 0.5 * rest_lengths[-1] * kappa[2, -1]
    t = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    if t < 1e-8:
        a, b = 1.0 - t * t / 6.0, 0.5 - t * t / 24.0
    else:
        a, b = np.sin(t) / t, (1.0 - np.cos(t)) / (t * t)
    K = np.array([[0.0, -t2, t1], [t2, 0.0, -t0], [-t1, t0, 0.0]])
    E = np.eye(3) + a * K + b * (K @ K)
    return E.T @ np.ascontiguousarray(directors[:, :, -1])


@njit(cache=True)
def _apply_tip_force(directors, kappa, rest_lengths, force, weight, external_forces):
    Q = _tip_directors(directors, kappa, rest_lengths)
    f = Q.T @ force
    for i in range(3):
        external_forces[i, -1] += f[i] + weight[i]


@njit(cache=True)
def _apply_tip_torque(directors, kappa, rest_lengths, moment, external_torques):
    Q = _tip_directors(directors, kappa, rest_lengths)
    m = np.ascontiguousarray(directors[:, :, -1]) @ (Q.T @ moment)  # tip frame -> last element's
    for i in range(3):
        external_torques[i, -1] += m[i]


class TipLoad(ea.NoForces):
    """The tip wrench (force, moment) in the tip frame (ours: e1 along the backbone) plus a
    base-frame force (the tip mass's weight), on the last node and last element."""

    def __init__(self, wrench, weight):
        super().__init__()
        w = np.asarray(wrench, dtype=float)
        self.force = P @ w[:3]  # PyElastica's local components
        self.moment = P @ w[3:]
        self.weight = np.asarray(weight, dtype=float).copy()

    def apply_forces(self, system, time=0.0):
        _apply_tip_force(
            system.director_collection,
            system.kappa,
            system.rest_lengths,
            self.force,
            self.weight,
            system.external_forces,
        )

    def apply_torques(self, system, time=0.0):
        if self.moment.any():
            _apply_tip_torque(
                system.director_collection,
                system.kappa,
                system.rest_lengths,
                self.moment,
                system.external_torques,
            )


class _Simulator(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
    pass


@dataclass(frozen=True)
class Rest:
    """PyElastica's rest state. tip (3,) [m] and positions (3, n + 1) in the base frame;
    tip_directors (3, 3) Q at the tip. converged: the speeds fell below the tolerance within
    the step budget; steps, sim_time [s] simulated, wall_time [s] of the stepping (after
    building the rod); max_speed [m/s] at the end; max_strain: the largest |e - 1|."""

    tip: np.ndarray
    positions: np.ndarray
    tip_directors: np.ndarray
    converged: bool
    steps: int
    sim_time: float
    wall_time: float
    max_speed: float
    max_strain: float
    rod: EquivalentRod


def settle(
    arm,
    pressures,
    *,
    gravity=(0.0, 0.0, 0.0),
    tip_wrench=None,
    n_elements: int = 100,
    speed_tol: float = 1e-5,
    check_every: int = 200,
    max_steps: int = 400_000,
    cfl: float = 0.5,
    damping: float | None = None,
    inertia_scale: float = 9.0,
) -> Rest:
    """Time-step the equivalent rod from the unloaded equilibrium under the loads of
    ``arm.solve_loaded`` (gravity (3,) [m/s^2] in the base frame on the arm's mass and tip mass,
    ``tip_wrench`` (6,) [N, N m] in the tip frame) until it is at rest."""
    eq = equivalent_rod(arm, pressures, n_elements=n_elements, cfl=cfl, inertia_scale=inertia_scale)
    rod = eq.rod
    sim = _loaded_simulator(arm, eq, gravity, tip_wrench, damping)
    stepper = ea.PositionVerlet()
    dt = np.float64(eq.dt)
    t = np.float64(0.0)
    omega_tol = speed_tol / eq.length
    steps = 0
    converged = False
    speed = np.inf
    t0 = time.perf_counter()
    while steps < max_steps:
        for _ in range(check_every):
            t = stepper.step(sim, t, dt)
        steps += check_every
        speed = float(np.abs(rod.velocity_collection).max())
        if not np.isfinite(speed):
            break
        if speed < speed_tol and float(np.abs(rod.omega_collection).max()) < omega_tol:
            converged = True
            break
    wall = time.perf_counter() - t0
    return Rest(
        tip=rod.position_collection[:, -1].copy(),
        positions=rod.position_collection.copy(),
        tip_directors=_tip_directors(rod.director_collection, rod.kappa, rod.rest_lengths),
        converged=converged,
        steps=steps,
        sim_time=float(t),
        wall_time=wall,
        max_speed=speed,
        max_strain=float(np.abs(rod.dilatation - 1.0).max()),
        rod=eq,
    )


def _loaded_simulator(arm, eq: EquivalentRod, gravity, tip_wrench, damping: float | None) -> "_Simulator":
    """The finalized simulator of ``eq``'s rod: clamped at the base, under gravity on the
    arm's mass, the tip mass's weight and the tip wrench (see settle), damped."""
    rod = eq.rod
    gravity = np.asarray(gravity, dtype=float)
    wrench = np.zeros(6) if tip_wrench is None else np.asarray(tip_wrench, dtype=float)
    sim = _Simulator()
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    if arm.spec.mass > 0 and np.any(gravity):
        sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=gravity)
    tip_weight = arm.spec.tip_mass * gravity
    if np.any(wrench) or np.any(tip_weight):
        sim.add_forcing_to(rod).using(TipLoad, wrench=wrench, weight=tip_weight)
    nu = eq.damping if damping is None else float(damping)
    sim.dampen(rod).using(ea.AnalyticalLinearDamper, uniform_damping_constant=nu, time_step=eq.dt)
    sim.finalize()
    return sim


@dataclass(frozen=True)
class Reference:
    """PyElastica's rest tip (3,) [m] at n and 2n elements and Richardson's extrapolation
    2 tip(2n) - tip(n): the rod's tip error is first order in 1 / n (its first element is
    clamped whole, so the clamp sits half an element from the base), so the extrapolated tip
    is the rod's limit up to O(1 / n^2). error: |tip(2n) - tip(n)| [m], the first-order error
    of the finer rod. coarse, fine: the two Rest states."""

    tip: np.ndarray
    error: float
    coarse: Rest
    fine: Rest

    @property
    def converged(self) -> bool:
        return self.coarse.converged and self.fine.converged

    @property
    def wall_time(self) -> float:
        return self.coarse.wall_time + self.fine.wall_time


def reference_tip(
    arm, pressures, *, gravity=(0.0, 0.0, 0.0), tip_wrench=None, n_elements: int = 50, **settle_kwargs
) -> Reference:
    """PyElastica's rest tip under the loads of ``arm.solve_loaded``, from ``n_elements`` and
    twice as many, extrapolated (:class:`Reference`)."""
    coarse = settle(
        arm, pressures, gravity=gravity, tip_wrench=tip_wrench, n_elements=n_elements, **settle_kwargs
    )
    fine = settle(
        arm, pressures, gravity=gravity, tip_wrench=tip_wrench, n_elements=2 * n_elements, **settle_kwargs
    )
    return Reference(2.0 * fine.tip - coarse.tip, float(np.linalg.norm(fine.tip - coarse.tip)), coarse, fine)


def load_cases(arms_dir):
    """The comparison's load cases on the spatial 50.8 mm arm (A has no stretch-bend coupling
    and full rank, so every load is resisted): name -> (arm, pressures [Pa], gravity [m/s^2],
    tip_wrench [N, N m] in the tip frame). The arm lies along base +x, gravity along -z is
    across it."""
    import dataclasses
    from pathlib import Path

    from cctm_model import ArmModel

    arm = ArmModel.from_yaml(Path(arms_dir) / "spatial_50mm.yaml")
    heavy_tip = ArmModel(dataclasses.replace(arm.spec, tip_mass=0.05))  # a 50 g end cap
    g = (0.0, 0.0, -9.81)
    return {
        "gravity sideways, straight": (arm, [0.0, 0.0, 0.0], g, None),
        "tip force, straight": (arm, [0.0, 0.0, 0.0], (0.0, 0.0, 0.0), (0.0, 0.4, -0.3, 0.0, 0.0, 0.0)),
        "gravity + tip mass + tip wrench, bent": (
            heavy_tip,
            [250e3, 80e3, 0.0],
            g,
            (0.3, 0.0, 0.2, 0.0, 0.02, 0.01),
        ),
    }
