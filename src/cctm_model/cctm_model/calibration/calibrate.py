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

import math
import sys
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares

from ..arm.single_section import ArmModel
from ..config import MUSCLE_PARAMETERS, muscle_parameters
from ..errors import CalibrationError
from ..estimation.tag_fit import DEFAULT_LOSS_SCALE, FitError
from .files import arm_yaml, muscle_yaml
from .model_tags import LOADED_NODES, TagModel, model_twist
from .parameters import (
    ARM_PARAMETERS,
    BOUNDS,
    DEFAULT_FIT,
    LOADED_PARAMETERS,
    PARAMETERS,
    apply_parameters,
    calibrated_muscle,
    check_identifiable,
    checked_gravity,
    parse_fit,
    step_tip_masses,
)
from .result import CalibratedStep, Calibration, TagStep

# The parameters and the files are in .parameters and .files; their public names are also
# this module's (the calibration's one import path, as before the split).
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
    "LOADED_NODES",
]

#: A tag of a step whose loaded solve gave no finite shape sits this far off [m]: a large
#: residual the fit backs away from (it happens only far from any sensible parameters).
_FAILED_RESIDUAL = 1.0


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
            f"arm {arm.name!r} has no tag layout ('tags:' in its arm file): calibration needs the tags' "
            "mounts"
        )
    names = parse_fit(fit)
    g = checked_gravity(gravity)
    check_identifiable(arm, names, g, step_tip_masses(arm, steps))  # early, before the work
    notes: list[str] = []
    nominal = muscle_parameters(arm.spec.muscle) | {"mass": arm.spec.mass}
    usable, measured = _measured_twists(arm, steps, notes, progress)
    held = _split(len(usable), holdout, seed, len(names))
    tip_masses = step_tip_masses(arm, usable)
    # the rule again on what the fit sees: the held-out draw may take all of one tip mass
    check_identifiable(arm, names, g, [m for m, h in zip(tip_masses, held) if not h])
    model = TagModel(arm, usable, tip_masses, g)
    values, errors, evaluations = _fit(model, names, nominal, held, loss_scale, progress, notes)
    results, G_cal = _compare(model, nominal, values, measured, held, notes)
    muscle = calibrated_muscle(
        arm.spec.muscle,
        {n: values[n] for n in names if n in MUSCLE_PARAMETERS},
        name=f"{arm.spec.muscle.name}_calibrated",
    )
    train_rms = float(np.sqrt(np.mean(np.sum(model.tag_errors(G_cal, ~held[model.rows]) ** 2, axis=1))))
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


def _measured_twists(arm: ArmModel, steps: Sequence[TagStep], notes: list[str], progress: bool):
    """The steps whose twist can be fitted to their tags, and those twists (6,) (each one's
    tip is the measured tip), fitted once: they do not depend on the muscle parameters. The
    others are left out with a note; CalibrationError when none is left."""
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
    return usable, measured


def _fit(model: TagModel, names, nominal, held, loss_scale: float, progress: bool, notes: list[str]):
    """The robust least-squares fit of ``names`` on the training steps (not ``held``): the
    values (every parameter), the 1-sigma standard errors of the fitted ones and the number
    of residual evaluations. Notes a parameter at a search bound or poorly determined."""
    # Optimised in units of a reference per parameter (torsion's nominal 0 has none of its
    # own: it shares bending's, the same kind of m^2 quantity; a massless arm's mass 0.1 kg).
    fallback = {"torsion": nominal["bending"], "mass": 0.1}
    ref = {n: (nominal[n] if nominal[n] > 0 else fallback[n]) for n in names}
    lower = np.array([BOUNDS[n][0] / ref[n] for n in names])
    upper = np.array([BOUNDS[n][1] / ref[n] for n in names])
    train = ~held[model.rows]
    train_steps = ~held
    evaluations = 0

    def unpack(x) -> dict[str, float]:
        return nominal | {n: float(v * ref[n]) for n, v in zip(names, x)}

    def residual(x) -> np.ndarray:
        r = model.tag_errors(model.tags(unpack(x), train_steps), train)
        return np.where(np.isfinite(r), r, _FAILED_RESIDUAL).ravel()

    loaded = model.loaded
    with _progress(None, "calibrating" + (" (loaded model)" if loaded else ""), progress) as bar:

        def counted(x):
            nonlocal evaluations
            evaluations += 1
            bar.update(1)
            return residual(x)

        x0 = np.clip(np.array([nominal[n] / ref[n] for n in names]), lower, upper)
        result = least_squares(
            counted, x0, bounds=(lower, upper), method="trf", x_scale="jac",
            loss="soft_l1", f_scale=loss_scale, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200,
            # loaded: differences well above the solver's tolerance (1e-10 L)
            diff_step=None if loaded is None else 1e-6,
        )  # fmt: skip
    if result.status < 0 or not np.all(np.isfinite(result.x)):
        raise CalibrationError(f"the calibration fit failed: {result.message}")
    values = unpack(result.x)
    at = [n for n, x, lo, hi in zip(names, result.x, lower, upper) if np.isclose(x, lo) or np.isclose(x, hi)]
    if at:
        notes.append(f"at a search bound: {', '.join(at)} (the data may not determine it)")
    errors = _standard_errors(residual, result.x, names, ref)
    _note_vague(names, values, errors, ref, notes)
    return values, errors, evaluations


