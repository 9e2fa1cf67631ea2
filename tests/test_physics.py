"""The MuJoCo scene: compiles, is consistent with the IK model, and simulates without warnings."""

import mujoco
import numpy as np
import pytest

from lerobot_fls.env import PegTransferEnv
from lerobot_fls.layout import ARMS, BoardLayout
from lerobot_fls.physics import FLSPhysics
from lerobot_fls.port_ik import PortIK


@pytest.fixture(scope="module")
def physics():
    return FLSPhysics(BoardLayout())


def test_scene_has_both_arms_ring_pegs_and_cameras(physics):
    m = physics.model
    bodies = {m.body(i).name for i in range(m.nbody)}
    for side in ARMS:
        assert f"{side}/tip" in bodies
        assert len(physics.jaw_geoms[side]) == 2
    assert {m.camera(i).name for i in range(m.ncam)} >= {"endoscope", "overview"}
    n_pegs = len(BoardLayout().all_pegs_m)
    assert sum(m.geom(i).name.startswith("peg") for i in range(m.ngeom)) == n_pegs
    ring_mass_g = m.body_mass[physics.ring_body] * 1e3
    assert 0.5 < ring_mass_g < 2.0


def test_full_fls_board_has_twelve_pegs():
    physics = FLSPhysics(BoardLayout.full_fls())
    assert sum(physics.model.geom(i).name.startswith("peg") for i in range(physics.model.ngeom)) == 12


def test_ring_clears_the_peg_by_about_one_millimetre():
    layout = BoardLayout()
    clearance_m = layout.ring.hole_apothem_m - layout.peg.radius_m
    assert clearance_m == pytest.approx(0.001)


@pytest.mark.parametrize("side", ARMS)
def test_ik_model_forward_kinematics_matches_mujoco(physics, side):
    mount = BoardLayout().arm(side)
    ik = PortIK(mount.base_pos_m, mount.base_yaw_rad, mount.port_m)
    rng = np.random.default_rng(0)
    data = mujoco.MjData(physics.model)
    for _ in range(5):
        q = np.array(mount.home_q_seed_rad) + rng.uniform(-0.5, 0.5, 7)
        ik.set_state(q)
        data.qpos[physics.arm_qpos_adr[side]] = q
        mujoco.mj_kinematics(physics.model, data)
        mujoco_tip = data.xpos[physics.tip_body[side]]
        np.testing.assert_allclose(ik.tip_world(), mujoco_tip, atol=1e-9)


def test_random_actions_for_1000_steps_raise_no_mujoco_warning():
    env = PegTransferEnv()
    rng = np.random.default_rng(0)
    env.action_space.seed(0)
    env.reset(seed=0)
    for step in range(1000):
        # Random walk of the tip targets inside the action space, random jaw commands.
        if step % 100 == 0:
            action = env.action_space.sample()
        action = np.clip(
            action + rng.normal(0, 0.004, 8).astype(np.float32), env.action_space.low, env.action_space.high
        )
        _, _, terminated, _, _ = env.step(action)
        if terminated:
            env.reset(seed=step)
        assert all(w.number == 0 for w in env.physics.data.warning), [
            w.number for w in env.physics.data.warning
        ]
        assert np.all(np.isfinite(env.physics.data.qpos))
    env.close()
