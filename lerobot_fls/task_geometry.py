"""Where the forceps go for the task, from the scene's state: the lug a forceps takes, the tip point that
grasps it, the tip point that carries the ring to a goal, the retreat along the shaft, and the task's
fixed points (handover, heights over the target peg). Both operators, the scripted oracle and the
simulated surgeon, plan on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_fls.physics import FLSPhysics

Vec3 = np.ndarray


@dataclass(frozen=True)
class TaskGeometry:
    """Grasp offsets and the task's fixed points (m, board frame)."""

    pregrasp_backoff_m: float = 0.015  # approach along the shaft from this far back
    # Jaw tips at the lug's lower inner part, so the jaws cover the lug along the slanted shaft while the
    # tips stay clear of the ring wall and of the board: offsets from the lug centre in the ring frame.
    tip_from_lug_radial_m: float = -0.0015  # along the lug, outwards
    tip_from_lug_up_m: float = -0.0015  # along the ring axis
    carry_height_m: float = 0.045  # ring centre height while carried
    handover_xy_m: tuple[float, float] = (0.0, 0.0)  # ring centre at the handover
    above_peg_clearance_m: float = 0.006  # ring bottom above the target peg's top before lowering
    release_bottom_m: float = 0.010  # ring bottom height when the jaws open over the target peg


def lug_facing_port(physics: FLSPhysics, side: str) -> int:
    """Index of the ring lug pointing most nearly at arm ``side``'s port (in the ring's plane): the
    horizontal jaw axis then lies across its thickness."""
    centre = physics.ring_pose()[:3]
    towards_port = (physics.port_m[side] - centre)[:2]
    towards_port /= np.linalg.norm(towards_port)
    radial = (physics.ring_lug_centres_m() - centre)[:, :2]
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    return int(np.argmax(radial @ towards_port))


def grasp_tip_m(
    physics: FLSPhysics, side: str, lug: int, geometry: TaskGeometry, backoff_m: float = 0.0
) -> Vec3:
    """Tip goal (3,) that puts arm ``side``'s jaws across ring lug ``lug``, backed off along the shaft by
    ``backoff_m``."""
    lug_centre = physics.ring_lug_centres_m()[lug]
    ring_axis = physics.ring_axis()
    radial = lug_centre - physics.ring_pose()[:3]
    radial -= np.dot(radial, ring_axis) * ring_axis
    radial /= np.linalg.norm(radial)
    tip = lug_centre + geometry.tip_from_lug_radial_m * radial + geometry.tip_from_lug_up_m * ring_axis
    shaft = tip - physics.port_m[side]
    shaft /= np.linalg.norm(shaft)
    return tip - backoff_m * shaft


def carry_tip_m(physics: FLSPhysics, side: str, ring_goal_m: Vec3) -> Vec3:
    """Tip goal of arm ``side`` that moves the ring it holds so the ring's centre reaches ``ring_goal_m``."""
    return physics.shaft(side).tip_m + (np.asarray(ring_goal_m) - physics.ring_pose()[:3])


def retract_tip_m(physics: FLSPhysics, side: str, distance_m: float) -> Vec3:
    """Tip goal ``distance_m`` back along arm ``side``'s shaft, towards its port."""
    state = physics.shaft(side)
    return state.tip_m - distance_m * state.axis
