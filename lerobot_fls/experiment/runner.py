"""Run the cells of an experiment spec: stock ``lerobot-train``, then ``fls evaluate``, one result file each.

A cell whose result file exists is skipped. A cell interrupted mid-training resumes from its last
checkpoint (``lerobot-train --resume=true``); one interrupted during evaluation is evaluated again
(evaluation is deterministic). Training runs in ``lerobot_fls.constants.TRAINING_ENV`` (one torch
thread; large tensors' memory kept between updates: fewer page faults, the same checkpoint).
"""

from __future__ import annotations

import json
import os
import platform
import re
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path

from tqdm import tqdm

import lerobot_fls
from lerobot_fls.constants import TRAINING_ENV
from lerobot_fls.errors import CellFailed
from lerobot_fls.evaluation import episode_records, evaluate_policy
from lerobot_fls.experiment.datasets import dataset_hash, ensure_collection, repo_id
from lerobot_fls.experiment.spec import Cell, ExperimentSpec, SpecError
from lerobot_fls.latency import checkpoint_select_action_ms
from lerobot_fls.recording import VIDEO_BACKEND

LOG_FREQ = 100
"""lerobot-train logs (and the result keeps) the loss every this many updates."""
RESULT_FORMAT = "lerobot_fls.experiment.cell"
LOSS_PATTERN = re.compile(r"\bloss:([-+0-9.eE]+)")
LOAD_SAMPLE_S = 30.0
TRAIN_MODULE = ("-m", "lerobot.scripts.lerobot_train")


def longest_episode_frames(root: Path) -> int:
    """Frames of the longest episode of the LeRobotDataset at ``root``."""
    import pandas as pd

    episodes = pd.concat(pd.read_parquet(p) for p in sorted((root / "meta" / "episodes").rglob("*.parquet")))
    return int(episodes["length"].max())


def train_command(cell: Cell, root: Path, output_dir: Path) -> list[str]:
    """The ``lerobot-train`` arguments of a fresh run of ``cell`` on the dataset at ``root``.
    ``{longest_episode_frames_minus_1}`` in the policy's ``args`` becomes that number of the dataset."""
    policy = cell.policy
    window = longest_episode_frames(root) - 1
    extra = [a.format(longest_episode_frames_minus_1=window) for a in policy.args]
    return [
        sys.executable,
        *TRAIN_MODULE,
        f"--policy.type={policy.type}",
        f"--dataset.repo_id={repo_id(cell.collection, cell.dataset)}",
        f"--dataset.root={root}",
        f"--dataset.video_backend={VIDEO_BACKEND}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        f"--batch_size={policy.batch_size}",
        f"--num_workers={policy.num_workers}",
        f"--seed={cell.seed}",
        f"--steps={policy.steps}",
        f"--save_freq={policy.save_freq}",
        f"--log_freq={LOG_FREQ}",
        "--wandb.enable=false",
        f"--output_dir={output_dir}",
        *extra,
    ]


def _last_checkpoint_step(output_dir: Path) -> int | None:
    state = output_dir / "checkpoints" / "last" / "training_state" / "training_step.json"
    if not state.is_file():
        return None
    return int(json.loads(state.read_text())["step"])


class _LoadSampler:
    """Samples the 1-minute load average in the background while a training runs."""

    def __init__(self) -> None:
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(LOAD_SAMPLE_S):
            self.samples.append(os.getloadavg()[0])

    def __enter__(self) -> _LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def _run_training(
    command: list[str], log_path: Path, total_steps: int, start_step: int, desc: str
) -> list[tuple[int, float]]:
    """Run ``lerobot-train``, its output appended to ``log_path``; returns (step, loss) of its log lines."""
    env = {**os.environ, **TRAINING_ENV}
    losses: list[tuple[int, float]] = []
    with (
        log_path.open("a") as log,
        tqdm(total=total_steps, initial=start_step, desc=desc, unit="update") as bar,
    ):
        process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
        )
        assert process.stdout is not None  # stdout=PIPE
        for line in process.stdout:
            log.write(line)
            log.flush()
            match = LOSS_PATTERN.search(line)
            if match and "step:" in line:
                step = start_step + (len(losses) + 1) * LOG_FREQ
                losses.append((min(step, total_steps), float(match.group(1))))
                bar.update(min(step, total_steps) - bar.n)
        if process.wait() != 0:
            raise CellFailed(f"lerobot-train failed (rc {process.returncode}); see {log_path}")
    return losses


def code_state() -> dict:
    """The commit of this checkout and whether tracked files differ from it."""
    return {
        "commit": _git("rev-parse", "HEAD"),
        "dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
    }


def _git(*args: str) -> str:
    root = Path(lerobot_fls.__file__).resolve().parent.parent
    try:
        return subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def _versions() -> dict:
    from importlib.metadata import version

    return {
        name: version(name) for name in ("lerobot", "torch", "mujoco", "lerobot_fls", "lerobot_policy_rnnpb")
    }


def _machine() -> dict:
    cpu = platform.processor()
    try:
        cpu = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
    }


def _check_same_setup(started: list[str], now: list[str], output_dir: Path) -> None:
    """Refuse to resume a training that the spec has since changed (the update count aside)."""

    def setup(command: list[str]) -> list[str]:
        return [a for a in command[1:] if not a.startswith("--steps=")]

    if setup(started) != setup(now):
        changed = sorted(set(setup(started)) ^ set(setup(now)))
        raise SpecError(
            f"{output_dir} was started with other settings than the spec's now ({changed}); "
            "remove it to train the cell afresh"
        )


