"""Calibrating the muscle characterization from recorded tags (``cctm-calibrate``).

    cctm-calibrate BAG... [--arm ARM_YAML] -o MUSCLE.yaml [--fit bending,length_scale]
                   [--gravity GX GY GZ] [--tip-mass KG...] [--arm-output ARM.yaml]
                   [--holdout 0.3] [--seed N] [--plots DIR] [--namespace NS]
                   [--extrinsic X Y Z ROLL PITCH YAW] [--no-progress]

On a real arm the unloaded model misses the measured backbone by several per cent of the
length, so some muscle parameters are fitted to recorded data. The parameters
(:data:`PARAMETERS`): the stiffness entries ``bending`` [m^2], ``shear`` [-] and
``torsion`` [m^2] of the muscle, and ``length_scale`` k [-], which scales the contraction
curve, l(p) -> k l(p). The scaled curve is written as scaled polynomial coefficients, so the
calibrated file keeps the muscle schema (``load_muscle`` reads it, an arm's ``muscle:`` can
point at it). Under a load two more: the muscle's ``axial_stiffness`` k_a [N/m] and the arm's
``mass`` M [kg] (:data:`LOADED_PARAMETERS`).

The loaded model. With ``gravity`` (3,) [m/s^2] in the arm base frame (``--gravity``; none
by default: the unloaded model, as the paper's), the model tags ride on the loaded backbone
(:func:`cctm_model.statics.loaded.solve_loaded` on the arm's mass and each step's tip mass, at the
free lengths k l(p); tags between the solver's nodes by :func:`~cctm_model.statics.loaded.interpolate_poses`),
each step's solve warm-started from its previous wrench. axial_stiffness and mass change the
shape only there, so fitting them needs gravity. Identifiability: in the balance the loads
enter only divided by k_a (the strain is A^+ W / k_a + xi0), so the shape depends on M g / k_a
and m_tip g / k_a, not on M and k_a apart. The rule (:func:`calibrate` raises
CalibrationError otherwise):
- axial_stiffness alone (the arm's configured ``mass``, weighed): needs a load, i.e. a mass
  or a tip mass > 0;
- mass alone (k_a known, e.g. from hanging masses on one muscle): always identifiable;
- both: the fitted steps must carry at least two different known tip masses (a payload
  added for some steps, :attr:`TagStep.tip_mass`, ``--tip-mass`` per bag): the change of
  shape between them is m_tip g / k_a with m_tip known, which sets k_a, and then M. With
  one tip mass, M and k_a would be told apart only by how a distributed load bends the arm
  differently from a tip load, which tag noise swamps (and with none not at all): refused
  rather than a meaningless pair. A fitted mass belongs to the arm file, not the muscle file:
  it is printed, written into the YAML's comments, and into ``--arm-output`` (a copy of the
  arm file with the mass and ``muscle:`` pointing at the calibrated muscle).

The data are the steady pressure steps of the bags (as ``cctm-eval`` finds them): per step
its median gauge pressures and the median position of each tag of the arm's layout, in the
arm base frame (the camera frame aligned once per bag). The fit is least squares on the tag
position residuals, model tags exp(s xi(p)) g_oi g_offset against measured ones, with
scipy's robust soft_l1 loss at the tag noise scale. Why tag residuals rather than fitted
twists: the tags are what is measured, with about isotropic noise of known size and one
residual per sighting, so missing tags just leave residuals out; a twist fitted to a step's
few tags is badly conditioned in some directions (the helical arm nearly straight), and
matching twists would need its covariance to weight them. Tags at s = 0 are left out: they
depend on the camera alignment only, never on the muscle.

A share of the steps (``holdout``, drawn with ``seed``) is held out of the fit; on those the
tip error (model tip against the tip of the twist fitted to the step's tags, over the arm
length) and the tag RMS are reported for the nominal and the calibrated muscle. A loaded
backbone is no constant-strain helix: its model twist is the one fitted, the same way, to the
model's own tags at the step's sighted ids, so model and measured tips are extrapolated alike. The pure
core (:func:`calibrate`, :func:`apply_parameters`, :func:`muscle_yaml`) needs numpy and
scipy only; :func:`main` reads the bags with ``cctm_model.bag``.
"""

