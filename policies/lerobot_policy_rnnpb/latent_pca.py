"""``rnnpb-latent-pca``: the LSTM's hidden states during env rollouts, projected to 2-D by PCA.

The paper's latent-space figure: one trajectory per source peg, each point one control step,
coloured by time. Runs ``n_episodes`` rollouts side by side through LeRobot's own ``rollout`` (as
``lerobot-eval`` does), records h of the LSTM after every step, fits the PCA on every recorded step of
every rollout, and draws the first rollout of each ``group_by`` value::

    rnnpb-latent-pca --policy.path=outputs/train/<run>/checkpoints/last/pretrained_model \\
        --env.type=fls --policy.device=cpu --n_episodes=6 --output_dir=outputs/latent_pca

Writes ``latent_pca.png`` (needs matplotlib: ``pip install 'lerobot_policy_rnnpb[analysis]'``),
``latent_pca.npz`` (hidden states, lengths, projections) and ``latent_pca.json`` (groups, successes,
explained variance) under ``output_dir``.
"""

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from lerobot import envs
from lerobot.configs import PreTrainedConfig, parser
from lerobot.envs.factory import make_env, make_env_pre_post_processors
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.scripts.lerobot_eval import rollout
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.random_utils import set_seed
from lerobot.utils.utils import init_logging
from torch import Tensor

from .modeling_rnnpb import RNNPBPolicy

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.collections import PathCollection

logger = logging.getLogger(__name__)


@dataclass
class LatentPCAConfig:
    """Command line of ``rnnpb-latent-pca``; ``--policy.path`` loads a checkpoint."""

    env: envs.EnvConfig
    """The env to roll out in, e.g. ``--env.type=fls``."""
    policy: PreTrainedConfig | None = None
    """An RNNPB checkpoint, from ``--policy.path=...``; other ``--policy.*`` flags override its config."""
    n_episodes: int = 6
    """Rollouts, run side by side in one synchronous vector env, seeded ``seed``, ``seed + 1``, ..."""
    seed: int = 1000
    """Seed of the first rollout (lerobot-eval's default start seed)."""
    group_by: str | None = "source_peg"
    """Env attribute, read right after the reset, that names a rollout's group (FLS: the source peg);
    the first rollout of each value is drawn. None: every rollout is drawn, labelled by its seed."""
    lstm_layer: int | None = None
    """LSTM layer whose h is recorded (0 = first); None: all layers' h, concatenated."""
    output_dir: Path = Path("outputs/latent_pca")
    """Folder for the figure and the data (created)."""

    def __post_init__(self) -> None:
        policy_path = parser.get_path_arg("policy")
        if policy_path:
            cli_overrides = parser.get_cli_overrides("policy") or []
            self.policy = PreTrainedConfig.from_pretrained(policy_path, cli_overrides=cli_overrides)
            self.policy.pretrained_path = Path(policy_path)
        if self.n_episodes <= 0:
            raise ValueError(f"n_episodes must be positive, got {self.n_episodes}")

    @classmethod
    def __get_path_fields__(cls) -> list[str]:
        """Lets the parser load the policy config from ``--policy.path``."""
        return ["policy"]


class Rollouts(NamedTuple):
    """Hidden states of a batch of rollouts."""

    hidden: Tensor
    """(B, T, H) h after each step (H = lstm_dim, or lstm_layers * lstm_dim for all layers)."""
    lengths: Tensor
    """(B,) steps until each rollout ended (terminated, truncated, or the last step)."""
    groups: list[str]
    """(B,) the ``group_by`` value of each rollout, as text."""
    successes: Tensor
    """(B,) bool, whether each rollout succeeded."""


class PCA2D(NamedTuple):
    """A 2-D principal component projection, x -> (x - mean) @ components.T."""

    mean: Tensor
    """(D,)"""
    components: Tensor
    """(2, D) orthonormal, by decreasing variance."""
    explained_ratio: Tensor
    """(2,) fraction of the total variance along each component."""

    def project(self, x: Tensor) -> Tensor:
        """(..., D) -> (..., 2)."""
        return (x - self.mean) @ self.components.T


