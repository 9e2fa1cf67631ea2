"""Throughput of lerobot_fls/PegTransfer-v0 on one core: env steps/s with the endoscope image on,
mj_step time, port-IK time per call, render time per frame (against MuJoCo's full render of the same
image); then gymnasium's async vector env of one env per core replaying the same actions. Targets:
>= 300 env steps/s on one core, and the vector env >= 1.8x that on 2 cores.

Runs the scripted oracle (the realistic load: contacts, grasps, IK motion) for a few episodes. The
reference, measured in the same run, is what one step's parts cost alone (the physics substeps, two IK
calls and one endoscope render): the rest is the env's own overhead.

    MUJOCO_GL=egl python benchmarks/env_throughput.py [--episodes 6]
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import mujoco
import numpy as np

from lerobot_fls import ENV_ID
from lerobot_fls.constants import EPISODE_STEPS
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.oracle import ScriptedOracle

TARGET_STEPS_PER_S = 300.0
TARGET_VECTOR_SPEEDUP = 1.8


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    cores = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cores)})  # one core
    env = PegTransferEnv()

    steps, elapsed = 0, 0.0
    actions: list[list[np.ndarray]] = []  # each episode's oracle actions, replayed by the vector env
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=episode, options={"source_peg": episode % 3})
        oracle = ScriptedOracle(env)
        actions.append([])
        start = time.perf_counter()
        for _ in range(EPISODE_STEPS):
            action = oracle.act()
            obs, _, terminated, _, _ = env.step(action)
            actions[-1].append(action)
            steps += 1
            if terminated:
                break
        elapsed += time.perf_counter() - start
    env_rate = steps / elapsed

    physics = env.physics
    n = 2000
    start = time.perf_counter()
    mujoco.mj_step(physics.model, physics.data, n)
    mj_step_us = (time.perf_counter() - start) / n * 1e6

    ik = env.ik["right"]
    ik.set_state(env.home_q["right"])
    home = np.array(env.layout.right_arm.home_tip_m)
    targets = home + np.random.default_rng(0).uniform(-0.004, 0.004, (200, 3))  # 10 Hz-sized moves
    start = time.perf_counter()
    for target in targets:
        ik.solve(target)
    ik_ms = (time.perf_counter() - start) / len(targets) * 1e3

    frames = 200
    start = time.perf_counter()
    for _ in range(frames):
        env.render_camera("endoscope", env.image_size)
    render_ms = (time.perf_counter() - start) / frames * 1e3
    full = mujoco.Renderer(physics.model, height=env.image_size[1], width=env.image_size[0])
    start = time.perf_counter()
    for _ in range(frames):
        full.update_scene(physics.data, camera="endoscope")
        full.render()
    full_render_ms = (time.perf_counter() - start) / frames * 1e3
    full.close()
    env.close()

    os.sched_setaffinity(0, cores)  # the vector env's workers inherit this process's cores
    vector_rate = vector_steps_per_s(actions, len(cores))

    print(
        f"env steps/s (endoscope {env.image_size[0]}x{env.image_size[1]} on, oracle): {env_rate:.1f}"
        f"  (target {TARGET_STEPS_PER_S:.0f}: {'met' if env_rate >= TARGET_STEPS_PER_S else 'NOT met'})"
    )
    parts_ms = mj_step_us * env.n_substeps / 1e3 + 2 * ik_ms + render_ms
    print(
        f"  one step {1e3 / env_rate:.2f} ms against {parts_ms:.2f} ms for its parts alone "
        f"(x{1e3 / env_rate / parts_ms:.2f}: the rest is the env's own work)"
    )
    print(
        f"mj_step: {mj_step_us:.1f} us  ({env.n_substeps} per env step = {mj_step_us * env.n_substeps / 1e3:.2f} ms)"
    )
    print(f"port IK per call (one arm, 10 Hz-sized move): {ik_ms:.3f} ms")
    print(
        f"endoscope render per frame: {render_ms:.2f} ms against {full_render_ms:.2f} ms for MuJoCo's full scene "
        f"(x{full_render_ms / render_ms:.2f}; the same image without the geoms it cannot show)"
    )
    speedup = vector_rate / env_rate
    print(
        f"async vector env, {len(cores)} envs on {len(cores)} cores: {vector_rate:.1f} steps/s, x{speedup:.2f} "
        f"one core (target x{TARGET_VECTOR_SPEEDUP}: {'met' if speedup >= TARGET_VECTOR_SPEEDUP else 'NOT met'})"
    )


def vector_steps_per_s(actions: list[list[np.ndarray]], num_envs: int) -> float:
    """Env steps per second of ``gymnasium.make_vec(..., vectorization_mode="async")`` with ``num_envs``
    envs, each replaying the same episodes' actions from the same seeds (the single env's load)."""
    envs = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="async")
    steps, elapsed = 0, 0.0
    try:
        for episode, episode_actions in enumerate(actions):
            envs.reset(seed=[episode] * num_envs, options={"source_peg": episode % 3})
            start = time.perf_counter()
            for action in episode_actions:
                envs.step(np.repeat(action[None], num_envs, axis=0))
                steps += num_envs
            elapsed += time.perf_counter() - start
    finally:
        envs.close()
    return steps / elapsed


if __name__ == "__main__":
    main()
