"""Scripted expert for peg transfer, from privileged state (ring pose, lug positions).

It runs a fixed sequence of phases: approach, lower, grasp, lift with the right forceps; carry the ring
to the handover point; approach, lower and grasp with the left forceps; release and retract the right;
carry the ring above the target peg, lower it onto the peg, release, retract. Tip commands move towards
each phase's goal at a bounded speed; goals are recomputed every step from the ring's current pose, so
the script corrects for slip and swing. Lugs are grasped across their thickness: the chosen lug is the
one pointing most nearly at the forceps' port, so that the horizontal jaw axis lies across it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lerobot_fls.constants import CONTROL_PERIOD_S, EPISODE_STEPS
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.layout import ARMS
from lerobot_fls.task_geometry import (
    TaskGeometry,
    Vec3,
    carry_tip_m,
    grasp_tip_m,
    lug_facing_port,
    retract_tip_m,
)


@dataclass(frozen=True)
class OracleParams:
    """Motion parameters of the scripted expert (SI units) and the task geometry it plans on."""

    speed_m_s: float = 0.04  # tip speed while moving between goals
    slow_speed_m_s: float = 0.015  # tip speed for the last centimetres into a grasp and onto the peg
    reach_tolerance_m: float = 0.0005  # a goal is reached within this distance
    grip_wait_steps: int = 4  # control steps to wait after closing or opening jaws
    geometry: TaskGeometry = field(default_factory=TaskGeometry)


@dataclass
class _Phase:
    name: str
    goals: Callable[[], dict[str, Vec3]]  # tip goals of the arms that move in this phase
    jaws: tuple[bool, bool]  # (left closed, right closed) during the phase
    slow: bool = False
    wait_steps: int = 0


class ScriptedOracle:
    """Solves ``PegTransferEnv`` from privileged state. ``act()`` returns the next action (8,) float32."""

    def __init__(self, env: PegTransferEnv, params: OracleParams | None = None) -> None:
        self.env = env
        self.params = params or OracleParams()
        self.phases = self._make_phases()
        self.reset()

    def reset(self) -> None:
        """Start a new episode from the env's current (just reset) state."""
        self.index = 0
        self.waited = 0
        self.command = {side: self.env.physics.shaft(side).tip_m.copy() for side in ARMS}
        self.lug: dict[str, int | None] = {"left": None, "right": None}  # chosen at the first grasp goal

    @property
    def phase(self) -> str:
        return self.phases[self.index].name if self.index < len(self.phases) else "done"

    # --- geometry from privileged state ------------------------------------------------------
    def _ring_centre(self) -> Vec3:
        return self.env.physics.ring_pose()[:3]

    def _grasp_tip(self, side: str, backoff_m: float = 0.0) -> Vec3:
        lug = self.lug[side]
        if lug is None:
            lug = self.lug[side] = lug_facing_port(self.env.physics, side)
        return grasp_tip_m(self.env.physics, side, lug, self.params.geometry, backoff_m)

    def _carry_tip(self, side: str, ring_goal_m: Vec3) -> Vec3:
        return carry_tip_m(self.env.physics, side, ring_goal_m)

    def _retract_tip(self, side: str) -> Vec3:
        return retract_tip_m(self.env.physics, side, self.params.geometry.pregrasp_backoff_m)

    def _make_phases(self) -> list[_Phase]:
        p, g, layout = self.params, self.params.geometry, self.env.layout
        home = {side: np.array(layout.arm(side).home_tip_m) for side in ARMS}
        handover = np.array([*g.handover_xy_m, g.carry_height_m])
        ring_half_height = 0.5 * layout.ring.height_m
        target = np.asarray(layout.target_peg_m)
        above_target = np.array([*target, layout.peg.height_m + g.above_peg_clearance_m + ring_half_height])
        onto_target = np.array([*target, g.release_bottom_m + ring_half_height])
        retracted: dict[str, Vec3] = {}

        def above_source() -> Vec3:
            """Straight up the source peg's axis, so the ring does not jam on the peg."""
            return np.array([*layout.source_peg(self.env.source_peg), g.carry_height_m])

        def retract_once(side: str) -> Vec3:
            if side not in retracted:
                retracted[side] = self._retract_tip(side)
            return retracted[side]

        return [
            _Phase(
                "right_approach",
                lambda: {"right": self._grasp_tip("right", g.pregrasp_backoff_m)},
                (False, False),
            ),
            _Phase("right_lower", lambda: {"right": self._grasp_tip("right")}, (False, False), slow=True),
            _Phase("right_grasp", lambda: {}, (False, True), wait_steps=p.grip_wait_steps),
            _Phase(
                "lift", lambda: {"right": self._carry_tip("right", above_source())}, (False, True), slow=True
            ),
            _Phase("to_handover", lambda: {"right": self._carry_tip("right", handover)}, (False, True)),
            _Phase(
                "left_approach",
                lambda: {"left": self._grasp_tip("left", g.pregrasp_backoff_m)},
                (False, True),
            ),
            _Phase("left_lower", lambda: {"left": self._grasp_tip("left")}, (False, True), slow=True),
            _Phase("left_grasp", lambda: {}, (True, True), wait_steps=p.grip_wait_steps),
            _Phase("right_release", lambda: {}, (True, False), wait_steps=p.grip_wait_steps),
            _Phase("right_retract", lambda: {"right": retract_once("right")}, (True, False)),
            _Phase("right_home", lambda: {"right": home["right"]}, (True, False)),
            _Phase("to_target", lambda: {"left": self._carry_tip("left", above_target)}, (True, False)),
            _Phase(
                "insert", lambda: {"left": self._carry_tip("left", onto_target)}, (True, False), slow=True
            ),
            _Phase("left_release", lambda: {}, (False, False), wait_steps=p.grip_wait_steps),
            _Phase("left_retract", lambda: {"left": retract_once("left")}, (False, False)),
            _Phase("left_home", lambda: {"left": home["left"]}, (False, False)),
        ]

    # --- policy ---------------------------------------------------------------------------------
    def act(self) -> np.ndarray:
        """The next action (8,) float32: tip targets left, right (m), jaws left, right (1 closed)."""
        jaws = (False, False)
        while self.index < len(self.phases):
            phase = self.phases[self.index]
            jaws = phase.jaws
            if phase.wait_steps:
                if self.waited < phase.wait_steps:
                    self.waited += 1
                    break
                self.waited = 0
                self.index += 1
                continue
            goals = phase.goals()
            speed = self.params.slow_speed_m_s if phase.slow else self.params.speed_m_s
            max_step = speed * CONTROL_PERIOD_S
            reached = all(
                np.linalg.norm(goal - self.env.physics.shaft(side).tip_m) < self.params.reach_tolerance_m
                for side, goal in goals.items()
            )
            if not reached:
                for side, goal in goals.items():
                    delta = goal - self.command[side]
                    distance = float(np.linalg.norm(delta))
                    self.command[side] = self.command[side] + delta * min(
                        1.0, max_step / max(distance, 1e-12)
                    )
                break
            self.index += 1
        left, right = self.command["left"], self.command["right"]
        return np.concatenate([left, right, np.array(jaws, dtype=float)]).astype(np.float32)


