"""Calibrating the muscle characterization and the rig's geometry from recorded tags
(``cctm-calibrate``).

    cctm-calibrate BAG... [--arm ARM_YAML] -o MUSCLE.yaml [--fit bending,length_scale]
                   [--gravity GX GY GZ] [--tip-mass KG...] [--arm-output ARM.yaml]
                   [--holdout 0.3] [--seed N] [--plots DIR] [--namespace NS]
                   [--extrinsic X Y Z ROLL PITCH YAW] [--force] [--no-progress]

The rig's geometry (:data:`GEOMETRY_PARAMETERS`, :mod:`.parameters`): the base tag's mount
(``base_mount``, ``base_mount_roll``), one roll of the other tags' mounts (``tag_mounts``)
and the actuator layout's phase (``actuator_phase``), fitted jointly with the muscle. The
steps' base frame came from the base tag, so a base mount correction moves the measured
positions with it (:class:`~.model_tags.TagModel`). Which of the requested parameters are
fitted is chosen by cross-validation over the training steps (:mod:`.selection`); the
held-out steps only judge (:meth:`Calibration.judgement`), and cctm-calibrate writes nothing
and exits 1 when the judged tag RMS is not lower than the nominal's.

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

(Over 400 lines: most of it is this doc, the reference for what a calibration can and cannot
determine; the least squares are in :mod:`.fitter`, the choice of parameters in
:mod:`.selection`.)
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..arm.single_section import ArmModel
from ..config import MUSCLE_PARAMETERS, muscle_parameters
from ..errors import CalibrationError
from ..estimation.tag_fit import DEFAULT_LOSS_SCALE, FitError
from .files import arm_yaml, muscle_yaml
from .fitter import Fitter, note_fit, progress_bar
from .model_tags import LOADED_NODES, TagModel, model_twist
from .parameters import (
    ARM_PARAMETERS,
    BOUNDS,
    DEFAULT_FIT,
    GEOMETRY_PARAMETERS,
    GEOMETRY_SCALARS,
    LOADED_PARAMETERS,
    PARAMETERS,
    apply_parameters,
    calibrated_muscle,
    check_identifiable,
    checked_gravity,
    parse_fit,
    scalars_of,
    step_tip_masses,
)
from .result import CalibratedStep, Calibration, TagStep
from .selection import candidate_subsets, choose_subset, fold_masks, subset_table

# The parameters and the files are in .parameters and .files; their public names are also
# this module's (the calibration's one import path, as before the split).
__all__ = [
    "PARAMETERS",
    "ARM_PARAMETERS",
    "LOADED_PARAMETERS",
    "DEFAULT_FIT",
    "GEOMETRY_PARAMETERS",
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
    base_aligned: bool = True,
    select: bool = True,
    force: bool = False,
    folds: int = 5,
) -> Calibration:
    """Fit the ``fit`` parameters of ``arm``'s muscle, mass and rig geometry to the tag steps
    (module doc).

    steps: TagStep per steady pressure step (positions in the arm base frame). holdout:
    share of the steps held out (seeded by ``seed``) to judge the result on data the fit did
    not see. loss_scale [m]: the soft_l1 scale, about the tag noise of a median. gravity:
    (3,) [m/s^2] in the arm base frame: the loaded model (module doc); None: unloaded.
    base_aligned: the steps' base frame came from the layout's base tag (False for a known
    extrinsic: the base mount then cannot be seen). select: choose among the subsets of
    ``fit`` by a ``folds``-fold cross-validation over the training steps
    (:mod:`.selection`); a parameter the data do not see is dropped, and one that ends at a
    search bound is dropped and the rest refitted, unless ``force``. Steps whose twist cannot
    be fitted (fewer than two tags with s > 0) are left out with a note. Raises
    CalibrationError (also for parameters the data cannot tell apart, see
    :func:`check_identifiable`).
    """
    if arm.tags is None:
        raise CalibrationError(
            f"arm {arm.name!r} has no tag layout ('tags:' in its arm file): calibration needs the tags' "
            "mounts"
        )
    requested = parse_fit(fit)
    g = checked_gravity(gravity)
    _check_geometry(arm, requested, base_aligned)
    check_identifiable(arm, requested, g, step_tip_masses(arm, steps))  # early, before the work
    notes: list[str] = []
    nominal = (
        muscle_parameters(arm.spec.muscle) | {"mass": arm.spec.mass} | dict.fromkeys(GEOMETRY_SCALARS, 0.0)
    )
    usable, measured = _measured_twists(arm, steps, notes, progress)
    held = _split(len(usable), holdout, seed, len(scalars_of(requested)))
    tip_masses = step_tip_masses(arm, usable)
    # the rule again on what the fit sees: the held-out draw may take all of one tip mass
    check_identifiable(arm, requested, g, [m for m, h in zip(tip_masses, held) if not h])
    model = TagModel(arm, usable, tip_masses, g, base_aligned)
    fitter = Fitter(model, nominal, loss_scale)
    names = _visible(fitter, requested, ~held, notes) if select else requested
    scores: list = []
    if select and names and model.loaded is None:
        # (loaded: not compared, each fit being a solve per step; ``selection`` stays empty)
        names, scores = _select(fitter, names, ~held, seed, folds, progress, notes)
    outcome = fitter.fit(names, ~held, progress)
    while outcome.at_bound and not force:
        notes.append(
            "at a search bound, dropped and the rest refitted (the data do not determine it; --force "
            f"keeps it): {', '.join(outcome.at_bound)}"
        )
        names = tuple(n for n in names if not set(scalars_of([n])) & set(outcome.at_bound))
        outcome = fitter.fit(names, ~held, progress)
    if outcome.at_bound:
        notes.append(f"at a search bound (kept: --force): {', '.join(outcome.at_bound)}")
    note_fit(outcome, notes)
    values = outcome.values
    results, G_cal = _compare(model, nominal, values, measured, held, notes)
    muscle = calibrated_muscle(
        arm.spec.muscle,
        {n: values[n] for n in names if n in MUSCLE_PARAMETERS},
        name=f"{arm.spec.muscle.name}_calibrated",
    )
    train = ~held[model.rows]
    train_rms = float(np.sqrt(np.mean(np.sum(model.tag_errors(G_cal, train, values) ** 2, axis=1))))
    return Calibration(
        arm,
        tuple(names),
        nominal,
        values,
        outcome.errors,
        muscle,
        results,
        holdout,
        seed,
        train_rms,
        fitter.evaluations,
        notes,
        g,
        tuple(tip_masses),
        requested=requested,
        selection=tuple(scores),
    )


def _check_geometry(arm: ArmModel, names, base_aligned: bool) -> None:
    """CalibrationError for geometry the data cannot hold: a multi-section arm, a base mount
    without a base tag or with the camera aligned by a known extrinsic."""
    geometry = [n for n in names if n in GEOMETRY_PARAMETERS]
    if not geometry:
        return
    if arm.n_sections > 1:
        raise CalibrationError(f"{', '.join(geometry)}: geometry calibration covers single-section arms")
    mount = [n for n in geometry if n.startswith("base_mount")]
    if mount and arm.tags.base is None:
        raise CalibrationError(f"{mount[0]}: arm {arm.name!r} has no base tag ('tags.base') to correct")
    if mount and not base_aligned:
        raise CalibrationError(
            f"{mount[0]}: with a known camera extrinsic (--extrinsic) the base tag does not align the frame, "
            "so its mount changes no residual; fit it without --extrinsic (the base tag aligns the camera)"
        )


def _visible(fitter: "Fitter", names, train, notes: list[str]) -> tuple[str, ...]:
    """``names`` without the parameters that leave the training cost unchanged when moved (by
    half their reference scale either way), noted. E.g. actuator_phase when the base tag rides
    on a muscle and aligns the frame: turning every muscle turns the base tag and so the
    measured frame with them; the residuals turn, their sizes do not (so the test is on the
    cost, not on the Jacobian, which is not zero)."""
    dropped = []
    for n in names:
        scalars = scalars_of([n])
        residual, _ = fitter.residual_of(scalars, train)
        x0 = np.array([fitter.nominal[k] / fitter.ref(k) for k in scalars])
        cost0 = float(residual(x0) @ residual(x0))
        changes = []
        for j, k in enumerate(scalars):
            for step in (-0.5, 0.5):
                x = x0.copy()
                # within the search bounds (torsion's nominal 0 is its lower bound)
                x[j] = np.clip(x0[j] + step, BOUNDS[k][0] / fitter.ref(k), BOUNDS[k][1] / fitter.ref(k))
                if x[j] != x0[j]:
                    r = residual(x)
                    changes.append(abs(float(r @ r) - cost0))
        if changes and max(changes) <= 1e-9 * cost0 + 1e-18:
            dropped.append(n)
    for n in dropped:
        why = (
            ": the base tag sits on a muscle and aligns the camera, so turning the muscles turns the "
            "measured frame with them"
            if n == "actuator_phase"
            else ""
        )
        notes.append(f"{n} changes no residual of these data{why}; not fitted")
    return tuple(n for n in names if n not in dropped)


def _select(fitter: "Fitter", names, train, seed: int, folds: int, progress: bool, notes: list[str]):
    """The subset of ``names`` chosen by cross-validation over the training steps, and the
    scores; noted."""
    train_steps = np.flatnonzero(train)
    masks = fold_masks(len(train_steps), folds, seed)
    subsets = candidate_subsets(names)
    with progress_bar(len(subsets) * len(masks), "comparing parameter subsets", progress) as bar:

        def cv_rms(subset) -> float:
            sq, count = 0.0, 0
            for m in masks:
                left = np.zeros_like(train)
                left[train_steps[m]] = True
                outcome = fitter.fit(subset, train & ~left, False)
                e = fitter.model.tag_errors(
                    fitter.model.tags(outcome.values, left), left[fitter.model.rows], outcome.values
                )
                bar.update(1)
                sq += float(np.nansum(e**2))
                count += int(np.count_nonzero(np.all(np.isfinite(e), axis=1)))
            return math.sqrt(sq / count) if count else math.nan

        chosen, scores = choose_subset(subsets, cv_rms, lambda sub: len(scalars_of(sub)))
    left = [n for n in names if n not in chosen]
    if left:
        notes.append(
            f"not fitted: {', '.join(left)} (a {len(masks)}-fold cross-validation over the fitted steps "
            f"preferred {', '.join(chosen) or 'the nominal model'}; {subset_table(scores)})"
        )
    return tuple(chosen), scores


def _measured_twists(arm: ArmModel, steps: Sequence[TagStep], notes: list[str], progress: bool):
    """The steps whose twist can be fitted to their tags, and those twists (6,) (each one's
    tip is the measured tip), fitted once: they do not depend on the muscle parameters. The
    others are left out with a note; CalibrationError when none is left."""
    usable, measured = [], []
    with progress_bar(len(steps), "fitting step twists", progress) as bar:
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


def _compare(model: TagModel, nominal, values, measured, held, notes: list[str]):
    """Before / after, per step: the CalibratedSteps, and the calibrated model's tag poses
    (S, K, 4, 4). Loaded, the model twists are fitted to the model's own tags. Each step's
    floor: the tag RMS of the best constant twist for it alone (the calibrated geometry)."""
    arm, loaded, usable = model.arm, model.loaded, model.steps
    if loaded is None:
        xi_nom, xi_cal = model.twists(nominal), model.twists(values)
        G_nom, G_cal = model.tags(nominal), model.tags(values)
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
    calibrated_arm = model.arm_at(values)
    results = []
    for k, st in enumerate(usable):
        sel = model.rows == k
        rms = [
            _rms(model.tag_errors(G, sel, v)) if sel.any() else math.nan
            for G, v in ((G_nom, nominal), (G_cal, values))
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
                floor_tag_rms=_floor(calibrated_arm, model, k, values, measured[k]),
            )
        )
    return results, G_cal


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def _floor(arm: ArmModel, model: TagModel, k: int, values, start) -> float:
    """Tag RMS [m] of step k's own best constant twist on ``arm`` (its sightings with s > 0,
    measured in the frame of ``values``), every sighting counted as in the model figures."""
    sel = model.rows == k
    if not sel.any():
        return math.nan
    ids = [arm.tags.markers[j].id for j in model.cols[sel]]
    poses = np.tile(np.eye(4), (len(ids), 1, 1))
    poses[:, :3, 3] = model.measured(values)[sel]
    try:
        xi = arm.fit_tags(ids, poses, frame="base", xi0=start).twist
    except FitError:
        return math.nan
    G = arm.tag_poses(xi, ids)
    return _rms(G[:, :3, 3] - poses[:, :3, 3])
