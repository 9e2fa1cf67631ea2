"""Gymnasium env ``lerobot_fls/PegTransfer-v0``: FLS peg transfer with two port-constrained forceps.

Action ``u`` (8,) float32, board frame (see ``lerobot_fls.layout``): forceps-tip target xyz of the left
arm (m), of the right arm (m), then jaw left, jaw right in [0, 1] (>= 0.5 closes the jaws, as in the
paper). Each step holds the command for 0.1 s (10 Hz): the port IK turns the tip targets into joint
targets, the physics runs 50 steps of 2 ms with the joint targets ramped across the period (updated
every 10 ms) and the ramp velocity fed forward.

Observation: ``pixels: {"endoscope": (H, W, 3) uint8}`` and ``agent_pos`` (8,) float32, the current u:
the tip targets in force (the last action, clipped to the action space; the home tips after a reset)
and the jaw states h in {0, 1} in force, the paper's (x_ref_forcep-left, x_ref_forcep-right, h). With
``obs_type="pixels_agent_pos_environment_state"`` also ``environment_state`` (7,) float64, the ring pose
(position in m, quaternion w x y z).

Reward: the stage reached so far (0 to 3, see ``lerobot_fls.task``); the episode terminates at stage 3.
``info``: ``is_success`` (stage 3), ``stage``, ``source_peg``, ``contact_force_n`` (the largest normal
force of a forceps jaw on the board or a peg during the step, sampled every 10 ms, N) and
``max_contact_force_n`` (the same over the episode so far), and per arm (left, right): ``tip_pos_m``
(2, 3) the simulated tip positions, ``tip_error_m`` the distance from the simulated tip to its target,
``port_error_m`` the distance from the port point to the shaft axis, ``ik_clamped``, whether the
target was out of reach, and ``action_clipped``, whether the commanded tip lay outside the workspace box
(the action space) and was clipped to it.

With ``shield_constraints`` (a constraints file from ``fls exemplar``) every command passes a
``lerobot_fls.shield.ConstraintShield`` in ``shield_mode`` ("hard", "soft" or "none") before the IK;
``info`` then also has ``shield_phase``, ``shield_changed`` and ``shield_correction_m`` (2,) (the z change
of the left, right tip target, m), and the episode record a ``shield`` entry with the episode's
safety figures.

With ``episode_record_dir`` set, every episode that was reset with a seed leaves one JSON record
there when the next reset or ``close()`` ends it: ``episode_seed<seed>.json`` with ``seed``,
``source_peg``, ``stage`` (the highest reached), ``steps`` and ``max_contact_force_n``. This is how
per-episode figures that ``lerobot-eval`` does not keep reach ``fls evaluate``.
"""

from __future__ import annotations

import json
import os
import sys
import weakref
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from lerobot_fls.constants import CONTROL_PERIOD_S, IMAGE_SIZE, JAW_CLOSED_THRESHOLD, JAW_INDICES
from lerobot_fls.constraints import ConstraintSet
from lerobot_fls.errors import ActionError, EnvConfigError
from lerobot_fls.layout import ARMS, BoardLayout
from lerobot_fls.physics import JAW_CLOSED_M, JAW_OPEN_M, FLSPhysics
from lerobot_fls.port_ik import IKResult, PortIK
from lerobot_fls.rendering import CameraRenderer
from lerobot_fls.shield import ConstraintShield, ShieldStep
from lerobot_fls.task import PLACED, STAGE_NAMES, StageTracker, task_string
from lerobot_fls.video import labelled_side_by_side

IK_ITERATIONS = 10  # QP steps per control period: together they span 0.1 s of joint motion
JOINT_TARGET_DECIMALS = 6  # joint targets are quantized to 1 urad (about 1 um at the tip)
SUBSTEPS_PER_TARGET = 5  # physics steps between updates of the ramped joint targets (10 ms)
OBS_TYPES = ("pixels_agent_pos", "pixels_agent_pos_environment_state")
# Tip workspace in the board frame (m): the board's area up to 9 cm above it.
TIP_LOW_M = np.array([-0.085, -0.065, 0.0], dtype=np.float32)
TIP_HIGH_M = np.array([0.085, 0.065, 0.09], dtype=np.float32)
SETTLE_S = 0.2
RING_XY_JITTER_M = 0.0004
RING_YAW_JITTER_RAD = np.deg2rad(5.0)


