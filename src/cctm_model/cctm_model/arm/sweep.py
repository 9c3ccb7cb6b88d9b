"""Offline pressure sweeps: one muscle at a time from 0 to p_max, as in the paper's experiments.

python -m cctm_model.cli.sweep config/arms/helical_50mm.yaml --steps 5 --plot out/helical.png
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..kinematics.backbone import backbone_shape
from .single_section import ArmModel

__all__ = ["one_at_a_time", "sweep_table", "plot_backbones"]


def one_at_a_time(arm: ArmModel, steps: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """-> (muscle index (M,), gauge pressures (M, n) [Pa]): each muscle 0..p_max in ``steps``
    equal steps with the others at p_min."""
    p_min, p_max = arm.pressure_limits
    levels = np.linspace(p_min, p_max, steps + 1)
    n = arm.n_actuators
    index = np.repeat(np.arange(n), levels.size)
    pressures = np.full((index.size, n), p_min)
    pressures[np.arange(index.size), index] = np.tile(levels, n)
    return index, pressures


def sweep_table(arm: ArmModel, steps: int = 5) -> list[dict]:
    """One row per configuration of :func:`one_at_a_time`, model quantities in SI units."""
    index, pressures = one_at_a_time(arm, steps)
    # Batched: one matrix product per section for the whole sweep. The shape and twist of a
    # row are those of the swept muscle's section (the only section of a one-section arm).
    X = arm.section_twists(pressures)
    owner = np.array([s.index for s in arm.sections for _ in range(s.n_actuators)])
    xi = X[np.arange(len(index)), owner[index]]
    shape = backbone_shape(xi)
    tips = arm.tip_pose_for_pressures(pressures)[:, :3, 3]
    return [
        {
            "muscle": arm.actuator_names[i],
            "pressure": float(pressures[k, i]),
            "arc_length": float(shape.arc_length[k]),
            "curvature": float(shape.curvature[k]),
            "bending_plane_angle": float(shape.bending_plane_angle[k]),
            "torsion": float(shape.torsion[k]),
            "tip": tips[k],
            "twist": xi[k],
        }
        for k, i in enumerate(index)
    ]


def format_table(arm: ArmModel, rows: list[dict]) -> str:
    head = (
        f"{'muscle':>6} {'p [kPa]':>8} {'length [m]':>10} {'bend [rad]':>10} {'plane [rad]':>11} "
        f"{'torsion [rad]':>13}   tip [m]"
    )
    lines = [f"arm {arm.name} ({arm.n_actuators} muscles)", head]
    for r in rows:
        tip = " ".join(f"{x:+.4f}" for x in r["tip"])
        lines.append(
            f"{r['muscle']:>6} {r['pressure'] / 1e3:8.1f} {r['arc_length']:10.4f} {r['curvature']:10.4f} "
            f"{r['bending_plane_angle']:11.4f} {r['torsion']:13.4f}   {tip}"
        )
    return "\n".join(lines)


def plot_backbones(arms: list[ArmModel], path: str | Path, steps: int = 4, num: int = 40) -> Path:
    """PNG of each arm's backbone (solid) and muscle centre-lines (thin) over the sweep."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncols = min(3, len(arms))
    nrows = -(-len(arms) // ncols)
    fig = plt.figure(figsize=(4.6 * ncols, 4.4 * nrows))
    for j, arm in enumerate(arms):
        ax = fig.add_subplot(nrows, ncols, j + 1, projection="3d")
        index, pressures = one_at_a_time(arm, steps)
        pts = arm.backbone_poses_for_pressures(pressures, num)[..., :3, 3]
        X = arm.section_twists(pressures)
        lines = arm.actuator_centerlines(X if arm.n_sections > 1 else X[:, 0], num)
        cmap = plt.get_cmap("viridis")
        p_max = arm.pressure_limits[1]
        for k in range(len(index)):
            c = cmap(pressures[k].max() / p_max)
            ax.plot(pts[k, :, 0], pts[k, :, 1], pts[k, :, 2], color=c, lw=1.8)
            for m in range(arm.n_actuators):
                ax.plot(*lines[k, m].T, color=c, lw=0.4, alpha=0.5)
        ax.set_title(f"{arm.name}\none muscle at a time, 0-{p_max / 1e3:.0f} kPa", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        lim = 0.3 * arm.n_sections
        ax.set_xlim(0, 0.46 * arm.n_sections)
        ax.set_ylim(-lim, lim)
        ax.set_zlim(-lim, lim)
        ax.view_init(elev=25, azim=-60)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
