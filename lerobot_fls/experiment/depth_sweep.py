"""Depth-error sweep: sigma_ave of Constrained vs Normal collections as the surgeon misjudges depth more.

For every dataset seed: one exemplar (the careful preset, independent of the sweep), then for every
depth error (the std of the simulated surgeon's per-approach z bias) a Constrained and a Normal
collection of the spec's protocol, and their sigma_ave per arm. No training. Rows are written to
``depth_sweep.json`` beside the spec as they finish, so an interrupted sweep resumes where it stopped;
``depth_sweep.md`` and ``depth_sweep.png`` / ``.pdf`` are rebuilt from that file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_fls.collect import MODES, collect, collection_started, run_exemplar
from lerobot_fls.constraints import ConstraintSet
from lerobot_fls.experiment.spec import ExperimentSpec, SpecError
from lerobot_fls.recording import load_u_trajectories
from lerobot_fls.zstats import trajectories_sigma_ave_mm2

ARM_NAMES = ("left", "right")


def _row_key(row: dict) -> tuple[float, int]:
    return row["depth_bias_std_m"], row["seed"]


def run_sweep(spec: ExperimentSpec) -> Path:
    """Collect every (depth error, seed) without a row in ``depth_sweep.json``; returns that file."""
    sweep = spec.depth_sweep
    if sweep is None:
        raise SpecError(f"{spec.path} has no [depth_sweep] table")
    path = spec.results_dir / "depth_sweep.json"
    settings = {
        "depth_bias_std_m": list(sweep.depth_bias_std_m),
        "seeds": list(sweep.seeds),
        "episodes_per_peg": sweep.episodes_per_peg,
        "max_attempts": sweep.max_attempts,
    }
    rows = []
    if path.is_file():
        document = json.loads(path.read_text())
        protocol = {key: document["sweep"].get(key) for key in ("episodes_per_peg", "max_attempts")}
        if protocol != {key: settings[key] for key in protocol}:
            raise SpecError(
                f"{path} was collected with {protocol}, the spec now asks for "
                f"episodes_per_peg={sweep.episodes_per_peg}, max_attempts={sweep.max_attempts}: remove it "
                "(and its datasets) to collect the sweep again"
            )
        rows = document["rows"]
    done = {_row_key(r) for r in rows}
    work = spec.outputs_dir / "depth_sweep"
    for seed in sweep.seeds:
        constraints_path = work / f"seed{seed}" / "constraints.json"
        for depth in sweep.depth_bias_std_m:
            if (depth, seed) in done:
                continue
            if not constraints_path.is_file():
                constraints_path.parent.mkdir(parents=True, exist_ok=True)
                run_exemplar(constraints_path, seed=seed)
            constraints = ConstraintSet.load(constraints_path)
            row: dict[str, Any] = {
                "depth_bias_std_m": depth,
                "seed": seed,
                "episodes_per_peg": sweep.episodes_per_peg,
            }
            for mode in MODES:
                root = work / f"seed{seed}" / f"depth{depth * 1e3:g}mm" / mode
                report = collect(
                    mode,
                    constraints,
                    root,
                    f"local/fls_depth_sweep_{mode}",
                    episodes_per_peg=sweep.episodes_per_peg,
                    seed=seed,
                    depth_bias_std_m=depth,
                    max_attempts=sweep.max_attempts,
                    resume=collection_started(root),
                )  # an interrupted collection continues
                sigma = trajectories_sigma_ave_mm2(load_u_trajectories(root))
                row[mode] = {
                    "sigma_ave_mm2": dict(zip(ARM_NAMES, map(float, sigma), strict=True)),
                    "kept": report.kept,
                    "failed_attempts": sum(report.failures_per_peg.values()),
                }
            rows.append(row)
            rows.sort(key=_row_key)
            path.write_text(json.dumps({"sweep": settings, "rows": rows}, indent=2) + "\n")
    return path


def sweep_markdown(rows: list[dict]) -> str:
    """Per depth error: sigma_ave (mm^2) mean and range over the seeds, per mode and arm, and the
    Constrained/Normal ratio of the means."""
    lines = [
        "| depth error std (mm) | seeds | arm | Constrained sigma_ave (mm^2), mean [min, max] "
        "| Normal sigma_ave (mm^2), mean [min, max] | Constrained / Normal | demonstrations kept C / N "
        "| failed attempts C / N |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for depth in sorted({r["depth_bias_std_m"] for r in rows}):
        group = [r for r in rows if r["depth_bias_std_m"] == depth]
        seeds = ", ".join(str(r["seed"]) for r in group)
        for arm in ARM_NAMES:
            values = {m: np.array([r[m]["sigma_ave_mm2"][arm] for r in group]) for m in MODES}
            cells = [f"{v.mean():.2f} [{v.min():.2f}, {v.max():.2f}]" for v in values.values()]
            failed = " / ".join(str(sum(r[m]["failed_attempts"] for r in group)) for m in MODES)
            kept = " / ".join(str(sum(r[m]["kept"] for r in group)) for m in MODES)
            lines.append(
                f"| {depth * 1e3:g} | {seeds} | {arm} | {cells[0]} | {cells[1]} | "
                f"{values['constrained'].mean() / values['normal'].mean():.2f} | {kept} | {failed} |"
            )
    return "\n".join(lines) + "\n"


def plot_sweep(rows: list[dict], path: Path) -> Path:
    """sigma_ave against depth error, one panel per arm, Constrained and Normal, mean over seeds with
    each seed's value as a dot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    depths = sorted({r["depth_bias_std_m"] for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(7.0, 3.0), sharey=True)
    colours = {"constrained": "#1f77b4", "normal": "#ff7f0e"}
    for ax, arm in zip(axes, ARM_NAMES, strict=True):
        for mode in MODES:
            per_depth = [
                [r[mode]["sigma_ave_mm2"][arm] for r in rows if r["depth_bias_std_m"] == d] for d in depths
            ]
            x_mm = np.array(depths) * 1e3
            ax.plot(x_mm, [np.mean(v) for v in per_depth], "-o", color=colours[mode], label=mode.capitalize())
            for x, values in zip(x_mm, per_depth, strict=True):
                ax.scatter([x] * len(values), values, s=8, color=colours[mode], alpha=0.4)
        ax.set_title(f"{arm} forceps")
        ax.set_xlabel("surgeon's depth error, std (mm)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("sigma_ave (mm$^2$)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    metadata = {"CreationDate": None} if path.suffix == ".pdf" else {}
    fig.savefig(path, dpi=150, metadata=metadata)
    plt.close(fig)
    return path


def write_sweep_report(spec: ExperimentSpec) -> list[Path]:
    """``depth_sweep.md`` and the figures from ``depth_sweep.json``; nothing when the sweep has not run."""
    path = spec.results_dir / "depth_sweep.json"
    if not path.is_file():
        return []
    rows = json.loads(path.read_text())["rows"]
    table = spec.results_dir / "depth_sweep.md"
    table.write_text(sweep_markdown(rows))
    return [table, *(plot_sweep(rows, spec.results_dir / f"depth_sweep{s}") for s in (".png", ".pdf"))]
