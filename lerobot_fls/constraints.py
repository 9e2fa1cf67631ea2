"""Motion constraints C_i per phase, their versioned JSON file, and the feedback law F_i.

C_i (paper, steps 2 and "Experiments / Data Collection"): for phase i of the exemplar and each arm,
``z_min <= z_ref <= z_max`` with z_min, z_max the min and max of z_ref at the phase's start and end
frames only, so an unsteady motion inside the phase does not widen them.

F_i (paper, step 3), per arm: ``F_z = k_p (z_min - z)`` below the band, ``k_p (z_max - z)`` above it,
0 inside: a proportional push back into the band.

File layout (``"format": "lerobot_fls.constraints"``, ``"version": 1``)::

    {"format": ..., "version": 1,
     "transition_condition": {"v_stop_m_s": 0.01, "n_stop": 20, "dt_s": 0.1},   # S of the exemplar
     "collection_n_stop": 10, "k_p_n_per_m": 200.0, "metadata": {...},
     "phases": [{"index": 0, "name": "...", "trigger": "still", "start_frame": 0, "end_frame": 41,
                 "z_bounds_m": {"left": [z_min, z_max], "right": [z_min, z_max]}}, ...]}
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np

from lerobot_fls.errors import ConstraintsError
from lerobot_fls.layout import ARMS
from lerobot_fls.phases import (
    TRIGGERS,
    Phase,
    TransitionCondition,
    check_phase_sequence,
    validate_trajectory,
    z_ref,
)

FILE_FORMAT = "lerobot_fls.constraints"
FILE_VERSION = 1


@dataclass(frozen=True, eq=False)
class PhaseConstraint:
    """C_i of phase ``index``: ``z_bounds_m`` (2, 2) rows left, right; columns z_min, z_max (m).

    The array is copied and made read-only. Two constraints are equal when all fields are.
    """

    index: int
    name: str
    trigger: str
    start_frame: int
    end_frame: int
    z_bounds_m: np.ndarray

    def __post_init__(self) -> None:
        bounds = np.array(self.z_bounds_m, dtype=float)
        if bounds.shape != (2, 2):
            raise ConstraintsError(
                f"phase {self.index}: z_bounds_m must have shape (2, 2), got {bounds.shape}"
            )
        if not np.all(np.isfinite(bounds)):
            raise ConstraintsError(f"phase {self.index}: z_bounds_m must be finite, got {bounds.tolist()}")
        for arm, (z_min, z_max) in zip(ARMS, bounds, strict=True):
            if z_min > z_max:
                raise ConstraintsError(f"phase {self.index}: {arm} z_min {z_min} m > z_max {z_max} m")
        if self.trigger not in TRIGGERS:
            raise ConstraintsError(
                f"phase {self.index}: unknown trigger {self.trigger!r} (known: {', '.join(TRIGGERS)})"
            )
        bounds.setflags(write=False)
        object.__setattr__(self, "z_bounds_m", bounds)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PhaseConstraint):
            return NotImplemented
        return (self.index, self.name, self.trigger, self.start_frame, self.end_frame) == (
            other.index,
            other.name,
            other.trigger,
            other.start_frame,
            other.end_frame,
        ) and np.array_equal(self.z_bounds_m, other.z_bounds_m)


def extract_constraints(
    u: np.ndarray, phases: Sequence[Phase], names: Sequence[str] | None = None, margin_m: float = 0.0
) -> list[PhaseConstraint]:
    """C_i for each phase of the exemplar u (T, 8), split by ``phases`` (from ``segment``).

    Per arm: ``z_min = min(z_start, z_end) - margin_m``, ``z_max = max(z_start, z_end) + margin_m``.
    ``names``: one per phase (default ``"phase <index>"``).
    """
    u = validate_trajectory(u)
    try:
        check_phase_sequence(phases)
    except ValueError as exc:
        raise ConstraintsError(str(exc)) from exc
    if phases[-1].end_frame != u.shape[0] - 1:
        raise ConstraintsError(
            f"the phases end at frame {phases[-1].end_frame}, the trajectory at {u.shape[0] - 1}"
        )
    if names is None:
        names = [f"phase {phase.index}" for phase in phases]
    if len(names) != len(phases):
        raise ConstraintsError(f"{len(names)} names for {len(phases)} phases")
    if not (isinstance(margin_m, numbers.Real) and math.isfinite(margin_m) and margin_m >= 0):
        raise ConstraintsError(f"margin_m must be finite and >= 0, got {margin_m!r}")
    heights = z_ref(u)
    constraints = []
    for phase, name in zip(phases, names, strict=True):
        ends = heights[[phase.start_frame, phase.end_frame]]  # (2 frames, 2 arms)
        bounds = np.stack([ends.min(axis=0) - margin_m, ends.max(axis=0) + margin_m], axis=1)
        constraints.append(
            PhaseConstraint(phase.index, str(name), phase.trigger, phase.start_frame, phase.end_frame, bounds)
        )
    return constraints


@dataclass(kw_only=True)
class ConstraintSet:
    """Everything constrained collection needs from the exemplar.

    ``phases``: C_i in order. ``exemplar_condition``: S used to segment the exemplar.
    ``collection_n_stop``: n_stop of S during collection (paper: 10). ``k_p_n_per_m``: feedback gain
    (N/m). ``metadata``: free JSON-serialisable notes (seed, where the phase names came from, ...).
    """

    phases: list[PhaseConstraint]
    exemplar_condition: TransitionCondition
    collection_n_stop: int = 10
    k_p_n_per_m: float
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.phases = list(self.phases)
        if not all(isinstance(phase, PhaseConstraint) for phase in self.phases):
            raise ConstraintsError("phases must be PhaseConstraint instances")
        try:
            check_phase_sequence(self.phases)
        except ValueError as exc:
            raise ConstraintsError(str(exc)) from exc
        if not isinstance(self.exemplar_condition, TransitionCondition):
            raise ConstraintsError(
                f"exemplar_condition must be a TransitionCondition, got {type(self.exemplar_condition).__name__}"
            )
        if (
            isinstance(self.collection_n_stop, bool)
            or not isinstance(self.collection_n_stop, numbers.Integral)
            or self.collection_n_stop < 1
        ):
            raise ConstraintsError(
                f"collection_n_stop must be an integer >= 1, got {self.collection_n_stop!r}"
            )
        if (
            isinstance(self.k_p_n_per_m, bool)
            or not isinstance(self.k_p_n_per_m, numbers.Real)
            or not math.isfinite(self.k_p_n_per_m)
            or self.k_p_n_per_m <= 0
        ):
            raise ConstraintsError(
                f"k_p_n_per_m must be a positive finite gain (N/m), got {self.k_p_n_per_m!r}"
            )
        if not isinstance(self.metadata, dict) or not all(isinstance(key, str) for key in self.metadata):
            raise ConstraintsError("metadata must be a dict with string keys")
        self.collection_n_stop = int(self.collection_n_stop)
        self.k_p_n_per_m = float(self.k_p_n_per_m)

    @property
    def expected_triggers(self) -> tuple[str, ...]:
        """The trigger that ended each exemplar phase, for ``PhaseTracker``."""
        return tuple(phase.trigger for phase in self.phases)

    @property
    def collection_condition(self) -> TransitionCondition:
        """S during collection: the exemplar's with ``n_stop = collection_n_stop``."""
        return dataclasses.replace(self.exemplar_condition, n_stop=self.collection_n_stop)

    def bounds_for(self, phase_index: int) -> np.ndarray:
        """(2, 2) read-only z bounds (m) of a phase: rows left, right; columns z_min, z_max."""
        if not 0 <= phase_index < len(self.phases):
            raise IndexError(f"phase index {phase_index} out of range [0, {len(self.phases) - 1}]")
        return self.phases[phase_index].z_bounds_m

    def to_json_dict(self) -> dict:
        """The file's content as a JSON-ready dict."""
        return {
            "format": FILE_FORMAT,
            "version": FILE_VERSION,
            "transition_condition": dataclasses.asdict(self.exemplar_condition),
            "collection_n_stop": self.collection_n_stop,
            "k_p_n_per_m": self.k_p_n_per_m,
            "metadata": self.metadata,
            "phases": [
                {
                    "index": phase.index,
                    "name": phase.name,
                    "trigger": phase.trigger,
                    "start_frame": phase.start_frame,
                    "end_frame": phase.end_frame,
                    "z_bounds_m": {arm: phase.z_bounds_m[row].tolist() for row, arm in enumerate(ARMS)},
                }
                for phase in self.phases
            ],
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the set as JSON to ``path`` (atomically: a failed save leaves no file); return the path."""
        path = Path(path)
        try:
            text = json.dumps(self.to_json_dict(), indent=2, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ConstraintsError(f"{path}: cannot write the constraint set as JSON: {exc}") from exc
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".partial")
        partial.write_text(text + "\n", encoding="utf-8")
        partial.replace(path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> ConstraintSet:
        """Read and validate a constraints file; raise ``ConstraintsError`` naming the file and the problem."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConstraintsError(f"{path}: cannot read the file: {exc}") from exc
        try:
            return cls.from_json_dict(json.loads(text, parse_constant=_reject_constant))
        except json.JSONDecodeError as exc:
            raise ConstraintsError(f"{path}: not valid JSON: {exc}") from exc
        except ConstraintsError as exc:
            raise ConstraintsError(f"{path}: {exc}") from exc

    @classmethod
    def from_json_dict(cls, document: object) -> ConstraintSet:
        """Build a set from the file's parsed content; raise ``ConstraintsError`` on any problem."""
        top = _Fields(document, "the file")
        file_format = top.take("format", str)
        if file_format != FILE_FORMAT:
            raise ConstraintsError(f"format is {file_format!r}, expected {FILE_FORMAT!r}")
        version = top.take("version", int)
        if version != FILE_VERSION:
            raise ConstraintsError(
                f"version {version} is not supported (this reader knows version {FILE_VERSION})"
            )
        s = _Fields(top.take("transition_condition", dict), "transition_condition")
        v_stop_m_s = s.take("v_stop_m_s", float)
        n_stop = s.take("n_stop", int)
        dt_s = s.take("dt_s", float)
        s.reject_unknown()
        try:
            condition = TransitionCondition(v_stop_m_s=v_stop_m_s, n_stop=n_stop, dt_s=dt_s)
        except ValueError as exc:
            raise ConstraintsError(f"transition_condition: {exc}") from exc
        phases = [
            _phase_from_json(entry, position) for position, entry in enumerate(top.take("phases", list))
        ]
        constraint_set = cls(
            phases=phases,
            exemplar_condition=condition,
            collection_n_stop=top.take("collection_n_stop", int),
            k_p_n_per_m=top.take("k_p_n_per_m", float),
            metadata=top.take("metadata", dict),
        )
        top.reject_unknown()
        return constraint_set


def feedback_force(
    z_ref_m: np.ndarray, z_bounds_m: np.ndarray, k_p_n_per_m: float, max_force_n: float | None = None
) -> np.ndarray:
    """F_z (N) per arm that pushes z_ref back into its band.

    ``z_ref_m`` (..., 2) heights (m) left, right; ``z_bounds_m`` (..., 2, 2) rows left, right, columns
    z_min, z_max (m). ``F = k_p (z_min - z)`` if z < z_min, ``k_p (z_max - z)`` if z > z_max, else 0;
    clipped to ``[-max_force_n, max_force_n]`` when given (a haptic device's force limit).
    Returns (..., 2).
    """
    z = np.asarray(z_ref_m, dtype=float)
    bounds = np.asarray(z_bounds_m, dtype=float)
    if z.shape[-1:] != (2,) or bounds.shape[-2:] != (2, 2):
        raise ConstraintsError(
            f"z_ref_m must be (..., 2) and z_bounds_m (..., 2, 2), got {z.shape} and {bounds.shape}"
        )
    if not (math.isfinite(k_p_n_per_m) and k_p_n_per_m > 0):
        raise ConstraintsError(f"k_p_n_per_m must be positive and finite, got {k_p_n_per_m!r}")
    z_min, z_max = bounds[..., 0], bounds[..., 1]
    force = k_p_n_per_m * (np.maximum(z_min - z, 0.0) - np.maximum(z - z_max, 0.0))
    if max_force_n is not None:
        if not max_force_n > 0:
            raise ConstraintsError(f"max_force_n must be positive, got {max_force_n!r}")
        force = np.clip(force, -max_force_n, max_force_n)
    return force


def _reject_constant(name: str) -> float:
    raise ConstraintsError(f"non-finite number {name} (NaN and infinities are not allowed)")


class _Fields:
    """Typed, one-by-one reading of a JSON object, so every error names its field."""

    def __init__(self, value: object, where: str) -> None:
        if not isinstance(value, dict):
            raise ConstraintsError(f"{where} must be a JSON object, got {_json_type(value)}")
        self._value, self._where = value, where
        self._taken: set[str] = set()

    def take[T](self, key: str, kind: type[T]) -> T:
        """The field ``key``, checked to be a ``kind`` (int, float, str, list or dict; an int is taken
        as a float)."""
        if key not in self._value:
            raise ConstraintsError(f"{self._where}: missing field {key!r}")
        self._taken.add(key)
        value = self._value[key]
        if kind is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            if ok and not math.isfinite(value):
                raise ConstraintsError(f"{self._where}: field {key!r} is not finite ({value})")
        elif kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, kind)
        if not ok:
            expected = {
                float: "a number",
                int: "an integer",
                str: "a string",
                list: "a list",
                dict: "an object",
            }[kind]
            raise ConstraintsError(
                f"{self._where}: field {key!r} must be {expected}, got {_json_type(value)} {value!r}"
            )
        return cast(T, float(value)) if kind is float else value  # T is float in the first branch

    def reject_unknown(self) -> None:
        unknown = sorted(set(self._value) - self._taken)
        if unknown:
            raise ConstraintsError(f"{self._where}: unknown field(s) {', '.join(map(repr, unknown))}")


