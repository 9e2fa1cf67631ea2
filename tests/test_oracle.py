"""The scripted oracle solves the task with real contact, and the stages need a real transfer."""

import numpy as np
import pytest

from lerobot_fls.env import PegTransferEnv
from lerobot_fls.oracle import ScriptedOracle
from lerobot_fls.task import HANDED_OVER, LIFTED, PLACED


@pytest.fixture(scope="module")
def env():
    env = PegTransferEnv()
    yield env
    env.close()


@pytest.mark.parametrize("peg", [0, 1, 2])
def test_oracle_transfers_the_ring_from_each_source_peg(env, peg):
    obs, info = env.reset(seed=10 + peg, options={"source_peg": peg})
    oracle = ScriptedOracle(env)
    stages, tip_errors, port_errors, link_contacts = [0], [], [], 0
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(oracle.act())
        assert reward == info["stage"]
        stages.append(info["stage"])
        tip_errors.append(info["tip_error_m"].max())
        port_errors.append(info["port_error_m"].max())
        link_contacts += env.physics.arm_link_contacts()
        if terminated or truncated:
            break
    assert info["is_success"] and terminated
    assert stages == sorted(stages) and {LIFTED, HANDED_OVER, PLACED} <= set(stages)
    assert max(tip_errors) < 1e-3, "the simulated tip must follow the command within 1 mm"
    assert max(port_errors) < 1e-3, "the shaft must stay within 1 mm of its port"
    assert link_contacts == 0
    assert not env.physics.ring_contacts() & {"left_jaw_a", "left_jaw_b", "right_jaw_a", "right_jaw_b"}


def test_ring_put_on_the_target_peg_without_a_transfer_is_no_success(env):
    """Success needs lift, handover and placement in order; a ring that is just there does not count."""
    obs, _ = env.reset(seed=0, options={"source_peg": 0})
    env.physics.set_ring_pose(np.array([*env.layout.target_peg_m, 0.0041]), 0.0)
    hold = np.concatenate([obs["agent_pos"][:6], [0.0, 0.0]]).astype(np.float32)
    for _ in range(5):
        _, reward, terminated, _, info = env.step(hold)
    assert env.physics.ring_bottom_z_m() < 1e-3
    assert info["stage"] == 0 and not info["is_success"] and not terminated and reward == 0.0
