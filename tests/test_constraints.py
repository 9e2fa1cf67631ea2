"""Constraint extraction C_i, the constraints file, and the feedback law F_i."""

from __future__ import annotations

import copy
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lerobot_fls.constraints import (
    FILE_FORMAT,
    ConstraintsError,
    ConstraintSet,
    PhaseConstraint,
    extract_constraints,
    feedback_force,
)
from lerobot_fls.errors import FLSError
from lerobot_fls.phases import END, RIGHT_JAW_CLOSED, STILL, Phase, TransitionCondition, segment

CONDITION = TransitionCondition(v_stop_m_s=0.01, n_stop=3, dt_s=0.1)


def heights_to_u(
    z_left_m: list[float], z_right_m: list[float], right_jaw: list[int] | None = None
) -> np.ndarray:
    """u (T, 8) with the given tip heights (x, y = 0) and jaw commands (left open)."""
    u = np.zeros((len(z_left_m), 8))
    u[:, 2], u[:, 5] = z_left_m, z_right_m
    if right_jaw is not None:
        u[:, 7] = right_jaw
    return u


# Right tip: down 0.10 -> 0.09 m (frames 0-5), rest (6-9), grasp at 10, lift with an overshoot to 0.12 m
# and back to 0.10 (11-18), rest (19-22). Left tip wanders between 0.05 and 0.06 m in phase 2.
Z_RIGHT = [
    0.10,
    0.098,
    0.096,
    0.094,
    0.092,
    0.09,
    0.09,
    0.09,
    0.09,
    0.09,
    0.09,
    0.095,
    0.10,
    0.105,
    0.11,
    0.115,
    0.12,
    0.11,
    0.10,
    0.10,
    0.10,
    0.10,
    0.10,
]
Z_LEFT = [0.05] * 11 + [0.0501, 0.06, 0.06, 0.06, 0.06, 0.06, 0.0501] + [0.05] * 5
EXEMPLAR = heights_to_u(Z_LEFT, Z_RIGHT, right_jaw=[0] * 10 + [1] * 13)
PHASES = [
    Phase(0, 0, 8, STILL),
    Phase(1, 8, 10, RIGHT_JAW_CLOSED),
    Phase(2, 10, 21, STILL),
    Phase(3, 21, 22, END),
]


def make_set(**overrides: object) -> ConstraintSet:
    arguments = {
        "phases": extract_constraints(EXEMPLAR, PHASES, names=["approach", "grasp", "lift", "hold"]),
        "exemplar_condition": TransitionCondition(n_stop=20),
        "k_p_n_per_m": 250.0,
        "metadata": {"seed": 3, "phase_names": "oracle script"},
    }
    arguments.update(overrides)
    return ConstraintSet(**arguments)


def test_segment_finds_the_hand_made_phases() -> None:
    assert segment(EXEMPLAR, CONDITION) == PHASES


def test_bounds_come_from_the_start_and_end_frames_only() -> None:
    constraints = extract_constraints(EXEMPLAR, PHASES)
    bounds = np.array([c.z_bounds_m for c in constraints])
    np.testing.assert_allclose(
        bounds[:, 0], [[0.05, 0.05]] * 4
    )  # the left wander in phase 2 does not widen it
    # nor does the right tip's overshoot to 0.12 m in phase 2
    np.testing.assert_allclose(bounds[:, 1], [[0.09, 0.10], [0.09, 0.09], [0.09, 0.10], [0.10, 0.10]])
    assert [(c.index, c.name, c.trigger, c.start_frame, c.end_frame) for c in constraints] == [
        (0, "phase 0", STILL, 0, 8),
        (1, "phase 1", RIGHT_JAW_CLOSED, 8, 10),
        (2, "phase 2", STILL, 10, 21),
        (3, "phase 3", END, 21, 22),
    ]


def test_margin_widens_both_ends() -> None:
    constraints = extract_constraints(EXEMPLAR, PHASES, margin_m=0.002)
    np.testing.assert_allclose(constraints[1].z_bounds_m, [[0.048, 0.052], [0.088, 0.092]])


