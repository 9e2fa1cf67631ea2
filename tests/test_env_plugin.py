"""The ``lerobot_env_fls`` plugin: discovery by LeRobot, the ``fls`` config, and ``make_env`` vector envs."""

import subprocess
import sys
import textwrap
from dataclasses import dataclass

import draccus
import gymnasium as gym
import numpy as np
import pytest
import torch
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env, make_env_config
from lerobot.envs.utils import env_to_policy_features, preprocess_observation
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE
from lerobot_env_fls import FLSEnvConfig

from lerobot_fls.video import LABEL_HEIGHT_PX

ENDOSCOPE = f"{OBS_IMAGES}.endoscope"


@dataclass
class _CommandLine:
    """Stands in for lerobot-eval's config: an ``env`` choice parsed from ``--env.*`` arguments."""

    env: EnvConfig


def test_plugin_discovery_registers_fls_in_a_fresh_interpreter():
    script = textwrap.dedent(
        """
        from lerobot.envs.configs import EnvConfig
        from lerobot.utils.import_utils import register_third_party_plugins

        assert "fls" not in EnvConfig.get_known_choices()
        register_third_party_plugins()
        print(EnvConfig.get_choice_class("fls").__module__)
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "lerobot_env_fls.configs"


def test_default_config_targets_the_registered_gym_id():
    cfg = make_env_config("fls")
    assert isinstance(cfg, FLSEnvConfig)
    assert cfg.type == "fls"
    assert cfg.gym_id == "lerobot_fls/PegTransfer-v0"
    assert cfg.fps == 10
    assert cfg.gym_kwargs == {
        "obs_type": "pixels_agent_pos",
        "render_mode": "rgb_array",
        "image_width": 128,
        "image_height": 96,
        "render_width": 320,
        "render_height": 240,
        "source_peg": None,
        "episode_record_dir": None,
        "shield_constraints": None,
        "shield_mode": "hard",
        "max_episode_steps": 400,
    }


def test_default_policy_features():
    features = env_to_policy_features(make_env_config("fls"))
    assert {key: ft.shape for key, ft in features.items()} == {
        ACTION: (8,),
        OBS_STATE: (8,),
        ENDOSCOPE: (3, 96, 128),
    }


def test_command_line_sizes_and_obs_type_reach_the_features():
    args = [
        "--env.type=fls",
        "--env.image_width=64",
        "--env.image_height=48",
        "--env.obs_type=pixels_agent_pos_environment_state",
    ]
    cfg = draccus.parse(_CommandLine, args=args).env
    assert isinstance(cfg, FLSEnvConfig)
    features = env_to_policy_features(cfg)
    assert features[ENDOSCOPE].shape == (3, 48, 64)
    assert features[OBS_ENV_STATE].shape == (7,)
    assert cfg.gym_kwargs["image_width"] == 64 and cfg.gym_kwargs["image_height"] == 48


@pytest.mark.parametrize(
    "overrides",
    [{"obs_type": "pixels"}, {"image_width": 0}, {"episode_length": -1}, {"fps": 30}, {"source_peg": 3}],
    ids=str,
)
def test_invalid_config_raises(overrides):
    with pytest.raises(ValueError):
        FLSEnvConfig(**overrides)


def test_source_peg_reaches_every_episode_of_make_env():
    cfg = draccus.parse(_CommandLine, args=["--env.type=fls", "--env.source_peg=2"]).env
    vec = _make_vector_env(cfg, n_envs=2, use_async_envs=False)
    for seed in range(3):
        _, info = vec.reset(seed=seed)
        assert list(info["source_peg"]) == [2, 2]
    vec.close()


def _make_vector_env(cfg: FLSEnvConfig, n_envs: int, use_async_envs: bool) -> gym.vector.VectorEnv:
    envs = make_env(cfg, n_envs=n_envs, use_async_envs=use_async_envs)
    assert list(envs) == ["fls"] and list(envs["fls"]) == [0]
    return envs["fls"][0]


def _check_rollout_through_lerobot(vec: gym.vector.VectorEnv, cfg: FLSEnvConfig, n_envs: int) -> dict:
    """Reset, step twice holding still, and check what lerobot-eval's rollout reads; returns the batch."""
    assert vec.num_envs == n_envs
    assert vec.metadata["render_fps"] == cfg.fps
    assert tuple(vec.call("_max_episode_steps")) == (cfg.episode_length,) * n_envs

    raw, _ = vec.reset(seed=0)
    batch = preprocess_observation(raw)
    image = batch[ENDOSCOPE]
    assert image.shape == (n_envs, 3, cfg.image_height, cfg.image_width)
    assert image.dtype == torch.float32 and 0.0 <= image.min() and image.max() <= 1.0
    assert image.std() > 0, "endoscope image is blank"
    assert batch[OBS_STATE].shape == (n_envs, 8)

    hold = raw["agent_pos"].astype(np.float32)
    for _ in range(2):
        raw, reward, terminated, truncated, info = vec.step(hold)
        assert reward.shape == terminated.shape == truncated.shape == (n_envs,)
        assert info["is_success"].shape == (n_envs,)
        assert not info["is_success"].any()

    # lerobot-eval asks every sub-env for its task, in async workers too
    assert list(vec.call("task_description")) == list(vec.call("task"))
    assert all(task.startswith("transfer the ring from source peg") for task in vec.call("task_description"))

    frames = vec.call("render")
    assert len(frames) == n_envs
    for frame in frames:
        assert (
            frame.shape == (cfg.render_height + LABEL_HEIGHT_PX, 2 * cfg.render_width, 3)
            and frame.dtype == np.uint8
        )
    return preprocess_observation(raw)


def test_sync_vector_env_from_make_env():
    cfg = FLSEnvConfig()
    vec = _make_vector_env(cfg, n_envs=2, use_async_envs=False)
    try:
        assert isinstance(vec, gym.vector.SyncVectorEnv)
        batch = _check_rollout_through_lerobot(vec, cfg, n_envs=2)
        assert OBS_ENV_STATE not in batch
    finally:
        vec.close()


def test_async_vector_env_renders_in_its_workers():
    cfg = FLSEnvConfig()
    vec = _make_vector_env(cfg, n_envs=2, use_async_envs=True)
    try:
        assert isinstance(vec, gym.vector.AsyncVectorEnv)
        _check_rollout_through_lerobot(vec, cfg, n_envs=2)
    finally:
        vec.close()


def test_environment_state_obs_type_through_make_env():
    cfg = FLSEnvConfig(obs_type="pixels_agent_pos_environment_state", image_width=64, image_height=48)
    vec = _make_vector_env(cfg, n_envs=1, use_async_envs=False)
    try:
        batch = _check_rollout_through_lerobot(vec, cfg, n_envs=1)
        env_state = batch[OBS_ENV_STATE]
        assert env_state.shape == (1, 7)
        quaternion = env_state[0, 3:]
        assert torch.isclose(quaternion.norm(), torch.tensor(1.0), atol=1e-4)
    finally:
        vec.close()
