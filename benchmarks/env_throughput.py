"""Throughput of lerobot_fls/PegTransfer-v0 on one core: env steps/s with the endoscope image on,
mj_step time, port-IK time per call, render time per frame. Target: >= 300 env steps/s.

Runs the scripted oracle (the realistic load: contacts, grasps, IK motion) for a few episodes. The
reference, measured in the same run, is what one step's parts cost alone (the physics substeps, two IK
calls and one endoscope render): the rest is the env's own overhead.

    MUJOCO_GL=egl python benchmarks/env_throughput.py [--episodes 6]
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np

from lerobot_fls.constants import EPISODE_STEPS
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.oracle import ScriptedOracle

TARGET_STEPS_PER_S = 300.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    env = PegTransferEnv()

    steps, elapsed = 0, 0.0
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=episode, options={"source_peg": episode % 3})
        oracle = ScriptedOracle(env)
        start = time.perf_counter()
        for _ in range(EPISODE_STEPS):
            obs, _, terminated, _, _ = env.step(oracle.act())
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
    env.close()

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
    print(f"endoscope render per frame: {render_ms:.2f} ms")


if __name__ == "__main__":
    main()