def _standard_errors(residual, x, names, ref) -> dict[str, float]:
    """1 sigma of each fitted parameter [SI] from the Gauss-Newton covariance of the plain
    least squares at the optimum ``x`` (central differences; least_squares' jac is the
    robust loss's), in SI units: d value = ref d x. NaN without degrees of freedom."""
    r = residual(x)
    h = 1e-6 * np.maximum(np.abs(x), 1.0)
    J = np.stack(
        [(residual(x + e) - residual(x - e)) / (2 * e[j]) for j, e in enumerate(np.diag(h))],
        axis=1,
    )
    J = J / np.array([ref[n] for n in names])
    dof = r.size - len(names)
    cov = (r @ r / dof) * np.linalg.pinv(J.T @ J) if dof > 0 else np.full((len(names),) * 2, np.nan)
    return {n: float(math.sqrt(max(cov[j, j], 0.0))) for j, n in enumerate(names)}


def _note_vague(names, values, errors, ref, notes: list[str]) -> None:
    """A note naming the parameters whose 1 sigma is above 25 % of the value (or of the
    reference, for a value near 0 such as torsion's)."""
    vague = [
        n
        for n in names
        if not errors[n] < 0.25 * (abs(values[n]) if abs(values[n]) > 0.01 * ref[n] else ref[n])
    ]
    if vague:
        # e.g. shear with bending on one-muscle sweeps: both mainly set how far the arm bends
        notes.append(
            f"poorly determined by these data (1 sigma above 25 %): {', '.join(vague)}; "
            "fit fewer parameters or record more varied steps"
        )


def _compare(model: TagModel, nominal, values, measured, held, notes: list[str]):
    """Before / after, per step: the CalibratedSteps, and the calibrated model's tag poses
    (S, K, 4, 4). Loaded, the model twists are fitted to the model's own tags."""
    arm, loaded, usable = model.arm, model.loaded, model.steps
    if loaded is None:
        xi_nom, xi_cal = model.twists(nominal), model.twists(values)
        G_nom, G_cal = arm.tag_poses(xi_nom), arm.tag_poses(xi_cal)
    else:
        loaded.warm[:] = [None] * len(usable)  # cold: the nominal is far from the optimum
        G_nom = model.tags(nominal)
        loaded.warm[:] = [None] * len(usable)
        G_cal = model.tags(values)
        if loaded.failed:
            which = ", ".join(usable[k].label or str(k) for k in sorted(loaded.failed))
            notes.append(f"loaded solve did not converge at the calibrated values for step(s) {which}")
        xi_nom, xi_cal = (
            np.array([model_twist(arm, st, G[k], measured[k]) for k, st in enumerate(usable)])
            for G in (G_nom, G_cal)
        )
    results = []
    for k, st in enumerate(usable):
        sel = model.rows == k
        rms = [
            float(np.sqrt(np.mean(np.sum(model.tag_errors(G, sel) ** 2, axis=1)))) if sel.any() else math.nan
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
    return results, G_cal
