"""Closed-loop ``select_action`` timing of a LeRobot policy in ``lerobot_fls/PegTransfer-v0``."""

from __future__ import annotations

import time

import numpy as np
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.utils.import_utils import register_third_party_plugins

from lerobot_fls.env import PegTransferEnv


def _batch_of_one(obs: dict) -> dict:
    """An env observation as a batch of 1, the layout ``preprocess_observation`` reads."""
    return {
        "pixels": {name: image[None] for name, image in obs["pixels"].items()},
        "agent_pos": obs["agent_pos"][None],
    }


def select_action_latency_ms(
    policy, preprocessor, postprocessor, env: PegTransferEnv, steps: int, warmup: int = 10
) -> dict[str, np.ndarray]:
    """Wall times (ms) over a closed-loop rollout at batch 1, each (steps,): ``select_action`` alone
    (``"select_action"``, under ``torch.inference_mode`` as in ``lerobot-eval``'s rollout), and the
    policy's pre- and postprocessor together (``"processors"``)."""
    obs, _ = env.reset(seed=0, options={"source_peg": 0})
    policy.reset()
    times: dict[str, list[float]] = {"select_action": [], "processors": []}
    for i in range(warmup + steps):
        observation = preprocess_observation(_batch_of_one(obs))
        start = time.perf_counter()
        batch = preprocessor(observation)
        preprocessed = time.perf_counter()
        with torch.inference_mode():
            action = policy.select_action(batch)
        selected = time.perf_counter()
        command = postprocessor(action)
        postprocessed = time.perf_counter()
        if i >= warmup:
            times["select_action"].append((selected - preprocessed) * 1e3)
            times["processors"].append((preprocessed - start + postprocessed - selected) * 1e3)
        obs, _, terminated, truncated, _ = env.step(
            np.clip(
                command.squeeze(0).numpy().astype(np.float32), env.action_space.low, env.action_space.high
            )
        )
        if terminated or truncated:
            obs, _ = env.reset(seed=i)
            policy.reset()
    return {name: np.asarray(values) for name, values in times.items()}


def checkpoint_select_action_ms(
    policy_path: str, steps: int = 100, torch_threads: int = 1
) -> dict[str, float]:
    """``select_action`` at batch 1 of the checkpoint at ``policy_path`` over ``steps`` closed-loop steps
    on ``torch_threads`` threads: mean, median and largest wall time (ms). The mean is the per-step cost
    of policies that plan once per chunk (ACT, Diffusion); the largest, a step that plans."""
    register_third_party_plugins()
    config = PreTrainedConfig.from_pretrained(policy_path)
    config.device = "cpu"
    policy = get_policy_class(config.type).from_pretrained(policy_path, config=config).eval()
    preprocessor, postprocessor = make_pre_post_processors(config, pretrained_path=policy_path)
    env = PegTransferEnv()
    threads = torch.get_num_threads()
    torch.set_num_threads(torch_threads)
    try:
        times = select_action_latency_ms(policy, preprocessor, postprocessor, env, steps)["select_action"]
    finally:
        torch.set_num_threads(threads)
        env.close()
    return {
        "mean_ms": float(times.mean()),
        "median_ms": float(np.median(times)),
        "max_ms": float(times.max()),
        "torch_threads": torch_threads,
    }
