"""The model side of a calibration's residuals: the model tag poses of the steps for given
parameter values, on the unloaded arm or on the loaded backbone, and the sightings they are
compared with."""

from __future__ import annotations

from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from ..arm.single_section import ArmModel
from ..estimation.tag_fit import FitError
from ..lie.se3 import se3_inverse
from ..statics.loaded import interpolate_poses
from .parameters import STIFFNESS_PARAMETERS, arm_with_geometry

if TYPE_CHECKING:
    from .result import TagStep

__all__ = ["LOADED_NODES", "TagModel", "LoadedTags", "model_twist"]

#: Nodes of each loaded solve (tags between nodes interpolated on SE(3)).
LOADED_NODES = 50


class TagModel:
    """The model side of the residuals: the model tag poses of the steps for given parameter
    values (unloaded: the twists k A^+ D l(p) of the stiffness; loaded: :class:`LoadedTags`),
    on the arm with the values' geometry, and the sightings they are compared with: every
    (step, tag) with s > 0, as ``rows`` (step) and ``cols`` (layout index) into the tag
    poses, ``meas`` (m, 3) [m] in the nominal base frame. ``base_aligned``: that frame came
    from the layout's base tag (T = g_base inv(measured)), so a geometry that moves the base
    tag's mount moves the measured frame with it: p -> g_base' g_base^-1 p
    (:meth:`measured`); False for a known extrinsic."""

    def __init__(
        self, arm: ArmModel, usable: Sequence[TagStep], tip_masses: Sequence[float], gravity,
        base_aligned: bool = True,
    ):  # fmt: skip
        self.arm, self.steps, self.n_steps = arm, list(usable), len(usable)
        moving = {m.id for m in arm.tags.markers if m.s > 0}
        order = {i: j for j, i in enumerate(arm.tags.ids)}
        rows, cols, meas = [], [], []
        for k, st in enumerate(usable):
            for i, p in zip(st.ids.tolist(), st.positions):
                if i in moving:
                    rows.append(k), cols.append(order[i]), meas.append(p)
        self.rows, self.cols, self.meas = np.array(rows), np.array(cols), np.array(meas)
        P = np.array([st.pressures for st in usable])
        self.lengths = arm.free_lengths(P)  # (S, n) nominal free lengths [m]; k l(p) is linear in k
        self.loaded = None if gravity is None else LoadedTags(arm, self.lengths, tip_masses, gravity)
        base = arm.tags.base
        self.base_k = order[base] if base_aligned and base is not None else None
        self._cached: tuple | None = None

    def arm_at(self, values: Mapping[str, float]) -> ArmModel:
        """The arm with the geometry of ``values`` (the last one kept: a fit asks repeatedly)."""
        key = tuple(sorted((k, float(v)) for k, v in values.items()))
        if self._cached is None or self._cached[0] != key:
            self._cached = (key, arm_with_geometry(self.arm, values))
        return self._cached[1]

    def twists(self, values: Mapping[str, float]) -> np.ndarray:
        """(S, 6) unloaded twists of the steps at ``values``."""
        model = self.arm_at(values).with_stiffness(**{n: values[n] for n in STIFFNESS_PARAMETERS})
        return values["length_scale"] * (self.lengths @ model.twist_map.T)

    def tags(self, values: Mapping[str, float], which: np.ndarray | None = None) -> np.ndarray:
        """(S, K, 4, 4) model tag poses of the steps ``which`` (bool (S,), default all; the
        others NaN when loaded)."""
        if self.loaded is None:
            return self.arm_at(values).tag_poses(self.twists(values))
        which = np.ones(self.n_steps, dtype=bool) if which is None else which
        return self.loaded(values, which, self.arm_at(values))

    def measured(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """(m, 3) the measured positions [m] in the base frame of the values' geometry."""
        if values is None or self.base_k is None:
            return self.meas
        arm = self.arm_at(values)
        if arm is self.arm:
            return self.meas
        C = arm.tag_mounts[self.base_k] @ se3_inverse(self.arm.tag_mounts[self.base_k])
        return self.meas @ C[:3, :3].T + C[:3, 3]

    def tag_errors(self, G: np.ndarray, select: np.ndarray, values: Mapping[str, float] | None = None):
        """(m, 3) model (tag poses G (S, K, 4, 4)) minus measured positions of the sightings
        ``select`` (in the frame of the values' geometry)."""
        return G[self.rows[select], self.cols[select], :3, 3] - self.measured(values)[select]


class LoadedTags:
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

    def __call__(self, values: Mapping[str, float], which: np.ndarray, arm: ArmModel | None = None):
        """(S, K, 4, 4) of the steps ``which`` on ``arm`` (default: the nominal geometry)."""
        arm = self.arm if arm is None else arm
        stiffness = {n: values[n] for n in (*STIFFNESS_PARAMETERS, "axial_stiffness")}
        base = arm.with_stiffness(**stiffness).with_masses(mass=values["mass"])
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
            out[k] = interpolate_poses(sol.poses, self.s) @ arm.tag_mounts
        return out


def model_twist(arm: ArmModel, step: TagStep, G: np.ndarray, start: np.ndarray) -> np.ndarray:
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
