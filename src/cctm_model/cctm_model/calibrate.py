"""Calibrating the muscle characterization from recorded tags (``cctm-calibrate``).

    cctm-calibrate BAG... [--arm ARM_YAML] -o MUSCLE.yaml [--fit bending,length_scale]
                   [--holdout 0.3] [--seed N] [--plots DIR] [--namespace NS]
                   [--extrinsic X Y Z ROLL PITCH YAW] [--no-progress]

On a real arm the unloaded model misses the measured backbone by several per cent of the
length, so some muscle parameters are fitted to recorded data. The parameters
(:data:`PARAMETERS`): the stiffness entries ``bending`` [m^2], ``shear`` [-] and
``torsion`` [m^2] of the muscle, and ``length_scale`` k [-], which scales the contraction
curve, l(p) -> k l(p). The scaled curve is written as scaled polynomial coefficients, so the
calibrated file keeps the muscle schema (``load_muscle`` reads it, an arm's ``muscle:`` can
point at it).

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
length) and the tag RMS are reported for the nominal and the calibrated muscle. The pure
core (:func:`calibrate`, :func:`apply_parameters`, :func:`muscle_yaml`) needs numpy and
scipy only; :func:`main` reads the bags with ``cctm_model.bag``.
"""

from __future__ import annotations

import argparse
import datetime
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import yaml
from scipy.optimize import least_squares

from .config import MUSCLE_PARAMETERS, ConfigError, MuscleSpec, muscle_parameters, muscle_with_parameters
from .fitting import DEFAULT_LOSS_SCALE, FitError
from .model import ArmModel

__all__ = [
    "PARAMETERS",
    "DEFAULT_FIT",
    "CalibrationError",
    "TagStep",
    "CalibratedStep",
    "Calibration",
    "parse_fit",
    "apply_parameters",
    "calibrated_muscle",
    "calibrate",
    "muscle_yaml",
    "main",
]

#: What can be fitted: the muscle's stiffness entries and the contraction length scale.
PARAMETERS = MUSCLE_PARAMETERS
DEFAULT_FIT = ("bending", "length_scale")
_STIFFNESS = tuple(p for p in PARAMETERS if p != "length_scale")
#: Search bounds of each parameter (values, SI): wide, but away from a singular A.
_BOUNDS = {"bending": (1e-7, 1e-2), "shear": (1e-2, 1e3), "torsion": (0.0, 1e-2), "length_scale": (0.5, 2.0)}


class CalibrationError(ValueError):
    """The data or the request cannot give a calibration (no tags, no layout, unknown
    parameter names, too few steps)."""


