"""The paper's constrained data collection (steps 1-3), in simulation.

``run_exemplar``: one slow, careful demonstration by the simulated surgeon -> phases by S -> C_i ->
constraints file (+ the phase figure). ``collect``: the protocol of the paper (3 source pegs x 4 trials)
with the online phase tracker selecting C_i and the feedback law F_i pushing the surgeon's devices
back inside it ("constrained"), or the same without feedback ("normal"), stored as a LeRobotDataset.

Per frame, besides the image, ``observation.state`` (u_t) and ``action`` (u_{t+1}): ``phase`` (the
tracker's phase index), ``z_bounds`` (the bounds of that phase, left min/max, right min/max, m) and
``feedback_force_z`` (the force on the devices while u_{t+1} was produced, N; zero in normal mode).
The constraint set, the protocol and one record per episode go to ``meta/fls_collection.json``.
Every finished attempt is journaled first (``lerobot_fls.journal``) and the dataset is built from the
journal, so an interrupted collection resumes to exactly the uninterrupted one.
"""

from __future__ import annotations

import json
import shutil
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.teleoperators.config import TeleoperatorConfig
from lerobot.teleoperators.utils import make_teleoperator_from_config
from tqdm import tqdm

from lerobot_fls.constants import COLLECTION_EPISODE_STEPS, FEEDBACK_NAMES, IMAGE_KEY, IMAGE_SIZE, Z_INDICES
from lerobot_fls.constraints import ConstraintSet, extract_constraints, feedback_force
from lerobot_fls.dataset_card import build_card
from lerobot_fls.env import TIP_HIGH_M, TIP_LOW_M, PegTransferEnv
from lerobot_fls.errors import CollectionError, FLSError
from lerobot_fls.haptics import DEVICE_MAX_FORCE_N, DEVICE_MAX_STIFFNESS_N_PER_M
from lerobot_fls.journal import CollectionJournal, journal_path
from lerobot_fls.layout import ARMS
from lerobot_fls.operators import DemonstrationOperator, action_to_u
from lerobot_fls.phases import PhaseTracker, TransitionCondition, segment
from lerobot_fls.plots import plot_exemplar
from lerobot_fls.recording import DemonstrationWriter, dataset_features
from lerobot_fls.surgeon import SimulatedSurgeonConfig
from lerobot_fls.task import task_string

MODES = ("constrained", "normal")
SIDECAR = "meta/fls_collection.json"
SIDECAR_FORMAT = "lerobot_fls.collection"
SIDECAR_VERSION = 1
# What the simulated surgeon's exemplar splits into under S (n_stop = 20), in order.
EXEMPLAR_PHASE_NAMES = (
    "right_approach",
    "right_lower_grasp",
    "lift_carry",
    "left_approach",
    "left_lower_grasp",
    "right_release",
    "carry_to_target",
    "insert_release",
    "return",
)
K_P_N_PER_M = 300.0  # feedback gain: twice the hand's stiffness, so a violation shrinks to a third
# Bounds widened by this on each side: where the ring hangs at the handover depends on how the right
# forceps took it, so the left's grasp height varies by a few mm from the exemplar's.
MARGIN_M = 0.002
# Attempts per demonstration slot before it is left short. Every slot of the paper grid's datasets took
# at most 3, so they are the same with any limit from 3 on; the committed depth sweep pins 3.
COLLECTION_MAX_ATTEMPTS = 10
EXTRA_FEATURES: dict[str, dict[str, Any]] = {
    "phase": {"dtype": "int64", "shape": (1,), "names": None},
    "z_bounds": {
        "dtype": "float32",
        "shape": (4,),
        "names": ["left_z_min_m", "left_z_max_m", "right_z_min_m", "right_z_max_m"],
    },
    "feedback_force_z": {"dtype": "float32", "shape": (2,), "names": list(FEEDBACK_NAMES)},
}


