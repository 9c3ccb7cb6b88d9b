"""PNG plots of an :class:`~cctm_model.bag.compare.Evaluation`, in the style of the paper
(matplotlib, Agg backend: no display needed).

- curvature.png: length-scaled curvature over the inflated muscle's pressure, model dashed,
  measured solid with markers, one colour per inflated muscle (for a multi-section arm,
  the own curvature of the section(s) of the inflated muscle);
- tip_error.png: tip error normalised by the arm length over pressure (with strain="linear"
  also against the linear-strain fit's tip, dashed);
- backbones.png: model (dashed) and measured (solid, tags as markers) backbones (through
  all sections) at a few pressures, in the two projections x-y and x-z of the arm's base frame.

And of a calibration result (``cctm-calibrate --plots``):
calibration_curvature.png and calibration_tip_error.png, the nominal (dashed) and the
calibrated (solid) model against the measurement, held-out steps drawn hollow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..calibration.parameters import scalars_of

__all__ = ["plot_curvature", "plot_tip_error", "plot_backbones", "plot_calibration"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _series(ev):
    """{label: [(pressure of that muscle [Pa], step), ...]} sorted by pressure; a step at rest
    starts every single-muscle series (the paper's curves start at 0 kPa)."""
    names = ev.arm.actuator_names
    rest = [s for s in ev.steps if s.inflated == "none"]
    out: dict[str, list] = {}
    for s in ev.steps:
        if s.inflated == "none":
            continue
        members = s.inflated.split("+")
        x = max(s.pressures[names.index(m)] for m in members)
        out.setdefault(s.inflated, []).append((x, s))
    for label, items in out.items():
        if "+" not in label and rest:
            # the rest step just before this muscle's sweep (else the nearest one)
            first = min(st.t_start for _, st in items)
            before = [r for r in rest if r.t_end <= first]
            r = before[-1] if before else min(rest, key=lambda r: abs(r.t_start - first))
            items.append((r.pressures[names.index(label)], r))
        items.sort(key=lambda t: t[0])
    if not out and rest:
        out["none"] = [(float(np.max(r.pressures)), r) for r in rest]
    return out


def _title(ev, what: str) -> str:
    return f"{ev.arm.name}: {what}" + ("" if ev.has_tags else " (model only: no tag observations)")


def plot_curvature(ev, path: str | Path) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colors = plt.get_cmap("tab10")
    # A multi-section arm: per series the curvature of the section(s) of the inflated muscles.
    multi = ev.arm.n_sections > 1
    j = 0
    for label, items in sorted(_series(ev).items()):
        x = np.array([p for p, _ in items]) / 1e3
        if multi:
            members = set(label.split("+"))
            sections = [
                (k, sec.name)
                for k, sec in enumerate(ev.arm.sections)
                if members & set(sec.actuator_names) or label == "none"
            ]
        else:
            sections = [(0, None)]
        for k, sec in sections:
            c = colors(j % 10)
            j += 1
            name = label if sec is None else f"{label} ({sec})"
            model = [s.model_curvature if sec is None else s.model_section_curvature[k] for _, s in items]
            ax.plot(x, model, "--", color=c, label=f"{name} model")
            if ev.has_tags:
                measured = [
                    s.measured_curvature if sec is None else s.measured_section_curvature[k] for _, s in items
                ]
                ax.plot(x, measured, "-o", color=c, ms=4, label=f"{name} measured")
    ax.set_xlabel("pressure of the inflated muscle [kPa]")
    ax.set_ylabel("length-scaled curvature [rad]")
    ax.set_title(_title(ev, "curvature"))
    ax.grid(True, alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7 if multi else 8, ncol=2 if multi else 1)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_tip_error(ev, path: str | Path) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colors = plt.get_cmap("tab10")
    if ev.has_tags:
        for j, (label, items) in enumerate(sorted(_series(ev).items())):
            x = np.array([p for p, _ in items]) / 1e3
            ax.plot(
                x,
                [100 * s.normalized_tip_error for _, s in items],
                "-o",
                color=colors(j % 10),
                ms=4,
                label=label,
            )
            if ev.strain == "linear":  # the same steps against the linear-strain fit's tip
                ax.plot(
                    x,
                    [100 * s.normalized_linear_tip_error for _, s in items],
                    "--s",
                    color=colors(j % 10),
                    ms=3,
                    label=f"{label} (linear strain)",
                )
        ax.axhline(10.0, color="0.5", lw=0.8, ls=":", label="10 % (paper's bound)")
        ax.legend(fontsize=8)
    else:
        ax.text(
            0.5,
            0.5,
            "no tag observations in the bag:\nno measured tip",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
    ax.set_xlabel("pressure of the inflated muscle [kPa]")
    ax.set_ylabel("tip error / arm length [%]")
    ax.set_title(_title(ev, "normalised tip error"))
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _pick_steps(ev, per_series: int = 2, limit: int = 8):
    """A few steps: the rest step, and per muscle the highest and a middle pressure."""
    chosen = [s for s in ev.steps if s.inflated == "none"][:1]
    for _, items in sorted(_series(ev).items()):
        steps = [s for _, s in items if s.inflated != "none"]
        picks = [steps[-1], steps[len(steps) // 2]] if steps else []
        for s in picks[:per_series]:
            if s not in chosen:
                chosen.append(s)
    return chosen[:limit]


def plot_backbones(ev, path: str | Path, num: int = 40) -> Path:
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.6))
    colors = plt.get_cmap("viridis")
    picks = _pick_steps(ev)
    handles = []
    for j, s in enumerate(picks):
        c = colors(j / max(1, len(picks) - 1))
        model = ev.arm.backbone_poses(s.model_twist, num)[:, :3, 3]
        label = f"{s.inflated}: " + "/".join(f"{p / 1e3:.0f}" for p in s.pressures) + " kPa"
        measured = None
        if ev.has_tags and np.all(np.isfinite(s.measured_twist)):
            measured = ev.arm.backbone_poses(s.measured_twist, num)[:, :3, 3]
        for k, (ax, (a, b)) in enumerate(zip(axes, ((0, 1), (0, 2)))):
            (line,) = ax.plot(model[:, a], model[:, b], "--", color=c, lw=1.3)
            if measured is not None:
                (line,) = ax.plot(measured[:, a], measured[:, b], "-", color=c, lw=1.6)
                if s.measured_tags is not None:
                    ax.plot(s.measured_tags[:, a], s.measured_tags[:, b], "o", color=c, ms=4)
            if k == 0:
                line.set_label(label)
                handles.append(line)
    for ax, ylabel, title in zip(axes, ("y [m]", "z [m]"), ("top (x-y)", "side (x-z)")):
        ax.set_xlabel("x [m]")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    style = "model dashed, measured solid, tags o" if ev.has_tags else "model"
    fig.suptitle(_title(ev, f"backbones ({style})"))
    fig.tight_layout(rect=(0, 0.12 if handles else 0, 1, 1))
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=min(4, len(handles)), fontsize=7, frameon=False)
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _calibration_series(cal, tolerance: float = 3000.0):
    """{inflated muscle(s): [CalibratedStep, ...] by pressure}; x is the highest pressure of the
    inflated muscles [Pa] (rest steps, at p_min: 'none')."""
    lo = cal.arm.pressure_limits[0]
    out: dict[str, list] = {}
    for r in cal.steps:
        p = r.step.pressures
        label = "+".join(a for a, x in zip(cal.arm.actuator_names, p) if x > lo + tolerance) or "none"
        out.setdefault(label, []).append(r)
    for items in out.values():
        items.sort(key=lambda r: float(np.max(r.step.pressures)))
    return out


def plot_calibration(cal, out_dir: str | Path) -> list[Path]:
    """calibration_curvature.png (length-scaled curvature: measured markers, nominal model
    dashed, calibrated solid), calibration_tip_error.png (tip error / length, nominal dashed,
    calibrated solid) and calibration_tag_rms.png (the tag RMS the calibration is judged by,
    nominal dashed, calibrated solid, each step's floor as markers) over the inflated muscle's
    pressure; held-out steps hollow."""
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    colors = plt.get_cmap("tab10")
    series = sorted(_calibration_series(cal).items())

    def curvature(xi) -> float:
        return float(cal.arm.shape(xi).curvature)

    def tip_error(r, which: str) -> float:
        return 100 * getattr(r, f"{which}_tip_error") / r.arm_length

    def figure(name: str, ylabel: str, nominal, calibrated, measured=None) -> Path:
        fig, ax = plt.subplots(figsize=(6.8, 4.6))
        for j, (label, items) in enumerate(series):
            c = colors(j % 10)
            x = np.array([np.max(r.step.pressures) for r in items]) / 1e3
            held = np.array([r.held_out for r in items])
            y_nom, y_cal = np.array([nominal(r) for r in items]), np.array([calibrated(r) for r in items])
            ax.plot(x, y_nom, "--", color=c, lw=1.2, label=f"{label} nominal")
            ax.plot(x, y_cal, "-", color=c, lw=1.6, label=f"{label} calibrated")
            points = y_cal if measured is None else np.array([measured(r) for r in items])
            ax.plot(
                x[~held],
                points[~held],
                "o",
                color=c,
                ms=5,
                label=f"{label} {'measured' if measured else 'fitted steps'}",
            )
            if held.any():
                ax.plot(x[held], points[held], "o", mfc="none", color=c, ms=7, label=f"{label} held out")
        ax.set_xlabel("pressure of the inflated muscle [kPa]")
        ax.set_ylabel(ylabel)
        fitted = ", ".join(f"{n} {cal.values[n]:.4g}" for n in scalars_of(cal.fit)) or "nothing fitted"
        ax.set_title(f"{cal.arm.name}: nominal (dashed) and calibrated (solid) model\n{fitted}", fontsize=9)
        ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return path

    return [
        figure(
            "calibration_curvature.png", "length-scaled curvature [rad]",
            lambda r: curvature(r.nominal_twist), lambda r: curvature(r.calibrated_twist),
            lambda r: curvature(r.measured_twist),
        ),
        figure(
            "calibration_tip_error.png", "tip error / arm length [%]",
            lambda r: tip_error(r, "nominal"), lambda r: tip_error(r, "calibrated"),
        ),
        # the figure the calibration is judged by; the markers: each step's own best twist
        figure(
            "calibration_tag_rms.png", "tag RMS, model vs measured [mm] (markers: floor)",
            lambda r: 1e3 * r.nominal_tag_rms, lambda r: 1e3 * r.calibrated_tag_rms,
            lambda r: 1e3 * r.floor_tag_rms,
        ),
    ]  # fmt: skip
