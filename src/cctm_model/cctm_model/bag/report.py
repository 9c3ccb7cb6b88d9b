"""The report of an evaluation: the printed table, summary.csv and the report folder.

The folder holds summary.csv (one row per step, SI units), summary.txt (the table) and, with
plots, curvature.png, tip_error.png and backbones.png (plots.py). An evaluation with
``strain="linear"`` (cctm-eval --strain linear) adds the linear-strain fit's tip figures:
columns at the end of the table and of summary.csv, and a second summary line; without it
the report is as it was.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .compare import Evaluation

__all__ = [
    "LEVEL_COLUMNS",
    "LINEAR_COLUMNS",
    "SUMMARY_HEADER",
    "format_table",
    "summary_line",
    "linear_summary_line",
    "write_csv",
    "write_report",
]

#: summary.csv's last columns, appended after the older ones (write_csv)
LEVEL_COLUMNS = ["level", "visit", "visits", "visit_spread_m"]

#: summary.csv's columns of the linear-strain fit, after LEVEL_COLUMNS (strain="linear" only)
LINEAR_COLUMNS = [
    "linear_tip_x_m",
    "linear_tip_y_m",
    "linear_tip_z_m",
    "linear_tip_error_m",
    "linear_normalized_tip_error",
    "linear_fit_rms_m",
]

SUMMARY_HEADER = f"{'arm':<16} {'steps':>5} {'mean tip err/L':>15} {'max tip err/L':>14}"


def summary_line(ev: Evaluation) -> str:
    """arm, steps, mean and max normalised tip error (the row under SUMMARY_HEADER)."""
    e = ev.normalized_tip_error
    if ev.has_tags and e.size and np.any(np.isfinite(e)):
        mean, worst = f"{100 * np.nanmean(e):.2f} %", f"{100 * np.nanmax(e):.2f} %"
    else:
        mean = worst = "n/a (model only)" if not ev.has_tags else "n/a"
    return f"{ev.arm.name:<16} {len(ev.steps):>5} {mean:>15} {worst:>14}"


def linear_summary_line(ev: Evaluation) -> str:
    """The row under summary_line of the linear-strain fit's tips (strain="linear"):
    '(linear strain)', steps, mean and max normalised linear tip error."""
    e = ev.normalized_linear_tip_error
    if ev.has_tags and e.size and np.any(np.isfinite(e)):
        mean, worst = f"{100 * np.nanmean(e):.2f} %", f"{100 * np.nanmax(e):.2f} %"
    else:
        mean = worst = "n/a"
    return f"{'(linear strain)':<16} {len(ev.steps):>5} {mean:>15} {worst:>14}"


def _outliers(s) -> str:
    """The ids the step's fit rejected, '+'-joined, or '-'."""
    return "+".join(str(i) for i in s.outliers) or "-"


def _visit(s) -> str:
    """'2/3' (the second of the level's 3 visits), 'all 3' (3 visits pooled)."""
    return f"all {s.visits}" if s.visit == 0 else f"{s.visit}/{s.visits}"