@dataclass
class Demonstration:
    """One operator episode: the commands u (T + 1, 8) including u_0, whether it succeeded, the operator's
    notes on it (e.g. the surgeon's grasp attempts per arm), and jaw events the phase tracker could not
    place."""

    u: np.ndarray
    success: bool
    notes: dict
    unexpected_jaw_events: int


@dataclass
class CollectionReport:
    """What a collection did; ``episodes`` are the sidecar's per-episode records."""

    mode: str
    root: str
    kept: int
    failures_per_peg: dict[str, int] = field(default_factory=dict)
    missing_per_peg: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    episodes: list[dict] = field(default_factory=list)
    already_complete: bool = False  # a resume found the collection finished and did nothing


def _run_episode(
    env: PegTransferEnv,
    operator: DemonstrationOperator,
    seed: int,
    source_peg: int,
    constraints: ConstraintSet | None,
    feedback: bool,
    record: bool,
) -> tuple[Demonstration, dict[str, np.ndarray] | None]:
    """Reset the env, run the operator's demonstration to its end through the operator protocol; with
    ``record``, also the episode's frame columns (the dataset's keys, one row per step)."""
    obs, _ = env.reset(seed=seed, options={"source_peg": source_peg})
    operator.start_demonstration(env, seed)
    tracker = (
        PhaseTracker(constraints.collection_condition, constraints.expected_triggers) if constraints else None
    )
    u_trace = [obs["agent_pos"].copy()]
    phase = tracker.update(u_trace[0]) if tracker else 0
    info = {"is_success": False}
    columns: dict[str, list] = {
        key: [] for key in (IMAGE_KEY, "observation.state", "action", *EXTRA_FEATURES)
    }
    force = np.zeros(2, dtype=np.float32)  # on the devices while the next command is made (N)
    for _ in range(COLLECTION_EPISODE_STEPS):
        action = action_to_u(operator.get_action())
        if record:
            bounds = constraints.bounds_for(phase) if constraints else np.full((2, 2), np.nan)
            columns[IMAGE_KEY].append(obs["pixels"]["endoscope"])
            columns["observation.state"].append(np.asarray(obs["agent_pos"], dtype=np.float32))
            columns["action"].append(np.asarray(action, dtype=np.float32))
            columns["phase"].append(np.array([phase], dtype=np.int64))
            columns["z_bounds"].append(np.asarray(bounds, dtype=np.float32).reshape(4))
            columns["feedback_force_z"].append(force)
        obs, _, _, _, info = env.step(action)
        u_trace.append(obs["agent_pos"].copy())
        if tracker is not None:
            phase = tracker.update(u_trace[-1])
        if feedback:
            assert constraints is not None, "feedback needs the constraints"  # only Constrained collection
            z = u_trace[-1][list(Z_INDICES)]
            push = feedback_force(
                z, constraints.bounds_for(phase), constraints.k_p_n_per_m, DEVICE_MAX_FORCE_N
            )
            operator.send_feedback(dict(zip(FEEDBACK_NAMES, push.tolist(), strict=True)))
            force = push.astype(np.float32)
        status = operator.demonstration_status()
        if status.done:
            break
    demo = Demonstration(
        np.array(u_trace),
        bool(info["is_success"]) and not status.failed,
        dict(status.notes),
        tracker.unexpected_events if tracker else 0,
    )
    return demo, {key: np.stack(rows) for key, rows in columns.items()} if record else None