from __future__ import annotations

import datetime
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import yaml
from scipy.optimize import least_squares

from ..arm.single_section import ArmModel
from ..config.spec import MUSCLE_PARAMETERS, MuscleSpec, muscle_parameters, muscle_with_parameters
from ..errors import CalibrationError
from ..estimation.tag_fit import DEFAULT_LOSS_SCALE, FitError
from ..statics.loaded import interpolate_poses

__all__ = [
    "PARAMETERS",
    "ARM_PARAMETERS",
    "LOADED_PARAMETERS",
    "DEFAULT_FIT",
    "CalibrationError",
    "TagStep",
    "CalibratedStep",
    "Calibration",
    "parse_fit",
    "apply_parameters",
    "calibrated_muscle",
    "calibrate",
    "check_identifiable",
    "muscle_yaml",
    "arm_yaml",
]

#: The arm's parameters that can be fitted (they go to the arm file, not the muscle file).
ARM_PARAMETERS = ("mass",)
#: What can be fitted: the muscle's stiffness entries, the contraction length scale and the
#: axial stiffness k_a [N/m] (config.MUSCLE_PARAMETERS), and the arm's mass [kg].
PARAMETERS = MUSCLE_PARAMETERS + ARM_PARAMETERS
#: The parameters that only the loaded model sees (they need gravity; module doc).
LOADED_PARAMETERS = ("axial_stiffness", "mass")
DEFAULT_FIT = ("bending", "length_scale")
_STIFFNESS = ("bending", "shear", "torsion")
#: Search bounds of each parameter (values, SI): wide, but away from a singular A (and from
#: loads a solve cannot carry: k_a >= 10 N/m).
_BOUNDS = {
    "bending": (1e-7, 1e-2), "shear": (1e-2, 1e3), "torsion": (0.0, 1e-2), "length_scale": (0.5, 2.0),
    "axial_stiffness": (10.0, 1e5), "mass": (0.0, 50.0),
}  # fmt: skip
#: Nodes of each loaded solve (tags between nodes interpolated on SE(3)).
LOADED_NODES = 50
#: A tag of a step whose loaded solve gave no finite shape sits this far off [m]: a large
#: residual the fit backs away from (it happens only far from any sensible parameters).
_FAILED_RESIDUAL = 1.0


@dataclass(frozen=True)
class TagStep:
    """One steady pressure step as measured: gauge pressures (n,) [Pa]; ids (K,) of the
    layout tags seen; their median positions (K, 3) [m] in the arm base frame; label: where
    it comes from (e.g. "bag#3"); tip_mass [kg]: the known mass at the tip during the step
    (end cap plus payload), None = the arm file's tip_mass (the loaded model only)."""

    pressures: np.ndarray
    ids: np.ndarray
    positions: np.ndarray
    label: str = ""
    tip_mass: float | None = None


@dataclass(frozen=True)
class CalibratedStep:
    """A step against the nominal and the calibrated model: measured_twist (6,) fitted to
    its tags; nominal/calibrated twist (6,); tip errors [m] of the model tip against the
    measured twist's tip; arm_length [m] (measured arc length); tag RMS [m] of the model
    tags against the measured ones (tags at s > 0); held_out: not used by the fit."""

    step: TagStep
    held_out: bool
    measured_twist: np.ndarray
    nominal_twist: np.ndarray
    calibrated_twist: np.ndarray
    nominal_tip_error: float
    calibrated_tip_error: float
    arm_length: float
    nominal_tag_rms: float
    calibrated_tag_rms: float