def format_table(ev: Evaluation) -> str:
    """Per-step table (kPa, rad, mm, %; fit rms: RMS tag residual of the fitted twist;
    outliers: tag ids its robust fit rejected; when a level was visited in several steps,
    also the step's level, its visit (2/3: the second of 3; all 3: 3 visits pooled) and the
    spread between the level's visits; with strain="linear", last, the linear-strain fit's
    tip error, over L and its fit rms), then what was skipped, the notes and the summary
    line (with strain="linear" a second one, of the linear tips)."""
    names = ev.arm.actuator_names
    sections = [sec.name for sec in ev.arm.sections] if ev.arm.n_sections > 1 else []
    head = f"{'step':>4} {'inflated':>9} " + " ".join(f"{'p_' + a + ' kPa':>10}" for a in names)
    if sections:  # per section: curvature model / measured, twist error |dv| [mm], |dw| [rad]
        head += "".join(
            f" {sec[:6] + ' k mod':>12} {sec[:6] + ' k meas':>13}"
            f" {sec[:6] + ' dv mm':>12} {sec[:6] + ' dw':>9}"
            for sec in sections
        )
    else:
        head += f" {'kappa mod':>9} {'kappa meas':>10} {'tau mod':>8} {'tau meas':>8}"
    head += f" {'tip err mm':>10} {'err/L %':>8} {'fit rms mm':>10} {'outliers':>8}"
    repeated = ev.repeated_levels
    if repeated:
        head += f" {'level':>5} {'visit':>7} {'spread mm':>9}"
    linear = ev.strain == "linear"
    if linear:
        head += f" {'lin tip err mm':>14} {'lin err/L %':>11} {'lin rms mm':>10}"
    lines = [
        f"arm {ev.arm.name} ({ev.arm.spec.source or 'inline'}), "
        f"namespace {ev.namespace or '/'}, bag {ev.bag}",
        head,
    ]
    for s in ev.steps:
        if sections:
            shape = "".join(
                f" {km:12.4f} {kf:13.4f} {1e3 * dv:12.3f} {dw:9.4f}"
                for km, kf, dv, dw in zip(
                    s.model_section_curvature,
                    s.measured_section_curvature,
                    s.section_twist_error_v,
                    s.section_twist_error_w,
                )
            )
        else:
            shape = (
                f" {s.model_curvature:9.4f} {s.measured_curvature:10.4f}"
                f" {s.model_torsion:8.4f} {s.measured_torsion:8.4f}"
            )
        lines.append(
            f"{s.index:>4} {s.inflated:>9} "
            + " ".join(f"{p / 1e3:10.1f}" for p in s.pressures)
            + shape
            + f" {1e3 * s.tip_error:10.2f} {100 * s.normalized_tip_error:8.2f}"
            + f" {1e3 * s.fit_rms:10.2f} {_outliers(s):>8}"
            + (f" {s.level:>5} {_visit(s):>7} {1e3 * s.visit_spread:9.2f}" if repeated else "")
            + (
                f" {1e3 * s.linear_tip_error:14.2f} {100 * s.normalized_linear_tip_error:11.2f}"
                f" {1e3 * s.linear_fit_rms:10.2f}"
                if linear
                else ""
            )
        )
    lines.append(
        f"messages used {ev.messages_used}, skipped {ev.messages_skipped}"
        + (f", {ev.bytes_skipped} damaged bytes skipped" if ev.bytes_skipped else "")
        + f"; captures {ev.captures_total}"
        + (
            ", skipped: " + ", ".join(f"{n} {why}" for why, n in sorted(ev.captures_skipped.items()))
            if ev.captures_skipped
            else ""
        )
    )
    lines += [f"note: {n}" for n in ev.notes]
    lines += ["", SUMMARY_HEADER, summary_line(ev)] + ([linear_summary_line(ev)] if linear else [])
    return "\n".join(lines)