def run_exemplar(
    out: str | Path,
    seed: int = 0,
    source_peg: int = 0,
    k_p_n_per_m: float = K_P_N_PER_M,
    condition: TransitionCondition | None = None,
    margin_m: float = MARGIN_M,
) -> tuple[ConstraintSet, np.ndarray]:
    """One exemplary demonstration -> constraints file at ``out`` and its phase figure beside it (.png).

    Returns the constraint set and the exemplar's u (T, 8). Raises ``FLSError`` if the demonstration
    does not succeed (its constraints would teach a failure).
    """
    condition = condition or TransitionCondition(n_stop=20)
    env = PegTransferEnv()
    surgeon = make_teleoperator_from_config(SimulatedSurgeonConfig.exemplar(seed))
    try:
        demo, _ = _run_episode(env, surgeon, seed, source_peg, None, False, record=False)
    finally:
        env.close()
    if not demo.success:
        raise FLSError(f"the exemplary demonstration (seed {seed}, source peg {source_peg}) did not succeed")
    phases = segment(demo.u, condition)
    names = EXEMPLAR_PHASE_NAMES if len(phases) == len(EXEMPLAR_PHASE_NAMES) else None
    constraint_set = ConstraintSet(
        phases=extract_constraints(demo.u, phases, names=names, margin_m=margin_m),
        exemplar_condition=condition,
        collection_n_stop=10,
        k_p_n_per_m=k_p_n_per_m,
        metadata={
            "seed": seed,
            "source_peg": source_peg,
            "frames": int(len(demo.u)),
            "margin_m": margin_m,
            "operator": "simulated surgeon, exemplar preset",
            "phase_names": "lerobot_fls.collect.EXEMPLAR_PHASE_NAMES" if names else "by index",
        },
    )
    out = Path(out)
    constraint_set.save(out)
    plot_exemplar(
        demo.u,
        phases,
        condition,
        out.with_suffix(".png"),
        phase_names=[p.name for p in constraint_set.phases],
    )
    return constraint_set, demo.u


class CollectionInterrupted(KeyboardInterrupt):
    """A collection stopped by SIGINT or SIGTERM; the message says what was kept and how to resume."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.signum = signum


@contextmanager
def signals_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM (``kill``) like SIGINT into KeyboardInterrupt carrying the signal number."""

    def interrupt(signum, frame):
        raise CollectionInterrupted(f"signal {signum}", signum)

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def read_sidecar(root: Path) -> dict:
    """The collection sidecar of the dataset at ``root``; ``CollectionError`` names what is wrong."""
    path = root / SIDECAR
    try:
        sidecar = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CollectionError(
            f"{root} has no readable {SIDECAR} ({exc}): it was not made by fls collect, or a "
            "LeRobot dataset edit (lerobot-edit-dataset) left it behind"
        ) from exc
    if sidecar.get("format") != SIDECAR_FORMAT or sidecar.get("version") != SIDECAR_VERSION:
        raise CollectionError(f"{path} is not a {SIDECAR_FORMAT} v{SIDECAR_VERSION} file")
    return sidecar


def _check_schema(root: Path, features: dict) -> None:
    """Refuse a dataset at ``root`` whose features differ from ``features``."""
    info_path = root / "meta" / "info.json"
    try:
        existing = json.loads(info_path.read_text())["features"]
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        raise CollectionError(f"cannot resume {root}: no readable LeRobot dataset there ({exc})") from exc
    for key, spec in features.items():
        if (
            key not in existing
            or list(existing[key]["shape"]) != list(spec["shape"])
            or existing[key]["dtype"] != spec["dtype"]
        ):
            raise CollectionError(
                f"cannot resume {root}: it is a dataset of another schema "
                f"(feature {key!r} is {existing.get(key)}, expected {spec})"
            )


def _differences(recorded: dict, given: dict, prefix: str = "") -> list[str]:
    """``key: recorded -> given`` for every (nested) entry where the two dicts differ."""
    changes = []
    for key in sorted(set(recorded) | set(given)):
        old, new = recorded.get(key), given.get(key)
        if isinstance(old, dict) and isinstance(new, dict):
            changes += _differences(old, new, f"{prefix}{key}.")
        elif old != new:
            changes.append(f"{prefix}{key}: {old!r} -> {new!r}")
    return changes


