"""The experiment's table and figures, rebuilt from the committed result files alone.

``table.md``: per stage (take = lifted, pass = handed over, insert = placed) k/n with Wilson 95 %
intervals per cell and pooled over training seeds per (policy, dataset), then Constrained minus Normal
per (policy, stage) with Newcombe's 95 % interval and Fisher's exact p-value, then the cost of each
policy (training time per cell, ``select_action`` per step) and the largest forceps contact forces.
``success.png`` / ``.pdf``: the paper's layout, stages x policy x dataset with the pooled intervals.
Cells of one (policy, collection, dataset) must share one dataset hash; mixing is refused.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lerobot_fls.collect import MODES
from lerobot_fls.experiment.runner import RESULT_FORMAT
from lerobot_fls.experiment.spec import DEFAULT_COLLECTION, ExperimentSpec, SpecError
from lerobot_fls.success_stats import Rate, rate_difference, wilson_interval
from lerobot_fls.task import HANDED_OVER, LIFTED, PLACED

if TYPE_CHECKING:
    from matplotlib.artist import Artist

STAGES = {"take": LIFTED, "pass": HANDED_OVER, "insert": PLACED}
"""The paper's stage names and the env's stage each one means (reached or beyond)."""


def load_results(spec: ExperimentSpec) -> list[dict]:
    """Every result file under the spec's ``cells/`` in spec order (files of cells no longer in the
    spec are ignored)."""
    results = []
    for cell in spec.cells:
        path = spec.result_path(cell)
        if path.is_file():
            result = json.loads(path.read_text())
            if result.get("format") != RESULT_FORMAT:
                raise SpecError(f"{path} is not a {RESULT_FORMAT} file")
            results.append(result)
    return results


def group_key(result: dict) -> tuple[str, str, str]:
    """(policy, collection, dataset): the cells pooled over training seeds."""
    return result["policy"], result["collection"]["name"], result["dataset"]


def stage_rate(episodes: list[dict], stage: int) -> Rate:
    """Episodes that reached ``stage`` or beyond, with the Wilson interval."""
    return wilson_interval(sum(e["stage"] >= stage for e in episodes), len(episodes))


def pooled(results: list[dict]) -> dict[tuple[str, str, str], list[dict]]:
    """Per (policy, collection, dataset), the cells' results; refuses cells trained on different data."""
    groups: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for result in results:
        groups[group_key(result)].append(result)
    for key, members in groups.items():
        hashes = {m["dataset_hash"] for m in members}
        if len(hashes) > 1:
            raise SpecError(
                f"cells of {key} were trained on different datasets (hashes "
                f"{sorted(h[:12] for h in hashes)}): they cannot be pooled"
            )
    return groups


def format_rate(rate: Rate) -> str:
    """``k/n (rate, low-high)``."""
    return f"{rate.k}/{rate.n} ({rate.value:.0%}, {rate.low:.0%}-{rate.high:.0%})"


def paired_difference(constrained: list[dict], normal: list[dict]) -> tuple[list[int], int, list[str]] | None:
    """Constrained minus Normal over the training seeds both lists of results have: those seeds, the
    episodes per side, and per stage ``+d [low, high], p = ...`` (Newcombe, Fisher); None without a
    common seed."""
    seeds = sorted({r["seed"] for r in constrained} & {r["seed"] for r in normal})
    if not seeds:
        return None
    a = [e for r in constrained if r["seed"] in seeds for e in r["episodes"]]
    b = [e for r in normal if r["seed"] in seeds for e in r["episodes"]]
    cells = []
    for stage in STAGES.values():
        d = rate_difference(
            sum(e["stage"] >= stage for e in a), len(a), sum(e["stage"] >= stage for e in b), len(b)
        )
        cells.append(f"{d.value:+.0%} [{d.low:+.0%}, {d.high:+.0%}], p = {d.p_value:.2g}")
    return seeds, len(a), cells


def _label(policy: str, collection: str) -> str:
    return policy if collection == DEFAULT_COLLECTION else f"{policy} ({collection})"


