"""Port-constrained inverse kinematics for one Panda holding a forceps (the paper's virtual linear joint).

The IK model is the arm of ``assets/panda_forceps.xml`` plus a virtual prismatic joint on the forceps
body, along the shaft axis; its end frame ``virtual`` is held on the port point by a hard task, so the
shaft always passes through the port. The tip task (soft) pulls the jaw tips to the target; a weak
orientation task keeps the jaw closing axis horizontal (the forceps cannot roll about its own shaft,
so the arm's redundancy sets the roll). Solved with placo, in the arm's base frame:

    theta, theta_virtual = IK(x_forcep, x_ref_forcep, x_virtual, x_port)
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np
import placo
from numpy.typing import ArrayLike

from lerobot_fls.errors import IKError
from lerobot_fls.physics import ARM_JOINTS, asset_path
from lerobot_fls.quiet import quiet_fd

VIRTUAL_JOINT = "virtual_slide"
TIP_FRAME = "tip"
VIRTUAL_FRAME = "virtual"
# Panda joint velocity limits (rad/s); placo reads MJCF limits as infinite.
VELOCITY_LIMITS_RAD_S = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
SHAFT_FROM_FORCEPS_M = (0.05, 0.395)  # the virtual joint's range: adapter end to jaw tips, along the shaft


class IKResult(NamedTuple):
    """One IK solution.

    ``q``: (7,) joint angles (rad); ``insertion_m``: virtual joint value (forceps frame to port along the
    shaft); ``tip_error_m`` / ``port_error_m``: residual distances of tip to target and of the shaft axis to
    the port; ``clamped``: the target was out of reach and the tip went to the nearest reachable point.
    """

    q: np.ndarray
    insertion_m: float
    tip_error_m: float
    port_error_m: float
    clamped: bool


def _ik_model_xml() -> str:
    """MJCF text of one arm plus the virtual prismatic joint, as placo reads it (no keyframes, no sites)."""
    spec = mujoco.MjSpec.from_file(asset_path("panda_forceps.xml"))
    forceps = spec.body("forceps")
    virtual = forceps.add_body(name=VIRTUAL_FRAME)
    virtual.add_joint(
        name=VIRTUAL_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], range=list(SHAFT_FROM_FORCEPS_M)
    )
    virtual.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.001, 0, 0], mass=1e-3, contype=0, conaffinity=0
    )
    spec.compile()
    return spec.to_xml()


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two (3,) vectors: the products and differences of ``numpy.cross`` (the same bits), without
    its general-axis handling (16 against 1.4 us a call, two calls per IK solve)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class PortIK:
    """Tip-position IK with a hard port constraint for one arm, in the arm's base frame.

    ``base_pos_m`` (3,) and ``base_yaw_rad`` place the base in the world; ``port_m`` (3,) is the port in
    the world. ``solve`` takes world-frame tip targets.
    """

    def __init__(
        self,
        base_pos_m: ArrayLike,
        base_yaw_rad: float,
        port_m: ArrayLike,
        step_dt_s: float = 0.01,
        max_iterations: int = 60,
        tolerance_m: float = 2e-5,
        reach_tolerance_m: float = 1e-3,
        orientation_weight: float = 1e-2,
    ) -> None:
        self.base_pos_m = np.asarray(base_pos_m, dtype=float)
        c, s = np.cos(base_yaw_rad), np.sin(base_yaw_rad)
        self.base_rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.port_m = np.asarray(port_m, dtype=float)
        self.port_base_m = self.to_base(self.port_m)  # the port in the base frame (3,)
        self.up_base = self.base_rot.T @ np.array([0.0, 0.0, 1.0])  # the world's up in the base frame (3,)
        self.max_iterations = max_iterations
        self.tolerance_m = tolerance_m
        self.reach_tolerance_m = reach_tolerance_m
        with tempfile.TemporaryDirectory() as tmp, quiet_fd(1):  # placo prints a line per model
            path = Path(tmp) / "panda_forceps_ik.xml"
            path.write_text(_ik_model_xml())
            self.robot = placo.RobotWrapper(str(path), placo.Flags.mjcf | placo.Flags.ignore_collisions)
        missing = {TIP_FRAME, VIRTUAL_FRAME} - set(self.robot.frame_names())
        if missing:
            raise IKError(f"IK model lacks frames {sorted(missing)}")
        for joint, limit in zip(ARM_JOINTS, VELOCITY_LIMITS_RAD_S, strict=True):
            self.robot.set_velocity_limit(joint, limit)
        self.robot.set_velocity_limit(VIRTUAL_JOINT, 1.0)
        self.step_dt_s = step_dt_s
        self.orientation_weight = orientation_weight
        self._make_solver()

    def _make_solver(self) -> None:
        """A fresh placo solver: it keeps warm-start state between solves, which would make episodes that
        start from the same configuration differ in the last digits."""
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        self.solver.dt = self.step_dt_s
        self.tip_task = self.solver.add_position_task(TIP_FRAME, self.port_base_m)
        self.tip_task.configure("tip", "soft", 1.0)
        self.port_task = self.solver.add_position_task(VIRTUAL_FRAME, self.port_base_m)
        self.port_task.configure("port", "hard", 1.0)
        self.roll_task = self.solver.add_orientation_task(TIP_FRAME, np.eye(3))
        self.roll_task.configure("roll", "soft", self.orientation_weight)
        self.solver.add_regularization_task(1e-6)

    def to_base(self, point_m: np.ndarray) -> np.ndarray:
        """World point (3,) -> arm base frame (3,)."""
        return self.base_rot.T @ (np.asarray(point_m, dtype=float) - self.base_pos_m)

    def to_world(self, point_m: np.ndarray) -> np.ndarray:
        return self.base_rot @ point_m + self.base_pos_m

    def set_state(self, q: np.ndarray) -> None:
        """Start from joint angles ``q`` (7,) at rest, with a fresh solver; the virtual joint starts at the
        current insertion depth."""
        self._make_solver()
        self.robot.set_T_world_fbase(np.eye(4))  # the masked floating base still drifts in the last digits
        self.robot.state.qd[:] = 0.0
        self.robot.state.qdd[:] = 0.0
        for joint, value in zip(ARM_JOINTS, q, strict=True):
            self.robot.set_joint(joint, float(value))
        self.robot.set_joint(VIRTUAL_JOINT, 0.0)
        self.robot.update_kinematics()
        forceps = self.robot.get_T_world_frame(TIP_FRAME)
        axis = forceps[:3, 2]
        start = forceps[:3, 3] - SHAFT_FROM_FORCEPS_M[1] * axis
        depth = float(np.dot(self.port_base_m - start, axis))
        self.robot.set_joint(VIRTUAL_JOINT, float(np.clip(depth, *SHAFT_FROM_FORCEPS_M)))
        self.robot.update_kinematics()

    def q(self) -> np.ndarray:
        return np.array([self.robot.get_joint(j) for j in ARM_JOINTS])

    def tip_world(self) -> np.ndarray:
        return self.to_world(self.robot.get_T_world_frame(TIP_FRAME)[:3, 3])

    def _roll_target(self, tip_base: np.ndarray) -> np.ndarray:
        """(3, 3) forceps orientation with z from the port to ``tip_base`` and the jaw axis x horizontal."""
        z_axis = tip_base - self.port_base_m
        z_axis /= np.linalg.norm(z_axis)
        x_axis = _cross(self.up_base, z_axis)
        x_axis /= np.linalg.norm(x_axis)
        return np.column_stack([x_axis, _cross(z_axis, x_axis), z_axis])

    def home(self, q_seed: np.ndarray, tip_target_m: np.ndarray, iterations: int = 3000) -> IKResult:
        """Find a configuration with the shaft through the port and the tip on ``tip_target_m`` (3,),
        starting from ``q_seed`` (7,) where the shaft may be far from the port.

        The port task is soft (weight 100) while the shaft travels to the port, then hard again.
        """
        self.set_state(q_seed)
        self.port_task.configure("port", "soft", 100.0)
        try:
            self.solve(tip_target_m, max_iterations=iterations)
        finally:
            self.port_task.configure("port", "hard", 1.0)
        return self.solve(tip_target_m, max_iterations=iterations)

    def solve(self, tip_target_m: np.ndarray, max_iterations: int | None = None) -> IKResult:
        """Move the IK state towards the world-frame tip target (3,) and return the solution reached.

        Each iteration is one QP step of ``step_dt_s`` seconds within the joint velocity limits, so a far
        target is approached at the arm's top speed, never in a jump; iterating stops when the tip stops
        moving. A target out of reach ends at the nearest reachable tip position, flagged ``clamped``.
        """
        target_base = self.to_base(tip_target_m)
        self.tip_task.target_world = target_base
        self.roll_task.R_world_frame = self._roll_target(target_base)
        start = self.robot.get_T_world_frame(TIP_FRAME)[:3, 3].copy()
        previous = start
        for _ in range(max_iterations or self.max_iterations):
            try:
                self.solver.solve(True)
            except RuntimeError:  # infeasible QP: keep the last feasible configuration
                break
            self.robot.update_kinematics()
            tip = self.robot.get_T_world_frame(TIP_FRAME)[:3, 3].copy()
            step = np.linalg.norm(tip - previous)
            previous = tip
            if step < self.tolerance_m:
                break
        tip_error = float(np.linalg.norm(previous - target_base))
        virtual = self.robot.get_T_world_frame(VIRTUAL_FRAME)[:3, 3]
        port_error = float(np.linalg.norm(virtual - self.port_base_m))
        # Out of reach: still far from the target although the tip no longer gets any closer.
        stuck = np.linalg.norm(previous - start) < 0.1 * self.reach_tolerance_m
        return IKResult(
            self.q(),
            float(self.robot.get_joint(VIRTUAL_JOINT)),
            tip_error,
            port_error,
            bool(stuck and tip_error > self.reach_tolerance_m),
        )
