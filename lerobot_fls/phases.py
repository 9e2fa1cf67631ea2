"""The paper's phase transition condition S and the phase segmentation it induces.

A trajectory is the operator's command u over T control steps, shape (T, 8):
``u[t, 0:3]`` left tip target xyz (m), ``u[t, 3:6]`` right tip target xyz (m), ``u[t, 6:8]`` jaw
commands left, right (a jaw is closed, h = 1, where the command is >= 0.5). The board frame has z up.

S (paper, "Experiments / Data Collection"): with the tip speed ``v_forcep = ||x_t - x_{t-1}||_2 / dt``
of each arm (0 at step 0), ``N_stop`` counts the consecutive steps where both arms move slower than
``v_stop``. A phase ends

- (a) at the step where ``N_stop`` reaches ``n_stop``. ``N_stop`` keeps counting while the arms stay
  still and only "reaches" ``n_stop`` once per still period, so a still period ends at most one phase:
  the arms must move again (``N_stop`` back to 0) before stillness can end another one. A jaw change
  also sets ``N_stop`` back to 0 (our reading: stillness is counted within a phase, so holding still
  across a grasp and a release does not add a phase of a few frames right after them);
- (b) at a step where the jaw state h of either arm changes. A jaw change wins over stillness at the
  same step (that still period then ends no other phase); if both jaws change at one step, the left
  one names the trigger.

Boundary frames are shared: phase i spans frames ``[start_i, end_i]`` inclusive and phase i + 1 starts
at ``end_i``. Frame 0 never ends a phase, and the last frame always ends the last phase with trigger
``"end"`` (an event there has no motion after it to constrain).

``segment`` is S exactly as in the paper (any trigger ends a phase) and is used on the exemplar;
``PhaseTracker`` follows a collection run against the exemplar's phase sequence.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lerobot_fls.constants import JAW_CLOSED_THRESHOLD, Z_INDICES
from lerobot_fls.errors import ActionError, PhaseError
from lerobot_fls.layout import ARMS

ACTION_DIM = 8

STILL = "still"
LEFT_JAW_CLOSED = "left_jaw_closed"
LEFT_JAW_OPENED = "left_jaw_opened"
RIGHT_JAW_CLOSED = "right_jaw_closed"
RIGHT_JAW_OPENED = "right_jaw_opened"
END = "end"
TRIGGERS = (STILL, LEFT_JAW_CLOSED, LEFT_JAW_OPENED, RIGHT_JAW_CLOSED, RIGHT_JAW_OPENED, END)
JAW_TRIGGERS = (LEFT_JAW_CLOSED, LEFT_JAW_OPENED, RIGHT_JAW_CLOSED, RIGHT_JAW_OPENED)
REVERSED_JAW_TRIGGER = {
    LEFT_JAW_CLOSED: LEFT_JAW_OPENED,
    LEFT_JAW_OPENED: LEFT_JAW_CLOSED,
    RIGHT_JAW_CLOSED: RIGHT_JAW_OPENED,
    RIGHT_JAW_OPENED: RIGHT_JAW_CLOSED,
}


@dataclass(frozen=True)
class TransitionCondition:
    """Parameters of S.

    ``v_stop_m_s``: speed below which a tip counts as still (m/s). The paper's threshold "1.0" has no
    unit; we read it as 1.0 cm/s = 0.01 m/s (haptic-device tips move a few cm/s when positioning).
    ``n_stop``: consecutive still steps that end a phase (the paper's N_stop^thre: 20 for the exemplar,
    10 during collection). ``dt_s``: control period (s), 0.1 at 10 Hz.
    """

    v_stop_m_s: float = 0.01
    n_stop: int = 20
    dt_s: float = 0.1

    def __post_init__(self) -> None:
        if not _is_positive_real(self.v_stop_m_s):
            raise PhaseError(f"v_stop_m_s must be a positive finite speed (m/s), got {self.v_stop_m_s!r}")
        if isinstance(self.n_stop, bool) or not isinstance(self.n_stop, numbers.Integral) or self.n_stop < 1:
            raise PhaseError(f"n_stop must be an integer >= 1, got {self.n_stop!r}")
        if not _is_positive_real(self.dt_s):
            raise PhaseError(f"dt_s must be a positive finite period (s), got {self.dt_s!r}")
        object.__setattr__(self, "v_stop_m_s", float(self.v_stop_m_s))
        object.__setattr__(self, "n_stop", int(self.n_stop))
        object.__setattr__(self, "dt_s", float(self.dt_s))


def _is_positive_real(value: object) -> bool:
    return (
        isinstance(value, numbers.Real)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and not value <= 0  # numbers.Real declares < and <= only; on finite values the same as > 0
    )


@dataclass(frozen=True)
class Phase:
    """Phase ``index`` (0-based) spans frames ``[start_frame, end_frame]``; ``trigger`` ended it."""

    index: int
    start_frame: int
    end_frame: int
    trigger: str


class PhaseLike(Protocol):
    """Anything with a phase's index, frame span and trigger (``Phase``, ``PhaseConstraint``)."""

    @property
    def index(self) -> int: ...
    @property
    def start_frame(self) -> int: ...
    @property
    def end_frame(self) -> int: ...
    @property
    def trigger(self) -> str: ...