def table_markdown(results: list[dict]) -> str:
    """The whole table as Markdown (see the module docstring)."""
    groups = pooled(results)
    lines = [
        "## Success per stage: k/n (rate, Wilson 95 % interval)",
        "",
        "| policy | dataset | training seed | take | pass | insert |",
        "|---|---|---|---|---|---|",
    ]
    for (policy, collection, dataset), members in groups.items():
        for m in sorted(members, key=lambda r: r["seed"]):
            rates = [format_rate(stage_rate(m["episodes"], s)) for s in STAGES.values()]
            lines.append(
                f"| {_label(policy, collection)} | {dataset} | {m['seed']} | " + " | ".join(rates) + " |"
            )
        if len(members) > 1:
            episodes = [e for m in members for e in m["episodes"]]
            rates = [format_rate(stage_rate(episodes, s)) for s in STAGES.values()]
            pooled_seeds = ", ".join(str(m["seed"]) for m in sorted(members, key=lambda r: r["seed"]))
            lines.append(
                f"| {_label(policy, collection)} | {dataset} | **pooled ({pooled_seeds})** | "
                + " | ".join(f"**{r}**" for r in rates)
                + " |"
            )
    lines += [
        "",
        "## Constrained minus Normal, pooled over the seeds both have "
        "(Newcombe 95 % interval, Fisher's exact two-sided p)",
        "",
        "| policy | seeds | take | pass | insert |",
        "|---|---|---|---|---|",
    ]
    pairs = sorted({(p, c) for p, c, _ in groups})
    for policy, collection in pairs:
        difference = paired_difference(
            groups.get((policy, collection, "constrained"), []),
            groups.get((policy, collection, "normal"), []),
        )
        if difference is None:
            continue
        seeds, n, cells = difference
        lines.append(
            f"| {_label(policy, collection)} | {', '.join(map(str, seeds))} (n = {n} each) | "
            + " | ".join(cells)
            + " |"
        )
    lines += [
        "",
        "## Cost and contact forces",
        "",
        "| policy | dataset | training seed | updates | training (min) | s / update | mean load (1 min) "
        "| select_action mean / max (ms) | final loss | largest forceps force on board or peg, median / max (N) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (policy, collection, dataset), members in groups.items():
        for m in sorted(members, key=lambda r: r["seed"]):
            loads = [s["mean_load_1min"] for s in m["train_segments"] if s["mean_load_1min"] is not None]
            load = f"{np.mean(loads):.1f}" if loads else "-"
            forces = [e["max_contact_force_n"] for e in m["episodes"]]
            loss = f"{m['final_loss']:.4g}" if m["final_loss"] is not None else "-"
            latency = m["select_action_ms"]
            threads = latency.get("torch_threads")  # earlier results timed it on PyTorch's default threads
            threads = f", {threads} thread{'s' if threads != 1 else ''}" if threads else ", default threads"
            lines.append(
                f"| {_label(policy, collection)} | {dataset} | {m['seed']} | {m['updates']} | "
                f"{m['train_seconds'] / 60:.1f} | {m['seconds_per_update']:.2f} | {load} | "
                f"{latency['mean_ms']:.2f} / {latency['max_ms']:.1f}{threads} | {loss} | "
                f"{np.median(forces):.2f} / {np.max(forces):.2f} |"
            )
    datasets = {(r["collection"]["name"], r["dataset"]): r["dataset_hash"][:12] for r in results}
    lines += [
        "",
        "Datasets (sha256 of data/ and videos/, first 12 hex digits): "
        + ", ".join(f"{c}/{d} `{h}`" for (c, d), h in sorted(datasets.items()))
        + ".",
    ]
    return "\n".join(lines) + "\n"


def plot_success(results: list[dict], path: Path) -> Path:
    """Bar chart in the paper's layout: one panel per policy, stages on x, Constrained beside Normal,
    pooled over seeds, with Wilson 95 % intervals; each panel's title gives n per bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = pooled(results)
    panels = sorted(
        {(p, c) for p, c, _ in groups}, key=lambda pc: [r["policy"] for r in results].index(pc[0])
    )
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.0), sharey=True, squeeze=False)
    colours = {"constrained": "#1f77b4", "normal": "#ff7f0e"}
    width = 0.38
    for ax, (policy, collection) in zip(axes[0], panels, strict=True):
        counts = []
        for j, mode in enumerate(MODES):
            members = groups.get((policy, collection, mode))
            if not members:
                continue
            episodes = [e for m in members for e in m["episodes"]]
            rates = [stage_rate(episodes, s) for s in STAGES.values()]
            x = np.arange(len(STAGES)) + (j - 0.5) * width
            values = np.array([r.value for r in rates])
            errors = np.array([[r.value - r.low for r in rates], [r.high - r.value for r in rates]])
            ax.bar(
                x,
                values * 100,
                width,
                yerr=errors * 100,
                capsize=3,
                color=colours[mode],
                label=mode.capitalize(),
            )
            counts.append(f"{mode[0].upper()} n={len(episodes)}")
        ax.set_xticks(np.arange(len(STAGES)), list(STAGES))
        ax.set_title(f"{_label(policy, collection)}\n{', '.join(counts)}", fontsize=9)
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("success rate (%)")
    handles: dict[str, Artist] = {}
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    fig.legend(
        list(handles.values()),
        list(handles),
        loc="lower center",
        ncol=len(handles),
        fontsize=8,
        frameon=False,
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    metadata = {"CreationDate": None} if path.suffix == ".pdf" else {}  # the same results give the same file
    fig.savefig(path, dpi=150, metadata=metadata)
    plt.close(fig)
    return path


def write_report(spec: ExperimentSpec) -> list[Path]:
    """Write ``table.md`` and ``success.png`` / ``.pdf`` beside the spec; returns the paths written."""
    results = load_results(spec)
    if not results:
        raise SpecError(f"no result files under {spec.cells_dir}: run `fls experiment run` first")
    table = spec.results_dir / "table.md"
    table.write_text(table_markdown(results))
    figures = [plot_success(results, spec.results_dir / f"success{suffix}") for suffix in (".png", ".pdf")]
    return [table, *figures]