def fit_pca_2d(x: Tensor) -> PCA2D:
    """PCA of the rows of x (N, D), N >= 2, by SVD of the centred data (float64)."""
    x = x.to(torch.float64)
    mean = x.mean(dim=0)
    _, singular_values, vh = torch.linalg.svd(x - mean, full_matrices=False)
    variance = singular_values**2
    k = min(2, vh.shape[0])
    components = torch.zeros(2, x.shape[1], dtype=torch.float64)
    components[:k] = vh[:k]
    explained = torch.zeros(2, dtype=torch.float64)
    explained[:k] = variance[:k] / variance.sum().clamp_min(torch.finfo(torch.float64).tiny)
    return PCA2D(mean, components, explained)


def record_rollouts(
    env: gym.vector.SyncVectorEnv | gym.vector.AsyncVectorEnv,
    policy: RNNPBPolicy,
    preprocessor,
    postprocessor,
    env_preprocessor,
    env_postprocessor,
    seeds: list[int],
    group_by: str | None,
    lstm_layer: int | None = None,
) -> Rollouts:
    """One batch of rollouts (``env.num_envs == len(seeds)``) recording the LSTM's h after every step."""
    steps: list[Tensor] = []
    groups: list[str] = [f"seed {seed}" for seed in seeds]

    def record(p: RNNPBPolicy) -> None:
        if not steps and group_by is not None:
            groups[:] = [f"{group_by} {value}" for value in env.call(group_by)]
        state = p.recurrent_state
        if state is None:
            raise RuntimeError(
                "the rollout called back before the policy's first step: no LSTM state to record"
            )
        h = state[0]  # (layers, B, lstm_dim)
        h = h[lstm_layer : lstm_layer + 1] if lstm_layer is not None else h
        steps.append(h.permute(1, 0, 2).reshape(h.shape[1], -1).detach().to("cpu", torch.float32).clone())

    data = rollout(
        env,
        policy,
        env_preprocessor,
        env_postprocessor,
        preprocessor,
        postprocessor,
        seeds=seeds,
        predicted_latents_callback=record,
    )
    done = data["done"]  # (B, T) cumulative
    lengths = torch.where(done.any(dim=1), done.int().argmax(dim=1) + 1, done.shape[1])
    return Rollouts(torch.stack(steps, dim=1), lengths, groups, data["success"].any(dim=1))


def draw_latent_trajectories(ax: "Axes", trajectories: list[tuple[str, np.ndarray]]) -> "PathCollection":
    """Draws on ``ax`` each (label, (T, 2) points) as a grey line through points coloured by time step (one
    scale for all), its start circled in black; returns the last scatter, for a colorbar."""
    from matplotlib.colors import Normalize

    if not trajectories:
        raise ValueError("no trajectory to draw")
    norm = Normalize(0, max(len(points) for _, points in trajectories) - 1)
    markers = "o^sDvP*X<>"
    for i, (label, points) in enumerate(trajectories):
        marker = markers[i % len(markers)]
        ax.plot(points[:, 0], points[:, 1], color="0.75", linewidth=0.8, zorder=1)
        scatter = ax.scatter(
            points[:, 0],
            points[:, 1],
            c=np.arange(len(points)),
            cmap="viridis",
            norm=norm,
            s=14,
            marker=marker,
            label=label,
            zorder=2,
        )
        ax.scatter(
            points[:1, 0], points[:1, 1], s=60, marker=marker, facecolors="none", edgecolors="black", zorder=3
        )
    return scatter


def label_pca_axes(ax: "Axes", explained_ratio: np.ndarray) -> None:
    """PC1 / PC2 axis labels with the share of the variance each explains."""
    ax.set_xlabel(f"PC1 ({100 * explained_ratio[0]:.0f} % of variance)")
    ax.set_ylabel(f"PC2 ({100 * explained_ratio[1]:.0f} % of variance)")


