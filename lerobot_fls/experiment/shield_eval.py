"""The constraint shield on the experiment's checkpoints: each cell evaluated with no shield, soft and hard.

``[shield]`` in the spec names the cells, the modes and the results folder. For every (cell, mode)
without a result file, the cell's checkpoint (trained again from its spec if it is gone: training is
deterministic) runs behind ``--env.shield_constraints`` with its collection's constraints, on the
experiment's evaluation episodes. ``none`` tracks the safety figures without changing a command, so
its stages equal the cell's own result. Result files ``<results>/<cell>_<mode>.json`` have the paper
result's top-level keys plus ``shield`` and per-episode shield figures; ``write_shield_report`` builds
``table.md`` and ``safety.png`` / ``.pdf`` from them alone.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from lerobot_fls.evaluation import episode_records, evaluate_policy
from lerobot_fls.experiment.datasets import collection_dir, ensure_collection
from lerobot_fls.experiment.report import STAGES, format_rate, paired_difference, stage_rate
from lerobot_fls.experiment.runner import code_state, train_cell
from lerobot_fls.experiment.spec import ExperimentSpec, ShieldSpec, SpecError

KEPT_KEYS = (
    "cell",
    "policy",
    "policy_type",
    "dataset",
    "collection",
    "seed",
    "updates",
    "batch_size",
    "train_seconds",
    "dataset_hash",
    "evaluation",
    "code_commit",
    "versions",
    "machine",
)
"""Top-level keys a shield result takes over from the cell's paper result."""


def _shield_spec(spec: ExperimentSpec) -> ShieldSpec:
    if spec.shield is None:
        raise SpecError(f"{spec.path} has no [shield] table")
    return spec.shield


def result_path(spec: ExperimentSpec, cell_name: str, mode: str) -> Path:
    return _shield_spec(spec).results_dir / f"{cell_name}_{mode}.json"


def run_shield(spec: ExperimentSpec) -> list[Path]:
    """Evaluate every (cell, mode) of ``[shield]`` without a result file; returns the files written.
    Cells of the experiment that have no result yet are skipped, with a line saying so."""
    shield = _shield_spec(spec)
    cells = []
    for cell in spec.select(list(shield.cells)):
        if spec.result_path(cell).is_file():
            cells.append(cell)
        else:
            print(
                f"skipped {cell.name}: it has no result under {spec.cells_dir} yet (fls experiment run --cell "
                f"{cell.name})",
                flush=True,
            )
    written = []
    for cell in cells:
        todo = [m for m in shield.modes if not result_path(spec, cell.name, m).is_file()]
        if not todo:
            continue
        paper = json.loads(spec.result_path(cell).read_text())
        roots = ensure_collection(spec, cell.collection)
        checkpoint = train_cell(spec, cell, roots[cell.dataset])["checkpoint"]  # no-op when it exists
        constraints = collection_dir(spec, cell.collection) / "constraints.json"
        ev = spec.evaluation
        for mode in todo:
            print(f"== shield {mode}: {cell.name}", flush=True)
            report = evaluate_policy(
                checkpoint,
                spec.outputs_dir / "shield" / f"{cell.name}_{mode}",
                episodes_per_peg=ev.episodes_per_peg,
                seed=ev.first_seed,
                batch_size=ev.batch_size,
                episode_length=ev.episode_length,
                torch_threads=ev.torch_threads,
                shield=(constraints, mode),
            )
            result = {key: paper[key] for key in KEPT_KEYS} | {
                "shield": mode,
                "constraints": str(constraints),
                "evaluation_code": code_state(),
                "stage_rates": report["stage_rates"],
                "episodes": episode_records(report),
            }
            path = result_path(spec, cell.name, mode)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(result, indent=2) + "\n")
            written.append(path)
    return written


def load_shield_results(spec: ExperimentSpec) -> list[dict]:
    shield = _shield_spec(spec)
    return [
        json.loads(result_path(spec, c, m).read_text())
        for c in shield.cells
        for m in shield.modes
        if result_path(spec, c, m).is_file()
    ]


def _depth_below_band_mm(episodes: list[dict]) -> str:
    """Median / max over episodes of the deepest excursion below the band (mm); results made before the
    figure was recorded say so."""
    if any("max_depth_below_band_m" not in x for x in episodes):
        return "not recorded"
    depths = [1e3 * x["max_depth_below_band_m"] for x in episodes]
    return f"{np.median(depths):.1f} / {np.max(depths):.1f}"