@dataclass
class Calibration:
    """The result of :func:`calibrate`. nominal, values: {parameter: value} before and
    after (every parameter of PARAMETERS); standard_errors: {fitted parameter: 1 sigma}
    from the Gauss-Newton covariance at the optimum; muscle: the calibrated MuscleSpec (the
    fitted mass is in values, :attr:`calibrated_arm` carries both); steps: per step (the
    steps whose twist could be fitted); rms [m]: tag RMS over the training steps after the
    fit; notes: what was left out and why; gravity: (3,) [m/s^2] in the arm base frame of
    the loaded model, or None (unloaded); tip_masses: [kg] per step of ``steps``."""

    arm: ArmModel
    fit: tuple[str, ...]
    nominal: dict[str, float]
    values: dict[str, float]
    standard_errors: dict[str, float]
    muscle: MuscleSpec
    steps: list[CalibratedStep]
    holdout: float
    seed: int
    rms: float
    evaluations: int
    notes: list[str] = field(default_factory=list)
    gravity: np.ndarray | None = None
    tip_masses: tuple[float, ...] = ()

    @property
    def loaded(self) -> bool:
        """The model tags came from the loaded equilibrium (gravity given)."""
        return self.gravity is not None

    @property
    def calibrated_arm(self) -> ArmModel:
        """The arm with the calibrated muscle and, when fitted, mass."""
        return self.arm.with_muscle(self.muscle).with_masses(mass=self.values["mass"])

    def errors(self, held_out: bool = True) -> dict[str, float]:
        """Over the held-out (or the training) steps: mean normalised tip error [-] and tag
        RMS [m] before (nominal) and after (calibrated); NaN without such steps."""
        chosen = [r for r in self.steps if r.held_out == held_out]
        out = {}
        for which in ("nominal", "calibrated"):
            tip = [getattr(r, f"{which}_tip_error") / r.arm_length for r in chosen]
            rms = [getattr(r, f"{which}_tag_rms") for r in chosen]
            out[f"{which}_tip_error"] = float(np.mean(tip)) if tip else math.nan
            # all tags of the steps alike: RMS of the per-step RMS weighted equally per step
            out[f"{which}_tag_rms"] = float(np.sqrt(np.mean(np.square(rms)))) if rms else math.nan
        out["steps"] = len(chosen)
        return out


def parse_fit(text: str | Sequence[str]) -> tuple[str, ...]:
    """'bending,length_scale' (or a sequence of names) -> the names, checked."""
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown:
        raise CalibrationError(
            f"unknown parameter(s) {', '.join(map(repr, unknown))} to fit (choose from {', '.join(PARAMETERS)})"
        )
    if not names:
        raise CalibrationError(f"no parameter to fit (choose from {', '.join(PARAMETERS)})")
    if len(set(names)) != len(names):
        raise CalibrationError(f"a parameter is named twice in {','.join(names)}")
    return tuple(names)


def calibrated_muscle(muscle: MuscleSpec, values: Mapping[str, float], name: str | None = None) -> MuscleSpec:
    """config.muscle_with_parameters, its ValueError as a CalibrationError."""
    try:
        return muscle_with_parameters(muscle, values, name)
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None


def apply_parameters(arm: ArmModel, values: Mapping[str, float]) -> ArmModel:
    """The same arm with its muscle changed by ``values`` (see :func:`calibrated_muscle`)
    and its mass by ``values['mass']``, e.g. a truth arm for synthetic data:
    ``apply_parameters(arm, {"bending": 1.4e-4, "length_scale": 1.03, "axial_stiffness": 300.0})``."""
    unknown = [k for k in values if k not in PARAMETERS]
    if unknown:
        raise CalibrationError(
            f"unknown parameter(s) {', '.join(map(repr, unknown))} (choose from {', '.join(PARAMETERS)})"
        )
    out = arm.with_muscle(
        calibrated_muscle(arm.spec.muscle, {k: v for k, v in values.items() if k in MUSCLE_PARAMETERS})
    )
    if "mass" in values:
        try:
            out = out.with_masses(mass=values["mass"])
        except ValueError as exc:
            raise CalibrationError(str(exc)) from None
    return out


def _gravity(gravity) -> np.ndarray | None:
    """(3,) finite gravity [m/s^2], or None for none (or all zero: no load)."""
    if gravity is None:
        return None
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise CalibrationError(
            f"gravity must be 3 finite values [m/s^2] in the arm base frame, got {np.asarray(gravity).tolist()}"
        )
    return g if np.any(g) else None