def validate_trajectory(u: np.ndarray) -> np.ndarray:
    """Return u as a float (T, 8) array; raise ``ActionError`` if it is empty, misshapen or not finite."""
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != ACTION_DIM or u.shape[0] == 0:
        raise ActionError(f"a trajectory must have shape (T >= 1, {ACTION_DIM}), got {u.shape}")
    if not np.all(np.isfinite(u)):
        bad_steps = np.unique(np.argwhere(~np.isfinite(u))[:, 0])
        raise ActionError(f"a trajectory must be finite; NaN or inf at steps {bad_steps.tolist()}")
    return u


def tip_positions(u: np.ndarray) -> np.ndarray:
    """(..., 2, 3) tip targets (m), rows left, right, from u (..., 8)."""
    return np.asarray(u, dtype=float)[..., :6].reshape(*np.shape(u)[:-1], 2, 3)


def z_ref(u: np.ndarray) -> np.ndarray:
    """(..., 2) tip target heights z_ref (m), left, right, from u (..., 8)."""
    return np.asarray(u, dtype=float)[..., list(Z_INDICES)]


def jaw_closed(u: np.ndarray) -> np.ndarray:
    """(..., 2) bool jaw states h, left, right, from u (..., 8)."""
    return np.asarray(u, dtype=float)[..., 6:8] >= JAW_CLOSED_THRESHOLD


def tip_speeds(u: np.ndarray, dt_s: float) -> np.ndarray:
    """(T, 2) tip speeds v_forcep (m/s), left, right: ``||x_t - x_{t-1}|| / dt``, 0 at step 0."""
    tips = tip_positions(validate_trajectory(u))
    speeds = np.zeros(tips.shape[:2])
    speeds[1:] = np.linalg.norm(np.diff(tips, axis=0), axis=-1) / dt_s
    return speeds


def stillness_counts(u: np.ndarray, condition: TransitionCondition) -> np.ndarray:
    """(T,) int N_stop: consecutive steps up to t where both tips are slower than ``v_stop``, counted
    from the last jaw change (a jaw change sets it to 0)."""
    both_still = np.all(tip_speeds(u, condition.dt_s) < condition.v_stop_m_s, axis=1)
    closed = jaw_closed(validate_trajectory(u))
    jaw_changed = np.zeros(both_still.shape[0], dtype=bool)
    jaw_changed[1:] = np.any(closed[1:] != closed[:-1], axis=1)
    counts = np.zeros(both_still.shape[0], dtype=int)
    running = 0
    for t, still in enumerate(both_still):
        running = running + 1 if still and not jaw_changed[t] else 0
        counts[t] = running
    return counts


