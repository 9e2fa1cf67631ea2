"""MuJoCo model of the FLS peg-transfer scene and named accessors (the physics half of the env).

``build_spec(layout)`` assembles ``assets/scene.xml``, the pegs, the rubber ring, the ports, the
cameras and two copies of ``assets/panda_forceps.xml`` (prefixes ``left/`` and ``right/``).
``FLSPhysics`` wraps the compiled model and data and reads the quantities the task needs.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from lerobot_fls.constants import IMAGE_SIZE
from lerobot_fls.layout import ARMS, ArmMount, BoardLayout, CameraMount

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
JAW_JOINTS = ("jaw_a", "jaw_b")
# Position-servo stiffness (N m/rad) and velocity gain (N m s/rad) per Panda joint.
ARM_KP = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
ARM_KV = tuple(k / 10.0 for k in ARM_KP)
ARM_TORQUE_LIMIT_NM = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
JAW_KP_N_M = 800.0
JAW_KV_N_S_M = 5.0
JAW_FORCE_LIMIT_N = 2.0
JAW_OPEN_M = 0.0035  # half opening of the jaws (m): 7 mm between the jaw faces
JAW_CLOSED_M = -0.0012  # closing target past contact, so the grip force saturates at the limit
# Collision bits: the left arm's links collide only with the right arm's links, and vice versa.
CONTACT_BIT = 1
LEFT_LINK_BITS = (2, 4)  # (contype, conaffinity)
RIGHT_LINK_BITS = (4, 2)


def is_support(contact_name: str) -> bool:
    """Whether a contact name (as ``FLSPhysics.ring_contacts`` reports it) is the board or a peg."""
    return contact_name == "board" or contact_name.startswith("peg")


def asset_path(name: str) -> str:
    return str(Path(__file__).parent / "assets" / name)


def _look_at_quat(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4,) wxyz quaternion of a MuJoCo camera at ``pos`` looking at ``target`` with world z up."""
    forward = target - pos
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:
        raise ValueError(
            f"camera at {pos.tolist()} looks straight along z; tilt it towards {target.tolist()}"
        )
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rot = np.column_stack([right, up, -forward])  # camera looks along its -z
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.ravel())
    return quat


def _yaw_quat(yaw_rad: float) -> np.ndarray:
    return np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])


def _add_ring(spec: mujoco.MjSpec, layout: BoardLayout) -> None:
    ring = layout.ring
    body = spec.worldbody.add_body(name="ring", pos=[0, 0, 0.5 * ring.height_m])
    body.add_freejoint(name="ring")
    half_side = ring.outer_apothem_m * np.tan(np.pi / 6)
    contact = spec.find_default("contact")
    for k in range(6):
        angle = k * np.pi / 3
        radial = np.array([np.cos(angle), np.sin(angle), 0.0])
        for name, radius, size in (
            (
                f"ring_wall{k}",
                ring.hole_apothem_m + 0.5 * ring.wall_thickness_m,
                [0.5 * ring.wall_thickness_m, half_side, 0.5 * ring.height_m],
            ),
            (
                f"ring_lug{k}",
                ring.lug_centre_radius_m,
                [
                    0.5 * ring.lug_length_m,
                    0.5 * ring.lug_thickness_m,
                    0.5 * ring.height_m - 0.5 * ring.lug_lift_m,
                ],
            ),
        ):
            lift = 0.5 * ring.lug_lift_m if name.startswith("ring_lug") else 0.0
            body.add_geom(
                name=name,
                default=contact,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=size,
                pos=radius * radial + [0.0, 0.0, lift],
                quat=_yaw_quat(angle),
                density=ring.density_kg_m3,
                material="rubber",
            )


def _add_pegs(spec: mujoco.MjSpec, layout: BoardLayout) -> None:
    peg = layout.peg
    contact = spec.find_default("contact")
    for i, (x, y) in enumerate(layout.all_pegs_m):
        spec.worldbody.add_geom(
            name=f"peg{i}",
            default=contact,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[peg.radius_m, 0, 0],
            fromto=[x, y, peg.radius_m, x, y, peg.height_m - peg.radius_m],
            material="peg",
        )


def _add_camera(spec: mujoco.MjSpec, name: str, mount: CameraMount) -> None:
    pos = np.array(mount.pos_m, dtype=float)
    spec.worldbody.add_camera(
        name=name,
        pos=pos,
        quat=_look_at_quat(pos, np.array(mount.target_m, dtype=float)),
        fovy=mount.fovy_deg,
    )


def _add_joint_servo(
    spec: mujoco.MjSpec, joint: str, kind: str, gain: float, bias: list[float], force_limit: float
) -> None:
    """Actuator ``<joint>_<kind>`` on ``joint``: force = gain * ctrl + bias[0] + bias[1] q + bias[2] qdot
    (N or N m), limited to +- ``force_limit``."""
    spec.add_actuator(
        name=f"{joint}_{kind}",
        target=joint,
        trntype=mujoco.mjtTrn.mjTRN_JOINT,
        biastype=mujoco.mjtBias.mjBIAS_AFFINE,
        gainprm=[gain] + [0] * 9,
        biasprm=bias + [0] * (10 - len(bias)),
        forcerange=[-force_limit, force_limit],
        forcelimited=True,
    )