def _check_same_collection(where: Path, recorded: dict, given: dict) -> None:
    """Refuse to resume a collection recorded (mode, constraints, protocol) with other arguments."""
    if recorded["mode"] != given["mode"]:
        raise CollectionError(
            f"cannot resume {where}: it holds {recorded['mode']} demonstrations, not {given['mode']}"
        )
    if recorded["constraints"] != given["constraints"]:
        raise CollectionError(f"cannot resume {where}: it was collected with other constraints")
    changes = _differences(recorded["protocol"], given["protocol"])
    if changes:
        raise CollectionError(
            f"cannot resume {where}: it was started with other arguments ({'; '.join(changes)}); "
            "resume with the original ones, or collect into a new root"
        )


def _sidecar(header: dict, records: list[dict], complete: bool, n_pegs: int) -> dict:
    """The dataset's collection sidecar: the journal's header, one entry per kept attempt, and per source
    peg the failed attempts and the demonstrations the protocol still lacks."""
    kept = [r for r in records if r["kept"]]
    pegs = [str(p) for p in range(n_pegs)]
    wanted = header["protocol"]["episodes_per_peg"]
    episodes = [
        {"episode_index": i} | {k: v for k, v in r.items() if k not in ("attempt", "kept")}
        for i, r in enumerate(kept)
    ]

    def count(peg: str, success: bool) -> int:
        return sum(1 for r in records if str(r["source_peg"]) == peg and r["success"] == success)

    return {
        "format": SIDECAR_FORMAT,
        "version": SIDECAR_VERSION,
        "mode": header["mode"],
        "constraints": header["constraints"],
        "protocol": header["protocol"],
        "episodes": episodes,
        "attempts": len(records),
        "complete": complete,
        "failures_per_peg": {p: count(p, success=False) for p in pegs},
        "missing_per_peg": {p: wanted - count(p, success=True) for p in pegs},
    }


def _build_dataset(
    root: Path, repo_id: str, journal: CollectionJournal, records: list[dict], features: dict, sidecar: dict
) -> None:
    """(Re)build the LeRobotDataset at ``root`` from the journal's kept attempts, then swap it in whole."""
    staging, replaced = root.with_name(root.name + ".building"), root.with_name(root.name + ".replaced")
    for leftover in (staging, replaced):
        shutil.rmtree(leftover, ignore_errors=True)
    writer = DemonstrationWriter(staging, repo_id, features)
    try:
        for record in records:
            if record["kept"]:
                writer.add_episode(journal.frames(record["attempt"]), task_string(record["source_peg"]))
    finally:
        writer.finalize()
    (staging / SIDECAR).write_text(json.dumps(sidecar, indent=2))
    (staging / "README.md").write_text(
        build_card(LeRobotDatasetMetadata(repo_id, root=staging), repo_id, sidecar).content
    )
    if root.exists():
        root.rename(replaced)
    staging.rename(root)
    shutil.rmtree(replaced, ignore_errors=True)


def _check_feasible(constraints: ConstraintSet) -> None:
    """Refuse constraints no collection can follow: a band outside the tips' workspace, or a feedback gain
    stiffer than the haptic device can render."""
    z_low_m, z_high_m = float(TIP_LOW_M[2]), float(TIP_HIGH_M[2])
    for phase in constraints.phases:
        for arm, (z_min, z_max) in zip(ARMS, phase.z_bounds_m, strict=True):
            if z_min < z_low_m or z_max > z_high_m:
                raise CollectionError(
                    f"phase {phase.index} ({phase.name}): the {arm} band [{z_min}, {z_max}] m "
                    f"leaves the tips' workspace [{z_low_m}, {z_high_m}] m above the board"
                )
    if constraints.k_p_n_per_m > DEVICE_MAX_STIFFNESS_N_PER_M:
        raise CollectionError(
            f"k_p_n_per_m {constraints.k_p_n_per_m} N/m is stiffer than the haptic device renders "
            f"({DEVICE_MAX_STIFFNESS_N_PER_M} N/m)"
        )