def _phase_from_json(entry: object, position: int) -> PhaseConstraint:
    where = f"phases[{position}]"
    fields = _Fields(entry, where)
    index = fields.take("index", int)
    name = fields.take("name", str)
    trigger = fields.take("trigger", str)
    start_frame = fields.take("start_frame", int)
    end_frame = fields.take("end_frame", int)
    bounds_fields = _Fields(fields.take("z_bounds_m", dict), f"{where}.z_bounds_m")
    rows = []
    for arm in ARMS:
        row = bounds_fields.take(arm, list)
        if len(row) != 2:
            raise ConstraintsError(f"{where}.z_bounds_m.{arm} must be [z_min, z_max], got {row!r}")
        row_fields = _Fields({"z_min": row[0], "z_max": row[1]}, f"{where}.z_bounds_m.{arm}")
        rows.append([row_fields.take("z_min", float), row_fields.take("z_max", float)])
    bounds_fields.reject_unknown()
    fields.reject_unknown()
    try:
        return PhaseConstraint(
            index=index,
            name=name,
            trigger=trigger,
            start_frame=start_frame,
            end_frame=end_frame,
            z_bounds_m=np.array(rows),
        )
    except ConstraintsError as exc:
        raise ConstraintsError(f"{where}: {exc}") from exc


def _json_type(value: object) -> str:
    names = {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "an object",
        type(None): "null",
    }
    return names.get(type(value), type(value).__name__)
