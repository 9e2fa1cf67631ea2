"""A simulated surgeon at two haptic devices.

It reads the ring pose and the jaw contacts from the physics (privileged state, as the scripted oracle
does) and plans the transfer like the oracle, but adds the errors of a person judging that state from a
monocular endoscope image at a monitor: lateral positions well (``lateral_noise_std_m``), depth poorly
(a bias of ``depth_bias_std_m`` along z, drawn anew for every approach). It moves like a person: minimum-jerk segments, per-episode speed and style
(carry height, approach distance), a low-pass tremor, pauses at aim points that settle (so the
stillness condition S fires), and corrections from what it sees: a grasp that did not take is opened,
backed off and tried again.

It holds a haptic device per hand: the command u is the device position; the device follows the hand's
intent through a first-order impedance model (stiffness ``hand_stiffness_n_per_m``, time constant
``device_time_constant_s``), so a feedback force F_z sent with ``send_feedback`` displaces the realized
command by up to F_z / stiffness, softly, as on a real device; under a sustained force the surgeon
yields, its intent drifting the way it is pushed (``guidance_rate_per_s``), except after it saw a
grasp end too high: then it holds its hand against the force until that grasp takes. ``exemplar`` presets the paper's single
slow, careful demonstration. It is a LeRobot ``Teleoperator`` that collection drives through the
operator protocol of ``lerobot_fls.operators``, so a real input device can take its place.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_fls.constants import CONTROL_PERIOD_S, FEEDBACK_NAMES, U_NAMES
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.errors import OperatorError
from lerobot_fls.haptics import DEVICE_MAX_FORCE_N, HAND_STIFFNESS_N_PER_M
from lerobot_fls.layout import ARMS
from lerobot_fls.operators import DemonstrationStatus, SimulatedOperator, SimulatedOperatorConfig
from lerobot_fls.task_geometry import TaskGeometry, carry_tip_m, grasp_tip_m, lug_facing_port, retract_tip_m

TREMOR_SMOOTHING = 0.5  # weight of the new sample in the tremor's low-pass filter, per 0.1 s step
MAX_NUDGE_M = 0.003  # largest lateral correction the surgeon makes after one look
MAX_GRIP_HEIGHT_FRACTION = (
    0.8  # jaw tips higher up the ring than this (of its height) make a grasp that slips
)


@TeleoperatorConfig.register_subclass("fls_simulated_surgeon")
@dataclass
class SimulatedSurgeonConfig(SimulatedOperatorConfig):
    """Perception, motion and device parameters of the simulated surgeon (SI units)."""

    seed: int = 0
    """Seed of the surgeon's own randomness (perception errors, style, tremor)."""
    speed_m_s: float = 0.03
    """Mean tip speed of a motion segment."""
    speed_spread: float = 0.2
    """Per-episode speed factor drawn uniformly in [1 - spread, 1 + spread]."""
    aim_pause_s: float = 1.9
    """Pause at an aim point (above the ring, at the handover, above the target peg), +- spread."""
    aim_pause_spread_s: float = 0.3
    settle_s: float = 0.4
    """Pause before and after opening or closing a jaw."""
    depth_bias_std_m: float = 0.002
    """Std of the per-approach depth (z) misjudgement."""
    lateral_noise_std_m: float = 0.0003
    """Std of the per-approach lateral (x, y) misjudgement."""
    tremor_std_m: float = 0.00008
    """Std of the hand tremor (low-pass filtered white noise) per axis."""
    carry_height_m: float = 0.045
    """Mean height of the ring's centre while carried."""
    carry_height_spread_m: float = 0.008
    """Per-episode carry height drawn uniformly within +- this."""
    approach_backoff_m: tuple[float, float] = (0.012, 0.022)
    """Range of the distance back along the shaft from which a grasp is approached."""
    hand_stiffness_n_per_m: float = HAND_STIFFNESS_N_PER_M
    device_time_constant_s: float = 0.15
    guidance_rate_per_s: float = 1.0
    """How fast the surgeon yields to a sustained feedback force: its intended z drifts the way the force
    pushes at this rate (and drifts back to its own plan at the same rate once the force is gone)."""
    max_force_n: float = DEVICE_MAX_FORCE_N
    """Force limit of the haptic device (N)."""
    max_grasp_attempts: int = 3

    def __post_init__(self) -> None:
        super().__post_init__()
        positive = (
            "speed_m_s",
            "aim_pause_s",
            "hand_stiffness_n_per_m",
            "device_time_constant_s",
            "max_force_n",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise OperatorError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.speed_spread < 1:
            raise OperatorError(f"speed_spread must be in [0, 1), got {self.speed_spread}")
        if self.max_grasp_attempts < 1:
            raise OperatorError(f"max_grasp_attempts must be >= 1, got {self.max_grasp_attempts}")

    @classmethod
    def exemplar(cls, seed: int = 0) -> SimulatedSurgeonConfig:
        """The paper's exemplary demonstration: slow, long pauses, careful in z, no style variation."""
        return cls(
            seed=seed,
            speed_m_s=0.02,
            speed_spread=0.0,
            aim_pause_s=3.0,
            aim_pause_spread_s=0.0,
            settle_s=0.4,
            depth_bias_std_m=0.0003,
            lateral_noise_std_m=0.0001,
            carry_height_spread_m=0.0,
            approach_backoff_m=(0.018, 0.018),
        )


class Intent(NamedTuple):
    """What the hands aim for at one step: tip positions (m) per arm and jaw states (True closed)."""

    tips: dict[str, np.ndarray]
    jaws: dict[str, bool]


class SimulatedSurgeon(SimulatedOperator):
    """Drives a ``PegTransferEnv`` through two simulated haptic devices (the operator protocol of
    ``lerobot_fls.operators``: ``start_demonstration`` after each ``env.reset``, then ``get_action``,
    ``env.step``, ``send_feedback`` and ``demonstration_status`` every step)."""

    config_class = SimulatedSurgeonConfig
    name = "fls_simulated_surgeon"

    def __init__(self, config: SimulatedSurgeonConfig) -> None:
        super().__init__(config)
        self.config = config
        self.env: PegTransferEnv | None = None
        self.rng = np.random.default_rng(config.seed)
        # Like the paper's expert, it aims at the top of the object: 1 mm above the oracle's grasp point.
        self.geometry = replace(TaskGeometry(), tip_from_lug_up_m=TaskGeometry().tip_from_lug_up_m + 0.001)
        self.done = True

    @property
    def _demo_env(self) -> PegTransferEnv:
        """The env of the demonstration in progress: the plan that reads it exists only once
        ``start_demonstration`` has set it."""
        assert self.env is not None, "start_demonstration sets the env before the plan runs"
        return self.env

    # --- Teleoperator API -----------------------------------------------------------------------
    def get_action(self) -> dict[str, float]:
        """Advance one control step; the command u keyed by ``U_NAMES``: device positions (m), jaw states."""
        return dict(zip(U_NAMES, self._step_devices().tolist(), strict=True))

    def send_feedback(self, feedback: dict[str, float]) -> None:
        """Forces on the devices along z (N), keyed by ``FEEDBACK_NAMES``; saturated at the device limit."""
        force = np.array([feedback[name] for name in FEEDBACK_NAMES], dtype=float)
        if not np.all(np.isfinite(force)):
            raise OperatorError(f"feedback force must be finite, got {force.tolist()}")
        self.force_z_n = np.clip(force, -self.config.max_force_n, self.config.max_force_n)

    # --- demonstrations ---------------------------------------------------------------------------
    def start_demonstration(self, env: PegTransferEnv, seed: int) -> None:
        """Start a new demonstration from ``env``'s state right after its reset; ``seed`` restarts the
        surgeon's randomness (one seed per demonstration makes each replayable on its own)."""
        self.env = env
        self.rng = np.random.default_rng(seed)
        cfg = self.config
        self.speed_m_s = cfg.speed_m_s * self.rng.uniform(1 - cfg.speed_spread, 1 + cfg.speed_spread)
        self.carry_height_m = cfg.carry_height_m + self.rng.uniform(-1, 1) * cfg.carry_height_spread_m
        self.device = {side: self.env.tip_target[side].copy() for side in ARMS}
        self.intent = Intent(
            {side: self.device[side].copy() for side in ARMS}, {side: False for side in ARMS}
        )
        self.tremor: dict[str, np.ndarray] = {side: np.zeros(3) for side in ARMS}
        self.force_z_n = np.zeros(2)
        self.guidance_m = np.zeros(2)
        self.overriding = {side: False for side in ARMS}
        self.grasp_attempts = {side: 0 for side in ARMS}
        self.failed = False
        self.done = False
        self._plan = self._transfer()

    def demonstration_status(self) -> DemonstrationStatus:
        """Done when its plan has run out; failed when it saw a grasp or the ring get lost for good."""
        return DemonstrationStatus(self.done, self.failed, {"grasp_attempts": dict(self.grasp_attempts)})

    def _step_devices(self) -> np.ndarray:
        """Advance one control step and return u (8,) float32."""
        if not self.done:
            try:
                self.intent = next(self._plan)
            except StopIteration:
                self.done = True
        cfg = self.config
        alpha = 1.0 - np.exp(-CONTROL_PERIOD_S / cfg.device_time_constant_s)
        adoption = cfg.guidance_rate_per_s * CONTROL_PERIOD_S
        # AR(1) low-pass white noise, scaled so that its stationary std is tremor_std_m
        a = TREMOR_SMOOTHING
        noise_std_m = cfg.tremor_std_m * np.sqrt((2 - a) / a)
        for i, side in enumerate(ARMS):
            self.tremor[side] = (1 - a) * self.tremor[side] + a * self.rng.normal(0.0, noise_std_m, 3)
            push_m = 0.0 if self.overriding[side] else self.force_z_n[i] / cfg.hand_stiffness_n_per_m
            self.guidance_m[i] += adoption * (push_m if push_m != 0.0 else -self.guidance_m[i])
            offset = np.array([0.0, 0.0, push_m + self.guidance_m[i]])
            self.device[side] += alpha * (
                self.intent.tips[side] + self.tremor[side] + offset - self.device[side]
            )
        jaws = [float(self.intent.jaws[side]) for side in ARMS]
        return np.concatenate([self.device["left"], self.device["right"], jaws]).astype(np.float32)

    # --- perception -------------------------------------------------------------------------------
    def _misjudgement(self) -> np.ndarray:
        """(3,) error of one look at the monitor: small laterally, large in depth."""
        cfg = self.config
        return np.array(
            [*self.rng.normal(0.0, cfg.lateral_noise_std_m, 2), self.rng.normal(0.0, cfg.depth_bias_std_m)]
        )

    def _grip_height_m(self, side: str) -> float:
        """Height of ``side``'s jaw tips above the ring's bottom face, along the ring's axis (m)."""
        env = self._demo_env
        physics = env.physics
        bottom = physics.ring_pose()[:3] - 0.5 * env.layout.ring.height_m * physics.ring_axis()
        return float(np.dot(physics.shaft(side).tip_m - bottom, physics.ring_axis()))

    def _holds(self, side: str) -> bool:
        """What the surgeon sees: both jaws of ``side`` around the ring."""
        return {f"{side}_jaw_a", f"{side}_jaw_b"} <= self._demo_env.physics.ring_contacts()

    # --- motion primitives ------------------------------------------------------------------------
    def _move(self, goals: dict[str, np.ndarray], speed_m_s: float | None = None) -> Iterator[Intent]:
        """Minimum-jerk motion of the intended tips to ``goals`` at the mean speed ``speed_m_s``."""
        start = {side: self.intent.tips[side].copy() for side in goals}
        distance = max(float(np.linalg.norm(goals[s] - start[s])) for s in goals)
        steps = max(2, int(np.ceil(distance / (speed_m_s or self.speed_m_s) / CONTROL_PERIOD_S)))
        for k in range(1, steps + 1):
            tau = k / steps
            blend = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
            tips = dict(self.intent.tips)
            for side in goals:
                tips[side] = start[side] + blend * (goals[side] - start[side])
            yield Intent(tips, self.intent.jaws)

    def _pause(self, seconds: float) -> Iterator[Intent]:
        for _ in range(max(1, int(round(seconds / CONTROL_PERIOD_S)))):
            yield self.intent

    def _aim_pause(self) -> Iterator[Intent]:
        cfg = self.config
        yield from self._pause(cfg.aim_pause_s + self.rng.uniform(-1, 1) * cfg.aim_pause_spread_s)

    def _set_jaw(self, side: str, closed: bool) -> Iterator[Intent]:
        yield from self._pause(self.config.settle_s)
        jaws = dict(self.intent.jaws)
        jaws[side] = closed
        self.intent = Intent(self.intent.tips, jaws)
        yield self.intent
        yield from self._pause(self.config.settle_s)

    def _align_over(
        self, side: str, peg_xy_m: np.ndarray, looks: int = 3, tolerance_m: float = 0.0004
    ) -> Iterator[Intent]:
        """Look, and nudge the held ring over the peg laterally (at most ``MAX_NUDGE_M`` a look), until it
        looks centred; a ring that is no longer held ends the demonstration as failed."""
        for _ in range(looks):
            if not self._holds(side):
                self.failed = True
                return
            seen = self._demo_env.physics.ring_pose()[:2] + self._misjudgement()[:2]
            offset = np.asarray(peg_xy_m) - seen
            if np.linalg.norm(offset) < tolerance_m:
                return
            offset *= min(1.0, MAX_NUDGE_M / np.linalg.norm(offset))
            yield from self._move({side: self.intent.tips[side] + [*offset, 0.0]}, 0.5 * self.speed_m_s)
            yield from self._pause(self.config.settle_s)

    # --- the task ---------------------------------------------------------------------------------
    def _grasp(self, side: str) -> Iterator[Intent]:
        """Approach a lug along the shaft (aim, pause), lower, close; retry while the grasp does not take."""
        env, cfg = self._demo_env, self.config
        physics = env.physics
        lug = lug_facing_port(physics, side)
        correction = np.zeros(3)  # what the surgeon learnt from looking at its previous attempts
        while True:
            self.grasp_attempts[side] += 1
            error = self._misjudgement() + correction
            backoff = self.rng.uniform(*cfg.approach_backoff_m)
            yield from self._move({side: grasp_tip_m(physics, side, lug, self.geometry, backoff) + error})
            yield from self._aim_pause()
            yield from self._move(
                {side: grasp_tip_m(physics, side, lug, self.geometry) + error}, 0.5 * self.speed_m_s
            )
            yield from self._set_jaw(side, True)
            if side == "right":  # lift a little and look whether the ring came along
                ring_z = physics.ring_pose()[2]
                yield from self._move(
                    {side: self.intent.tips[side] + [0.0, 0.0, 0.006]}, 0.5 * self.speed_m_s
                )
                taken = physics.ring_pose()[2] > ring_z + 0.003 and self._holds(side)
            else:
                taken = self._holds(side)
            # The jaws around the lug but only by its top edge: a grasp that would slip. It sees how high.
            too_high_m = self._grip_height_m(side) - MAX_GRIP_HEIGHT_FRACTION * env.layout.ring.height_m
            taken &= too_high_m <= 0.0
            if taken or self.grasp_attempts[side] >= cfg.max_grasp_attempts:
                self.failed |= not taken
                self.overriding[side] = False
                return
            correction[2] -= max(too_high_m, 0.0)
            # It saw the jaws end up too high: on the next attempts it holds its hand against the feedback.
            self.overriding[side] |= too_high_m > 0.0
            yield from self._set_jaw(side, False)
            yield from self._move({side: retract_tip_m(physics, side, cfg.approach_backoff_m[1])})

    def _transfer(self) -> Iterator[Intent]:
        env = self._demo_env
        physics, geometry = env.physics, self.geometry
        layout = env.layout
        half_height = 0.5 * layout.ring.height_m
        yield from self._grasp("right")
        if self.failed:
            return
        source = layout.source_peg(env.source_peg)
        clear_of_peg = np.array([*source, layout.peg.height_m + half_height + 0.004])
        yield from self._move({"right": carry_tip_m(physics, "right", clear_of_peg) + self._misjudgement()})
        while not self._holds("right"):  # it slipped back onto the peg: grasp again
            if self.grasp_attempts["right"] >= self.config.max_grasp_attempts:
                self.failed = True
                return
            yield from self._set_jaw("right", False)
            yield from self._grasp("right")
            if self.failed:
                return
            yield from self._move(
                {"right": carry_tip_m(physics, "right", clear_of_peg) + self._misjudgement()}
            )
        handover = np.array([*geometry.handover_xy_m, self.carry_height_m])
        yield from self._move({"right": carry_tip_m(physics, "right", handover) + self._misjudgement()})
        yield from self._aim_pause()
        yield from self._grasp("left")
        if self.failed:
            return
        yield from self._set_jaw("right", False)
        target = np.asarray(layout.target_peg_m)
        above_target = np.array([*target, layout.peg.height_m + geometry.above_peg_clearance_m + half_height])
        right_back = retract_tip_m(physics, "right", geometry.pregrasp_backoff_m)
        yield from self._move(
            {"right": right_back, "left": carry_tip_m(physics, "left", above_target) + self._misjudgement()}
        )
        yield from self._aim_pause()
        yield from self._align_over("left", target)
        if self.failed:
            return
        # Thread the ring on the peg's top, look and centre it again, then push it down the peg.
        threaded = np.array([*target, layout.peg.height_m - 0.002 + half_height])
        onto_target = np.array([*target, geometry.release_bottom_m + half_height])
        for goal in (threaded, onto_target):
            yield from self._move(
                {"left": carry_tip_m(physics, "left", goal) + self._misjudgement() * [0, 0, 1]},
                0.5 * self.speed_m_s,
            )
            yield from self._align_over("left", target)
            if self.failed:
                return
        yield from self._set_jaw("left", False)
        left_back = retract_tip_m(physics, "left", geometry.pregrasp_backoff_m)
        yield from self._move({"left": left_back})
        homes = {side: np.array(layout.arm(side).home_tip_m) for side in ARMS}
        yield from self._move(homes)
        yield from self._pause(0.5)