_LIVE_ENVS: weakref.WeakSet[PegTransferEnv] = weakref.WeakSet()


def _release_gl_before_fork() -> None:
    """Drop every renderer and the EGL display before the process forks (e.g. gymnasium's async vector
    env): a child inheriting them hangs on its first render. Both processes make new ones when they
    next render."""
    for env in list(_LIVE_ENVS):
        env.release_renderers()
    egl = sys.modules.get("mujoco.egl")
    if egl is not None:
        egl._terminate_display()  # what MuJoCo runs at exit; the next GLContext initializes a new display


os.register_at_fork(before=_release_gl_before_fork)


def ring_yaw_facing(layout: BoardLayout, peg_xy_m: np.ndarray, side: str = "right") -> float:
    """Ring yaw (rad) that points lug 0 from ``peg_xy_m`` towards arm ``side``'s port, in the board plane."""
    port = np.asarray(layout.arm(side).port_m[:2])
    direction = port - peg_xy_m
    return float(np.arctan2(direction[1], direction[0]))


class PegTransferEnv(gym.Env):
    """FLS peg transfer: move the ring from a source peg, hand it over, and insert it on the target peg.

    ``obs_type``: one of ``OBS_TYPES``. ``image_width`` x ``image_height``: endoscope image (pixels).
    ``render_width`` x ``render_height``: each of the two views in a ``render()`` frame (pixels).
    ``layout``: board geometry (the paper's simplified board by default).
    ``source_peg``: index of the peg the ring starts on when ``reset`` options do not name one; None
    draws it from the reset seed.
    ``episode_record_dir``: folder for one JSON record per seeded episode (see the module docstring).
    ``shield_constraints`` / ``shield_mode``: run every command through a constraint shield (see the
    module docstring); a missing or malformed file is refused here, before any step.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        obs_type: str = "pixels_agent_pos",
        render_mode: str | None = "rgb_array",
        image_width: int = IMAGE_SIZE[0],
        image_height: int = IMAGE_SIZE[1],
        render_width: int = 320,
        render_height: int = 240,
        layout: BoardLayout | None = None,
        source_peg: int | None = None,
        episode_record_dir: str | Path | None = None,
        shield_constraints: str | Path | None = None,
        shield_mode: str = "hard",
    ) -> None:
        if obs_type not in OBS_TYPES:
            raise EnvConfigError(f"unknown obs_type {obs_type!r}; valid values are {OBS_TYPES}")
        if render_mode not in (None, "rgb_array"):
            raise EnvConfigError(f"unknown render_mode {render_mode!r}; the only render mode is 'rgb_array'")
        for name, size in (
            ("image_width", image_width),
            ("image_height", image_height),
            ("render_width", render_width),
            ("render_height", render_height),
        ):
            if isinstance(size, bool) or not isinstance(size, int) or size < 1:
                raise EnvConfigError(f"{name} must be a positive number of pixels, got {size!r}")
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.image_size = (image_width, image_height)
        self.render_size = (render_width, render_height)
        self.layout = layout or BoardLayout.simplified()
        if source_peg is not None:
            self.layout.source_peg(source_peg)  # raises LayoutError (a ValueError) naming the valid values
        self.default_source_peg = source_peg
        self.episode_record_dir = None if episode_record_dir is None else Path(episode_record_dir)
        self.shield = (
            None
            if shield_constraints is None
            else ConstraintShield(ConstraintSet.load(shield_constraints), shield_mode)
        )
        self.last_shield_step: ShieldStep | None = None
        self.physics = FLSPhysics(self.layout, self.image_size, self.render_size)
        self.n_substeps = int(round(CONTROL_PERIOD_S / self.physics.model.opt.timestep))
        self.ik = {
            s: PortIK(
                m.base_pos_m,
                m.base_yaw_rad,
                m.port_m,
                step_dt_s=CONTROL_PERIOD_S / IK_ITERATIONS,
                max_iterations=IK_ITERATIONS,
            )
            for s in ARMS
            for m in [self.layout.arm(s)]
        }
        self.home_q = {
            s: np.round(
                self.ik[s]
                .home(np.array(self.layout.arm(s).home_q_seed_rad), np.array(self.layout.arm(s).home_tip_m))
                .q,
                JOINT_TARGET_DECIMALS,
            )
            for s in ARMS
        }
        self.tracker = StageTracker(self.layout)
        # (camera, (width, height)) -> renderer, made lazily, in the process that renders
        self._renderers: dict[tuple[str, tuple[int, int]], CameraRenderer] = {}
        _LIVE_ENVS.add(self)
        low = np.concatenate([TIP_LOW_M, TIP_LOW_M, [0.0, 0.0]]).astype(np.float32)
        high = np.concatenate([TIP_HIGH_M, TIP_HIGH_M, [1.0, 1.0]]).astype(np.float32)
        self.action_space: spaces.Box = spaces.Box(low, high, dtype=np.float32)
        obs = {
            "pixels": spaces.Dict(
                {"endoscope": spaces.Box(0, 255, (image_height, image_width, 3), np.uint8)}
            ),
            "agent_pos": spaces.Box(
                np.array([-0.5] * 6 + [0, 0], np.float32),
                np.array([0.5] * 6 + [1, 1], np.float32),
                dtype=np.float32,
            ),
        }
        if obs_type == "pixels_agent_pos_environment_state":
            obs["environment_state"] = spaces.Box(-1.0, 1.0, (7,), np.float64)
        self.observation_space = spaces.Dict(obs)
        self.source_peg = 0
        self.jaw_closed = np.zeros(2, dtype=bool)
        self.q_command = dict(self.home_q)
        self.tip_target = {s: np.array(self.layout.arm(s).home_tip_m) for s in ARMS}
        self.last_ik: dict[str, IKResult] = {}
        self.action_clipped = np.zeros(2, dtype=bool)
        self.episode_seed: int | None = None
        self.episode_steps = 0
        self.step_contact_force_n = 0.0
        self.max_contact_force_n = 0.0

    # --- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._write_episode_record()
        options = options or {}
        n_source = len(self.layout.source_pegs_m)
        source = options.get("source_peg", self.default_source_peg)
        if source is None:
            source = int(self.np_random.integers(n_source))
        peg_xy = self.layout.source_peg(source)  # raises LayoutError (a ValueError) naming the valid values
        self.source_peg = int(source)
        physics = self.physics
        mujoco.mj_resetData(physics.model, physics.data)
        for side in ARMS:
            physics.data.qpos[physics.arm_qpos_adr[side]] = self.home_q[side]
            physics.data.qpos[physics.jaw_qpos_adr[side]] = JAW_OPEN_M
            self.ik[side].set_state(self.home_q[side])
        radius = RING_XY_JITTER_M * np.sqrt(self.np_random.uniform())
        angle = self.np_random.uniform(0.0, 2 * np.pi)
        ring_xy = peg_xy + radius * np.array([np.cos(angle), np.sin(angle)])
        yaw = ring_yaw_facing(self.layout, peg_xy) + self.np_random.uniform(-1, 1) * RING_YAW_JITTER_RAD
        physics.set_ring_pose(np.array([*ring_xy, 0.5 * self.layout.ring.height_m + 1e-4]), yaw)
        self.jaw_closed[:] = False
        self.q_command = dict(self.home_q)
        self.tip_target = {s: np.array(self.layout.arm(s).home_tip_m) for s in ARMS}
        self.last_ik = {}
        self.action_clipped = np.zeros(2, dtype=bool)
        self._hold_command(int(round(SETTLE_S / physics.model.opt.timestep)))
        self.tracker.reset()
        self.episode_seed, self.episode_steps = seed, 0
        self.step_contact_force_n = self.max_contact_force_n = 0.0
        self.last_shield_step = None
        if self.shield is not None:
            self.shield.reset(self.agent_pos())
        return self._observation(), self._info()

    def step(self, action):
        u = np.asarray(action, dtype=np.float64)
        if u.shape != self.action_space.shape:
            raise ActionError(f"action must have shape {self.action_space.shape}, got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ActionError(f"action contains NaN or infinite values: {u.tolist()}")
        clipped = np.clip(u, self.action_space.low, self.action_space.high)
        self.action_clipped = np.array(
            [np.any(clipped[3 * i : 3 * i + 3] != u[3 * i : 3 * i + 3]) for i in range(2)]
        )
        u = clipped
        if self.shield is not None:
            self.last_shield_step = self.shield.filter(u)
            u = self.last_shield_step.command
        q_start = dict(self.q_command)
        for i, side in enumerate(ARMS):
            self.tip_target[side] = u[3 * i : 3 * i + 3]
            self.last_ik[side] = self.ik[side].solve(self.tip_target[side])
            # placo's QP differs run to run in the last digits (memory-alignment dependent); quantizing the
            # joint targets keeps those differences out of the physics, so a seed replays exactly.
            self.q_command[side] = np.round(self.last_ik[side].q, JOINT_TARGET_DECIMALS)
        self.jaw_closed = u[list(JAW_INDICES)] >= JAW_CLOSED_THRESHOLD
        self._ramp_command(q_start, self.q_command)
        self.episode_steps += 1
        self.max_contact_force_n = max(self.max_contact_force_n, self.step_contact_force_n)
        if self.shield is not None:
            self.shield.observe(self.agent_pos(), np.array([self.physics.shaft(s).tip_m[2] for s in ARMS]))
        stage = self.tracker.update(self.physics)
        terminated = stage == PLACED
        return self._observation(), float(stage), terminated, False, self._info()

    @property
    def task_description(self) -> str:
        """The episode's instruction in words (``lerobot-eval`` passes it to language-conditioned policies)."""
        return task_string(self.source_peg)

    @property
    def task(self) -> str:
        return self.task_description

    def render(self) -> np.ndarray:
        """(render_height + 20, 2 * render_width, 3) uint8 video frame: the trainer camera's view into the
        box beside the endoscope's, under a strip naming the source peg and the stage reached."""
        stage = self.tracker.stage
        label = f"source peg {self.source_peg} | stage {stage}/{PLACED}: {STAGE_NAMES[stage]}"
        return labelled_side_by_side(
            self.render_camera("trainer", self.render_size),
            self.render_camera("endoscope", self.render_size),
            label,
        )

    def close(self) -> None:
        self._write_episode_record()
        self.release_renderers()

    def release_renderers(self) -> None:
        """Close the cameras' renderers (and their GL contexts); the next render makes new ones."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    # --- internals ----------------------------------------------------------------------------
    def _apply_jaws(self) -> None:
        d, p = self.physics.data, self.physics
        for i, side in enumerate(ARMS):
            d.ctrl[p.jaw_act[side]] = JAW_CLOSED_M if self.jaw_closed[i] else JAW_OPEN_M

    def _hold_command(self, n_steps: int) -> None:
        """Step the physics ``n_steps`` times holding the current joint and jaw commands."""
        p = self.physics
        for side in ARMS:
            p.data.ctrl[p.arm_pos_act[side]] = self.q_command[side]
            p.data.ctrl[p.arm_vel_act[side]] = 0.0
        self._apply_jaws()
        mujoco.mj_step(p.model, p.data, n_steps)

    def _ramp_command(self, q_start: dict[str, np.ndarray], q_end: dict[str, np.ndarray]) -> None:
        """One control period: joint targets ramp linearly from ``q_start`` to ``q_end`` (rad)."""
        p = self.physics
        d = p.data
        velocity = {s: (q_end[s] - q_start[s]) / CONTROL_PERIOD_S for s in ARMS}
        for side in ARMS:
            d.ctrl[p.arm_vel_act[side]] = velocity[side]
        self._apply_jaws()
        n_chunks = self.n_substeps // SUBSTEPS_PER_TARGET
        self.step_contact_force_n = 0.0
        for k in range(1, n_chunks + 1):
            fraction = k / n_chunks
            for side in ARMS:
                d.ctrl[p.arm_pos_act[side]] = q_start[side] + fraction * (q_end[side] - q_start[side])
            mujoco.mj_step(p.model, d, SUBSTEPS_PER_TARGET)
            self.step_contact_force_n = max(self.step_contact_force_n, p.forceps_contact_force_n())
        for side in ARMS:
            d.ctrl[p.arm_vel_act[side]] = 0.0

    def _write_episode_record(self) -> None:
        """Write the record of the episode that is ending, if records are on and it was seeded."""
        if self.episode_record_dir is None or self.episode_seed is None:
            return
        record: dict[str, Any] = {
            "seed": self.episode_seed,
            "source_peg": self.source_peg,
            "stage": self.tracker.stage,
            "steps": self.episode_steps,
            "max_contact_force_n": self.max_contact_force_n,
        }
        if self.shield is not None:
            record["shield"] = {"mode": self.shield.mode, **self.shield.episode.as_record()}
        self.episode_record_dir.mkdir(parents=True, exist_ok=True)
        (self.episode_record_dir / f"episode_seed{self.episode_seed}.json").write_text(json.dumps(record))
        self.episode_seed = None

    def render_camera(self, camera: str, size: tuple[int, int]) -> np.ndarray:
        """(height, width, 3) uint8 image of ``camera`` ("endoscope", "trainer" or "overview"); ``size``
        is (width, height) in pixels."""
        renderer = self._renderers.get((camera, size))
        if renderer is None:
            renderer = CameraRenderer(self.physics.model, camera, size)
            self._renderers[(camera, size)] = renderer
        return renderer.render(self.physics.data)

    def agent_pos(self) -> np.ndarray:
        """(8,) float32 current u: tip targets left, right (m), jaw states h left, right in {0, 1}."""
        tips = [self.tip_target[side] for side in ARMS]
        return np.concatenate([*tips, self.jaw_closed.astype(float)]).astype(np.float32)

    def _observation(self) -> dict[str, Any]:
        obs: dict[str, Any] = {
            "pixels": {"endoscope": self.render_camera("endoscope", self.image_size)},
            "agent_pos": self.agent_pos(),
        }
        if self.obs_type == "pixels_agent_pos_environment_state":
            obs["environment_state"] = self.physics.ring_pose()
        return obs

    def _info(self) -> dict[str, Any]:
        p = self.physics
        tips = np.array([p.shaft(s).tip_m for s in ARMS])
        tip_error = [float(np.linalg.norm(tips[i] - self.tip_target[s])) for i, s in enumerate(ARMS)]
        shield = {}
        if self.shield is not None:
            step = self.last_shield_step
            shield = {
                "shield_phase": self.shield.phase,
                "shield_changed": step is not None and step.changed,
                "shield_correction_m": np.zeros(2) if step is None else step.correction_m,
            }
        return shield | {
            "is_success": self.tracker.stage == PLACED,
            "stage": self.tracker.stage,
            "source_peg": self.source_peg,
            "contact_force_n": self.step_contact_force_n,
            "max_contact_force_n": self.max_contact_force_n,
            "tip_pos_m": tips,
            "tip_error_m": np.array(tip_error),
            "port_error_m": np.array([p.port_error_m(s) for s in ARMS]),
            "ik_clamped": np.array([self.last_ik[s].clamped if s in self.last_ik else False for s in ARMS]),
            "action_clipped": self.action_clipped.copy(),
        }
