"""Camera images that skip drawing the geoms a fixed camera cannot see.

MuJoCo hands every geom of the scene to OpenGL, and Mesa's software rasteriser processes the box's
walls, cover and floor and the arms' links although none of them shows in the endoscope's image
(outside its view or behind the board). For a camera fixed in the world, a static geom (one welded to
the world body) that changes no pixel of the static scene (every moving geom left out) is never seen
in any frame: no moving geom can uncover it. A moving geom whose bounding sphere lies wholly outside
the camera's view frustum shows in no pixel of the current frame. Such geoms get alpha 0 in the
renderer's own copy of the model (the static ones once, the moving ones frame by frame), which MuJoCo
skips, so each image is the same bytes as MuJoCo's full render at about half its cost for the
endoscope (``benchmarks/env_throughput.py`` prints both).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np


class CameraRenderer:
    """Images of one fixed-size view of ``camera``; ``size`` is (width, height) in pixels. Holds a GL
    context: make it in the process that renders, ``close()`` it before a fork."""

    def __init__(self, model: mujoco.MjModel, camera: str, size: tuple[int, int]) -> None:
        self.camera = camera
        self._model = copy.copy(model)  # geom alphas and buffer size of its own; the physics never reads them
        self._model.vis.global_.offwidth, self._model.vis.global_.offheight = size
        self._renderer = mujoco.Renderer(self._model, height=size[1], width=size[0])
        m = self._model
        cam = m.camera(camera).id
        self.hidden_geoms = np.zeros(0, dtype=int)
        self._frustum: _CameraFrustum | None = None
        if _is_fixed(m, cam):
            rest = mujoco.MjData(m)
            mujoco.mj_forward(m, rest)  # the static geoms' and the camera's poses do not depend on the joints
            self.hidden_geoms = self._never_visible_static_geoms(rest)
            m.geom_rgba[self.hidden_geoms, 3] = 0.0
            self._frustum = _CameraFrustum.of_fixed_camera(m, cam, size, rest)
        self._moving_geoms = np.flatnonzero(
            (m.body_weldid[m.geom_bodyid] != 0) & (m.geom_rgba[:, 3] > 0) & (m.geom_rbound > 0)
        )
        self._moving_alpha = m.geom_rgba[self._moving_geoms, 3].copy()
        self._moving_radius_m = m.geom_rbound[self._moving_geoms]

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """(height, width, 3) uint8 image of ``camera`` in the state ``data`` (of the model given)."""
        if self._frustum is not None:
            outside = self._frustum.excludes(data.geom_xpos[self._moving_geoms], self._moving_radius_m)
            self._model.geom_rgba[self._moving_geoms, 3] = np.where(outside, 0.0, self._moving_alpha)
        return self._draw(data)

    def _draw(self, data: mujoco.MjData) -> np.ndarray:
        """The image of the model's geoms with their current alphas."""
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        """Release the GL context."""
        self._renderer.close()

    def _never_visible_static_geoms(self, rest: mujoco.MjData) -> np.ndarray:
        """Indices of the static geoms whose removal leaves the static scene's image unchanged, for a fixed
        camera; ``rest`` is a state of the model after ``mj_forward``."""
        m = self._model
        alpha = m.geom_rgba[:, 3].copy()
        static = np.flatnonzero((m.body_weldid[m.geom_bodyid] == 0) & (alpha > 0))
        m.geom_rgba[:, 3] = 0.0
        m.geom_rgba[static, 3] = alpha[static]
        static_scene = self._draw(rest).copy()
        hidden = []
        for geom in static:
            m.geom_rgba[geom, 3] = 0.0
            if np.array_equal(self._draw(rest), static_scene):
                hidden.append(geom)
            else:
                m.geom_rgba[geom, 3] = alpha[geom]
        m.geom_rgba[:, 3] = alpha
        return np.array(hidden, dtype=int)


def _is_fixed(model: mujoco.MjModel, cam: int) -> bool:
    """Whether camera ``cam`` stays put in the world: on a static body and not tracking anything."""
    return bool(
        model.body_weldid[model.cam_bodyid[cam]] == 0
        and model.cam_mode[cam] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED
    )


class _CameraFrustum:
    """The view frustum of a fixed perspective camera in the world frame: its side and near planes."""

    # A sphere counts as outside a plane only beyond this distance (m), a margin over rounding.
    MARGIN_M = 1e-3

    def __init__(self, position_m: np.ndarray, normals: np.ndarray, offsets_m: np.ndarray) -> None:
        self.position_m = position_m  # (3,) the camera's position
        self.normals = normals  # (5, 3) outward unit normals: top, bottom, right, left, near
        self.offsets_m = offsets_m  # (5,) each plane's signed distance from the camera along its normal

    @classmethod
    def of_fixed_camera(
        cls, model: mujoco.MjModel, cam: int, size: tuple[int, int], rest: mujoco.MjData
    ) -> _CameraFrustum | None:
        """The frustum of the fixed camera ``cam`` for an image of ``size`` (width, height), its pose from
        ``rest`` (a state after ``mj_forward``); None where the projection is not given by the vertical
        field of view alone."""
        perspective = model.cam_projection[cam] == mujoco.mjtProjection.mjPROJ_PERSPECTIVE
        if not perspective or np.any(model.cam_sensorsize[cam] > 0):
            return None
        axes = rest.cam_xmat[cam].reshape(3, 3)  # columns: the camera's x (right), y (up), z (backwards)
        tan_y = np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
        tan_x = tan_y * size[0] / size[1]
        in_camera = np.array([[0, 1, tan_y], [0, -1, tan_y], [1, 0, tan_x], [-1, 0, tan_x], [0, 0, 1]])
        in_camera /= np.linalg.norm(in_camera, axis=1, keepdims=True)
        z_near_m = model.vis.map.znear * model.stat.extent
        offsets = np.array([0, 0, 0, 0, -z_near_m])
        return cls(rest.cam_xpos[cam].copy(), in_camera @ axes.T, offsets)

    def excludes(self, centres_m: np.ndarray, radii_m: np.ndarray) -> np.ndarray:
        """(n,) bool: whether each sphere (centres (n, 3), radii (n,), m) lies wholly outside the frustum."""
        distance = (centres_m - self.position_m) @ self.normals.T - self.offsets_m
        return np.any(distance > (radii_m + self.MARGIN_M)[:, None], axis=1)
