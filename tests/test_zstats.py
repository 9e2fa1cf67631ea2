"""sigma_ave: grasp alignment and across-trial variance of z_ref."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lerobot_fls.errors import StatsError
from lerobot_fls.zstats import align_at, grasp_frame, m2_to_mm2, sigma_ave


def with_right_jaw(states: list[int]) -> np.ndarray:
    u = np.zeros((len(states), 8))
    u[:, 7] = states
    return u


def test_grasp_frame_is_the_right_jaw_closing_held_longest() -> None:
    assert grasp_frame(with_right_jaw([0, 0, 0, 1, 1, 0, 1])) == 3
    assert (
        grasp_frame(with_right_jaw([0, 1, 0, 0, 1, 1, 1, 0])) == 4
    )  # a missed grasp, then the one that took
    assert grasp_frame(with_right_jaw([1, 1, 0, 0.7, 1])) == 3  # closed from the start: the first re-closing
    u = with_right_jaw([0, 0, 1])
    u[1, 6] = 1.0  # the left jaw closing is no grasp
    assert grasp_frame(u) == 2


@pytest.mark.parametrize("states", [[0, 0, 0], [1, 1, 1], [0, 0.49, 0.2]])
def test_grasp_frame_rejects_trials_without_a_right_grasp(states: list[float]) -> None:
    with pytest.raises(StatsError, match="right jaw never closes"):
        grasp_frame(with_right_jaw(states))


def test_align_at_keeps_the_window_every_trial_covers() -> None:
    first = np.arange(10.0)[:, None] * [1.0, -1.0]  # grasp at 4: 4 frames before, 6 from it
    second = np.arange(7.0)[:, None] * [1.0, -1.0] + 100.0  # grasp at 2: 2 before, 5 from it
    aligned = align_at([first, second], [4, 2])
    assert aligned.shape == (2, 7, 2)
    np.testing.assert_array_equal(aligned[0, :, 0], np.arange(2.0, 9.0))
    np.testing.assert_array_equal(aligned[1, :, 0], np.arange(0.0, 7.0) + 100.0)
    np.testing.assert_array_equal(aligned[:, 2, 0], [4.0, 102.0])  # the grasp sits at index min(grasp_frames)


@pytest.mark.parametrize(
    "trials, frames, message",
    [
        ([], [], "at least one trial"),
        ([np.zeros((5, 2))], [1, 2], "one grasp frame per trial"),
        ([np.zeros((5, 3))], [1], r"trial 0 must be a finite \(T, 2\) array"),
        ([np.zeros((5, 2)), np.full((5, 2), np.nan)], [1, 1], "trial 1 must be a finite"),
        ([np.zeros((5, 2))], [5], r"grasp frame 5 outside \[0, 4\]"),
    ],
)
def test_align_at_rejects_bad_input(trials: list, frames: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        align_at(trials, frames)


def test_sigma_ave_needs_two_trials() -> None:
    with pytest.raises(ValueError, match="at least 2 trials"):
        sigma_ave([np.zeros((5, 2))], [1])


def test_sigma_ave_of_a_known_pair() -> None:
    # Left: 0 vs 2 mm at every step -> variance 1 mm^2. Right: 0 vs 0, then 0 vs 4 mm -> (0 + 4) / 2 mm^2.
    first = np.zeros((2, 2))
    second = np.array([[0.002, 0.0], [0.002, 0.004]])
    np.testing.assert_allclose(m2_to_mm2(sigma_ave([first, second], [0, 0])), [1.0, 2.0])


def test_m2_to_mm2() -> None:
    assert m2_to_mm2(2.5e-6) == pytest.approx(2.5)
    np.testing.assert_allclose(m2_to_mm2(np.array([1e-6, 0.0])), [1.0, 0.0])


@st.composite
def shifted_copies(draw: st.DrawFn) -> tuple[np.ndarray, list[int], np.ndarray]:
    """One z_ref profile (T, 2) copied into K trials, each delayed by its own number of frames."""
    profile = draw(arrays(float, (draw(st.integers(1, 25)), 2), elements=st.floats(-0.1, 0.1)))
    delays = draw(st.lists(st.integers(0, 6), min_size=2, max_size=6))
    offsets = draw(arrays(float, (len(delays), 2), elements=st.floats(-0.05, 0.05)))
    return profile, delays, offsets


@settings(max_examples=100, deadline=None)
@given(shifted_copies())
def test_sigma_ave_of_aligned_copies_is_the_variance_of_their_offsets(
    case: tuple[np.ndarray, list[int], np.ndarray],
) -> None:
    profile, delays, offsets = case
    grasp = len(profile) // 2
    trials = [
        np.concatenate([np.full((delay, 2), -1.0), profile]) for delay in delays
    ]  # lead-ins of different lengths
    frames = [delay + grasp for delay in delays]
    np.testing.assert_allclose(sigma_ave(trials, frames), 0.0, atol=1e-18)
    offset_trials = [trial + offset for trial, offset in zip(trials, offsets, strict=True)]
    np.testing.assert_allclose(sigma_ave(offset_trials, frames), offsets.var(axis=0), rtol=1e-6, atol=1e-15)