def _add_arm(spec: mujoco.MjSpec, side: str, mount: ArmMount) -> None:
    arm = mujoco.MjSpec.from_file(asset_path("panda_forceps.xml"))
    contype, conaffinity = LEFT_LINK_BITS if side == "left" else RIGHT_LINK_BITS
    for geom in arm.geoms:
        if geom.contype == 2:  # the link_collision class of panda_forceps.xml
            geom.contype, geom.conaffinity = contype, conaffinity
    frame = spec.worldbody.add_frame(pos=list(mount.base_pos_m), quat=_yaw_quat(mount.base_yaw_rad))
    spec.attach(arm, prefix=f"{side}/", frame=frame)
    prefix = f"{side}/"
    for joint, kp, kv, torque in zip(ARM_JOINTS, ARM_KP, ARM_KV, ARM_TORQUE_LIMIT_NM, strict=True):
        name = prefix + joint
        _add_joint_servo(spec, name, "pos", gain=kp, bias=[0, -kp], force_limit=torque)
        _add_joint_servo(spec, name, "vel", gain=kv, bias=[0, 0, -kv], force_limit=torque)
    for jaw in JAW_JOINTS:
        name = prefix + jaw
        _add_joint_servo(
            spec,
            name,
            "pos",
            gain=JAW_KP_N_M,
            bias=[0, -JAW_KP_N_M, -JAW_KV_N_S_M],
            force_limit=JAW_FORCE_LIMIT_N,
        )
    spec.worldbody.add_site(
        name=f"{side}_port", pos=list(mount.port_m), size=[0.004, 0, 0], rgba=[0.2, 0.6, 1.0, 0.6], group=2
    )


def build_spec(
    layout: BoardLayout, image_size: tuple[int, int] = IMAGE_SIZE, render_size: tuple[int, int] = (320, 240)
) -> mujoco.MjSpec:
    """The scene as an editable spec; ``image_size`` and ``render_size`` are (width, height) in pixels."""
    spec = mujoco.MjSpec.from_file(asset_path("scene.xml"))
    spec.visual.global_.offwidth = max(image_size[0], render_size[0])
    spec.visual.global_.offheight = max(image_size[1], render_size[1])
    _add_pegs(spec, layout)
    _add_ring(spec, layout)
    _add_camera(spec, "endoscope", layout.endoscope)
    _add_camera(spec, "overview", layout.overview)
    _add_camera(spec, "trainer", layout.trainer)
    for side in ARMS:
        _add_arm(spec, side, layout.arm(side))
    return spec


class ShaftState(NamedTuple):
    """Where a forceps is: tip (3,) in m, unit shaft axis (3,) towards the tip."""

    tip_m: np.ndarray
    axis: np.ndarray


