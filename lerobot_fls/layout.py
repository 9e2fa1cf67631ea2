"""Geometry of the FLS peg-transfer setup, in the board frame.

Board frame: origin at the centre of the peg board's top surface, x to the robots' right, y away from
the robots (into the box trainer), z up. All lengths in metres, angles in radians.

The paper's simplified task: three source pegs on the robots' right, one target peg on the left.
The full FLS board (six pegs a side) is available with ``BoardLayout.full_fls()``; the task still
moves the object from one of the three source pegs to the target peg.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lerobot_fls.errors import LayoutError

ARMS = ("left", "right")


@dataclass(frozen=True)
class RingGeometry:
    """A hexagonal FLS rubber ring with six radial lugs (the grasp handles), built from boxes.

    The hole is a hexagon of apothem ``hole_apothem_m``; pegs of radius ``PegGeometry.radius_m``
    leave ``hole_apothem_m - radius_m`` of radial clearance. Lugs point along the hexagon's face
    normals, at ring yaw + k * 60 deg.
    """

    hole_apothem_m: float = 0.003
    wall_thickness_m: float = 0.002
    height_m: float = 0.008
    lug_length_m: float = 0.006
    lug_thickness_m: float = 0.002
    lug_lift_m: float = (
        0.0004  # lug bottoms sit this far above the wall bottoms: only the walls touch the board
    )
    density_kg_m3: float = 1200.0

    @property
    def outer_apothem_m(self) -> float:
        return self.hole_apothem_m + self.wall_thickness_m

    @property
    def lug_centre_radius_m(self) -> float:
        """Distance from the ring axis to a lug's centre."""
        return self.outer_apothem_m + 0.5 * self.lug_length_m


@dataclass(frozen=True)
class PegGeometry:
    """Capsule pegs (rounded tops tolerate small misalignment on insertion)."""

    radius_m: float = 0.002
    height_m: float = 0.025


@dataclass(frozen=True)
class ArmMount:
    """Where one Panda stands and where its forceps enters the box.

    ``base_pos_m``: (3,) base position; ``base_yaw_rad``: rotation of the base about z;
    ``port_m``: (3,) the body-surface port the shaft must pass through;
    ``home_tip_m``: (3,) forceps-tip position at reset; ``home_q_seed_rad``: (7,) joint angles the IK
    starts from when it finds the home configuration.
    """

    base_pos_m: tuple[float, float, float]
    base_yaw_rad: float
    port_m: tuple[float, float, float]
    home_tip_m: tuple[float, float, float]
    home_q_seed_rad: tuple[float, ...]


@dataclass(frozen=True)
class CameraMount:
    """A fixed camera looking from ``pos_m`` at ``target_m`` with vertical field of view ``fovy_deg``."""

    pos_m: tuple[float, float, float]
    target_m: tuple[float, float, float]
    fovy_deg: float


def _right_arm() -> ArmMount:
    # Base placed (by a search over positions) for the widest joint-limit margin over the workspace:
    # at least 0.73 rad on every joint for tip targets across the board, with the base facing its port.
    base, port = (0.577, -0.527, -0.45), (0.07, -0.12, 0.13)
    return ArmMount(
        base_pos_m=base,
        base_yaw_rad=float(np.arctan2(port[1] - base[1], port[0] - base[0])),
        port_m=port,
        home_tip_m=(0.035, -0.03, 0.05),
        home_q_seed_rad=(0.1, -0.33, 0.14, -1.8, -0.61, 2.08, 0.13),
    )


def _mirror(mount: ArmMount) -> ArmMount:
    """The same mount reflected through the board's y-z plane (x -> -x)."""
    bx, by, bz = mount.base_pos_m
    px, py, pz = mount.port_m
    hx, hy, hz = mount.home_tip_m
    q1, q2, q3, q4, q5, q6, q7 = mount.home_q_seed_rad
    return ArmMount(
        base_pos_m=(-bx, by, bz),
        base_yaw_rad=float(np.pi - mount.base_yaw_rad),
        port_m=(-px, py, pz),
        home_tip_m=(-hx, hy, hz),
        home_q_seed_rad=(-q1, q2, -q3, q4, -q5, q6, -q7),
    )


@dataclass(frozen=True)
class BoardLayout:
    """Pegs, object, ports, arm bases and cameras of one FLS setup.

    ``source_pegs_m``: (3, 2) xy of the three pegs the object can start on (robots' right);
    ``target_peg_m``: (2,) xy of the peg it must end on (robots' left);
    ``extra_pegs_m``: (n, 2) pegs that are part of the board but not of the task.
    """

    source_pegs_m: tuple[tuple[float, float], ...] = ((0.040, -0.022), (0.052, 0.004), (0.040, 0.030))
    target_peg_m: tuple[float, float] = (-0.045, 0.004)
    extra_pegs_m: tuple[tuple[float, float], ...] = ()
    peg: PegGeometry = field(default_factory=PegGeometry)
    ring: RingGeometry = field(default_factory=RingGeometry)
    right_arm: ArmMount = field(default_factory=_right_arm)
    endoscope: CameraMount = CameraMount(pos_m=(0.0, -0.11, 0.12), target_m=(0.0, 0.0, 0.0), fovy_deg=55.0)
    overview: CameraMount = CameraMount(pos_m=(0.0, 0.6, 0.75), target_m=(0.0, -0.22, -0.03), fovy_deg=50.0)
    # Evaluation videos: low through the front of the box trainer, framing the board, ring and jaws.
    trainer: CameraMount = CameraMount(pos_m=(0.0, -0.17, 0.09), target_m=(0.0, 0.006, 0.006), fovy_deg=38.0)

    @classmethod
    def simplified(cls) -> BoardLayout:
        """The paper's board: three source pegs on the right, one target peg on the left."""
        return cls()

    @classmethod
    def full_fls(cls) -> BoardLayout:
        """The 12-peg FLS board: six pegs a side; the task uses three right pegs and one left peg."""
        base = cls()
        right_extra = ((0.070, -0.030), (0.078, 0.010), (0.066, 0.045))
        left = ((-0.040, -0.022), (-0.052, 0.030), (-0.070, -0.030), (-0.078, 0.010), (-0.066, 0.045))
        return cls(extra_pegs_m=right_extra + left, target_peg_m=base.target_peg_m)

    @property
    def left_arm(self) -> ArmMount:
        return _mirror(self.right_arm)

    def arm(self, side: str) -> ArmMount:
        """The mount of arm ``side`` ("left" or "right")."""
        if side not in ARMS:
            raise LayoutError(f"unknown arm {side!r}; valid arms are {ARMS}")
        return self.left_arm if side == "left" else self.right_arm

    @property
    def all_pegs_m(self) -> np.ndarray:
        """(n, 2) xy of every peg on the board: source pegs first, then the target, then the rest."""
        return np.array([*self.source_pegs_m, self.target_peg_m, *self.extra_pegs_m], dtype=float)

    def source_peg(self, index: int) -> np.ndarray:
        """(2,) xy of source peg ``index``; raises LayoutError naming the valid indices."""
        valid = tuple(range(len(self.source_pegs_m)))
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or int(index) not in valid:
            raise LayoutError(f"unknown source_peg {index!r}; valid values are {valid}")
        return np.array(self.source_pegs_m[int(index)], dtype=float)