def _tip_masses(arm: ArmModel, steps: Sequence[TagStep]) -> list[float]:
    out = []
    for k, st in enumerate(steps):
        m = arm.spec.tip_mass if st.tip_mass is None else float(st.tip_mass)
        if not (math.isfinite(m) and m >= 0):
            raise CalibrationError(
                f"step {st.label or k}: tip_mass must be finite and >= 0 kg, got {st.tip_mass!r}"
            )
        out.append(m)
    return out


def check_identifiable(arm: ArmModel, fit: Sequence[str], gravity, tip_masses: Sequence[float]) -> None:
    """The identifiability rule of the loaded parameters (module doc) for fitting ``fit`` of
    ``arm`` under ``gravity`` (or None) on steps with these tip masses [kg]; CalibrationError
    saying what to do when they cannot be determined."""
    g = _gravity(gravity)
    loaded = [n for n in fit if n in LOADED_PARAMETERS]
    if loaded and g is None:
        raise CalibrationError(
            f"{' and '.join(loaded)} change the arm's shape only under a load: give the gravity in the arm base frame "
            "(--gravity GX GY GZ [m/s^2], e.g. 9.81 0 0 for an arm hanging down along its base x axis)"
        )
    if (
        "axial_stiffness" in fit
        and "mass" not in fit
        and arm.spec.mass == 0
        and not any(m > 0 for m in tip_masses)
    ):
        raise CalibrationError(
            f"axial_stiffness needs a load to stretch the muscles: arm {arm.name!r} has mass 0 kg and the steps no tip mass; "
            "set the arm's weighed mass (mass: in the arm file) or record steps with a known tip mass"
        )
    if "axial_stiffness" in fit and "mass" in fit and len(set(tip_masses)) < 2:
        which = f"the same known tip mass ({tip_masses[0]:g} kg)" if tip_masses else "no steps"
        raise CalibrationError(
            "axial_stiffness and mass cannot both be fitted from these steps: the loaded shape depends on them only through "
            f"mass*g/k_a and tip_mass*g/k_a, and the fitted steps all carry {which}. Fit one of them with the other measured "
            "(weigh the arm and fit axial_stiffness, or measure k_a, e.g. by hanging known masses from one muscle, and fit mass), "
            "or record steps with two or more different known tip masses (--tip-mass per bag)"
        )


def _split(n_steps: int, holdout: float, seed: int, n_fit: int) -> np.ndarray:
    """Boolean mask of the held-out steps: round(holdout * n) of them (at least one when
    holdout > 0), drawn with ``seed``; CalibrationError when too few are left to fit."""
    if not 0.0 <= holdout < 1.0:
        raise CalibrationError(f"holdout must be a share in [0, 1), got {holdout}")
    n_hold = max(1, int(round(holdout * n_steps))) if holdout > 0 else 0
    need = n_fit + 2  # a few more steps than parameters: the fit must not just interpolate
    if n_steps - n_hold < need:
        raise CalibrationError(
            f"too few steps: {n_steps} usable step(s), {n_hold} held out, leaves {n_steps - n_hold} to fit "
            f"{n_fit} parameter(s); need at least {need} (record more pressure steps or lower --holdout)"
        )
    mask = np.zeros(n_steps, dtype=bool)
    mask[np.random.default_rng(seed).permutation(n_steps)[:n_hold]] = True
    return mask


def _progress(total, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False, disable=not enabled)


