"""The paper's figures: the exemplar's S signals, and z_ref of the collection trials.

Figures are drawn on matplotlib's Agg canvas without pyplot, so no display and no global backend
state is touched. Each function writes exactly the file it is given (the format follows its suffix:
.png, .pdf, .svg) and returns its path.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lerobot_fls.errors import PlotError
from lerobot_fls.layout import ARMS
from lerobot_fls.phases import (
    Phase,
    TransitionCondition,
    jaw_closed,
    stillness_counts,
    tip_speeds,
    validate_trajectory,
    z_ref,
)
from lerobot_fls.zstats import align_at, grasp_frame, m2_to_mm2, sigma_ave

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

ARM_COLORS = {"left": "tab:blue", "right": "tab:red"}
STYLE: dict[RcKeyType, Any] = {
    "font.size": 10,
    "axes.titlesize": 10,
    "axes.labelsize": 10,
    "legend.fontsize": 8,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "savefig.dpi": 200,
    "pdf.fonttype": 42,  # embed TrueType: text stays editable in the PDF
}


def plot_exemplar(
    u: np.ndarray,
    phases: Sequence[Phase],
    condition: TransitionCondition,
    path: str | os.PathLike,
    phase_names: Sequence[str] | None = None,
) -> Path:
    """The exemplar's S signals over time (s), one panel each, phase boundaries as vertical lines.

    Panels: z_ref left / right (mm); jaw state h left / right; tip speed v_forcep (cm/s) with the
    v_stop line; N_stop with the n_stop threshold. Each phase is labelled between its boundaries with
    ``phase_names`` (default P1, P2, ..., the paper's 1-based numbering).
    """
    u = validate_trajectory(u)
    if phase_names is not None and len(phase_names) != len(phases):
        raise PlotError(f"{len(phase_names)} phase names for {len(phases)} phases")
    labels = list(phase_names) if phase_names is not None else [f"P{phase.index + 1}" for phase in phases]
    time_s = np.arange(u.shape[0]) * condition.dt_s
    heights_mm = z_ref(u) * 1e3
    closed = jaw_closed(u).astype(float)
    speeds_cm_s = tip_speeds(u, condition.dt_s) * 1e2
    counts = stillness_counts(u, condition)

    with mpl.rc_context(STYLE):
        figure = Figure(figsize=(8.0, 7.5), layout="constrained")
        FigureCanvasAgg(figure)
        z_axes, jaw_axes, speed_axes, count_axes = figure.subplots(
            4, 1, sharex=True, height_ratios=[3, 1.2, 2, 2]
        )
        for row, arm in enumerate(ARMS):
            color = ARM_COLORS[arm]
            z_axes.plot(time_s, heights_mm[:, row], color=color, label=arm)
            jaw_axes.step(
                time_s, closed[:, row] + (0.04 if row else -0.04), where="post", color=color, label=arm
            )
            speed_axes.plot(time_s, speeds_cm_s[:, row], color=color, label=arm)
        speed_axes.axhline(
            condition.v_stop_m_s * 1e2,
            color="k",
            linestyle="--",
            linewidth=1,
            label=f"$v_{{stop}}$ = {condition.v_stop_m_s * 1e2:g} cm/s",
        )
        count_axes.plot(time_s, counts, color="tab:green", label="$N_{stop}$")
        count_axes.axhline(
            condition.n_stop,
            color="k",
            linestyle="--",
            linewidth=1,
            label=f"$N_{{stop}}^{{thre}}$ = {condition.n_stop}",
        )

        z_axes.set_ylabel("$z^{ref}_{forcep}$ (mm)")
        jaw_axes.set_ylabel("$h$")
        jaw_axes.set_yticks([0, 1], ["open", "closed"])
        jaw_axes.set_ylim(-0.3, 1.3)
        speed_axes.set_ylabel("$v_{forcep}$ (cm/s)")
        count_axes.set_ylabel("$N_{stop}$ (steps)")
        count_axes.set_xlabel("time (s)")
        count_axes.set_xlim(time_s[0], time_s[-1])
        for axes in (z_axes, jaw_axes, speed_axes, count_axes):
            for phase in phases[1:]:
                axes.axvline(phase.start_frame * condition.dt_s, color="0.4", linewidth=0.8, linestyle=":")
            axes.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        label_transform = z_axes.get_xaxis_transform()  # x in data (s), y in axes fraction
        for phase, label in zip(phases, labels, strict=True):
            middle_s = 0.5 * (phase.start_frame + phase.end_frame) * condition.dt_s
            z_axes.text(
                middle_s,
                1.02,
                label,
                transform=label_transform,
                ha="left",
                va="bottom",
                fontsize=8,
                rotation=30,
                rotation_mode="anchor",
            )
        figure.suptitle(f"Exemplary demonstration: {len(phases)} phases")
        return _save(figure, path)


def plot_z_trajectories(
    trials_by_mode: Mapping[str, Sequence[np.ndarray]],
    path: str | os.PathLike,
    align: bool = True,
    dt_s: float = 0.1,
) -> Path:
    """z_ref (mm) of K trials per mode: rows arms (left, right), columns modes (e.g. Constrained, Normal).

    ``trials_by_mode``: mode name -> trajectories u (T_k, 8), at least 2 per mode. With ``align`` the
    trials are cut to their common window around the grasp (``zstats.grasp_frame``) and plotted against
    time relative to it (s); otherwise each is plotted whole from its own start. Rows share y-limits;
    each panel's title gives sigma_ave (mm^2, always computed aligned at the grasp).
    """
    if not trials_by_mode:
        raise PlotError("trials_by_mode is empty: nothing to plot")
    modes = list(trials_by_mode)
    with mpl.rc_context(STYLE):
        figure = Figure(figsize=(3.6 * len(modes) + 0.6, 5.5), layout="constrained")
        FigureCanvasAgg(figure)
        grid = figure.subplots(len(ARMS), len(modes), sharex=True, sharey="row", squeeze=False)
        for column, mode in enumerate(modes):
            trajectories = [validate_trajectory(u) for u in trials_by_mode[mode]]
            if len(trajectories) < 2:
                raise PlotError(f"mode {mode!r} has {len(trajectories)} trial(s); sigma_ave needs at least 2")
            heights = [z_ref(u) for u in trajectories]
            grasps = [grasp_frame(u) for u in trajectories]
            spread_mm2 = m2_to_mm2(sigma_ave(heights, grasps))
            if align:
                aligned = align_at(heights, grasps)
                time_s = (np.arange(aligned.shape[1]) - min(grasps)) * dt_s
                curves = [(time_s, trial) for trial in aligned]
            else:
                curves = [(np.arange(h.shape[0]) * dt_s, h) for h in heights]
            colors = mpl.colormaps["viridis"](np.linspace(0.0, 0.9, len(curves)))
            for row, arm in enumerate(ARMS):
                axes = grid[row, column]
                for k, ((time_s, trial), color) in enumerate(zip(curves, colors, strict=True)):
                    axes.plot(
                        time_s,
                        trial[:, row] * 1e3,
                        color=color,
                        linewidth=1.0,
                        alpha=0.85,
                        label=f"trial {k + 1}",
                    )
                if align:
                    axes.axvline(0.0, color="k", linestyle="--", linewidth=0.8, label="grasp")
                axes.set_title(
                    f"{mode}, {arm} arm (K = {len(curves)}): $\\sigma_{{ave}}$ = {spread_mm2[row]:.2f} mm$^2$"
                )
                if column == 0:
                    axes.set_ylabel(f"{arm} $z^{{ref}}_{{forcep}}$ (mm)")
                if row == len(ARMS) - 1:
                    axes.set_xlabel("time from grasp (s)" if align else "time (s)")
        handles, labels = grid[0, 0].get_legend_handles_labels()
        figure.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 7))
        return _save(figure, path)


def _save(figure: Figure, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path