def test_bounds_are_read_only_copies() -> None:
    bounds = np.array([[0.0, 0.1], [0.0, 0.1]])
    constraint = PhaseConstraint(0, "a", END, 0, 1, bounds)
    bounds[0, 0] = 5.0
    assert constraint.z_bounds_m[0, 0] == 0.0
    with pytest.raises(ValueError):
        constraint.z_bounds_m[0, 0] = 1.0


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: extract_constraints(EXEMPLAR, PHASES[:-1]), "last phase"),
        (lambda: extract_constraints(EXEMPLAR[:-1], PHASES), "trajectory at 21"),
        (lambda: extract_constraints(EXEMPLAR, PHASES, names=["a"]), "1 names for 4 phases"),
        (lambda: extract_constraints(EXEMPLAR, PHASES, margin_m=-0.001), "margin_m"),
        (lambda: PhaseConstraint(0, "a", END, 0, 1, np.zeros(4)), "shape"),
        (lambda: PhaseConstraint(0, "a", END, 0, 1, [[0.1, 0.0], [0.0, 0.1]]), "left z_min"),
        (lambda: PhaseConstraint(0, "a", "nod", 0, 1, np.zeros((2, 2))), "unknown trigger"),
    ],
)
def test_extraction_rejects_inconsistent_input(call, message: str) -> None:
    with pytest.raises(ConstraintsError, match=message):
        call()


@st.composite
def exemplars(draw: st.DrawFn) -> tuple[np.ndarray, list[Phase], float]:
    n_frames = draw(st.integers(2, 30))
    heights = draw(arrays(float, (n_frames, 2), elements=st.floats(-0.1, 0.2)))
    cuts = sorted(draw(st.sets(st.integers(1, n_frames - 2), max_size=5)) if n_frames > 2 else set())
    edges = [0, *cuts, n_frames - 1]
    phases = [
        Phase(i, a, b, END if i == len(edges) - 2 else STILL)
        for i, (a, b) in enumerate(itertools.pairwise(edges))
    ]
    return heights_to_u(heights[:, 0], heights[:, 1]), phases, draw(st.floats(0.0, 0.01))


@settings(max_examples=100, deadline=None)
@given(exemplars())
def test_bounds_contain_the_phase_ends_and_are_ordered(
    exemplar: tuple[np.ndarray, list[Phase], float],
) -> None:
    u, phases, margin_m = exemplar
    for phase, constraint in zip(phases, extract_constraints(u, phases, margin_m=margin_m), strict=True):
        z_min, z_max = constraint.z_bounds_m[:, 0], constraint.z_bounds_m[:, 1]
        assert np.all(z_min <= z_max)
        for frame in (phase.start_frame, phase.end_frame):
            z = u[frame, [2, 5]]
            assert np.all(z_min <= z - margin_m + 1e-12) and np.all(z + margin_m <= z_max + 1e-12)
        span = np.abs(u[phase.end_frame, [2, 5]] - u[phase.start_frame, [2, 5]])
        assert np.allclose(z_max - z_min, span + 2 * margin_m)


def test_feedback_force_is_the_papers_proportional_law() -> None:
    bounds = np.array([[0.02, 0.05], [0.03, 0.03]])
    np.testing.assert_allclose(feedback_force(np.array([0.03, 0.03]), bounds, 100.0), [0.0, 0.0])
    np.testing.assert_allclose(feedback_force(np.array([0.01, 0.04]), bounds, 100.0), [1.0, -1.0])
    np.testing.assert_allclose(feedback_force(np.array([0.07, 0.0]), bounds, 100.0), [-2.0, 3.0])
    np.testing.assert_allclose(
        feedback_force(np.array([0.07, 0.0]), bounds, 100.0, max_force_n=2.5), [-2.0, 2.5]
    )


def test_feedback_force_broadcasts_over_a_trajectory() -> None:
    z = np.array([[0.0, 0.1], [0.05, 0.05]])
    bounds = np.broadcast_to(np.array([[0.01, 0.06], [0.01, 0.06]]), (2, 2, 2))
    np.testing.assert_allclose(feedback_force(z, bounds, 10.0), [[0.1, -0.4], [0.0, 0.0]])