@dataclass
class EpisodeResult:
    """Outcome of one oracle episode; frames are filled only when recording."""

    seed: int
    source_peg: int
    success: bool
    stage: int
    steps: int
    max_tip_error_m: float
    max_port_error_m: float
    endoscope_frames: list[np.ndarray]
    video_frames: list[np.ndarray]  # env.render(): the trainer and endoscope views with the stage


def run_oracle_episode(
    env: PegTransferEnv,
    seed: int,
    source_peg: int | None = None,
    record: bool = False,
    max_steps: int = EPISODE_STEPS,
    params: OracleParams | None = None,
) -> EpisodeResult:
    """Reset ``env`` with ``seed`` (and ``source_peg``), run the oracle to the end of the episode."""
    obs, info = env.reset(seed=seed, options=None if source_peg is None else {"source_peg": source_peg})
    oracle = ScriptedOracle(env, params)
    endoscope, video = [], []
    tip_error = port_error = 0.0
    steps = 0
    for steps in range(1, max_steps + 1):  # noqa: B007 (the count is read after the loop)
        if record:
            endoscope.append(obs["pixels"]["endoscope"])
            video.append(env.render())
        obs, _, terminated, truncated, info = env.step(oracle.act())
        tip_error = max(tip_error, float(np.max(info["tip_error_m"])))
        port_error = max(port_error, float(np.max(info["port_error_m"])))
        if terminated or truncated or oracle.phase == "done":
            break
    if record:
        endoscope.append(obs["pixels"]["endoscope"])
        video.append(env.render())
    return EpisodeResult(
        seed,
        info["source_peg"],
        bool(info["is_success"]),
        int(info["stage"]),
        steps,
        tip_error,
        port_error,
        endoscope,
        video,
    )
