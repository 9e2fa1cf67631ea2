"""Transition condition S, offline segmentation and the online phase tracker."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lerobot_fls.errors import ActionError
from lerobot_fls.phases import (
    END,
    LEFT_JAW_CLOSED,
    LEFT_JAW_OPENED,
    RIGHT_JAW_CLOSED,
    RIGHT_JAW_OPENED,
    STILL,
    Phase,
    PhaseTracker,
    TransitionCondition,
    check_phase_sequence,
    jaw_closed,
    segment,
    stillness_counts,
    tip_speeds,
)

CONDITION = TransitionCondition(v_stop_m_s=0.01, n_stop=3, dt_s=0.1)
STEP_M = 0.002  # 2 mm per 0.1 s step: 2 cm/s, above v_stop
DOWN, UP, STAY = (0.0, 0.0, -STEP_M), (0.0, 0.0, STEP_M), (0.0, 0.0, 0.0)


def trajectory(*segments: tuple[int, tuple, tuple, tuple[int, int]], start_z_m: float = 0.10) -> np.ndarray:
    """u (T, 8): frame 0 at rest with open jaws, then per segment ``(steps, left_step_m, right_step_m,
    (jaw_left, jaw_right))``: ``steps`` frames, each moving the tips by their step and holding the jaws."""
    frames = [np.array([0.0, 0.0, start_z_m, 0.0, 0.0, start_z_m, 0.0, 0.0])]
    for steps, left_step, right_step, jaws in segments:
        for _ in range(steps):
            frame = frames[-1].copy()
            frame[0:3] += left_step
            frame[3:6] += right_step
            frame[6:8] = jaws
            frames.append(frame)
    return np.array(frames)


# Lower the right tip, settle, grasp, lift, settle: S ends phases at frames 8 (still), 10 (grasp), 18 (still).
EXEMPLAR = trajectory(
    (5, STAY, DOWN, (0, 0)),  # frames 1-5: right tip 0.10 -> 0.09 m
    (4, STAY, STAY, (0, 0)),  # frames 6-9: N_stop 1..4, reaches 3 at frame 8
    (1, STAY, STAY, (0, 1)),  # frame 10: right jaw closes
    (5, STAY, UP, (0, 1)),  # frames 11-15: right tip back to 0.10 m
    (7, STAY, STAY, (0, 1)),  # frames 16-22: N_stop reaches 3 at frame 18
)
EXEMPLAR_PHASES = [
    Phase(0, 0, 8, STILL),
    Phase(1, 8, 10, RIGHT_JAW_CLOSED),
    Phase(2, 10, 18, STILL),
    Phase(3, 18, 22, END),
]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"v_stop_m_s": 0.0}, "v_stop_m_s"),
        ({"v_stop_m_s": float("nan")}, "v_stop_m_s"),
        ({"n_stop": 0}, "n_stop"),
        ({"n_stop": 2.5}, "n_stop"),
        ({"n_stop": True}, "n_stop"),
        ({"dt_s": -0.1}, "dt_s"),
        ({"dt_s": float("inf")}, "dt_s"),
    ],
)
def test_condition_rejects_bad_parameters(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        TransitionCondition(**kwargs)


def test_condition_defaults_are_the_papers_exemplar_settings() -> None:
    condition = TransitionCondition()
    assert (condition.v_stop_m_s, condition.n_stop, condition.dt_s) == (0.01, 20, 0.1)
    assert type(TransitionCondition(n_stop=np.int64(10)).n_stop) is int


def test_tip_speeds_and_stillness_counts_of_the_exemplar() -> None:
    speeds = tip_speeds(EXEMPLAR, CONDITION.dt_s)
    assert speeds.shape == (23, 2)
    np.testing.assert_allclose(speeds[:, 0], 0.0)
    expected_right = np.zeros(23)
    expected_right[1:6] = expected_right[11:16] = 0.02
    np.testing.assert_allclose(speeds[:, 1], expected_right, atol=1e-12)
    counts = stillness_counts(EXEMPLAR, CONDITION)
    # the grasp at frame 10 sets N_stop back to 0
    assert counts.tolist() == [1, 0, 0, 0, 0, 0, 1, 2, 3, 4, 0, 0, 0, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7]


def test_segment_splits_the_exemplar_where_s_fires() -> None:
    assert segment(EXEMPLAR, CONDITION) == EXEMPLAR_PHASES


def test_a_long_still_period_ends_one_phase() -> None:
    u = trajectory(
        (2, UP, STAY, (0, 0)), (10, STAY, STAY, (0, 0)), (2, UP, STAY, (0, 0)), (4, STAY, STAY, (0, 0))
    )
    # N_stop reaches 3 at frames 5 and 17; frames 6-12 stay still without ending another phase.
    assert segment(u, CONDITION) == [Phase(0, 0, 5, STILL), Phase(1, 5, 17, STILL), Phase(2, 17, 18, END)]


def test_a_jaw_change_wins_over_stillness_and_restarts_the_count() -> None:
    u = trajectory((2, UP, STAY, (0, 0)), (2, STAY, STAY, (0, 0)), (8, STAY, STAY, (1, 0)))
    # N_stop would reach 3 at frame 5, exactly where the left jaw closes: the jaw change ends the phase
    # and N_stop counts again from 0, reaching 3 at frame 8.
    assert segment(u, CONDITION) == [
        Phase(0, 0, 5, LEFT_JAW_CLOSED),
        Phase(1, 5, 8, STILL),
        Phase(2, 8, 12, END),
    ]


def test_every_jaw_change_ends_a_phase_and_left_names_a_simultaneous_pair() -> None:
    u = trajectory((2, UP, UP, (0, 0)), (2, UP, UP, (1, 1)), (2, UP, UP, (0, 1)), (2, UP, UP, (0, 0)))
    assert segment(u, CONDITION) == [
        Phase(0, 0, 3, LEFT_JAW_CLOSED),
        Phase(1, 3, 5, LEFT_JAW_OPENED),
        Phase(2, 5, 7, RIGHT_JAW_OPENED),
        Phase(3, 7, 8, END),
    ]


def test_events_at_the_first_and_last_frames_do_not_split() -> None:
    condition = TransitionCondition(n_stop=1)
    u = trajectory(
        (3, UP, UP, (0, 0)), (1, UP, UP, (1, 0))
    )  # still at frame 0 (N_stop = 1); jaw closes at the end
    assert segment(u, condition) == [Phase(0, 0, 4, END)]
    assert segment(u[:1], condition) == [Phase(0, 0, 0, END)]


@pytest.mark.parametrize("bad", [np.zeros((0, 8)), np.zeros((5, 7)), np.zeros(8), np.full((3, 8), np.nan)])
def test_segment_rejects_malformed_trajectories(bad: np.ndarray) -> None:
    with pytest.raises(ActionError):
        segment(bad, CONDITION)


@pytest.mark.parametrize(
    "phases, message",
    [
        ([], "empty"),
        ([Phase(1, 0, 5, END)], "index"),
        ([Phase(0, 1, 5, END)], "starts at frame 1"),
        ([Phase(0, 0, 5, STILL), Phase(1, 6, 9, END)], "contiguous"),
        ([Phase(0, 0, 5, STILL), Phase(1, 5, 4, END)], "after it ends"),
        ([Phase(0, 0, 5, "blink"), Phase(1, 5, 9, END)], "unknown trigger"),
        ([Phase(0, 0, 5, END), Phase(1, 5, 9, END)], "last phase"),
        ([Phase(0, 0, 5, STILL), Phase(1, 5, 9, STILL)], "last phase"),
    ],
)
def test_check_phase_sequence_names_the_problem(phases: list[Phase], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        check_phase_sequence(phases)


@st.composite
def random_runs(draw: st.DrawFn) -> tuple[np.ndarray, TransitionCondition]:
    """Random piecewise motions (some below v_stop), still periods and jaw changes."""
    condition = TransitionCondition(v_stop_m_s=0.01, n_stop=draw(st.integers(1, 5)), dt_s=0.1)
    segments = []
    for _ in range(draw(st.integers(0, 8))):
        steps = draw(st.integers(1, 7))
        speeds_m_s = draw(st.tuples(st.sampled_from([0.0, 0.005, 0.02]), st.sampled_from([0.0, 0.005, 0.02])))
        direction = np.array(draw(st.sampled_from([(0, 0, 1), (0, 0, -1), (1, 0, 0), (0, 0.6, 0.8)])), float)
        jaws = draw(st.tuples(st.integers(0, 1), st.integers(0, 1)))
        segments.append((steps, direction * speeds_m_s[0] * 0.1, -direction * speeds_m_s[1] * 0.1, jaws))
    return trajectory(*segments), condition


@settings(max_examples=150, deadline=None)
@given(random_runs())
def test_segment_ends_a_phase_exactly_at_each_jaw_change_or_stillness_threshold(
    run: tuple[np.ndarray, TransitionCondition],
) -> None:
    u, condition = run
    phases = segment(u, condition)
    check_phase_sequence(phases)
    assert phases[-1].end_frame == len(u) - 1
    assert all(phase.end_frame > phase.start_frame for phase in phases) or len(u) == 1
    closed, counts = jaw_closed(u), stillness_counts(u, condition)
    jaw_frames = {t for t in range(1, len(u) - 1) if np.any(closed[t] != closed[t - 1])}
    still_frames = {t for t in range(1, len(u) - 1) if counts[t] == condition.n_stop}
    assert {phase.end_frame for phase in phases[:-1]} == jaw_frames | still_frames
    for phase in phases[:-1]:
        assert (phase.trigger == STILL) == (phase.end_frame not in jaw_frames)
    still_ends = [phase.end_frame for phase in phases[:-1] if phase.trigger == STILL]
    for earlier, later in itertools.pairwise(still_ends):
        assert np.any(
            counts[earlier + 1 : later + 1] == 0
        )  # the arms moved in between: one end per still period


@settings(max_examples=150, deadline=None)
@given(random_runs())
def test_tracker_follows_segment_when_a_run_repeats_the_exemplar(
    run: tuple[np.ndarray, TransitionCondition],
) -> None:
    u, condition = run
    phases = segment(u, condition)
    tracker = PhaseTracker(condition, [phase.trigger for phase in phases])
    boundaries = np.array([phase.end_frame for phase in phases[:-1]], dtype=int)
    counts, closed = stillness_counts(u, condition), jaw_closed(u)
    for t in range(len(u) - 1):
        assert tracker.update(u[t]) == np.count_nonzero(boundaries <= t)
        assert tracker.stillness_count == counts[t]
    both_jaws_changed = [np.all(closed[t] != closed[t - 1]) for t in range(1, len(u) - 1)]
    assert tracker.unexpected_events == sum(both_jaws_changed)  # the right jaw of a simultaneous pair


EXPECTED = [STILL, RIGHT_JAW_CLOSED, STILL, END]  # the exemplar's phase end-triggers


def run_tracker(tracker: PhaseTracker, u: np.ndarray) -> list[int]:
    return [tracker.update(u_t) for u_t in u]


def test_tracker_returns_to_the_grasp_phase_after_a_missed_grasp() -> None:
    u = trajectory(
        (5, STAY, DOWN, (0, 0)),
        (3, STAY, STAY, (0, 0)),  # still -> phase 1 at frame 8
        (1, STAY, STAY, (0, 1)),  # grasp -> phase 2 at frame 9
        (2, STAY, UP, (0, 1)),  # lifting ...
        (1, STAY, STAY, (0, 0)),  # ... the jaw reopens: missed, back to phase 1 at frame 12
        (5, STAY, DOWN, (0, 0)),  # still phase 1: a jaw phase ignores stillness (below)
        (6, STAY, STAY, (0, 0)),
        (1, STAY, STAY, (0, 1)),  # re-grasp -> phase 2 at frame 24
        (3, STAY, UP, (0, 1)),
        (4, STAY, STAY, (0, 1)),  # still -> phase 3 at frame 30
    )
    tracker = PhaseTracker(CONDITION, EXPECTED)
    phases = run_tracker(tracker, u)
    assert phases == [0] * 8 + [1] + [2] * 3 + [1] * 12 + [2] * 6 + [3] * 2
    assert tracker.unexpected_events == 0


def test_tracker_ignores_and_counts_unexpected_jaw_events() -> None:
    u = trajectory(
        (2, STAY, DOWN, (0, 0)),
        (1, STAY, STAY, (1, 0)),  # left closes in a still phase: unexpected
        (1, STAY, STAY, (0, 0)),  # left reopens: reverses no phase-ending event: unexpected
        (3, STAY, STAY, (0, 0)),  # N_stop counts from the reopening, reaches 3 at frame 7 -> phase 1
        (1, STAY, STAY, (1, 0)),  # left closes in the right-jaw phase: unexpected
    )
    tracker = PhaseTracker(CONDITION, EXPECTED)
    assert run_tracker(tracker, u) == [0] * 7 + [1, 1]
    assert tracker.unexpected_events == 3


def test_tracker_never_passes_the_last_phase() -> None:
    tracker = PhaseTracker(CONDITION, [STILL, END])
    u = trajectory(*[(4, STAY, STAY, (0, 0)), (2, UP, UP, (0, 0))] * 4, (1, STAY, STAY, (1, 1)))
    phases = run_tracker(tracker, u)
    assert phases[:3] == [0, 0, 1] and set(phases[2:]) == {1}
    assert tracker.unexpected_events == 2


def test_tracker_unwinds_reversals_in_stack_order() -> None:
    # right grasps, lift (still), left grasps (handover); then the left reopens, then the right: both dropped.
    expected = [RIGHT_JAW_CLOSED, STILL, LEFT_JAW_CLOSED, RIGHT_JAW_OPENED, END]
    u = trajectory(
        (1, STAY, STAY, (0, 1)),  # frame 1 -> phase 1
        (2, UP, UP, (0, 1)),
        (3, STAY, STAY, (0, 1)),  # N_stop 3 at frame 6 -> phase 2
        (1, STAY, STAY, (1, 1)),  # frame 7 -> phase 3
        (1, STAY, STAY, (0, 1)),  # frame 8: left reopens -> back to phase 2
        (1, STAY, STAY, (0, 0)),  # frame 9: right reopens -> back to phase 0
    )
    tracker = PhaseTracker(CONDITION, expected)
    assert run_tracker(tracker, u) == [0, 1, 1, 1, 1, 1, 2, 3, 2, 0]
    assert tracker.unexpected_events == 0


def test_tracker_reset_starts_a_new_run() -> None:
    tracker = PhaseTracker(CONDITION, EXPECTED)
    run_tracker(tracker, EXEMPLAR)
    assert tracker.phase_index == 3
    tracker.reset()
    assert (tracker.phase_index, tracker.stillness_count, tracker.unexpected_events) == (0, 0, 0)
    assert run_tracker(tracker, EXEMPLAR)[-1] == 3


@pytest.mark.parametrize(
    "expected, message",
    [([], "empty"), ([STILL, "wave", END], "unknown"), ([STILL, END, STILL], "last"), ([STILL], "last")],
)
def test_tracker_rejects_bad_expected_triggers(expected: list[str], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PhaseTracker(CONDITION, expected)


@pytest.mark.parametrize("bad", [np.zeros(7), np.zeros((1, 8)), np.full(8, np.inf)])
def test_tracker_rejects_malformed_commands(bad: np.ndarray) -> None:
    with pytest.raises(ActionError):
        PhaseTracker(CONDITION, EXPECTED).update(bad)


def test_tracker_catches_up_when_the_operator_grasps_without_the_exemplars_pause() -> None:
    u = trajectory(
        (4, STAY, DOWN, (0, 0)),  # frames 1-4: no pause, so the still phase 0 never ends on stillness
        (1, STAY, STAY, (0, 1)),  # frame 5: right jaw closes, expected by phase 1 over still phase 0
        (2, STAY, UP, (0, 1)),
    )
    tracker = PhaseTracker(CONDITION, EXPECTED)
    assert run_tracker(tracker, u) == [0] * 5 + [2, 2, 2]
    assert tracker.unexpected_events == 0
