"""Peg-transfer task: reset layout and stage detection from physical state (the task half of the env).

Stages, each reached only after the previous one, decided from contacts and the ring's pose:

1. lifted: both right jaws touch the ring, no left jaw does, the ring touches no peg and no board,
   and its lowest point is above the pegs' tops (``PegGeometry.height_m``) plus ``clear_margin_m``.
2. handed over: both left jaws touch the ring, no right jaw does, and the ring touches no peg, no board.
3. placed: no jaw touches the ring, its centre is within ``place_radius_m`` of the target peg's axis
   (in the board plane) and its lowest point is below the target peg's top minus the ring height
   (the ring is threaded on the target peg and resting low on it).

The stage reached so far is the reward; stage 3 is success.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_fls.layout import BoardLayout
from lerobot_fls.physics import FLSPhysics, is_support

LIFTED, HANDED_OVER, PLACED = 1, 2, 3
STAGE_NAMES = {0: "start", LIFTED: "lifted", HANDED_OVER: "handed_over", PLACED: "placed"}


def task_string(source_peg: int) -> str:
    """The instruction of an episode that starts on source peg ``source_peg`` (dataset task strings too)."""
    return f"transfer the ring from source peg {source_peg} to the target peg"


def _holds(contacts: set[str], side: str) -> bool:
    return {f"{side}_jaw_a", f"{side}_jaw_b"} <= contacts


def _touches_jaw(contacts: set[str], side: str) -> bool:
    return bool({f"{side}_jaw_a", f"{side}_jaw_b"} & contacts)


@dataclass
class StageTracker:
    """Tracks the highest stage reached in an episode. All distances in metres."""

    layout: BoardLayout
    clear_margin_m: float = 0.001
    place_radius_m: float = 0.0015
    stage: int = 0

    def reset(self) -> None:
        self.stage = 0

    def update(self, physics: FLSPhysics) -> int:
        """Advance the stage from the current physical state and return it."""
        contacts = physics.ring_contacts()
        free = not any(is_support(name) for name in contacts)
        if self.stage == 0:
            clear = physics.ring_bottom_z_m() > self.layout.peg.height_m + self.clear_margin_m
            if free and clear and _holds(contacts, "right") and not _touches_jaw(contacts, "left"):
                self.stage = LIFTED
        elif self.stage == LIFTED:
            if free and _holds(contacts, "left") and not _touches_jaw(contacts, "right"):
                self.stage = HANDED_OVER
        elif self.stage == HANDED_OVER:
            centre = physics.ring_pose()[:2]
            near_axis = np.linalg.norm(centre - np.asarray(self.layout.target_peg_m)) < self.place_radius_m
            low = physics.ring_bottom_z_m() < self.layout.peg.height_m - self.layout.ring.height_m
            released = not (_touches_jaw(contacts, "left") or _touches_jaw(contacts, "right"))
            if near_axis and low and released:
                self.stage = PLACED
        return self.stage
