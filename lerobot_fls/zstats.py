"""The paper's sigma_ave: how consistent the z_ref trajectories of repeated demonstrations are.

Trials are aligned at their grasp time (as the paper synchronises its 12 collection trials): the
right-jaw closing that holds longest, i.e. the grasp that lifted the ring, not a missed one that was
opened again. They are cut to the window where every trial has data, and
``sigma_ave = mean over aligned steps t of Var_k(z_ref[k, t])`` per arm, in m^2. ``Var`` is the
population variance over the K trials (numpy's default, ddof = 0). The paper reports mm^2
(5.65 / 2.74 left / right with constraints, 6.56 / 4.78 without); the CLI prints
``m2_to_mm2(sigma_ave(...))``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import overload

import numpy as np

from lerobot_fls.constants import Z_INDICES
from lerobot_fls.errors import StatsError
from lerobot_fls.phases import jaw_closed, validate_trajectory

MM2_PER_M2 = 1e6


def grasp_frame(u: np.ndarray) -> int:
    """Frame t >= 1 where the right jaw closes (open at t - 1, closed at t) and then stays closed the
    longest, in u (T, 8): the grasp that took. The earliest such closing on a tie.

    Raises ``ValueError`` if the right jaw never closes.
    """
    right_closed = jaw_closed(validate_trajectory(u))[:, 1]
    closings = np.flatnonzero(right_closed[1:] & ~right_closed[:-1]) + 1
    if closings.size == 0:
        raise StatsError("the right jaw never closes in this trajectory: no grasp to align on")
    openings = np.flatnonzero(~right_closed[1:] & right_closed[:-1]) + 1
    held = [int(np.min(openings[openings > t], initial=len(right_closed))) - t for t in closings]
    return int(closings[int(np.argmax(held))])


def align_at(trials: Sequence[np.ndarray], grasp_frames: Sequence[int]) -> np.ndarray:
    """(K, T_common, 2) z_ref of K trials aligned at their grasp frames.

    ``trials``: K arrays (T_k, 2) of z_ref (m), left, right. ``grasp_frames``: one frame per trial.
    The window spans ``min_k(grasp_k)`` steps before the grasp to ``min_k(T_k - grasp_k)`` steps from it,
    so every trial has data; the grasp is at index ``min(grasp_frames)`` of the result.
    """
    if len(trials) == 0 or len(trials) != len(grasp_frames):
        raise StatsError(
            f"need one grasp frame per trial and at least one trial, got {len(trials)} trials "
            f"and {len(grasp_frames)} grasp frames"
        )
    arrays = []
    for k, (trial, frame) in enumerate(zip(trials, grasp_frames, strict=True)):
        trial = np.asarray(trial, dtype=float)
        if trial.ndim != 2 or trial.shape[1] != 2 or not np.all(np.isfinite(trial)):
            raise StatsError(f"trial {k} must be a finite (T, 2) array of z_ref, got shape {trial.shape}")
        if not 0 <= frame < trial.shape[0]:
            raise StatsError(f"trial {k}: grasp frame {frame} outside [0, {trial.shape[0] - 1}]")
        arrays.append(trial)
    before = min(grasp_frames)
    after = min(trial.shape[0] - frame for trial, frame in zip(arrays, grasp_frames, strict=True))
    return np.stack(
        [trial[frame - before : frame + after] for trial, frame in zip(arrays, grasp_frames, strict=True)]
    )


def sigma_ave(trials: Sequence[np.ndarray], grasp_frames: Sequence[int]) -> np.ndarray:
    """(2,) sigma_ave (m^2), left, right: the across-trial variance averaged over the aligned window.

    ``trials`` and ``grasp_frames`` as in ``align_at``; needs at least 2 trials.
    """
    if len(trials) < 2:
        raise StatsError(f"sigma_ave needs at least 2 trials, got {len(trials)}")
    return align_at(trials, grasp_frames).var(axis=0).mean(axis=0)


@overload
def m2_to_mm2(value_m2: np.ndarray) -> np.ndarray: ...
@overload
def m2_to_mm2(value_m2: float) -> float: ...
def m2_to_mm2(value_m2: np.ndarray | float) -> np.ndarray | float:
    """Convert an area or variance from m^2 to mm^2."""
    return value_m2 * MM2_PER_M2


def trajectories_sigma_ave_mm2(trials: Sequence[np.ndarray]) -> np.ndarray:
    """(2,) sigma_ave left, right (mm^2) of demonstrations u (T_k, 8), aligned at their grasp frames."""
    return m2_to_mm2(sigma_ave([u[:, list(Z_INDICES)] for u in trials], [grasp_frame(u) for u in trials]))
