"""The gymnasium env: API compliance, determinism, reset options, bad input."""

import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lerobot_fls
from lerobot_fls.constants import EPISODE_STEPS
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.errors import ActionError, LayoutError


@pytest.fixture(scope="module")
def env():
    env = PegTransferEnv()
    yield env
    env.close()


def _hold(obs) -> np.ndarray:
    return np.concatenate([obs["agent_pos"][:6], [0.0, 0.0]]).astype(np.float32)


def test_registered_with_time_limit_and_render_fps():
    env = gym.make(lerobot_fls.ENV_ID)
    assert env.spec.max_episode_steps == EPISODE_STEPS == 400
    assert env.metadata["render_fps"] == 10
    env.close()


def test_passes_gymnasium_env_checker_without_warnings():
    env = gym.make(lerobot_fls.ENV_ID).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        check_env(env, skip_render_check=False)
    env.close()


def test_observation_and_render(env):
    obs, info = env.reset(seed=0)
    assert obs["pixels"]["endoscope"].shape == (96, 128, 3)
    assert obs["pixels"]["endoscope"].dtype == np.uint8
    assert obs["agent_pos"].shape == (8,) and obs["agent_pos"].dtype == np.float32
    assert "environment_state" not in obs
    frame = env.render()
    assert frame.shape == (260, 640, 3) and frame.dtype == np.uint8 and frame.std() > 0
    assert info["stage"] == 0 and not info["is_success"]
    assert set(info) >= {"is_success", "stage", "source_peg", "tip_error_m", "port_error_m"}


def test_the_video_frame_shows_the_ring_large_enough_to_judge_a_transfer(env):
    env.reset(seed=0, options={"source_peg": 0})
    frame = env.render().astype(int)
    trainer, endoscope = frame[20:, :320], frame[20:, 320:]

    def ring_pixels(image):  # the ring's red, unlike the board, pegs, forceps and walls
        return int(np.sum((image[..., 0] > 120) & (image[..., 1] < 60) & (image[..., 2] < 60)))

    assert ring_pixels(trainer) > 300 and ring_pixels(endoscope) > 300  # 5 px across in the old overview
    assert frame[:20].max() == 255  # the label strip carries text


def test_environment_state_obs_type_gives_the_ring_pose():
    env = PegTransferEnv(obs_type="pixels_agent_pos_environment_state", image_width=64, image_height=48)
    obs, _ = env.reset(seed=0, options={"source_peg": 1})
    assert obs["pixels"]["endoscope"].shape == (48, 64, 3)
    np.testing.assert_allclose(obs["environment_state"][:2], env.layout.source_peg(1), atol=6e-4)
    assert np.linalg.norm(obs["environment_state"][3:]) == pytest.approx(1.0)
    env.close()