def calibrate(
    arm: ArmModel,
    steps: Sequence[TagStep],
    fit: str | Sequence[str] = DEFAULT_FIT,
    *,
    holdout: float = 0.3,
    seed: int = 0,
    loss_scale: float = DEFAULT_LOSS_SCALE,
    gravity=None,
    progress: bool = False,
) -> Calibration:
    """Fit the ``fit`` parameters of ``arm``'s muscle (and mass) to the tag steps (module doc).

    steps: TagStep per steady pressure step (positions in the arm base frame). holdout:
    share of the steps held out (seeded by ``seed``) to report errors on data the fit did
    not see. loss_scale [m]: the soft_l1 scale, about the tag noise of a median. gravity:
    (3,) [m/s^2] in the arm base frame: the loaded model (module doc); None: unloaded.
    Steps whose twist cannot be fitted (fewer than two tags with s > 0) are left out with a
    note. Raises CalibrationError (also for parameters the data cannot tell apart, see
    :func:`check_identifiable`).
    """
    if arm.tags is None:
        raise CalibrationError(
            f"arm {arm.name!r} has no tag layout ('tags:' in its arm file): calibration needs the tags' mounts"
        )
    names = parse_fit(fit)
    g = _gravity(gravity)
    check_identifiable(arm, names, g, _tip_masses(arm, steps))  # early, before the work
    notes: list[str] = []
    nominal = muscle_parameters(arm.spec.muscle) | {"mass": arm.spec.mass}
    moving = {m.id for m in arm.tags.markers if m.s > 0}

    # The measured twist of each step (its tip is the measured tip), fitted once: it does
    # not depend on the muscle parameters.
    usable, measured = [], []
    with _progress(len(steps), "fitting step twists", progress) as bar:
        for k, st in enumerate(steps):
            bar.update(1)
            poses = np.tile(np.eye(4), (len(st.ids), 1, 1))
            poses[:, :3, 3] = st.positions
            try:
                fitted = arm.fit_tags(st.ids, poses, frame="base", xi0=arm.equilibrium_twist(st.pressures))
            except FitError as exc:
                notes.append(f"step {st.label or k} left out: {exc}")
                continue
            usable.append(st)
            measured.append(fitted.twist)
    if not usable:
        raise CalibrationError(
            f"too few steps: none of the {len(steps)} step(s) has tags enough to fit a twist"
        )
    held = _split(len(usable), holdout, seed, len(names))
    tip_masses = _tip_masses(arm, usable)
    # the rule again on what the fit sees: the held-out draw may take all of one tip mass
    check_identifiable(arm, names, g, [m for m, h in zip(tip_masses, held) if not h])

    # Residual layout: every (step, tag) sighting with s > 0, as indices into tag_poses.
    order = {i: j for j, i in enumerate(arm.tags.ids)}
    rows, cols, meas = [], [], []
    for k, st in enumerate(usable):
        for i, p in zip(st.ids.tolist(), st.positions):
            if i in moving:
                rows.append(k), cols.append(order[i]), meas.append(p)
    rows, cols, meas = np.array(rows), np.array(cols), np.array(meas)
    P = np.array([st.pressures for st in usable])
    L = arm.free_lengths(P)  # (S, n) nominal free lengths [m]; k l(p) is linear in k
    loaded = None if g is None else _LoadedTags(arm, L, tip_masses, g)

    def twists(values: Mapping[str, float]) -> np.ndarray:
        model = arm.with_stiffness(**{n: values[n] for n in _STIFFNESS})
        return values["length_scale"] * (L @ model.twist_map.T)

    def model_tags(values: Mapping[str, float], which: np.ndarray | None = None) -> np.ndarray:
        """(S, K, 4, 4) model tag poses of the steps ``which`` (bool (S,), default all; the
        others NaN when loaded)."""
        if loaded is None:
            return arm.tag_poses(twists(values))
        return loaded(values, np.ones(len(usable), dtype=bool) if which is None else which)

    def tag_errors(G: np.ndarray, select: np.ndarray) -> np.ndarray:
        """(m, 3) model (tag poses G (S, K, 4, 4)) minus measured positions of the sightings ``select``."""
        return G[rows[select], cols[select], :3, 3] - meas[select]

    # Optimised in units of a reference per parameter (torsion's nominal 0 has none of its
    # own: it shares bending's, the same kind of m^2 quantity; a massless arm's mass 0.1 kg).
    fallback = {"torsion": nominal["bending"], "mass": 0.1}
    ref = {n: (nominal[n] if nominal[n] > 0 else fallback[n]) for n in names}
    lower = np.array([_BOUNDS[n][0] / ref[n] for n in names])
    upper = np.array([_BOUNDS[n][1] / ref[n] for n in names])
    train = ~held[rows]
    evaluations = 0

    def unpack(x) -> dict[str, float]:
        return nominal | {n: float(v * ref[n]) for n, v in zip(names, x)}

    train_steps = ~held

    def residual(x) -> np.ndarray:
        r = tag_errors(model_tags(unpack(x), train_steps), train)
        return np.where(np.isfinite(r), r, _FAILED_RESIDUAL).ravel()

    with _progress(None, "calibrating" + (" (loaded model)" if loaded else ""), progress) as bar:

        def counted(x):
            nonlocal evaluations
            evaluations += 1
            bar.update(1)
            return residual(x)

        x0 = np.clip(np.array([nominal[n] / ref[n] for n in names]), lower, upper)
        result = least_squares(
            counted, x0, bounds=(lower, upper), method="trf", x_scale="jac", loss="soft_l1", f_scale=loss_scale,
            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200,
            # loaded: differences well above the solver's tolerance (1e-10 L)
            diff_step=None if loaded is None else 1e-6,
        )  # fmt: skip
    if result.status < 0 or not np.all(np.isfinite(result.x)):
        raise CalibrationError(f"the calibration fit failed: {result.message}")
    values = unpack(result.x)
    at = [n for n, x, lo, hi in zip(names, result.x, lower, upper) if np.isclose(x, lo) or np.isclose(x, hi)]
    if at:
        notes.append(f"at a search bound: {', '.join(at)} (the data may not determine it)")
    # Gauss-Newton covariance of the plain least squares at the optimum (central
    # differences; result.jac is the robust loss's), in SI units: d value = ref d x.
    r = residual(result.x)
    h = 1e-6 * np.maximum(np.abs(result.x), 1.0)
    J = np.stack(
        [(residual(result.x + e) - residual(result.x - e)) / (2 * e[j]) for j, e in enumerate(np.diag(h))],
        axis=1,
    )
    J = J / np.array([ref[n] for n in names])
    dof = r.size - len(names)
    cov = (r @ r / dof) * np.linalg.pinv(J.T @ J) if dof > 0 else np.full((len(names),) * 2, np.nan)
    errors = {n: float(math.sqrt(max(cov[j, j], 0.0))) for j, n in enumerate(names)}
    # relative to the value, or to the reference for a value near 0 (torsion)
    vague = [
        n
        for n in names
        if not errors[n] < 0.25 * (abs(values[n]) if abs(values[n]) > 0.01 * ref[n] else ref[n])
    ]
    if vague:
        # e.g. shear with bending on one-muscle sweeps: both mainly set how far the arm bends
        notes.append(
            f"poorly determined by these data (1 sigma above 25 %): {', '.join(vague)}; fit fewer parameters or record more varied steps"
        )

    # Before / after, per step.
    if loaded is None:
        xi_nom, xi_cal = twists(nominal), twists(values)
        G_nom, G_cal = arm.tag_poses(xi_nom), arm.tag_poses(xi_cal)
    else:
        loaded.warm[:] = [None] * len(usable)  # cold: the nominal is far from the optimum
        G_nom = model_tags(nominal)
        loaded.warm[:] = [None] * len(usable)
        G_cal = model_tags(values)
        if loaded.failed:
            notes.append(
                f"loaded solve did not converge at the calibrated values for step(s) {', '.join(usable[k].label or str(k) for k in sorted(loaded.failed))}"
            )
        xi_nom, xi_cal = (
            np.array([_model_twist(arm, st, G[k], measured[k]) for k, st in enumerate(usable)])
            for G in (G_nom, G_cal)
        )
    results = []
    for k, st in enumerate(usable):
        sel = rows == k
        rms = [
            float(np.sqrt(np.mean(np.sum(tag_errors(G, sel) ** 2, axis=1)))) if sel.any() else math.nan
            for G in (G_nom, G_cal)
        ]
        tip = arm.tip_pose(measured[k])[:3, 3]
        results.append(
            CalibratedStep(
                step=st,
                held_out=bool(held[k]),
                measured_twist=measured[k],
                nominal_twist=xi_nom[k],
                calibrated_twist=xi_cal[k],
                nominal_tip_error=float(np.linalg.norm(arm.tip_pose(xi_nom[k])[:3, 3] - tip)),
                calibrated_tip_error=float(np.linalg.norm(arm.tip_pose(xi_cal[k])[:3, 3] - tip)),
                arm_length=float(np.linalg.norm(measured[k][:3])),
                nominal_tag_rms=rms[0],
                calibrated_tag_rms=rms[1],
            )
        )
    muscle = calibrated_muscle(
        arm.spec.muscle,
        {n: values[n] for n in names if n in MUSCLE_PARAMETERS},
        name=f"{arm.spec.muscle.name}_calibrated",
    )
    train_rms = float(np.sqrt(np.mean(np.sum(tag_errors(G_cal, train) ** 2, axis=1))))
    return Calibration(
        arm,
        names,
        nominal,
        values,
        errors,
        muscle,
        results,
        holdout,
        seed,
        train_rms,
        evaluations,
        notes,
        g,
        tuple(tip_masses),
    )