def _operator_record(operator: TeleoperatorConfig) -> dict:
    """The operator's config as the protocol records it: its fields, and its type unless it is the
    default simulated surgeon (whose record predates other operators)."""
    fields = asdict(operator) | {"calibration_dir": None}
    return fields if isinstance(operator, SimulatedSurgeonConfig) else {"type": operator.type} | fields


def collection_started(root: str | Path) -> bool:
    """Whether ``root`` holds a collected dataset or the journal of a collection into it."""
    return Path(root).exists() or CollectionJournal(journal_path(root)).exists()


def collect(
    mode: str,
    constraints: ConstraintSet,
    root: str | Path,
    repo_id: str,
    episodes_per_peg: int = 4,
    seed: int = 0,
    keep_failures: bool = False,
    resume: bool = False,
    max_attempts: int = COLLECTION_MAX_ATTEMPTS,
    progress: bool = True,
    depth_bias_std_m: float | None = None,
    operator: TeleoperatorConfig | None = None,
) -> CollectionReport:
    """Collect ``episodes_per_peg`` successful demonstrations per source peg into a LeRobotDataset.

    ``operator``: the config of the operator that demonstrates (any ``TeleoperatorConfig`` whose device
    follows ``lerobot_fls.operators.DemonstrationOperator``; built by LeRobot's factory); None: the
    simulated surgeon seeded with ``seed`` and, if given, ``depth_bias_std_m`` as its depth misjudgement
    (m, its default 2 mm).

    Attempt a of the collection uses env and operator seed ``seed * 10_000 + a``; each demonstration slot
    is tried up to ``max_attempts`` times; failures are counted (and kept when ``keep_failures``). Every
    finished attempt goes to the journal (``lerobot_fls.journal``) at once, and the dataset is built from
    it at the end, or when the run is interrupted. ``resume`` continues a collection with the same
    arguments from its journal, so the result holds exactly the demonstrations of an uninterrupted run.
    """
    if mode not in MODES:
        raise CollectionError(f"unknown mode {mode!r}; valid modes are {MODES}")
    if episodes_per_peg < 1:
        raise CollectionError(f"episodes_per_peg must be >= 1, got {episodes_per_peg}")
    if seed < 0:
        raise CollectionError(f"seed must be >= 0, got {seed}")
    if max_attempts < 1:
        raise CollectionError(f"max_attempts must be >= 1, got {max_attempts}")
    _check_feasible(constraints)
    root = Path(root)
    features = dataset_features(IMAGE_SIZE, EXTRA_FEATURES)
    if operator is None:
        operator = SimulatedSurgeonConfig(seed=seed)
        if depth_bias_std_m is not None:
            if depth_bias_std_m < 0:
                raise CollectionError(f"depth_bias_std_m must be >= 0, got {depth_bias_std_m}")
            operator = replace(operator, depth_bias_std_m=depth_bias_std_m)
    elif depth_bias_std_m is not None:
        raise CollectionError(
            "depth_bias_std_m is a parameter of the default simulated surgeon; with an "
            "operator config, set it there"
        )
    header = json.loads(
        json.dumps(
            {  # as it reads back from the journal
                "mode": mode,
                "constraints": constraints.to_json_dict(),
                "protocol": {
                    "episodes_per_peg": episodes_per_peg,
                    "seed": seed,
                    "keep_failures": keep_failures,
                    "max_attempts": max_attempts,
                    "operator": _operator_record(operator),
                },
            }
        )
    )
    journal = CollectionJournal(journal_path(root))
    if not resume:
        if collection_started(root):
            raise CollectionError(
                f"{root} already exists: choose a new --root, or pass --resume to continue it"
            )
        journal.create(header)
    elif journal.exists():
        _check_same_collection(journal.path, journal.header(), header)
    elif root.exists():  # a finished collection: nothing left to do
        shutil.rmtree(journal.path, ignore_errors=True)  # what a removal killed halfway left
        _check_schema(root, features)
        sidecar = read_sidecar(root)
        _check_same_collection(root, sidecar, header)
        if not sidecar.get("complete"):
            raise CollectionError(
                f"cannot resume {root}: it holds an interrupted collection without its journal "
                f"({journal.path}); collect it again into a new root"
            )
        return _report(root, sidecar, 0.0, already_complete=True)
    elif journal.path.exists():  # killed while the journal was being made: nothing was recorded yet
        journal.create(header)
    else:
        raise CollectionError(
            f"nothing to resume at {root}: neither a dataset nor a journal ({journal.path}); "
            "start the collection without --resume"
        )
    with journal.lock(), signals_as_interrupt():
        return _collect_from_journal(
            journal, root, repo_id, header, constraints, operator, features, progress
        )


