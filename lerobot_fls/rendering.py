"""Camera images that skip drawing the static geoms a fixed camera can never see.

MuJoCo hands every geom of the scene to OpenGL, and Mesa's software rasteriser processes the box's
walls, cover and floor although none of them shows in the endoscope's image (outside its view or
behind the board). For a camera fixed in the world, a static geom (one welded to the world body) that
changes no pixel of the static scene (every moving geom left out) is never seen in any frame: no
moving geom can uncover it. Such geoms get alpha 0 in the renderer's own copy of the model, which
MuJoCo skips, so each image is the same bytes as MuJoCo's full render at about two thirds of its cost
for the endoscope (``benchmarks/env_throughput.py`` prints both).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np


class CameraRenderer:
    """Images of one fixed-size view of ``camera``; ``size`` is (width, height) in pixels and must fit the
    model's offscreen buffer. Holds a GL context: make it in the process that renders, ``close()`` it
    before a fork."""

    def __init__(self, model: mujoco.MjModel, camera: str, size: tuple[int, int]) -> None:
        self.camera = camera
        self._model = copy.copy(model)  # geom alphas of its own; the physics never reads them
        self._renderer = mujoco.Renderer(self._model, height=size[1], width=size[0])
        self.hidden_geoms = self._never_visible_static_geoms()
        self._model.geom_rgba[self.hidden_geoms, 3] = 0.0

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """(height, width, 3) uint8 image of ``camera`` in the state ``data`` (of the model given)."""
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        """Release the GL context."""
        self._renderer.close()

    def _never_visible_static_geoms(self) -> np.ndarray:
        """Indices of the static geoms whose removal leaves the static scene's image unchanged; none for a
        camera that moves (on a moving body or tracking one)."""
        m = self._model
        cam = m.camera(self.camera).id
        if m.body_weldid[m.cam_bodyid[cam]] != 0 or m.cam_mode[cam] != mujoco.mjtCamLight.mjCAMLIGHT_FIXED:
            return np.zeros(0, dtype=int)
        alpha = m.geom_rgba[:, 3].copy()
        static = np.flatnonzero((m.body_weldid[m.geom_bodyid] == 0) & (alpha > 0))
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)  # static geom poses do not depend on the joints
        m.geom_rgba[:, 3] = 0.0
        m.geom_rgba[static, 3] = alpha[static]
        static_scene = self.render(data).copy()
        hidden = []
        for geom in static:
            m.geom_rgba[geom, 3] = 0.0
            if np.array_equal(self.render(data), static_scene):
                hidden.append(geom)
            else:
                m.geom_rgba[geom, 3] = alpha[geom]
        m.geom_rgba[:, 3] = alpha
        return np.array(hidden, dtype=int)