def plot_latent_trajectories(
    trajectories: list[tuple[str, np.ndarray]], explained_ratio: np.ndarray, path: Path
) -> None:
    """``draw_latent_trajectories`` on a figure of its own with a time colorbar; saves it to ``path``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 5.2), layout="constrained")
    ax = fig.add_subplot()
    fig.colorbar(draw_latent_trajectories(ax, trajectories), ax=ax, label="time step")
    label_pca_axes(ax, explained_ratio)
    ax.set_title("LSTM hidden state during rollouts")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=150)


def first_of_each_group(groups: list[str]) -> list[int]:
    """Indices of the first rollout of each distinct group, in order of appearance."""
    seen: dict[str, int] = {}
    for i, group in enumerate(groups):
        seen.setdefault(group, i)
    return list(seen.values())


@parser.wrap()
def latent_pca_main(cfg: LatentPCAConfig) -> dict:
    """Runs the rollouts, writes the figure and data under ``cfg.output_dir``; returns the summary."""
    if cfg.policy is None:
        raise ValueError("give the checkpoint with --policy.path=.../pretrained_model")
    set_seed(cfg.seed)
    vector_envs = [
        vec for suite in make_env(cfg.env, n_envs=cfg.n_episodes).values() for vec in suite.values()
    ]
    if len(vector_envs) != 1:
        raise ValueError(f"the env config makes {len(vector_envs)} tasks; choose one")
    env = vector_envs[0]
    try:
        policy = make_policy(cfg.policy, env_cfg=cfg.env)
        if not isinstance(policy, RNNPBPolicy):
            raise TypeError(f"the LSTM state is an RNNPB policy's; {cfg.policy.type} has none")
        policy.eval()
        preprocessor, postprocessor = make_pre_post_processors(
            cfg.policy,
            pretrained_path=cfg.policy.pretrained_path,
            preprocessor_overrides={"device_processor": {"device": str(policy.config.device)}},
        )
        env_preprocessor, env_postprocessor = make_env_pre_post_processors(cfg.env, cfg.policy)
        seeds = list(range(cfg.seed, cfg.seed + cfg.n_episodes))
        with torch.no_grad():
            rollouts = record_rollouts(
                env,
                policy,
                preprocessor,
                postprocessor,
                env_preprocessor,
                env_postprocessor,
                seeds,
                cfg.group_by,
                cfg.lstm_layer,
            )
    finally:
        env.close()

    valid = torch.arange(rollouts.hidden.shape[1])[None] < rollouts.lengths[:, None]  # (B, T)
    pca = fit_pca_2d(rollouts.hidden[valid])
    projected = pca.project(rollouts.hidden.to(torch.float64)).numpy()  # (B, T, 2)
    drawn = first_of_each_group(rollouts.groups)
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    plot_latent_trajectories(
        [(rollouts.groups[i], projected[i, : rollouts.lengths[i]]) for i in drawn],
        pca.explained_ratio.numpy(),
        cfg.output_dir / "latent_pca.png",
    )
    np.savez(
        cfg.output_dir / "latent_pca.npz",
        hidden=rollouts.hidden.numpy(),
        lengths=rollouts.lengths.numpy(),
        projected=projected,
        drawn=np.array(drawn),
        explained_ratio=pca.explained_ratio.numpy(),
    )
    summary = {
        "seeds": seeds,
        "groups": rollouts.groups,
        "lengths": rollouts.lengths.tolist(),
        "successes": rollouts.successes.tolist(),
        "drawn": drawn,
        "explained_ratio": pca.explained_ratio.tolist(),
    }
    (cfg.output_dir / "latent_pca.json").write_text(json.dumps(summary, indent=2))
    logger.info("latent PCA of %d rollouts written to %s: %s", cfg.n_episodes, cfg.output_dir, summary)
    return summary


def main() -> None:
    init_logging()
    register_third_party_plugins()
    latent_pca_main()