def test_same_seed_gives_the_same_observations():
    """A fresh env and replays in one env (whose IK solver has history) give bit-identical rollouts."""
    runs = []
    reused = PegTransferEnv()
    for env in (PegTransferEnv(), reused, reused, reused):
        obs, _ = env.reset(seed=123)
        trace = [obs["pixels"]["endoscope"].copy(), obs["agent_pos"].copy()]
        action = _hold(obs) + np.array([0.01, 0.0, -0.01, -0.01, 0.01, -0.02, 1.0, 0.0], dtype=np.float32)
        for _ in range(8):
            obs, *_ = env.step(action)
            trace += [obs["pixels"]["endoscope"].copy(), obs["agent_pos"].copy()]
        runs.append(trace)
    for run in runs[1:]:
        for a, b in zip(runs[0], run, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("peg", [0, 1, 2])
def test_reset_places_the_ring_on_the_chosen_source_peg(env, peg):
    _, info = env.reset(seed=5, options={"source_peg": peg})
    assert info["source_peg"] == peg
    ring = env.physics.ring_pose()
    assert np.linalg.norm(ring[:2] - env.layout.source_peg(peg)) < 1e-3
    assert env.physics.ring_bottom_z_m() < 1e-3  # resting on the board


def test_random_source_peg_comes_from_the_env_rng(env):
    pegs = {env.reset(seed=s)[1]["source_peg"] for s in range(12)}
    assert pegs == {0, 1, 2}


def test_constructor_source_peg_holds_unless_reset_options_name_another():
    env = PegTransferEnv(source_peg=1)
    assert {env.reset(seed=s)[1]["source_peg"] for s in range(6)} == {1}
    assert env.reset(seed=0, options={"source_peg": 2})[1]["source_peg"] == 2
    env.close()
    with pytest.raises(LayoutError, match=r"valid values are \(0, 1, 2\)"):
        PegTransferEnv(source_peg=3)


@pytest.mark.parametrize("bad", [3, -1, "left", 1.5])
def test_unknown_source_peg_is_a_value_error_naming_the_valid_values(env, bad):
    with pytest.raises(ValueError, match=r"valid values are \(0, 1, 2\)") as excinfo:
        env.reset(seed=0, options={"source_peg": bad})
    assert isinstance(excinfo.value, LayoutError)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_a_value_error(env, value):
    obs, _ = env.reset(seed=0)
    action = _hold(obs)
    action[4] = value
    qpos_before = env.physics.data.qpos.copy()
    with pytest.raises(ValueError, match="NaN or infinite") as excinfo:
        env.step(action)
    assert isinstance(excinfo.value, ActionError)
    np.testing.assert_array_equal(env.physics.data.qpos, qpos_before)  # nothing was simulated


def test_wrong_action_shape_is_a_value_error(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6, dtype=np.float32))


def test_out_of_range_action_is_clipped_to_the_action_space(env):
    obs, _ = env.reset(seed=0)
    action = _hold(obs)
    action[:3] += np.array([-1.0, -1.0, 5.0], dtype=np.float32)  # far outside the box, left arm
    action[6] = 7.0
    for _ in range(30):
        obs, _, _, _, info = env.step(action)
    low, high = env.action_space.low[:3], env.action_space.high[:3]
    corner = np.array([low[0], low[1], high[2]])
    np.testing.assert_array_equal(obs["agent_pos"][:3], corner)  # the target in force is the clipped one
    np.testing.assert_allclose(info["tip_pos_m"][0], corner, atol=2e-3)  # and the tip went there
    assert obs["agent_pos"][6] == 1.0
    assert np.all(info["port_error_m"] < 1e-3)
    assert info["action_clipped"].tolist() == [True, False]  # said, per arm
    _, _, _, _, info = env.step(_hold(obs))
    assert info["action_clipped"].tolist() == [False, False]


@pytest.mark.parametrize("size", [{"image_width": 0}, {"image_height": -4}, {"render_width": 2.5}])
def test_image_sizes_must_be_positive_pixel_counts(size):
    name = next(iter(size))
    with pytest.raises(ValueError, match=f"{name} must be a positive number of pixels"):
        PegTransferEnv(**size)


def test_doing_nothing_reaches_no_stage(env):
    obs, _ = env.reset(seed=1)
    for _ in range(20):
        obs, reward, terminated, _, info = env.step(_hold(obs))
    assert reward == 0.0 and info["stage"] == 0 and not terminated


@pytest.mark.slow
def test_async_vector_env_after_a_reset_in_the_parent_does_not_hang():
    """gymnasium's async vector env forks; a renderer or EGL display inherited by the children would hang
    their first render (run in a subprocess, so that a hang fails the test instead of stalling it)."""
    script = textwrap.dedent("""
        import gymnasium as gym
        import lerobot_fls
        env = gym.make(lerobot_fls.ENV_ID)
        first, _ = env.reset(seed=0)
        vec = gym.make_vec(lerobot_fls.ENV_ID, num_envs=2, vectorization_mode="async")
        obs, _ = vec.reset(seed=0)
        for _ in range(2):
            vec.step(vec.action_space.sample())
        vec.close()
        assert (obs["pixels"]["endoscope"][0] == first["pixels"]["endoscope"]).all()
        again, _ = env.reset(seed=0)  # the parent renders again after the fork
        assert (again["pixels"]["endoscope"] == first["pixels"]["endoscope"]).all()
        env.close()
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
