"""The paper's latent-space figure for two RNNPB cells: LSTM states during rollouts, Constrained beside Normal.

For each cell, ``rnnpb-latent-pca`` (the policy plugin's command) rolls the checkpoint (trained again
from the spec if it is gone) out on the
experiment's first evaluation seeds and projects the LSTM's hidden states to 2-D; this module draws the
first rollout per source peg of each cell side by side and measures what the paper reads off its
figure: whether the take runs a distinct trajectory per source peg or one shared trajectory
(``peg_separation`` over the first ``TAKE_WINDOW_STEPS`` steps).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from lerobot_fls.errors import FLSError, PlotError
from lerobot_fls.experiment.datasets import ensure_collection
from lerobot_fls.experiment.runner import train_cell
from lerobot_fls.experiment.spec import ExperimentSpec

ROLLOUTS = 12
"""Rollouts per cell: seeds first_seed .. first_seed + 11 cover every source peg at least twice."""
TAKE_WINDOW_STEPS = 60
"""The first 6 s of an episode: approach, grasp and lift (the paper's take)."""


def peg_separation(hidden: np.ndarray, lengths: np.ndarray, groups: list[str], steps: int) -> float:
    """How far apart the source pegs' hidden-state trajectories run during the first ``steps`` steps,
    relative to how far the state moves in an episode: the mean over t of the RMS distance between the
    per-peg mean states h_g(t), divided by the RMS distance of every valid state (all rollouts, all
    steps) from their mean. ``hidden`` (B, T, D), ``lengths`` (B,), ``groups`` B labels. 0: one shared
    trajectory; about 1: the pegs are as far apart as the whole episode's motion."""
    labels = np.array(groups)
    names = list(np.unique(labels))
    horizon = int(min(steps, lengths.min()))
    valid = np.concatenate([hidden[b, : int(lengths[b])] for b in range(len(hidden))]).astype(np.float64)
    spread = np.sqrt(((valid - valid.mean(axis=0)) ** 2).sum(axis=1).mean())
    distances = []
    for t in range(horizon):
        means = np.array([hidden[labels == g, t].astype(np.float64).mean(axis=0) for g in names])
        pairs = [
            np.sum((means[i] - means[j]) ** 2) for i in range(len(names)) for j in range(i + 1, len(names))
        ]
        distances.append(np.sqrt(np.mean(pairs)))
    return float(np.mean(distances) / spread)


def _checkpoint(spec: ExperimentSpec, cell_name: str) -> Path:
    """The cell's checkpoint, trained again from the spec if it is gone (training is deterministic)."""
    (cell,) = spec.select([cell_name])
    return train_cell(spec, cell, ensure_collection(spec, cell.collection)[cell.dataset])["checkpoint"]


def run_latent_pca(spec: ExperimentSpec, cell_name: str) -> Path:
    """``rnnpb-latent-pca`` on the checkpoint of ``cell_name``; returns its output folder. Rollouts
    recorded after the checkpoint was written are reused (they are deterministic)."""
    checkpoint = _checkpoint(spec, cell_name)
    output_dir = spec.outputs_dir / "latent" / cell_name
    recorded = output_dir / "latent_pca.npz"
    if recorded.is_file() and recorded.stat().st_mtime > (checkpoint / "config.json").stat().st_mtime:
        return output_dir
    command = [
        sys.executable,
        "-c",
        "from lerobot_policy_rnnpb.latent_pca import main; main()",
        f"--policy.path={checkpoint}",
        "--policy.device=cpu",
        "--env.type=fls",
        f"--n_episodes={ROLLOUTS}",
        f"--seed={spec.evaluation.first_seed}",
        f"--output_dir={output_dir}",
    ]
    if spec.evaluation.episode_length is not None:
        command.append(f"--env.episode_length={spec.evaluation.episode_length}")
    environment = {**os.environ, "OMP_NUM_THREADS": str(spec.evaluation.torch_threads)}
    completed = subprocess.run(command, capture_output=True, text=True, env=environment)
    if completed.returncode != 0:
        raise FLSError(
            f"rnnpb-latent-pca failed on {cell_name} (rc {completed.returncode}):\n{completed.stderr[-3000:]}"
        )
    return output_dir


def write_latent_figure(spec: ExperimentSpec, cells: dict[str, str]) -> list[Path]:
    """Roll out each of ``cells`` (panel title -> cell name), draw them side by side as
    ``latent_pca.png`` / ``.pdf`` beside the spec and write ``latent_pca.json``; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from lerobot_policy_rnnpb.latent_pca import draw_latent_trajectories, label_pca_axes

    spec.select(list(cells.values()))  # unknown cells are refused before any work
    summaries = {}
    fig, axes = plt.subplots(
        1, len(cells), figsize=(5.2 * len(cells), 4.6), squeeze=False, layout="constrained"
    )
    for ax, (title, cell_name) in zip(axes[0], cells.items(), strict=True):
        folder = run_latent_pca(spec, cell_name)
        data = np.load(folder / "latent_pca.npz")
        summary = json.loads((folder / "latent_pca.json").read_text())
        separation = peg_separation(data["hidden"], data["lengths"], summary["groups"], TAKE_WINDOW_STEPS)
        summaries[cell_name] = summary | {
            "peg_separation": separation,
            "take_window_steps": TAKE_WINDOW_STEPS,
        }
        drawn = sorted(data["drawn"].tolist(), key=lambda i: summary["groups"][i])
        if not drawn:
            raise PlotError(f"the latent recording of {cell_name} draws no rollout: nothing to plot")
        trajectories = [
            (summary["groups"][i].replace("_", " "), data["projected"][i, : int(data["lengths"][i])])
            for i in drawn
        ]
        scatter = draw_latent_trajectories(ax, trajectories)
        label_pca_axes(ax, data["explained_ratio"])
        successes = sum(summary["successes"])
        ax.set_title(
            f"{title} ({cell_name})\npeg separation in the take {separation:.2f}; "
            f"{successes}/{len(summary['successes'])} rollouts placed",
            fontsize=9,
        )
        ax.legend(fontsize=8)
    fig.colorbar(scatter, ax=axes[0].tolist(), label="time step")
    paths = []
    for suffix in (".png", ".pdf"):
        path = spec.results_dir / f"latent_pca{suffix}"
        fig.savefig(path, dpi=150, metadata={"CreationDate": None} if suffix == ".pdf" else {})
        paths.append(path)
    plt.close(fig)
    summary_path = spec.results_dir / "latent_pca.json"
    summary_path.write_text(json.dumps(summaries, indent=2) + "\n")
    return [*paths, summary_path]
