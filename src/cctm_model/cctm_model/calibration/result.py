"""What a calibration works on and gives: the measured steps (:class:`TagStep`), each step
against the nominal and the calibrated model (:class:`CalibratedStep`), and the whole
result (:class:`Calibration`); :func:`cctm_model.calibration.calibrate` makes them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..arm.single_section import ArmModel
from ..config import MuscleSpec
from .geometry import arm_with_geometry

__all__ = ["CalibratedStep", "Calibration", "TagStep"]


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
    floor_tag_rms: float = math.nan


@dataclass
class Calibration:
    """The result of :func:`calibrate`. nominal, values: {parameter: value} before and
    after (every parameter of PARAMETERS); standard_errors: {fitted parameter: 1 sigma}
    from the Gauss-Newton covariance at the optimum; muscle: the calibrated MuscleSpec (the
    fitted mass is in values, :attr:`calibrated_arm` carries both); steps: per step (the
    steps whose twist could be fitted); rms [m]: tag RMS over the training steps after the
    fit; notes: what was left out and why; gravity: (3,) [m/s^2] in the arm base frame of
    the loaded model, or None (unloaded); tip_masses: [kg] per step of ``steps``; requested:
    the parameters asked for (``fit`` holds those fitted, see :mod:`.selection`); selection:
    the subsets compared and their cross-validated tag RMS."""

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
    requested: tuple[str, ...] = ()
    selection: tuple = ()

    @property
    def loaded(self) -> bool:
        """The model tags came from the loaded equilibrium (gravity given)."""
        return self.gravity is not None

    @property
    def calibrated_arm(self) -> ArmModel:
        """The arm with the calibrated muscle, mass and geometry."""
        arm = self.arm.with_muscle(self.muscle).with_masses(mass=self.values["mass"])
        return arm_with_geometry(arm, self.values)

    def judgement(self) -> tuple[float, float, float, str]:
        """(nominal, calibrated, floor) tag RMS [m] the result is judged by, and on what: the
        held-out steps', or without held-out steps the training steps' (a weak judge: the
        fit saw them). The floor: each step's own best constant twist."""
        held = self.errors(held_out=True)
        if held["steps"]:
            e, on = held, f"{held['steps']} held-out steps"
        else:
            e, on = self.errors(held_out=False), "the fitted steps (none held out)"
        return e["nominal_tag_rms"], e["calibrated_tag_rms"], e["floor_tag_rms"], on

    @property
    def improved(self) -> bool:
        """Something was fitted and the judged tag RMS is lower than the nominal's."""
        nominal, calibrated, _, _ = self.judgement()
        return bool(self.fit) and calibrated < nominal

    def errors(self, held_out: bool = True) -> dict[str, float]:
        """Over the held-out (or the training) steps: mean normalised tip error [-] and tag
        RMS [m] before (nominal) and after (calibrated), and the floor's tag RMS (each step's
        own best constant twist); NaN without such steps."""
        chosen = [r for r in self.steps if r.held_out == held_out]
        out = {}
        for which in ("nominal", "calibrated"):
            tip = [getattr(r, f"{which}_tip_error") / r.arm_length for r in chosen]
            rms = [getattr(r, f"{which}_tag_rms") for r in chosen]
            out[f"{which}_tip_error"] = float(np.mean(tip)) if tip else math.nan
            # all tags of the steps alike: RMS of the per-step RMS weighted equally per step
            out[f"{which}_tag_rms"] = float(np.sqrt(np.mean(np.square(rms)))) if rms else math.nan
        floor = [r.floor_tag_rms for r in chosen]
        out["floor_tag_rms"] = float(np.sqrt(np.nanmean(np.square(floor)))) if floor else math.nan
        out["steps"] = len(chosen)
        return out
