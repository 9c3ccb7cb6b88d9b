"""LoadedTracker and EquilibriumTracker: one loaded solve after another under fixed loads,
set up once (what model_node runs per pressure set). Each answer must be the one the general
entry points give for the same warm start (bit for bit), a failed warm start must fall back to a
fresh solve that converges, and bad input must be refused as by solve_loaded."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.arm import EquilibriumTracker, arm_equilibrium
from cctm_model.errors import MultiSectionError, RankDeficiencyWarning, SolverError
from cctm_model.statics import LoadedTracker, solve_loaded
from cctm_model.statics import tracker as tracker_module

GRAVITY = (9.81, 0.0, 0.0)
TIP = (0.0, 0.2, -0.1, 0.0, 0.0, 0.005)


def pressure_walk(arm, count: int, step: float, seed: int = 0) -> np.ndarray:
    """(count, n) gauge pressures [Pa]: a random walk of ``step`` [Pa], clipped to the range."""
    rng = np.random.default_rng(seed)
    lo, hi = arm.pressure_limits
    p = rng.uniform(lo, 0.5 * (lo + hi), arm.n_actuators)
    out = np.empty((count, arm.n_actuators))
    for k in range(count):
        p = np.clip(p + rng.normal(0.0, step, p.size), lo, hi)
        out[k] = p
    return out


def assert_same(a, b) -> None:
    """Two LoadedSolutions with identical numbers (not merely close)."""
    assert a.converged and b.converged
    for field in ("s", "poses", "strains", "wrenches"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert a.iterations == b.iterations and a.message == b.message


def arm_of(name: str):
    """A shipped arm with a 50 g tip mass, or "planar_unbent": the planar arm without bending
    stiffness (wy unresisted: no fast path, solve_loaded's own warm start with its checks)."""
    if name == "planar_unbent":
        with pytest.warns(RankDeficiencyWarning, match="wy"):
            return ArmModel.from_yaml(ARMS / "planar_50mm.yaml").with_stiffness(bending=0.0)
    return ArmModel.from_yaml(ARMS / f"{name}.yaml").with_masses(tip_mass=0.05)


@pytest.mark.parametrize("name", ["helical_50mm", "spatial_50mm", "planar_50mm", "planar_unbent"])
def test_each_solve_is_solve_loaded_from_the_last_solution_bit_for_bit(name):
    """Over a walk of pressures (a regulator stream at 1 kHz), with gravity and a tip wrench:
    the tracker gives exactly solve_loaded(..., initial=previous)."""
    arm = arm_of(name)
    # in plane for the planar arms (x-y): what the one without bending stiffness can carry
    gravity, tip = (
        ((0.0, -9.81, 0.0), (0.1, 0.2, 0, 0, 0, 0.01)) if name.startswith("planar") else (GRAVITY, TIP)
    )
    tracker = LoadedTracker(arm, gravity=gravity, tip_wrench=tip, num=39)
    assert tracker._fast is (name != "planar_unbent")
    previous = None
    for p in pressure_walk(arm, 40, 2e3):
        ours = tracker.solve(p)
        reference = solve_loaded(arm, p, gravity=gravity, tip_wrench=tip, num=39, initial=previous)
        assert_same(ours, reference)
        assert tracker.last is ours
        previous = reference


def test_solving_by_lengths_is_solving_by_their_pressures():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    by_p, by_l = LoadedTracker(arm, gravity=GRAVITY), LoadedTracker(arm, gravity=GRAVITY)
    for p in pressure_walk(arm, 5, 5e3, seed=1):
        assert_same(by_p.solve(p), by_l.solve(lengths=arm.free_lengths(p)))


def test_a_failed_warm_start_falls_back_to_a_fresh_solve(monkeypatch):
    """The warm Newton allowed one iteration only (here, not in solve_loaded): whenever it
    needs more it fails, and the tracker must answer solve_loaded's fresh solve, converged."""
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    tracker = LoadedTracker(arm, gravity=GRAVITY, tip_wrench=TIP)
    tracker.solve(pressure_walk(arm, 1, 1.0)[0])
    monkeypatch.setattr(tracker_module, "_MAX_ITERATIONS", 1)
    fell_back = 0
    for p in pressure_walk(arm, 10, 30e3, seed=2):
        ours = tracker.solve(p)
        fresh = solve_loaded(arm, p, gravity=GRAVITY, tip_wrench=TIP)
        if ours.iterations > 1:  # the warm Newton could not have taken these
            assert_same(ours, fresh)
            fell_back += 1
        assert ours.converged and tracker.last is ours
    assert fell_back >= 5


def test_a_load_it_cannot_carry_is_not_kept_as_the_next_start():
    """A solve that does not converge is returned as such (its message), and the next solve
    starts afresh rather than from it."""
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml").with_masses(tip_mass=500.0)
    tracker = LoadedTracker(arm, gravity=(0.0, 9.81, 0.0), max_load_steps=2)
    out = tracker.solve(np.full(3, 100e3))
    assert not out.converged and "load stepping reached" in out.message
    assert tracker.last is None


def test_bad_input_is_refused_as_by_solve_loaded():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    with pytest.raises(ValueError, match="gravity"):
        LoadedTracker(arm, gravity=(np.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="num"):
        LoadedTracker(arm, gravity=GRAVITY, num=1)
    tracker = LoadedTracker(arm, gravity=GRAVITY)
    with pytest.raises(ValueError, match="pressure"):
        tracker.solve([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="outside"):
        tracker.solve([1e9, 0.0, 0.0])
    with pytest.raises(ValueError, match="either"):
        tracker.solve([0.0] * 3, lengths=[0.4] * 3)
    with pytest.raises(ValueError, match="shape"):
        tracker.solve(lengths=[0.4, 0.4])
    with pytest.raises(MultiSectionError):
        LoadedTracker(ArmModel.from_yaml(ARMS / "two_section_spatial.yaml"), gravity=GRAVITY)
    with pytest.raises(ValueError, match="unconstrained direction.*wy"):  # out of its plane
        LoadedTracker(arm_of("planar_unbent"), gravity=(0.0, 0.0, -9.81)).solve([100e3, 0.0])


def test_equilibrium_tracker_is_arm_equilibrium_warm_started_from_the_last_set():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml").with_masses(tip_mass=0.05)
    tracker = EquilibriumTracker(arm, gravity=GRAVITY, num=20)
    assert tracker.loaded
    previous = None
    for p in pressure_walk(arm, 20, 2e3, seed=3):
        ours = tracker.equilibrium(p)
        reference = arm_equilibrium(arm, p, gravity=GRAVITY, num=20, initial=previous)
        assert_same(ours.solution, reference.solution)
        for field in (
            "pressures",
            "lengths",
            "twist",
            "section_twists",
            "tip_pose",
            "tip_quaternion",
            "poses",
        ):
            assert np.array_equal(getattr(ours, field), getattr(reference, field)), field
        assert ours.loaded and ours.shape == reference.shape
        previous = reference.solution


@pytest.mark.parametrize("name", ["helical_50mm", "two_section_spatial"])
def test_equilibrium_tracker_without_loads_is_the_unloaded_model(name):
    arm = ArmModel.from_yaml(ARMS / f"{name}.yaml")
    tracker = EquilibriumTracker(arm, gravity=(0.0, 0.0, 0.0), num=7)
    assert not tracker.loaded
    for p in pressure_walk(arm, 3, 10e3, seed=4):
        ours, reference = tracker.equilibrium(p), arm_equilibrium(arm, p, num=7)
        assert not ours.loaded and ours.solution is None
        assert np.array_equal(ours.twist, reference.twist) and np.array_equal(ours.poses, reference.poses)


def test_equilibrium_tracker_raises_solver_error_and_then_starts_cold():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    heavy = arm.with_masses(tip_mass=500.0)
    tracker = EquilibriumTracker(heavy, gravity=(0.0, 9.81, 0.0))
    tracker._loads.max_load_steps = 2  # give up early: the load is far beyond the arm
    with pytest.raises(SolverError, match="not converged"):
        tracker.equilibrium(np.full(3, 100e3))
    assert tracker._loads.last is None
    with pytest.raises(MultiSectionError):
        EquilibriumTracker(ArmModel.from_yaml(ARMS / "two_section_spatial.yaml"), gravity=GRAVITY)
    with pytest.raises(ValueError, match="pressures must have shape"):
        EquilibriumTracker(arm, gravity=GRAVITY).equilibrium([0.0, 0.0])