class _LoadedTags:
    """The model tag poses of the steps on the loaded backbone: per step a solve_loaded of the
    arm with the parameters' muscle and mass, at the free lengths k l(p) and the step's tip
    mass, warm-started from the step's last base wrench; the tags interpolated between the
    nodes on SE(3) and mounted (g(s) g_oi g_offset)."""

    def __init__(self, arm: ArmModel, lengths: np.ndarray, tip_masses: Sequence[float], gravity: np.ndarray):
        self.arm, self.lengths, self.tip_masses, self.gravity = arm, lengths, list(tip_masses), gravity
        self.s = np.array([m.s for m in arm.tags.markers])
        self.mounts = arm.tag_mounts
        self.warm: list[np.ndarray | None] = [None] * len(lengths)
        self.failed: set[int] = set()

    def __call__(self, values: Mapping[str, float], which: np.ndarray) -> np.ndarray:
        stiffness = {n: values[n] for n in (*_STIFFNESS, "axial_stiffness")}
        base = self.arm.with_stiffness(**stiffness).with_masses(mass=values["mass"])
        models = {m: base.with_masses(tip_mass=m) for m in set(self.tip_masses)}
        out = np.full((len(self.lengths), len(self.s), 4, 4), np.nan)
        self.failed = set()
        for k in np.flatnonzero(which):
            sol = models[self.tip_masses[k]].solve_loaded(
                lengths=values["length_scale"] * self.lengths[k],
                gravity=self.gravity,
                num=LOADED_NODES,
                initial_wrench=self.warm[k],
            )
            if not sol.converged:
                self.failed.add(int(k))
                self.warm[k] = None
                if not np.all(np.isfinite(sol.poses)):
                    continue
            else:
                self.warm[k] = sol.wrenches[0]
            out[k] = interpolate_poses(sol.poses, self.s) @ self.mounts
        return out