@pytest.mark.parametrize(
    "arguments, message",
    [
        ((np.zeros(3), np.zeros((2, 2)), 1.0), "must be"),
        ((np.zeros(2), np.zeros((2, 3)), 1.0), "must be"),
        ((np.zeros(2), np.zeros((2, 2)), 0.0), "k_p"),
        ((np.zeros(2), np.zeros((2, 2)), 1.0, 0.0), "max_force_n"),
    ],
)
def test_feedback_force_rejects_bad_arguments(arguments: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        feedback_force(*arguments)


@settings(max_examples=200, deadline=None)
@given(
    z=st.floats(-1.0, 1.0),
    z_min=st.floats(-1.0, 1.0),
    width=st.floats(0.0, 1.0),
    k_p=st.floats(1.0, 1e4),
)
def test_feedback_force_is_zero_inside_and_restoring_outside(
    z: float, z_min: float, width: float, k_p: float
) -> None:
    z_max = z_min + width
    force = feedback_force(np.array([z, z]), np.array([[z_min, z_max], [z_min, z_max]]), k_p)
    assert force[0] == force[1]
    if z_min <= z <= z_max:
        assert force[0] == 0.0
    else:
        distance = z_min - z if z < z_min else z - z_max
        assert np.sign(force[0]) == (1.0 if z < z_min else -1.0)
        assert force[0] == pytest.approx(np.sign(force[0]) * k_p * distance)
    limited = feedback_force(
        np.array([z, z]), np.array([[z_min, z_max], [z_min, z_max]]), k_p, max_force_n=5.0
    )
    assert np.all(np.abs(limited) <= 5.0) and np.all(np.sign(limited) == np.sign(force))


def test_constraint_set_round_trips_through_its_file(tmp_path: Path) -> None:
    original = make_set()
    path = original.save(tmp_path / "sub" / "constraints.json")
    assert path == tmp_path / "sub" / "constraints.json"
    document = json.loads(path.read_text())
    assert (document["format"], document["version"]) == (FILE_FORMAT, 1)
    assert document["transition_condition"] == {"v_stop_m_s": 0.01, "n_stop": 20, "dt_s": 0.1}
    assert document["phases"][1]["z_bounds_m"] == {"left": [0.05, 0.05], "right": [0.09, 0.09]}
    loaded = ConstraintSet.load(path)
    assert loaded == original
    assert [p.name for p in loaded.phases] == ["approach", "grasp", "lift", "hold"]
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]


def test_constraint_set_accessors() -> None:
    constraint_set = make_set(collection_n_stop=7)
    assert constraint_set.expected_triggers == (STILL, RIGHT_JAW_CLOSED, STILL, END)
    assert constraint_set.collection_condition == TransitionCondition(n_stop=7)
    np.testing.assert_allclose(constraint_set.bounds_for(2), [[0.05, 0.05], [0.09, 0.10]])
    with pytest.raises(IndexError):
        constraint_set.bounds_for(4)
    with pytest.raises(IndexError):
        constraint_set.bounds_for(-1)


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"phases": []}, "empty"),
        ({"phases": extract_constraints(EXEMPLAR, PHASES)[1:]}, "index"),
        ({"k_p_n_per_m": 0.0}, "k_p_n_per_m"),
        ({"k_p_n_per_m": float("nan")}, "k_p_n_per_m"),
        ({"collection_n_stop": 0}, "collection_n_stop"),
        ({"exemplar_condition": {"n_stop": 20}}, "TransitionCondition"),
        ({"metadata": {1: "x"}}, "string keys"),
    ],
)
def test_constraint_set_validates_its_fields(overrides: dict, message: str) -> None:
    with pytest.raises(ConstraintsError, match=message):
        make_set(**overrides)


def test_save_refuses_metadata_that_is_not_json_and_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "constraints.json"
    with pytest.raises(ConstraintsError, match="constraints.json.*JSON"):
        make_set(metadata={"when": object()}).save(path)
    assert list(tmp_path.iterdir()) == []


def _set(document: dict, dotted: str, value: object) -> None:
    *parents, leaf = dotted.split(".")
    for key in parents:
        document = document[int(key)] if isinstance(document, list) else document[key]
    if isinstance(document, list):
        document[int(leaf)] = value
    else:
        document[leaf] = value


def _delete(document: dict, dotted: str) -> None:
    *parents, leaf = dotted.split(".")
    for key in parents:
        document = document[int(key)] if isinstance(document, list) else document[key]
    del document[leaf]


