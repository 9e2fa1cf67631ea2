"""Camera images without the never-visible static geoms and the moving geoms outside the view: the same
bytes as MuJoCo's full render."""

import mujoco
import numpy as np
import pytest

from lerobot_fls.env import PegTransferEnv
from lerobot_fls.oracle import ScriptedOracle
from lerobot_fls.rendering import CameraRenderer

# A camera looking down -x at a wall; behind the wall a static sphere and a free (moving) sphere, above
# the wall a static box in view, and a second camera on the moving body.
SCENE = """
<mujoco>
  <visual><global offwidth="64" offheight="48"/><quality shadowsize="0"/></visual>
  <worldbody>
    <light pos="1 0 2"/>
    <camera name="fixed" pos="1 0 0.2" xyaxes="0 1 0 0 0 1" fovy="60"/>
    <geom name="wall" type="box" pos="0 0 0" size="0.01 1 0.2" rgba="0.8 0.2 0.2 1"/>
    <geom name="behind_wall" type="sphere" pos="-0.3 0 0" size="0.05" rgba="0.2 0.8 0.2 1"/>
    <geom name="in_view" type="box" pos="0 0 0.45" size="0.05 0.05 0.05" rgba="0.2 0.2 0.8 1"/>
    <body name="mover" pos="-0.3 0 0.1">
      <freejoint/>
      <geom name="moving" type="sphere" size="0.05" rgba="0.9 0.9 0.1 1"/>
      <camera name="riding" pos="0 0 0.3" xyaxes="0 1 0 0 0 1"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene():
    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _names(model, geoms) -> set[str]:
    return {model.geom(int(g)).name for g in geoms}


def test_a_fixed_camera_skips_only_static_geoms_it_cannot_see(scene):
    model, data = scene
    renderer = CameraRenderer(model, "fixed", (64, 48))
    assert _names(model, renderer.hidden_geoms) == {"behind_wall"}  # never the moving sphere
    full = mujoco.Renderer(model, height=48, width=64)
    for height in (0.1, 0.3, 0.6):  # the moving sphere behind the wall, then above it, in view
        data.qpos[2] = height
        mujoco.mj_forward(model, data)
        full.update_scene(data, camera="fixed")
        np.testing.assert_array_equal(renderer.render(data), full.render())
    assert model.geom_rgba[:, 3].min() == 1.0  # the caller's model keeps its colours
    renderer.close()
    full.close()


def test_a_moving_geom_is_skipped_in_the_frames_it_is_outside_the_view(scene):
    model, data = scene
    renderer = CameraRenderer(model, "fixed", (64, 48))
    full = mujoco.Renderer(model, height=48, width=64)
    moving = model.geom("moving").id
    for side_m, outside in ((0.0, False), (3.0, True), (0.1, False)):  # in view, far to the side, back
        data.qpos[:3] = (-0.3, side_m, 0.6)
        mujoco.mj_forward(model, data)
        full.update_scene(data, camera="fixed")
        np.testing.assert_array_equal(renderer.render(data), full.render())
        assert (renderer._model.geom_rgba[moving, 3] == 0.0) == outside
    renderer.close()
    full.close()


def test_a_camera_on_a_moving_body_skips_nothing(scene):
    model, data = scene
    renderer = CameraRenderer(model, "riding", (64, 48))
    assert len(renderer.hidden_geoms) == 0
    renderer.render(data)
    assert renderer._model.geom_rgba[:, 3].min() == 1.0
    renderer.close()


def test_env_images_are_the_bytes_of_mujocos_full_render():
    env = PegTransferEnv()
    model, data = env.physics.model, env.physics.data
    views = [("endoscope", env.image_size), ("trainer", env.render_size)]
    full = {view: mujoco.Renderer(model, height=view[1][1], width=view[1][0]) for view in views}
    compared = 0
    for seed, peg in [(300, 0), (301, 2)]:
        env.reset(seed=seed, options={"source_peg": peg})
        oracle = ScriptedOracle(env)
        for step in range(120):  # reach, grasp, lift and move: the forceps sweep the endoscope's view
            env.step(oracle.act())
            if step % 4 == 0:
                for camera, size in views:
                    full[(camera, size)].update_scene(data, camera=camera)
                    np.testing.assert_array_equal(
                        env.render_camera(camera, size), full[(camera, size)].render()
                    )
                    compared += 1
    assert compared == 120
    endoscope = env._renderers[("endoscope", env.image_size)]
    assert len(endoscope.hidden_geoms) > 0
    assert np.any(endoscope._model.geom_rgba[endoscope._moving_geoms, 3] == 0.0)  # the arms' links
    env.close()
    for renderer in full.values():
        renderer.close()