@dataclass(frozen=True)
class TagStep:
    """One steady pressure step as measured: gauge pressures (n,) [Pa]; ids (K,) of the
    layout tags seen; their median positions (K, 3) [m] in the arm base frame; label: where
    it comes from (e.g. "bag#3")."""

    pressures: np.ndarray
    ids: np.ndarray
    positions: np.ndarray
    label: str = ""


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
    from the Gauss-Newton covariance at the optimum; muscle: the calibrated MuscleSpec;
    steps: per step (the steps whose twist could be fitted); rms [m]: tag RMS over the
    training steps after the fit; notes: what was left out and why."""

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

    @property
    def calibrated_arm(self) -> ArmModel:
        return self.arm.with_muscle(self.muscle)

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
        raise CalibrationError(f"unknown parameter(s) {', '.join(map(repr, unknown))} to fit (choose from {', '.join(PARAMETERS)})")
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
    """The same arm with its muscle changed by ``values`` (see :func:`calibrated_muscle`),
    e.g. a truth arm for synthetic data: ``apply_parameters(arm, {"bending": 1.4e-4,
    "length_scale": 1.03})``."""
    return arm.with_muscle(calibrated_muscle(arm.spec.muscle, values))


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
    progress: bool = False,
) -> Calibration:
    """Fit the ``fit`` parameters of ``arm``'s muscle to the tag steps (module doc).

    steps: TagStep per steady pressure step (positions in the arm base frame). holdout:
    share of the steps held out (seeded by ``seed``) to report errors on data the fit did
    not see. loss_scale [m]: the soft_l1 scale, about the tag noise of a median. Steps whose
    twist cannot be fitted (fewer than two tags with s > 0) are left out with a note.
    Raises CalibrationError.
    """
    if arm.tags is None:
        raise CalibrationError(f"arm {arm.name!r} has no tag layout ('tags:' in its arm file): calibration needs the tags' mounts")
    names = parse_fit(fit)
    notes: list[str] = []
    nominal = muscle_parameters(arm.spec.muscle)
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
        raise CalibrationError(f"too few steps: none of the {len(steps)} step(s) has tags enough to fit a twist")
    held = _split(len(usable), holdout, seed, len(names))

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

    def twists(values: Mapping[str, float]) -> np.ndarray:
        model = arm.with_stiffness(**{n: values[n] for n in _STIFFNESS})
        return values["length_scale"] * (L @ model.twist_map.T)

    def tag_errors(xi: np.ndarray, select: np.ndarray) -> np.ndarray:
        """(m, 3) model minus measured positions of the sightings ``select``."""
        g = arm.tag_poses(xi)  # (S, K, 4, 4)
        return g[rows[select], cols[select], :3, 3] - meas[select]

    # Optimised in units of a reference per parameter (torsion's nominal 0 has none of its
    # own: it shares bending's, the same kind of m^2 quantity).
    ref = {n: (nominal[n] if nominal[n] > 0 else nominal["bending"]) for n in names}
    lower = np.array([_BOUNDS[n][0] / ref[n] for n in names])
    upper = np.array([_BOUNDS[n][1] / ref[n] for n in names])
    train = ~held[rows]
    evaluations = 0

    def unpack(x) -> dict[str, float]:
        return nominal | {n: float(v * ref[n]) for n, v in zip(names, x)}

    def residual(x) -> np.ndarray:
        return tag_errors(twists(unpack(x)), train).ravel()

    with _progress(None, "calibrating", progress) as bar:

        def counted(x):
            nonlocal evaluations
            evaluations += 1
            bar.update(1)
            return residual(x)

        x0 = np.clip(np.array([nominal[n] / ref[n] for n in names]), lower, upper)
        result = least_squares(
            counted, x0, bounds=(lower, upper), method="trf", x_scale="jac", loss="soft_l1", f_scale=loss_scale,
            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200,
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
    J = np.stack([(residual(result.x + e) - residual(result.x - e)) / (2 * e[j]) for j, e in enumerate(np.diag(h))], axis=1)
    J = J / np.array([ref[n] for n in names])
    dof = r.size - len(names)
    cov = (r @ r / dof) * np.linalg.pinv(J.T @ J) if dof > 0 else np.full((len(names),) * 2, np.nan)
    errors = {n: float(math.sqrt(max(cov[j, j], 0.0))) for j, n in enumerate(names)}
    # relative to the value, or to the reference for a value near 0 (torsion)
    vague = [n for n in names if not errors[n] < 0.25 * (abs(values[n]) if abs(values[n]) > 0.01 * ref[n] else ref[n])]
    if vague:
        # e.g. shear with bending on one-muscle sweeps: both mainly set how far the arm bends
        notes.append(f"poorly determined by these data (1 sigma above 25 %): {', '.join(vague)}; fit fewer parameters or record more varied steps")

    # Before / after, per step.
    xi_nom, xi_cal = twists(nominal), twists(values)
    results = []
    for k, st in enumerate(usable):
        sel = rows == k
        rms = [float(np.sqrt(np.mean(np.sum(tag_errors(xi, sel) ** 2, axis=1)))) if sel.any() else math.nan for xi in (xi_nom, xi_cal)]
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
    muscle = calibrated_muscle(arm.spec.muscle, {n: values[n] for n in names}, name=f"{arm.spec.muscle.name}_calibrated")
    train_rms = float(np.sqrt(np.mean(np.sum(tag_errors(xi_cal, train) ** 2, axis=1))))
    return Calibration(arm, names, nominal, values, errors, muscle, results, holdout, seed, train_rms, evaluations, notes)


def muscle_yaml(cal: Calibration, bags: Sequence[str | Path] = (), command: str = "", date: datetime.date | None = None) -> str:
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
        "Bags: " + (", ".join(str(b) for b in bags) or "(given as data)") + f"; {len(cal.steps)} steady steps.",
        "Fitted (least squares on the tag position residuals, soft_l1), nominal -> calibrated +- 1 sigma:",
        *[f"  {n}: {cal.nominal[n]!r} -> {cal.values[n]!r} +- {cal.standard_errors[n]:.3g}" for n in cal.fit],
        "length_scale k scales the free-contraction curve, l(p) -> k l(p): the coefficients below are k times the nominal ones.",
        f"Held out (seed {cal.seed}, share {cal.holdout}): {held['steps']} steps: " + (errs(held) if held["steps"] else "none"),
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
            "source": (c.source + "; " if c.source else "") + (f"lengths scaled by {cal.values['length_scale']!r} (cctm-calibrate)" if "length_scale" in cal.fit else ""),
        },
    }
    body = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200)
    return "".join(f"# {line}\n" for line in header) + body


# ------------------------------------------------------------------------------- CLI


def _steps_of_bags(bags, arm_config, args) -> tuple[ArmModel, list[TagStep], list[str]]:
    from .bag.errors import BagError
    from .bag.evaluate import read_bag_steps
    from .lie import pose_from_xyz_rpy

    extrinsic = None if args.extrinsic is None else pose_from_xyz_rpy(args.extrinsic)
    arm = None if arm_config is None else ArmModel.from_yaml(arm_config)
    if arm is not None and arm.tags is None:
        raise CalibrationError(f"arm {arm.name!r} ({arm.spec.source}) has no tag layout ('tags:' in its arm file): calibration needs the tags' mounts")
    steps, notes = [], []
    for bag in bags:
        m = read_bag_steps(bag, arm, namespace=args.namespace, base_transform=extrinsic, progress=args.progress)
        if arm is None:
            arm = m.arm
            if arm.tags is None:
                raise CalibrationError(f"arm {arm.name!r} ({arm.spec.source}) has no tag layout ('tags:' in its arm file): calibration needs the tags' mounts")
        if not m.recording.has_tags:
            raise CalibrationError(f"{bag}: no usable tag observations on {m.recording.tags_topic}: nothing to calibrate against")
        if not m.recording.layout_tags:
            raise BagError(f"{bag}: its tags give arc positions (backbone tags); calibration needs tags of the arm's layout (ids, empty arc_positions)")
        notes += [f"{Path(bag).name}: {n}" for n in m.notes if n.startswith("camera") or "ignored" in n]
        for k, med in enumerate(m.medians):
            if med is not None:
                steps.append(TagStep(m.steps[k].pressures, med.ids, med.poses[:, :3, 3], f"{Path(bag).name}#{k}"))
    return arm, steps, notes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="cctm-calibrate", description="Fit muscle parameters to recorded tags and write a calibrated muscle YAML (offline).")
    ap.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bag directories (or .mcap files) with pressures and layout tags")
    ap.add_argument("--arm", metavar="ARM_YAML", help="arm config with a tag layout: a path, package://<pkg>/<path> or an installed arm's name "
                                                      "(default: the one named in the first bag's metadata)")
    ap.add_argument("-o", "--output", required=True, metavar="MUSCLE_YAML", help="calibrated muscle YAML to write")
    ap.add_argument("--fit", default=",".join(DEFAULT_FIT), help=f"parameters to fit, comma-separated, of {','.join(PARAMETERS)} (default {','.join(DEFAULT_FIT)})")
    ap.add_argument("--holdout", type=float, default=0.3, help="share of the steps held out to report errors on (default 0.3)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the held-out draw (default 0)")
    ap.add_argument("--plots", metavar="DIR", help="write model-vs-measured PNGs, before and after, into DIR")
    ap.add_argument("--namespace", metavar="NS", help="the arm's namespace in the bags (default: the only one)")
    ap.add_argument("--extrinsic", type=float, nargs=6, metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"), help="known camera pose in the arm base frame (default: estimated per bag from the base tag)")
    ap.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    args = ap.parse_args(argv)
    from .bag.errors import BagError

    try:
        names = parse_fit(args.fit)
        arm, steps, notes = _steps_of_bags(args.bags, args.arm, args)
        cal = calibrate(arm, steps, names, holdout=args.holdout, seed=args.seed, progress=args.progress)
        cal.notes[:0] = notes
        command = "cctm-calibrate " + " ".join(argv if argv is not None else sys.argv[1:])
        text = muscle_yaml(cal, args.bags, command)
        out = Path(args.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        files = []
        if args.plots:
            from .bag.plots import plot_calibration

            files = plot_calibration(cal, args.plots)
    except (CalibrationError, BagError, ConfigError, ValueError) as exc:
        print(f"cctm-calibrate: error: {exc}", file=sys.stderr)
        return 2
    print(f"arm {arm.name}: {len(cal.steps)} steps from {len(args.bags)} bag(s), {cal.evaluations} model evaluations")
    for n in cal.fit:
        print(f"  {n:<13} {cal.nominal[n]:<12.6g} -> {cal.values[n]:.6g} +- {cal.standard_errors[n]:.2g}")
    for label, held in (("held out", True), ("fitted", False)):
        e = cal.errors(held)
        if e["steps"]:
            print(
                f"  {label:<9} {e['steps']:>3} steps: tip error/L {100 * e['nominal_tip_error']:.2f} % -> {100 * e['calibrated_tip_error']:.2f} %,"
                f" tag RMS {1e3 * e['nominal_tag_rms']:.1f} -> {1e3 * e['calibrated_tag_rms']:.1f} mm"
            )
    for n in cal.notes:
        print(f"note: {n}")
    print(f"wrote {out}" + (f"; plots: {', '.join(str(f) for f in files)}" if files else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