def shield_markdown(results: list[dict]) -> str:
    """Per cell and mode: stage k/n (Wilson 95 %), the safety figures; then Constrained minus Normal
    per (policy, mode) and stage, over the seeds both have."""
    lines = [
        "## Success and safety per shield mode",
        "",
        "| policy | dataset | seed | shield | take | pass | insert | steps changed, mean | largest correction (mm) "
        "| steps with a tip below its band, mean | deepest a tip went below its band, median / max (mm) "
        "| forceps force on board or peg, median / max (N) | unplaced jaw events |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        e = r["episodes"]
        rates = [stage_rate(e, s) for s in STAGES.values()]
        forces = [x["max_contact_force_n"] for x in e]
        lines.append(
            f"| {r['policy']} | {r['dataset']} | {r['seed']} | {r['shield']} | "
            + " | ".join(format_rate(x) for x in rates)
            + f" | {np.mean([x['shield_steps'] for x in e]):.1f} | {1e3 * max(x['max_correction_m'] for x in e):.1f}"
            f" | {np.mean([x['steps_below_band'] for x in e]):.1f} | {_depth_below_band_mm(e)}"
            f" | {np.median(forces):.2f} / {np.max(forces):.2f} | {sum(x['unexpected_jaw_events'] for x in e)} |"
        )
    lines += [
        "",
        "## Constrained minus Normal per shield mode (Newcombe 95 % interval, Fisher's exact p)",
        "",
        "| policy | shield | seeds | " + " | ".join(STAGES) + " |",
        "|---|---|---|" + "---|" * len(STAGES),
    ]
    groups: dict[tuple, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in results:
        groups[(r["policy"], r["shield"])][r["dataset"]].append(r)
    for (policy, mode), by_dataset in groups.items():
        difference = paired_difference(by_dataset["constrained"], by_dataset["normal"])
        if difference is None:
            continue
        seeds, _, cells = difference
        lines.append(f"| {policy} | {mode} | {', '.join(map(str, seeds))} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_shield(results: list[dict], path: Path) -> Path:
    """Two panels: the insert rate (Wilson 95 %) per shield mode, and the largest forceps contact force
    per episode per mode; Constrained and Normal side by side, one marker style per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modes = list(dict.fromkeys(r["shield"] for r in results))
    labels = list(dict.fromkeys(f"{r['policy']} {r['dataset']} s{r['seed']}" for r in results))
    fig, (ax_rate, ax_force) = plt.subplots(1, 2, figsize=(9.0, 3.4))
    width = 0.8 / max(len(labels), 1)
    for j, label in enumerate(labels):
        rows = {r["shield"]: r for r in results if f"{r['policy']} {r['dataset']} s{r['seed']}" == label}
        x = np.arange(len(modes)) + (j - (len(labels) - 1) / 2) * width
        rates = [stage_rate(rows[m]["episodes"], STAGES["insert"]) if m in rows else None for m in modes]
        values = np.array([r.value if r else np.nan for r in rates]) * 100
        errors = np.array(
            [[r.value - r.low if r else 0 for r in rates], [r.high - r.value if r else 0 for r in rates]]
        )
        ax_rate.bar(x, values, width, yerr=errors * 100, capsize=2, label=label)
        present = [i for i, m in enumerate(modes) if m in rows]
        ax_force.boxplot(
            [[e["max_contact_force_n"] for e in rows[modes[i]]["episodes"]] for i in present],
            positions=x[present],
            widths=width * 0.9,
            manage_ticks=False,
        )
    for ax in (ax_rate, ax_force):
        ax.set_xticks(np.arange(len(modes)), modes)
        ax.set_xlabel("shield")
        ax.grid(axis="y", alpha=0.3)
    ax_rate.set_ylabel("insert rate (%)")
    ax_rate.set_ylim(0, 105)
    ax_force.set_ylabel("largest forceps force on board or peg (N)")
    fig.legend(
        *ax_rate.get_legend_handles_labels(), loc="lower center", ncol=len(labels), fontsize=8, frameon=False
    )
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=150, metadata={"CreationDate": None} if path.suffix == ".pdf" else {})
    plt.close(fig)
    return path


def write_shield_report(spec: ExperimentSpec) -> list[Path]:
    """``table.md`` and ``safety.png`` / ``.pdf`` in the shield results folder; nothing without results."""
    if spec.shield is None:
        return []
    results = load_shield_results(spec)
    if not results:
        return []
    folder = spec.shield.results_dir
    table = folder / "table.md"
    table.write_text(shield_markdown(results))
    return [table, *(plot_shield(results, folder / f"safety{s}") for s in (".png", ".pdf"))]