DELETE = object()
BAD_FILES = [
    ("format", "lerobot_fls.policy", "format is 'lerobot_fls.policy'"),
    ("version", 2, "version 2 is not supported"),
    ("version", "1", "'version' must be an integer, got a string"),
    ("format", DELETE, "missing field 'format'"),
    ("k_p_n_per_m", DELETE, "missing field 'k_p_n_per_m'"),
    ("transition_condition.n_stop", DELETE, "transition_condition: missing field 'n_stop'"),
    ("phases.2.z_bounds_m.right", DELETE, r"phases\[2\].z_bounds_m: missing field 'right'"),
    ("phases.1.trigger", DELETE, r"phases\[1\]: missing field 'trigger'"),
    ("k_p_n_per_m", "250", "'k_p_n_per_m' must be a number, got a string"),
    ("k_p_n_per_m", True, "'k_p_n_per_m' must be a number, got a boolean"),
    ("transition_condition.n_stop", 20.0, "'n_stop' must be an integer, got a number"),
    ("phases.0.start_frame", None, "'start_frame' must be an integer, got null"),
    ("phases", {"0": {}}, "'phases' must be a list"),
    ("phases.0", [], r"phases\[0\] must be a JSON object"),
    ("metadata", [], "'metadata' must be an object"),
    ("phases.0.z_bounds_m.left", [0.05], r"z_bounds_m.left must be \[z_min, z_max\]"),
    ("phases.0.z_bounds_m.left", [0.05, "x"], "'z_max' must be a number"),
    ("phases.0.z_bounds_m.left", [0.06, 0.05], "left z_min 0.06 m > z_max 0.05 m"),
    ("phases.1.start_frame", 9, "phase 1 starts at frame 9, expected 8"),
    ("phases.1.index", 2, "position 1 has index 2"),
    ("phases.1.trigger", "wink", "unknown trigger 'wink'"),
    ("phases.3.trigger", STILL, "must end the last phase"),
    ("phases", [], "the phase list is empty"),
    ("k_p_n_per_m", 0.0, "k_p_n_per_m must be a positive"),
    ("k_p_n_per_m", -3, "k_p_n_per_m must be a positive"),
    ("collection_n_stop", 0, "collection_n_stop must be an integer >= 1"),
    ("transition_condition.v_stop_m_s", 0, "transition_condition: v_stop_m_s"),
    ("transition_condition.extra", 1, "transition_condition: unknown field"),
    ("comment", "hi", "the file: unknown field"),
    ("phases.0.colour", "red", r"phases\[0\]: unknown field"),
]


@pytest.mark.parametrize(
    "dotted, value, message", BAD_FILES, ids=[f"{d}={v!r}"[:40] for d, v, _ in BAD_FILES]
)
def test_load_names_the_file_and_the_problem(
    tmp_path: Path, dotted: str, value: object, message: str
) -> None:
    document = copy.deepcopy(make_set().to_json_dict())
    if value is DELETE:
        _delete(document, dotted)
    else:
        _set(document, dotted, value)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(document))
    with pytest.raises(ConstraintsError, match=message) as raised:
        ConstraintSet.load(path)
    assert str(raised.value).startswith(str(path))
    assert isinstance(raised.value, FLSError) and isinstance(raised.value, ValueError)


@pytest.mark.parametrize(
    "text, message",
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "the file must be a JSON object, got a list"),
        ('{"format": "lerobot_fls.constraints", "version": NaN}', "non-finite number NaN"),
        ("FORMAT", "not valid JSON"),
    ],
)
def test_load_rejects_files_that_are_not_constraint_json(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ConstraintsError, match=message):
        ConstraintSet.load(path)


def test_load_rejects_non_finite_numbers_anywhere(tmp_path: Path) -> None:
    path = make_set().save(tmp_path / "c.json")
    for literal, message in (
        ("Infinity", "non-finite number Infinity"),
        ("-Infinity", "non-finite"),
        ("1e999", "not finite"),
    ):
        text = path.read_text().replace('"k_p_n_per_m": 250.0', f'"k_p_n_per_m": {literal}')
        path.with_name("bad.json").write_text(text)
        with pytest.raises(ConstraintsError, match=message):
            ConstraintSet.load(path.with_name("bad.json"))


def test_load_reports_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConstraintsError, match="missing.json: cannot read"):
        ConstraintSet.load(tmp_path / "missing.json")
