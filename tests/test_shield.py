"""The constraint shield: unchanged inside the band, hard clamp, soft virtual fixture, tracker
desynchronisation reported, bad constraints refused before the first step, and the env integration."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lerobot_fls.constraints import ConstraintsError, ConstraintSet, PhaseConstraint
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.evaluation import evaluate_policy
from lerobot_fls.haptics import DEVICE_MAX_FORCE_N, HAND_STIFFNESS_N_PER_M
from lerobot_fls.phases import END, RIGHT_JAW_CLOSED, STILL, TransitionCondition
from lerobot_fls.shield import ConstraintShield, ShieldError, soft_z

K_P = 300.0
# Phase 0 (right tip above the ring) ends when the tips stay still, phase 1 (lower and grasp) on the
# right jaw closing, phase 2 (lift) when they stay still again, phase 3 is the end. Rows left, right (m).
BANDS = [
    [[0.040, 0.060], [0.015, 0.050]],
    [[0.040, 0.060], [0.001, 0.020]],
    [[0.040, 0.060], [0.001, 0.050]],
    [[0.0, 0.09], [0.0, 0.09]],
]
TRIGGERS = [STILL, RIGHT_JAW_CLOSED, STILL, END]


def constraint_set() -> ConstraintSet:
    phases = [
        PhaseConstraint(i, f"phase{i}", trigger, 10 * i, 10 * i + 10, np.array(bands))
        for i, (bands, trigger) in enumerate(zip(BANDS, TRIGGERS, strict=True))
    ]
    return ConstraintSet(
        phases=phases, exemplar_condition=TransitionCondition(n_stop=20), collection_n_stop=3, k_p_n_per_m=K_P
    )


def command(z_left: float, z_right: float, right_jaw: float = 0.0, x: float = 0.0) -> np.ndarray:
    return np.array([x, 0.0, z_left, x, 0.0, z_right, 0.0, right_jaw])


def started(mode: str) -> ConstraintShield:
    shield = ConstraintShield(constraint_set(), mode)
    shield.reset(command(0.05, 0.04))
    return shield


@given(
    z_left=st.floats(0.040, 0.060), z_right=st.floats(0.015, 0.050), mode=st.sampled_from(["hard", "soft"])
)
def test_a_command_inside_its_band_passes_unchanged(z_left, z_right, mode):
    shield = started(mode)
    u = command(z_left, z_right, x=0.01)
    step = shield.filter(u)
    np.testing.assert_array_equal(step.command, u)
    assert not step.changed and shield.episode.steps_changed == 0


@given(depth=st.floats(1e-4, 0.015))
def test_hard_mode_clamps_a_command_below_the_band_onto_its_edge(depth):
    step = started("hard").filter(command(0.05, 0.015 - depth, x=0.02))
    assert step.command[5] == pytest.approx(0.015)
    assert step.correction_m[1] == pytest.approx(depth) and step.correction_m[0] == 0.0
    np.testing.assert_array_equal(
        step.command[[0, 1, 2, 3, 4, 6, 7]], command(0.05, 0, x=0.02)[[0, 1, 2, 3, 4, 6, 7]]
    )


@given(depth=st.floats(1e-4, 0.015))
def test_soft_mode_pushes_up_by_the_feedback_law_at_equilibrium_with_the_hand(depth):
    z = 0.015 - depth
    step = started("soft").filter(command(0.05, z))
    push = min(K_P / (K_P + HAND_STIFFNESS_N_PER_M) * depth, DEVICE_MAX_FORCE_N / HAND_STIFFNESS_N_PER_M)
    assert step.command[5] == pytest.approx(z + push)
    assert z < step.command[5] <= 0.015
    # the equilibrium: the hand's spring balances the (limited) fixture force at the corrected height
    force = min(K_P * (0.015 - step.command[5]), DEVICE_MAX_FORCE_N)
    assert HAND_STIFFNESS_N_PER_M * (step.command[5] - z) == pytest.approx(force, rel=1e-6, abs=1e-9)


def test_soft_mode_shrinks_a_small_violation_to_a_third():
    (_, right) = soft_z(
        np.array([0.05, 0.012]), np.array(BANDS[0]), K_P, HAND_STIFFNESS_N_PER_M, DEVICE_MAX_FORCE_N
    )
    assert 0.015 - right == pytest.approx(0.003 / 3)


def test_none_mode_changes_nothing_but_counts_a_tip_below_its_band():
    shield = started("none")
    u = command(0.05, 0.005)
    step = shield.filter(u)
    np.testing.assert_array_equal(step.command, u)
    shield.observe(u, tip_z_m=np.array([0.05, 0.005]))
    assert shield.episode.steps_below_band == 1 and shield.episode.steps_changed == 0
    assert shield.episode.max_depth_below_band_m == pytest.approx(BANDS[0][1][0] - 0.005)


def test_the_band_follows_the_phase_the_executed_commands_reach():
    shield = started("hard")
    still = command(0.05, 0.03)
    for _ in range(1 + 3):  # a move from reset's height, then collection_n_stop still steps end phase 0
        shield.observe(shield.filter(still).command, np.array([0.05, 0.03]))
    assert shield.phase == 1
    assert shield.filter(command(0.05, 0.005)).command[5] == pytest.approx(0.005)  # the grasp band allows it
    assert shield.filter(command(0.05, 0.03)).command[5] == pytest.approx(0.020)


def test_a_policy_that_skips_or_repeats_a_phase_is_tracked_and_reported():
    shield = started("hard")
    # Grasps without the exemplar's pause: the tracker catches up over the still phase.
    shield.observe(command(0.05, 0.01, right_jaw=1.0), np.array([0.05, 0.01]))
    assert shield.phase == 2 and shield.episode.unexpected_jaw_events == 0
    # Re-grasp: the reopening reverses the grasp (back to the grasp phase), closing again moves on.
    shield.observe(command(0.05, 0.01, right_jaw=0.0), np.array([0.05, 0.01]))
    assert shield.phase == 1
    shield.observe(command(0.05, 0.01, right_jaw=1.0), np.array([0.05, 0.01]))
    assert shield.phase == 2
    # A left-jaw event no phase expects is not placed, and it is counted, not silent.
    closed_left = command(0.05, 0.01, right_jaw=1.0)
    closed_left[6] = 1.0
    shield.observe(closed_left, np.array([0.05, 0.01]))
    record = shield.episode.as_record()
    assert record["unexpected_jaw_events"] == 1 and record["phases_reached"] == 3


def test_an_unknown_mode_is_refused():
    with pytest.raises(ShieldError, match="unknown shield mode 'firm'"):
        ConstraintShield(constraint_set(), "firm")


def test_a_missing_or_malformed_constraints_file_is_refused_before_the_first_step(tmp_path):
    with pytest.raises(ConstraintsError, match="cannot read the file"):
        PegTransferEnv(shield_constraints=tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "lerobot_fls.constraints"')
    with pytest.raises(ConstraintsError, match="broken.json"):
        PegTransferEnv(shield_constraints=broken)
    (tmp_path / "policy").mkdir()
    (tmp_path / "policy" / "config.json").write_text("{}")
    with pytest.raises(ConstraintsError, match="broken.json"):
        evaluate_policy(tmp_path / "policy", tmp_path / "out", shield=(broken, "hard"))
    assert not (tmp_path / "out").exists()


def test_the_env_runs_every_command_through_the_shield_and_records_the_episode(tmp_path):
    path = constraint_set().save(tmp_path / "constraints.json")
    env = PegTransferEnv(shield_constraints=path, shield_mode="hard", episode_record_dir=tmp_path / "records")
    obs, info = env.reset(seed=3)
    assert info["shield_phase"] == 0 and not info["shield_changed"]
    u = obs["agent_pos"].copy()
    u[5] = 0.002  # the right tip straight down, below phase 0's band
    obs, _, _, _, info = env.step(u)
    assert info["shield_changed"]
    assert obs["agent_pos"][5] == pytest.approx(0.015, abs=1e-6)
    assert info["shield_correction_m"][1] == pytest.approx(0.013, abs=1e-6)
    env.close()
    record = json.loads((tmp_path / "records" / "episode_seed3.json").read_text())
    assert record["shield"]["mode"] == "hard" and record["shield"]["steps_changed"] == 1
    assert record["shield"]["max_correction_m"] == pytest.approx(0.013, abs=1e-6)