def jaw_events(previous_closed: np.ndarray, closed: np.ndarray) -> list[str]:
    """Jaw triggers between two (2,) jaw states, left first; empty if neither jaw changed."""
    events = []
    for arm, was, now in zip(ARMS, previous_closed, closed, strict=True):
        if was != now:
            events.append(f"{arm}_jaw_{'closed' if now else 'opened'}")
    return events


def segment(u: np.ndarray, condition: TransitionCondition) -> list[Phase]:
    """Split a (T, 8) trajectory into phases with the paper's S (see the module docstring).

    Returns phases tiling ``[0, T - 1]``; the last one has trigger ``"end"``.
    """
    u = validate_trajectory(u)
    counts = stillness_counts(u, condition)
    closed = jaw_closed(u)
    last_frame = u.shape[0] - 1
    phases: list[Phase] = []
    start = 0
    for t in range(1, last_frame):
        events = jaw_events(closed[t - 1], closed[t])
        if events:
            trigger = events[0]
        elif counts[t] == condition.n_stop:
            trigger = STILL
        else:
            continue
        phases.append(Phase(len(phases), start, t, trigger))
        start = t
    phases.append(Phase(len(phases), start, last_frame, END))
    return phases


def check_phase_sequence(phases: Sequence[PhaseLike]) -> None:
    """Raise ``ValueError`` naming the first problem unless ``phases`` is a valid tiling.

    Valid: non-empty; phase k has index k; the first starts at frame 0; ``start <= end``; each phase
    starts where the previous one ended; triggers are known; ``"end"`` is the last trigger and only it.
    """
    if len(phases) == 0:
        raise PhaseError("the phase list is empty")
    for position, phase in enumerate(phases):
        if phase.index != position:
            raise PhaseError(
                f"phase at position {position} has index {phase.index} (phases must be ordered 0, 1, ...)"
            )
        if phase.trigger not in TRIGGERS:
            raise PhaseError(
                f"phase {position} has unknown trigger {phase.trigger!r} (known: {', '.join(TRIGGERS)})"
            )
        if (phase.trigger == END) != (position == len(phases) - 1):
            raise PhaseError(
                f"phase {position} has trigger {phase.trigger!r}: {END!r} must end the last phase and only it"
            )
        if phase.start_frame > phase.end_frame:
            raise PhaseError(
                f"phase {position} starts at frame {phase.start_frame} after it ends ({phase.end_frame})"
            )
        expected_start = 0 if position == 0 else phases[position - 1].end_frame
        if phase.start_frame != expected_start:
            raise PhaseError(
                f"phase {position} starts at frame {phase.start_frame}, expected {expected_start} "
                "(phases must be contiguous, sharing their boundary frames)"
            )