def _model_twist(arm: ArmModel, step: TagStep, G: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The twist fitted to a loaded model's tags (G (K, 4, 4), layout order) at the step's
    sighted ids, positions only, as the measured twist is fitted (NaN if it cannot be)."""
    order = {i: j for j, i in enumerate(arm.tags.ids)}
    poses = np.tile(np.eye(4), (len(step.ids), 1, 1))
    poses[:, :3, 3] = G[[order[i] for i in step.ids.tolist()], :3, 3]
    if not np.all(np.isfinite(poses)):
        return np.full(6, np.nan)
    try:
        return arm.fit_tags(step.ids, poses, frame="base", xi0=start).twist
    except FitError:
        return np.full(6, np.nan)


def muscle_yaml(
    cal: Calibration, bags: Sequence[str | Path] = (), command: str = "", date: datetime.date | None = None
) -> str:
    """The calibrated muscle as YAML in the muscle schema, with a comment header saying how
    it was obtained: bags, parameters, held-out errors before/after, date, command."""
    date = date or datetime.date.today()
    m, c, st = cal.muscle, cal.muscle.contraction, cal.muscle.stiffness
    held, train = cal.errors(held_out=True), cal.errors(held_out=False)

    def errs(e: dict) -> str:
        return (
            f"tip error/L {100 * e['nominal_tip_error']:.2f} % -> {100 * e['calibrated_tip_error']:.2f} %, "
            f"tag RMS {1e3 * e['nominal_tag_rms']:.1f} mm -> {1e3 * e['calibrated_tag_rms']:.1f} mm"
        )

    header = [
        f"Calibrated muscle characterization, by cctm-calibrate on {date.isoformat()}.",
        f"Arm {cal.arm.name} ({cal.arm.spec.source or 'inline'}), starting muscle {cal.arm.spec.muscle.name} ({cal.arm.spec.muscle.source or 'inline'}).",
        "Bags: "
        + (", ".join(str(b) for b in bags) or "(given as data)")
        + f"; {len(cal.steps)} steady steps.",
        _model_line(cal),
        "Fitted (least squares on the tag position residuals, soft_l1), nominal -> calibrated +- 1 sigma:",
        *[
            f"  {n}: {cal.nominal[n]!r} -> {cal.values[n]!r} +- {cal.standard_errors[n]:.3g}"
            + (
                " [kg], the arm's: not in this file, set mass: in the arm file (cctm-calibrate --arm-output)"
                if n in ARM_PARAMETERS
                else ""
            )
            for n in cal.fit
        ],
        "length_scale k scales the free-contraction curve, l(p) -> k l(p): the coefficients below are k times the nominal ones.",
        f"Held out (seed {cal.seed}, share {cal.holdout}): {held['steps']} steps: "
        + (errs(held) if held["steps"] else "none"),
        f"Fitted steps: {train['steps']}: {errs(train)}",
        *[f"Note: {n}" for n in cal.notes],
    ]
    if command:
        header.append(f"Command: {command}")
    doc = {
        "name": m.name,
        "stiffness": {"axial": st.axial, "shear": st.shear, "torsion": st.torsion, "bending": st.bending},
        "axial_stiffness": m.axial_stiffness,
        "contraction": {
            "model": "polynomial",
            "pressure_scale": c.pressure_scale,
            "coefficients": list(c.coefficients),
            "pressure_range": list(c.pressure_range),
            "source": (c.source + "; " if c.source else "")
            + (
                f"lengths scaled by {cal.values['length_scale']!r} (cctm-calibrate)"
                if "length_scale" in cal.fit
                else ""
            ),
        },
    }
    body = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200)
    return "".join(f"# {line}\n" for line in header) + body


def _model_line(cal: Calibration) -> str:
    if not cal.loaded:
        return "Model: unloaded (no gravity given; axial_stiffness below is not fitted, the loaded model's)."
    tips = ", ".join(f"{m:g}" for m in sorted(set(cal.tip_masses))) or "-"
    g = ", ".join(f"{x:g}" for x in cal.gravity)
    return (
        f"Model: loaded equilibrium (cctm_model.statics.loaded) under gravity [{g}] m/s^2 in the arm base frame, "
        f"arm mass {cal.values['mass']:g} kg, tip mass(es) {tips} kg."
    )


def arm_yaml(
    cal: Calibration,
    muscle_path: str | Path,
    arm_path: str | Path,
    command: str = "",
    date: datetime.date | None = None,
) -> str:
    """A copy of the calibration's arm file for ``arm_path``, with the calibrated ``mass``
    and ``muscle:`` pointing at ``muscle_path`` (relative to ``arm_path``'s folder): the arm
    half of a calibration (the muscle file holds the muscle's half). CalibrationError when
    the arm did not come from a file."""
    source = Path(cal.arm.spec.source) if cal.arm.spec.source else None
    if source is None or not source.is_file():
        raise CalibrationError(
            f"arm {cal.arm.name!r} did not come from a file ({cal.arm.spec.source or 'inline'}): cannot write a calibrated copy of it"
        )
    d = yaml.safe_load(source.read_text())
    d["muscle"] = os.path.relpath(Path(muscle_path).resolve(), Path(arm_path).resolve().parent)
    d["mass"] = float(cal.values["mass"])
    date = date or datetime.date.today()
    header = [
        f"Calibrated copy of {source}, by cctm-calibrate on {date.isoformat()}: muscle -> {d['muscle']}"
        + (
            f", mass {cal.nominal['mass']!r} -> {cal.values['mass']!r} kg +- {cal.standard_errors['mass']:.3g}"
            if "mass" in cal.fit
            else " (mass not fitted)"
        )
        + ".",
        _model_line(cal),
        "The comments of the original file are not kept.",
    ]
    if command:
        header.append(f"Command: {command}")
    body = yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=200)
    return "".join(f"# {line}\n" for line in header) + body