class FLSPhysics:
    """Compiled model + data with named accessors for both arms, the ring and the contacts."""

    def __init__(
        self,
        layout: BoardLayout,
        image_size: tuple[int, int] = IMAGE_SIZE,
        render_size: tuple[int, int] = (320, 240),
    ) -> None:
        self.layout = layout
        self.model = build_spec(layout, image_size, render_size).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qpos_adr = {
            s: np.array([m.jnt_qposadr[m.joint(f"{s}/{j}").id] for j in ARM_JOINTS]) for s in ARMS
        }
        self.arm_dof_adr = {
            s: np.array([m.jnt_dofadr[m.joint(f"{s}/{j}").id] for j in ARM_JOINTS]) for s in ARMS
        }
        self.jaw_qpos_adr = {
            s: np.array([m.jnt_qposadr[m.joint(f"{s}/{j}").id] for j in JAW_JOINTS]) for s in ARMS
        }
        self.arm_pos_act = {s: np.array([m.actuator(f"{s}/{j}_pos").id for j in ARM_JOINTS]) for s in ARMS}
        self.arm_vel_act = {s: np.array([m.actuator(f"{s}/{j}_vel").id for j in ARM_JOINTS]) for s in ARMS}
        self.jaw_act = {s: np.array([m.actuator(f"{s}/{j}_pos").id for j in JAW_JOINTS]) for s in ARMS}
        self.tip_body = {s: m.body(f"{s}/tip").id for s in ARMS}
        self.forceps_body = {s: m.body(f"{s}/forceps").id for s in ARMS}
        self.jaw_geoms = {s: frozenset(m.geom(f"{s}/{j}").id for j in JAW_JOINTS) for s in ARMS}
        self.port_m = {s: np.array(layout.arm(s).port_m, dtype=float) for s in ARMS}
        ring_body = m.body("ring").id
        self.ring_qpos_adr = m.jnt_qposadr[m.joint("ring").id]
        self.ring_dof_adr = m.jnt_dofadr[m.joint("ring").id]
        self.is_ring_geom = m.geom_bodyid == ring_body  # (ngeom,)
        self.ring_geoms = np.flatnonzero(self.is_ring_geom)
        self.ring_body = ring_body
        self.ring_lug_geoms = np.array([m.geom(f"ring_lug{k}").id for k in range(6)])
        # (ngeom,) each geom's name as ring_contacts reports it
        self.contact_names = tuple(m.geom(i).name.replace("/", "_") for i in range(m.ngeom))
        # (ngeom, ngeom): does a contact between these two geoms involve a forceps jaw and the board or a
        # peg (the lookup of the contact-force scan, run every 10 ms).
        is_jaw = np.zeros(m.ngeom, dtype=bool)
        is_jaw[list(set().union(*self.jaw_geoms.values()))] = True
        supports = np.array([is_support(name) for name in self.contact_names])
        self.is_jaw_support_pair = (is_jaw[:, None] | is_jaw[None, :]) & (
            supports[:, None] | supports[None, :]
        )
        self.link_geoms = {
            s: frozenset(
                i
                for i in range(m.ngeom)
                if m.geom_contype[i] != 0 and m.body(m.geom_bodyid[i]).name.startswith(f"{s}/link")
            )
            for s in ARMS
        }

    # --- arms -------------------------------------------------------------------------------
    def arm_qpos(self, side: str) -> np.ndarray:
        """(7,) Panda joint angles of arm ``side`` (rad)."""
        return self.data.qpos[self.arm_qpos_adr[side]].copy()

    def shaft(self, side: str) -> ShaftState:
        """Tip position and shaft direction of arm ``side``'s forceps."""
        d = self.data
        rot = d.xmat[self.forceps_body[side]].reshape(3, 3)
        return ShaftState(d.xpos[self.tip_body[side]].copy(), rot[:, 2].copy())

    def port_error_m(self, side: str) -> float:
        """Distance (m) from arm ``side``'s port point to its shaft axis."""
        state = self.shaft(side)
        offset = self.port_m[side] - state.tip_m
        return float(np.linalg.norm(offset - np.dot(offset, state.axis) * state.axis))

    # --- ring -------------------------------------------------------------------------------
    def ring_pose(self) -> np.ndarray:
        """(7,) ring position (m) and orientation quaternion (w, x, y, z)."""
        adr = self.ring_qpos_adr
        return self.data.qpos[adr : adr + 7].copy()

    def set_ring_pose(self, pos_m: np.ndarray, yaw_rad: float) -> None:
        adr = self.ring_qpos_adr
        self.data.qpos[adr : adr + 3] = pos_m
        self.data.qpos[adr + 3 : adr + 7] = _yaw_quat(yaw_rad)
        self.data.qvel[self.ring_dof_adr : self.ring_dof_adr + 6] = 0.0

    def ring_axis(self) -> np.ndarray:
        """(3,) unit axis of the ring (its local z) in the world."""
        return self.data.xmat[self.ring_body].reshape(3, 3)[:, 2].copy()

    def ring_lug_centres_m(self) -> np.ndarray:
        """(6, 3) world positions of the six lug centres, lug k at ring yaw + k * 60 deg."""
        return self.data.geom_xpos[self.ring_lug_geoms]  # indexing copies

    def ring_bottom_z_m(self) -> float:
        """Lowest z (m) of the ring's geoms (axis-aligned bounding boxes of the box geoms)."""
        m, d = self.model, self.data
        lowest = np.inf
        for g in self.ring_geoms:
            rot = d.geom_xmat[g].reshape(3, 3)
            half_extent_z = np.abs(rot[2]) @ m.geom_size[g]
            lowest = min(lowest, d.geom_xpos[g][2] - half_extent_z)
        return float(lowest)

    # --- contacts ---------------------------------------------------------------------------
    def ring_contacts(self) -> set[str]:
        """Names of what touches the ring now: "left_jaw_a", "right_jaw_b", "board", "peg3", ..."""
        d = self.data
        first, second = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
        ring_first, ring_second = self.is_ring_geom[first], self.is_ring_geom[second]
        others = np.concatenate([second[ring_first & ~ring_second], first[ring_second & ~ring_first]])
        return {self.contact_names[g] for g in others}

    def forceps_contact_force_n(self) -> float:
        """Largest normal force (N) of a forceps jaw on the board or a peg now; 0 without such a contact."""
        d = self.data
        pairs = self.is_jaw_support_pair[d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]]
        if not pairs.any():
            return 0.0
        force = np.zeros(6)
        largest = 0.0
        for i in np.flatnonzero(pairs):
            mujoco.mj_contactForce(self.model, d, int(i), force)
            largest = max(largest, float(force[0]))
        return largest

    def arm_link_contacts(self) -> int:
        """Number of contacts between a link of the left arm and a link of the right arm."""
        d = self.data
        count = 0
        for c in d.contact[: d.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            if pair & self.link_geoms["left"] and pair & self.link_geoms["right"]:
                count += 1
        return count