class PhaseTracker:
    """Online phase index during a collection run, against the exemplar's phase sequence.

    ``expected_triggers[i]`` is the trigger that ended exemplar phase i (the last one is ``"end"``).
    The same S is evaluated step by step (``condition`` is the collection condition, n_stop = 10 in the
    paper), but, as our extension of S for an operator who can miss and re-grasp:

    - the current phase i ends only on its own expected trigger: a ``"still"`` phase on stillness
      (``N_stop`` reaching ``n_stop``), a jaw phase on that specific jaw event (stillness is ignored);
    - a jaw event that reverses the most recent jaw event that ended a phase (e.g. the right jaw
      reopening after ``"right_jaw_closed"`` ended phase j: a missed grasp being retried) returns the
      tracker to phase j, whatever still phases passed since; reversals unwind in stack order;
    - a jaw event expected by a later phase, with only still phases before it, catches up: the operator
      grasped or released without the pause the exemplar made, and the tracker skips those phases;
    - any other jaw event is ignored and counted in ``unexpected_events``;
    - the index never passes the last phase, and it moves forward at most once per step (a jaw event
      first, so the tracker follows ``segment`` exactly when the run repeats the exemplar).
    """

    def __init__(self, condition: TransitionCondition, expected_triggers: Sequence[str]) -> None:
        triggers = tuple(expected_triggers)
        if not triggers:
            raise PhaseError("expected_triggers is empty: a tracker needs at least one phase")
        for position, trigger in enumerate(triggers):
            if trigger not in TRIGGERS:
                raise PhaseError(
                    f"expected trigger {position} is unknown: {trigger!r} (known: {', '.join(TRIGGERS)})"
                )
            if (trigger == END) != (position == len(triggers) - 1):
                raise PhaseError(
                    f"expected trigger {position} is {trigger!r}: {END!r} must be the last and only the last"
                )
        self.condition = condition
        self.expected_triggers = triggers
        self.reset()

    def reset(self) -> None:
        """Start a new run: phase 0, no history."""
        self._phase_index = 0
        self._stillness_count = 0
        self._unexpected_events = 0
        self._previous_tips: np.ndarray | None = None
        self._previous_closed: np.ndarray | None = None
        self._jaw_boundaries: list[tuple[int, str]] = []  # (phase it ended, trigger), most recent last

    @property
    def phase_index(self) -> int:
        """Current phase index (0-based)."""
        return self._phase_index

    @property
    def stillness_count(self) -> int:
        """N_stop after the last update."""
        return self._stillness_count

    @property
    def unexpected_events(self) -> int:
        """Jaw events since ``reset`` that neither ended the current phase nor reversed a grasp/release."""
        return self._unexpected_events

    def update(self, u_t: np.ndarray) -> int:
        """Take the (8,) command of the next step; return the phase index after it."""
        u_t = np.asarray(u_t, dtype=float)
        if u_t.shape != (ACTION_DIM,) or not np.all(np.isfinite(u_t)):
            raise ActionError(f"u_t must be a finite ({ACTION_DIM},) command, got shape {u_t.shape}: {u_t}")
        tips, closed = tip_positions(u_t), jaw_closed(u_t)
        first_step = self._previous_tips is None
        if first_step:
            speeds = np.zeros(2)
            events: list[str] = []
        else:
            assert self._previous_closed is not None  # set together with _previous_tips
            speeds = np.linalg.norm(tips - self._previous_tips, axis=-1) / self.condition.dt_s
            events = jaw_events(self._previous_closed, closed)
        self._previous_tips, self._previous_closed = tips, closed
        still = np.all(speeds < self.condition.v_stop_m_s) and not events
        self._stillness_count = self._stillness_count + 1 if still else 0

        advanced = False
        for event in events:
            catch_up = self._later_phase_ending_with(event)
            if not advanced and catch_up is not None:
                self._phase_index = catch_up
                self._jaw_boundaries.append((self._phase_index, event))
                self._advance()
                advanced = True
            elif self._jaw_boundaries and event == REVERSED_JAW_TRIGGER[self._jaw_boundaries[-1][1]]:
                self._phase_index, _ = self._jaw_boundaries.pop()
            else:
                self._unexpected_events += 1
        if (
            not advanced
            and not first_step
            and self._expected_trigger == STILL
            and self._stillness_count == self.condition.n_stop
        ):
            self._advance()
        return self._phase_index

    @property
    def _expected_trigger(self) -> str:
        return self.expected_triggers[self._phase_index]

    def _later_phase_ending_with(self, event: str) -> int | None:
        """The current or a later phase that ``event`` ends, reachable over still phases only; else None."""
        for index in range(self._phase_index, len(self.expected_triggers)):
            trigger = self.expected_triggers[index]
            if trigger == event:
                return index
            if trigger != STILL:
                return None
        return None

    def _advance(self) -> None:
        # Never past the last phase: its expected trigger is "end", which no event matches.
        self._phase_index += 1