def write_csv(ev: Evaluation, path: str | Path) -> Path:
    """summary.csv: one row per step, SI units (Pa, rad, m, s). tag_rms_error_m: the model's
    tags against the measured medians; fit_rms_m: the fitted twist's; outlier_ids: tags its
    robust fit rejected (space-separated); outlier_observations: sightings far from their
    tag's median, left out of it (layout tags).

    A multi-section arm has no whole-arm curvature/torsion columns; per section <sec> instead
    <sec>_model_curvature_rad, <sec>_measured_curvature_rad, <sec>_model_torsion_rad,
    <sec>_measured_torsion_rad and its twist error <sec>_twist_error_v_m, _w_rad (norms of
    fitted - model); the tips are the whole chain's and arm_length_m the whole arm's.

    The last columns (after those above, whose names and order stay as they are): level, the
    step's pressure level (steps at one level within the step tolerance are its visits, in
    separate trials); visit, which visit of it the step is (1, 2, ... in time order; 0: all
    visits pooled, cctm-eval --group-levels); visits, how many steps visited the level;
    visit_spread_m, the spread between those visits (evaluate.visit_spread: the RMS distance
    between their median tags; NaN for a level visited once or without tags).

    With strain="linear" (cctm-eval --strain linear) LINEAR_COLUMNS come last: the
    linear-strain fit's tip (its backbone at s = 1) linear_tip_x/y/z_m, the model tip's error
    against it linear_tip_error_m, over the arm length linear_normalized_tip_error, and the
    fit's RMS tag residual linear_fit_rms_m (NaN where it was not fitted or failed)."""
    path = Path(path)
    names = ev.arm.actuator_names
    sections = [sec.name for sec in ev.arm.sections] if ev.arm.n_sections > 1 else []
    per_section = (
        "model_curvature_rad",
        "measured_curvature_rad",
        "model_torsion_rad",
        "measured_torsion_rad",
        "twist_error_v_m",
        "twist_error_w_rad",
    )
    shape_cols = (
        [f"{sec}_{c}" for sec in sections for c in per_section]
        if sections
        else ["model_curvature_rad", "model_torsion_rad"]
    )
    header = (
        ["arm", "step", "inflated", "captures", "used", "t_start_s", "t_end_s"]
        + [f"p_{a}_pa" for a in names]
        + shape_cols
        + ["model_tip_x_m", "model_tip_y_m", "model_tip_z_m"]
        + ([] if sections else ["measured_curvature_rad", "measured_torsion_rad"])
        + ["measured_tip_x_m", "measured_tip_y_m", "measured_tip_z_m"]
        + ["tip_error_m", "arm_length_m", "normalized_tip_error", "tag_rms_error_m"]
        + ["fit_rms_m", "outlier_ids", "outlier_observations"]
        + LEVEL_COLUMNS
        + (LINEAR_COLUMNS if ev.strain == "linear" else [])
    )
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for s in ev.steps:
            w.writerow(
                [ev.arm.name, s.index, s.inflated, s.captures, s.used, f"{s.t_start:.6f}", f"{s.t_end:.6f}"]
                + [repr(float(p)) for p in s.pressures]
                + _shape_row(s, sections)
                + [repr(float(x)) for x in s.model_tip]
                + ([] if sections else [repr(float(s.measured_curvature)), repr(float(s.measured_torsion))])
                + [repr(float(x)) for x in s.measured_tip]
                + [
                    repr(float(x))
                    for x in (s.tip_error, s.arm_length, s.normalized_tip_error, s.tag_rms_error)
                ]
                + [repr(float(s.fit_rms)), " ".join(str(i) for i in s.outliers), s.outlier_observations]
                + [s.level, s.visit, s.visits, repr(float(s.visit_spread))]
                + (_linear_row(s) if ev.strain == "linear" else [])
            )
    return path


def _linear_row(s) -> list[str]:
    """The LINEAR_COLUMNS of a step (NaN where it has no linear fit)."""
    tip = np.full(3, np.nan) if s.linear_tip is None else s.linear_tip
    return [
        repr(float(x)) for x in (*tip, s.linear_tip_error, s.normalized_linear_tip_error, s.linear_fit_rms)
    ]


def _shape_row(s, sections) -> list[str]:
    if not sections:
        return [repr(float(s.model_curvature)), repr(float(s.model_torsion))]
    cols = (
        s.model_section_curvature,
        s.measured_section_curvature,
        s.model_section_torsion,
        s.measured_section_torsion,
        s.section_twist_error_v,
        s.section_twist_error_w,
    )
    return [repr(float(c[k])) for k in range(len(sections)) for c in cols]


def write_report(ev: Evaluation, report_dir: str | Path, plots: bool = True) -> list[Path]:
    """Write the report folder (see the module doc); its files go into ``ev.files`` too."""
    out = Path(report_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_csv(ev, out / "summary.csv")]
    (out / "summary.txt").write_text(format_table(ev) + "\n")
    files.append(out / "summary.txt")
    if plots:
        from .plots import plot_backbones, plot_curvature, plot_tip_error

        files += [
            plot_curvature(ev, out / "curvature.png"),
            plot_tip_error(ev, out / "tip_error.png"),
            plot_backbones(ev, out / "backbones.png"),
        ]
    ev.files = files
    return files