def train_cell(spec: ExperimentSpec, cell: Cell, root: Path) -> dict:
    """Train ``cell`` to its update count (resuming a partial run); returns the training record."""
    output_dir = spec.outputs_dir / "train" / cell.name
    progress_path = output_dir.with_name(cell.name + ".progress.json")
    progress = (
        json.loads(progress_path.read_text()) if progress_path.is_file() else {"segments": [], "losses": []}
    )
    done_step = _last_checkpoint_step(output_dir)
    if done_step is None:  # nothing to resume: start afresh
        shutil.rmtree(output_dir, ignore_errors=True)
        progress = {"segments": [], "losses": []}
    if done_step is None or done_step < cell.policy.steps:
        if done_step is None:
            command = train_command(cell, root, output_dir)
            progress["command"] = command
        else:
            _check_same_setup(progress.get("command", []), train_command(cell, root, output_dir), output_dir)
            config = output_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
            command = [
                sys.executable,
                *TRAIN_MODULE,
                f"--config_path={config}",
                "--resume=true",
                f"--steps={cell.policy.steps}",
            ]
        output_dir.parent.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        with _LoadSampler() as load:
            losses = _run_training(
                command,
                output_dir.with_name(cell.name + ".log"),
                cell.policy.steps,
                done_step or 0,
                cell.name,
            )
        seconds = time.perf_counter() - start
        progress["losses"] = [loss for loss in progress["losses"] if loss[0] <= (done_step or 0)] + losses
        progress["segments"].append(
            {
                "from_step": done_step or 0,
                "seconds": seconds,
                "mean_load_1min": sum(load.samples) / len(load.samples) if load.samples else None,
            }
        )
        progress_path.write_text(json.dumps(progress, indent=2))
    checkpoint = output_dir / "checkpoints" / "last" / "pretrained_model"
    return {"checkpoint": checkpoint, "progress": progress}


def _check_same_data(spec: ExperimentSpec, cell: Cell, data_hash: str) -> None:
    """Refuse to add a cell trained on other data than the committed cells of its dataset."""
    for path in sorted(spec.cells_dir.glob("*.json")):
        other = json.loads(path.read_text())
        if (
            other["collection"]["name"] == cell.collection.name
            and other["dataset"] == cell.dataset
            and other["dataset_hash"] != data_hash
        ):
            raise SpecError(
                f"the {cell.dataset} dataset of collection {cell.collection.name!r} made here (sha256 "
                f"{data_hash[:12]}) differs from the one {path.name} was trained on "
                f"({other['dataset_hash'][:12]}): results of different data would be mixed"
            )


def run_cell(spec: ExperimentSpec, cell: Cell) -> Path:
    """Train and evaluate ``cell``; write and return its result file."""
    roots = ensure_collection(spec, cell.collection)
    root = roots[cell.dataset]
    data_hash = dataset_hash(root)
    _check_same_data(spec, cell, data_hash)
    training = train_cell(spec, cell, root)
    checkpoint, progress = training["checkpoint"], training["progress"]
    evaluation_dir = spec.outputs_dir / "eval" / cell.name
    ev = spec.evaluation
    start = time.perf_counter()
    report = evaluate_policy(
        checkpoint,
        evaluation_dir,
        episodes_per_peg=ev.episodes_per_peg,
        seed=ev.first_seed,
        batch_size=ev.batch_size,
        episode_length=ev.episode_length,
        torch_threads=ev.torch_threads,
    )
    evaluation_seconds = time.perf_counter() - start
    latency = checkpoint_select_action_ms(
        str(checkpoint), steps=ev.latency_steps, torch_threads=ev.torch_threads
    )
    episodes = episode_records(report)
    train_seconds = sum(s["seconds"] for s in progress["segments"])
    result = {
        "format": RESULT_FORMAT,
        "cell": cell.name,
        "policy": cell.policy.name,
        "policy_type": cell.policy.type,
        "dataset": cell.dataset,
        "collection": asdict(cell.collection),
        "seed": cell.seed,
        "updates": cell.policy.steps,
        "batch_size": cell.policy.batch_size,
        "train_seconds": train_seconds,
        "seconds_per_update": train_seconds / cell.policy.steps,
        "train_segments": progress["segments"],
        "final_loss": progress["losses"][-1][1] if progress["losses"] else None,
        "losses": progress["losses"],
        "train_command": ["lerobot-train", *progress["command"][1 + len(TRAIN_MODULE) :]],
        "policy_config": json.loads((checkpoint / "config.json").read_text()),
        "dataset_root": str(root),
        "dataset_hash": data_hash,
        "evaluation": asdict(ev) | {"seconds": evaluation_seconds},
        "select_action_ms": latency,
        "stage_rates": report["stage_rates"],
        "episodes": episodes,
        "code_commit": (code := code_state())["commit"],
        "code_dirty": code["dirty"],
        "versions": _versions(),
        "machine": _machine(),
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    path = spec.result_path(cell)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(result, indent=2) + "\n")
    partial.replace(path)
    return path


def pending_cells(spec: ExperimentSpec, names: list[str] | None = None) -> list[Cell]:
    """The selected cells (all without ``names``) that have no result file yet, in spec order."""
    return [c for c in spec.select(names) if not spec.result_path(c).is_file()]


def run(spec: ExperimentSpec, names: list[str] | None = None) -> list[Path]:
    """Run every selected cell that has no result yet, in spec order; returns the result files written."""
    cells = pending_cells(spec, names)
    written = []
    for i, cell in enumerate(cells):
        print(f"== cell {i + 1}/{len(cells)}: {cell.name}", flush=True)
        written.append(run_cell(spec, cell))
        print(f"wrote {written[-1]}", flush=True)
    return written