def _collect_from_journal(
    journal: CollectionJournal,
    root: Path,
    repo_id: str,
    header: dict,
    constraints: ConstraintSet,
    operator_config: TeleoperatorConfig,
    features: dict,
    progress: bool,
) -> CollectionReport:
    """Run the protocol's attempts that the journal lacks, then build the dataset from it."""
    mode, protocol = header["mode"], header["protocol"]
    records = journal.records()
    env = PegTransferEnv()
    operator = make_teleoperator_from_config(operator_config)
    if not isinstance(operator, DemonstrationOperator):
        raise CollectionError(
            f"operator {operator_config.type!r} is a Teleoperator without the demonstration "
            "protocol (start_demonstration, demonstration_status; see lerobot_fls.operators)"
        )
    operator.connect()
    n_pegs = len(env.layout.source_pegs_m)
    slots = [p for p in range(n_pegs) for _ in range(protocol["episodes_per_peg"])]
    start = time.perf_counter()
    attempt = 0
    bar = tqdm(total=len(slots), desc=f"{mode} demonstrations", unit="demo", disable=not progress)
    try:
        for peg in slots:
            for _ in range(protocol["max_attempts"]):
                if attempt == len(records):
                    episode_seed = protocol["seed"] * 10_000 + attempt
                    demo, frames = _run_episode(
                        env, operator, episode_seed, peg, constraints, mode == "constrained", record=True
                    )
                    kept = demo.success or protocol["keep_failures"]
                    record = {
                        "attempt": attempt,
                        "source_peg": peg,
                        "seed": episode_seed,
                        "success": demo.success,
                        "kept": kept,
                        "frames": int(len(demo.u) - 1),
                        **demo.notes,
                        "unexpected_jaw_events": demo.unexpected_jaw_events,
                    }
                    journal.append(record, frames if kept else None)
                    records.append(record)
                attempt += 1
                if records[attempt - 1]["success"]:
                    break
            bar.update()
    except KeyboardInterrupt as interrupt:
        bar.close()
        if any(r["kept"] for r in records):
            _build_dataset(
                root,
                repo_id,
                journal,
                records,
                features,
                _sidecar(header, records, complete=False, n_pegs=n_pegs),
            )
        kept = sum(r["kept"] for r in records)
        raise CollectionInterrupted(
            f"interrupted: {kept} demonstrations kept ({root}; journal {journal.path}); "
            "rerun the same command with --resume to continue",
            getattr(interrupt, "signum", signal.SIGINT),
        ) from interrupt
    finally:
        bar.close()
        operator.disconnect()
        env.close()
    sidecar = _sidecar(header, records, complete=True, n_pegs=n_pegs)
    if sidecar["episodes"]:
        _build_dataset(root, repo_id, journal, records, features, sidecar)
    journal.remove()
    return _report(root, sidecar, time.perf_counter() - start)


def _report(root: Path, sidecar: dict, seconds: float, already_complete: bool = False) -> CollectionReport:
    return CollectionReport(
        sidecar["mode"],
        str(root),
        sum(e["success"] for e in sidecar["episodes"]),
        sidecar["failures_per_peg"],
        sidecar["missing_per_peg"],
        seconds,
        sidecar["episodes"],
        already_complete,
    )
