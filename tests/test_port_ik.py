"""Port-constrained IK: accuracy over the workspace, unreachable targets, jaw roll."""

import itertools

import numpy as np
import pytest

from lerobot_fls.layout import ARMS, BoardLayout
from lerobot_fls.port_ik import VELOCITY_LIMITS_RAD_S, PortIK

GRID_M = list(itertools.product((-0.06, 0.0, 0.06), (-0.045, 0.0, 0.045), (0.003, 0.035, 0.07)))


def _homed_ik(side: str, **kwargs) -> tuple[PortIK, np.ndarray]:
    mount = BoardLayout().arm(side)
    ik = PortIK(mount.base_pos_m, mount.base_yaw_rad, mount.port_m, **kwargs)
    result = ik.home(np.array(mount.home_q_seed_rad), np.array(mount.home_tip_m))
    assert result.tip_error_m < 1e-6 and result.port_error_m < 1e-6
    return ik, result.q


@pytest.mark.parametrize("side", ARMS)
def test_tip_and_port_errors_below_a_millimetre_on_a_workspace_grid(side):
    ik, home_q = _homed_ik(side)
    for target in GRID_M:
        ik.set_state(home_q)
        result = ik.solve(np.array(target), max_iterations=2000)
        assert not result.clamped, target
        assert result.tip_error_m < 1e-3, (target, result)
        assert result.port_error_m < 1e-3, (target, result)
        np.testing.assert_allclose(ik.tip_world(), target, atol=1e-3)


@pytest.mark.parametrize("side", ARMS)
def test_jaw_axis_stays_horizontal(side):
    ik, home_q = _homed_ik(side)
    for target in GRID_M[::4]:
        ik.set_state(home_q)
        ik.solve(np.array(target), max_iterations=2000)
        jaw_axis_base = ik.robot.get_T_world_frame("tip")[:3, 0]
        assert abs(jaw_axis_base[2]) < 0.05, target  # the base frame's z is the world's z


def test_unreachable_target_is_clamped_and_flagged_without_a_jump():
    dt, iterations = 0.01, 10
    ik, home_q = _homed_ik("right", step_dt_s=dt, max_iterations=iterations)
    far_target = np.array([0.0, 0.0, -0.6])  # 60 cm under the board
    q = home_q
    for _ in range(200):
        result = ik.solve(far_target)
        step = np.abs(result.q - q)
        assert np.all(step <= np.array(VELOCITY_LIMITS_RAD_S) * dt * iterations + 1e-6)
        assert result.port_error_m < 1e-3  # the port constraint is hard, reachable or not
        q = result.q
        if result.clamped:
            break
    assert result.clamped
    assert result.tip_error_m > 0.1
    # The clamped tip is the reachable point nearest to the target: it moved towards it.
    assert ik.tip_world()[2] < BoardLayout().right_arm.home_tip_m[2]
