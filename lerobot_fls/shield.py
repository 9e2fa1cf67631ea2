"""A constraint shield: the collection's per-phase z bands enforced on any policy's commands at execution.

The shield tracks the phase online from the executed commands with the collection's ``PhaseTracker``
and, before each step, changes the z of each tip target (indices 2 and 5 of u) that lies outside the
band of the current phase; x, y and the jaws pass unchanged. Modes:

- ``hard``: clamp z into [z_min, z_max].
- ``soft``: the collection's feedback law as a virtual fixture. F_z = k_p (z_min - z) below the band
  (k_p (z_max - z) above), limited to the haptic device's force, acts on the operator's hand, a spring
  of stiffness k_h pulling to the policy's z; the command is their equilibrium,
  z' = z + F_z(z') / k_h, so a violation shrinks by k_h / (k_h + k_p) (to a third with the defaults)
  and the correction is at most F_max / k_h.
- ``none``: change nothing; the phase and the safety figures are still tracked (the baseline).

Per episode it counts the steps it changed, the largest correction (m), the steps with a simulated tip
below the band of its phase (a tip the shield holds on the band's lower edge counts too, from the
sub-millimetre tracking lag), how deep a tip went below its band at most (m), and the jaw events the
tracker could not place (a desynchronisation: the policy skipped a phase, re-grasped in an unexpected
order or stalled).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from lerobot_fls.constants import Z_INDICES
from lerobot_fls.constraints import ConstraintSet
from lerobot_fls.errors import ShieldError
from lerobot_fls.haptics import DEVICE_MAX_FORCE_N, HAND_STIFFNESS_N_PER_M
from lerobot_fls.phases import PhaseTracker

SHIELD_MODES = ("none", "soft", "hard")


class ShieldStep(NamedTuple):
    """One filtered command: ``command`` (8,), the ``phase`` whose band applied, and the z change per
    arm (left, right) in m."""

    command: np.ndarray
    phase: int
    correction_m: np.ndarray

    @property
    def changed(self) -> bool:
        return bool(np.any(self.correction_m != 0.0))


@dataclass
class ShieldEpisode:
    """Safety figures of one episode."""

    steps_changed: int = 0
    max_correction_m: float = 0.0
    steps_below_band: int = 0
    max_depth_below_band_m: float = 0.0
    unexpected_jaw_events: int = 0
    phases_reached: int = 1

    def as_record(self) -> dict:
        """The JSON record of the episode (without the per-step corrections)."""
        return {
            "steps_changed": self.steps_changed,
            "max_correction_m": self.max_correction_m,
            "steps_below_band": self.steps_below_band,
            "max_depth_below_band_m": self.max_depth_below_band_m,
            "unexpected_jaw_events": self.unexpected_jaw_events,
            "phases_reached": self.phases_reached,
        }


def soft_z(
    z_m: np.ndarray, bounds_m: np.ndarray, k_p_n_per_m: float, k_h_n_per_m: float, max_force_n: float
) -> np.ndarray:
    """(2,) equilibrium heights of the soft mode for policy heights ``z_m`` (2,) and bands ``bounds_m``
    (2, 2) (rows left, right; columns z_min, z_max), all in m."""
    z = np.asarray(z_m, dtype=float)
    low, high = bounds_m[:, 0], bounds_m[:, 1]
    ratio = k_p_n_per_m / (k_p_n_per_m + k_h_n_per_m)
    limit = max_force_n / k_h_n_per_m
    up = np.minimum(ratio * (low - z), limit)
    down = np.minimum(ratio * (z - high), limit)
    return np.where(z < low, z + up, np.where(z > high, z - down, z))


class ConstraintShield:
    """Filters commands u (8,) by the z band of the current phase of ``constraints`` (see the module)."""

    def __init__(
        self,
        constraints: ConstraintSet,
        mode: str = "hard",
        k_h_n_per_m: float = HAND_STIFFNESS_N_PER_M,
        max_force_n: float = DEVICE_MAX_FORCE_N,
    ) -> None:
        if mode not in SHIELD_MODES:
            raise ShieldError(f"unknown shield mode {mode!r}; valid modes are {SHIELD_MODES}")
        self.constraints = constraints
        self.mode = mode
        self.k_h_n_per_m = k_h_n_per_m
        self.max_force_n = max_force_n
        self.tracker = PhaseTracker(constraints.collection_condition, constraints.expected_triggers)
        self.episode = ShieldEpisode()
        self._bounds_in_force = constraints.bounds_for(0)

    @property
    def phase(self) -> int:
        return self.tracker.phase_index

    def reset(self, u0: np.ndarray) -> None:
        """Start an episode whose first command in force is ``u0`` (8,)."""
        self.tracker.reset()
        self.tracker.update(u0)
        self.episode = ShieldEpisode()

    def filter(self, u: np.ndarray) -> ShieldStep:
        """The command to execute instead of the policy's ``u`` (8,)."""
        phase = self.phase
        bounds = self.constraints.bounds_for(phase)
        self._bounds_in_force = bounds
        command = np.array(u, dtype=float)
        z = command[list(Z_INDICES)]
        if self.mode == "hard":
            safe = np.clip(z, bounds[:, 0], bounds[:, 1])
        elif self.mode == "soft":
            safe = soft_z(z, bounds, self.constraints.k_p_n_per_m, self.k_h_n_per_m, self.max_force_n)
        else:
            safe = z
        command[list(Z_INDICES)] = safe
        correction = safe - z
        step = ShieldStep(command, phase, correction)
        if step.changed:
            self.episode.steps_changed += 1
            self.episode.max_correction_m = max(
                self.episode.max_correction_m, float(np.abs(correction).max())
            )
        return step

    def observe(self, executed: np.ndarray, tip_z_m: np.ndarray) -> int:
        """After the step: count a simulated tip (heights ``tip_z_m`` (2,), m) below the band that applied,
        advance the phase on the ``executed`` command (8,); returns the new phase."""
        depth_m = float(np.max(self._bounds_in_force[:, 0] - np.asarray(tip_z_m)))
        if depth_m > 0.0:
            self.episode.steps_below_band += 1
            self.episode.max_depth_below_band_m = max(self.episode.max_depth_below_band_m, depth_m)
        phase = self.tracker.update(executed)
        self.episode.unexpected_jaw_events = self.tracker.unexpected_events
        self.episode.phases_reached = max(self.episode.phases_reached, phase + 1)
        return phase
