"""Evaluate a trained LeRobot policy on every source peg with ``lerobot-eval``, and tabulate the stages.

One ``lerobot-eval`` run per source peg (``--env.source_peg=k``), each with the same seeds, so every
peg gets the same number of episodes and the same ring jitter. The env's reward is the stage reached
so far (``lerobot_fls.task``), so an episode's ``max_reward`` in ``eval_info.json`` is the highest
stage it reached: 1 lifted (the paper's "take"), 2 handed over, 3 placed (success).

The closed loop amplifies floating-point roundoff: the same checkpoint and seeds can give other
episodes with another number of CPU threads in PyTorch (measured on one RNNPB checkpoint: placed in
93 % of 30 episodes with one thread, 97 % with two). Each ``lerobot-eval`` therefore runs with a fixed
``OMP_NUM_THREADS`` (``torch_threads``, default 1), so a result does not depend on the machine's cores.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lerobot_fls.constraints import ConstraintSet
from lerobot_fls.errors import EvaluationError
from lerobot_fls.layout import BoardLayout
from lerobot_fls.shield import ConstraintShield
from lerobot_fls.task import HANDED_OVER, LIFTED, PLACED, STAGE_NAMES

REPORTED_STAGES = (LIFTED, HANDED_OVER, PLACED)
EXCEPTION_LINE = re.compile(r"^[A-Za-z_][\w.]*(Error|Exception|Interrupt|Exit)\b[^:]*: ")
"""A traceback's exception line (``module.SomeError: message``)."""


def stage_rate(max_stages: list[int], stage: int) -> float:
    """Fraction of the episodes whose highest stage (``max_stages``) is ``stage`` or beyond."""
    return float(np.mean(np.asarray(max_stages) >= stage))


@dataclass
class PegEvaluation:
    """Per episode on one source peg: the seed, the highest stage reached (0 to 3), the steps run and
    the largest contact force of a forceps jaw on the board or a peg (N)."""

    source_peg: int
    max_stages: list[int]
    seeds: list[int]
    steps: list[int]
    max_contact_forces_n: list[float]
    shield: list[dict] | None = None
    """Per episode, the shield's safety figures (``lerobot_fls.shield``), when a shield ran."""

    def stage_rate(self, stage: int) -> float:
        """Fraction of the episodes that reached ``stage`` or beyond."""
        return stage_rate(self.max_stages, stage)


def run_lerobot_eval(
    policy_path: Path,
    source_peg: int,
    episodes: int,
    seed: int,
    output_dir: Path,
    batch_size: int,
    device: str,
    episode_length: int | None = None,
    torch_threads: int = 1,
    shield: tuple[Path, str] | None = None,
) -> PegEvaluation:
    """One ``lerobot-eval`` of ``episodes`` episodes on ``source_peg``; its output lands in ``output_dir``,
    the env's episode records in ``output_dir/episodes``. ``episode_length``: env steps before
    truncation (None: the env config's default); ``torch_threads``: the run's ``OMP_NUM_THREADS``;
    ``shield``: (constraints file, mode) of a constraint shield in front of the policy."""
    length = [] if episode_length is None else [f"--env.episode_length={episode_length}"]
    if shield is not None:
        length += [f"--env.shield_constraints={shield[0]}", f"--env.shield_mode={shield[1]}"]
    record_dir = output_dir / "episodes"
    command = [
        sys.executable,
        "-m",
        "lerobot.scripts.lerobot_eval",
        f"--policy.path={policy_path}",
        f"--policy.device={device}",
        "--env.type=fls",
        f"--env.source_peg={source_peg}",
        f"--eval.n_episodes={episodes}",
        f"--eval.batch_size={batch_size}",
        "--eval.use_async_envs=false",
        f"--seed={seed}",
        f"--output_dir={output_dir}",
        f"--env.episode_record_dir={record_dir}",
        *length,
    ]
    shutil.rmtree(record_dir, ignore_errors=True)  # records of an earlier run must not be read as this one's
    environment = {**os.environ, "OMP_NUM_THREADS": str(torch_threads)}
    completed = subprocess.run(command, capture_output=True, text=True, env=environment)
    if completed.returncode != 0:
        output_dir.mkdir(parents=True, exist_ok=True)
        log = output_dir / "lerobot_eval_stderr.log"
        log.write_text(completed.stderr)
        raise EvaluationError(
            f"lerobot-eval failed on source peg {source_peg} (rc {completed.returncode}): "
            f"{_exception_summary(completed.stderr)} (its whole output: {log})"
        )
    info = json.loads((output_dir / "eval_info.json").read_text())
    (task,) = info["per_task"]
    max_stages = [int(round(r)) for r in task["metrics"]["max_rewards"]]
    seeds = list(range(seed, seed + episodes))
    records = [_read_episode_record(record_dir, s) for s in seeds]
    if [r["stage"] for r in records] != max_stages:
        raise EvaluationError(
            f"the env's episode records in {record_dir} disagree with lerobot-eval's "
            f"max rewards: {[r['stage'] for r in records]} against {max_stages}"
        )
    return PegEvaluation(
        source_peg,
        max_stages,
        seeds,
        steps=[r["steps"] for r in records],
        max_contact_forces_n=[r["max_contact_force_n"] for r in records],
        shield=[r["shield"] for r in records] if shield is not None else None,
    )


def _exception_summary(stderr: str, max_chars: int = 200) -> str:
    """The last two exception lines of a Python traceback (the error, then its cause), each cut short."""
    lines = [line.strip() for line in stderr.splitlines()]
    exceptions = [line for line in lines if EXCEPTION_LINE.match(line)] or [line for line in lines if line][
        -1:
    ]
    return " <- ".join(line[:max_chars] for line in reversed(exceptions[-2:]))


def _read_episode_record(record_dir: Path, seed: int) -> dict:
    path = record_dir / f"episode_seed{seed}.json"
    if not path.is_file():
        raise EvaluationError(f"lerobot-eval left no episode record for seed {seed} ({path} is missing)")
    return json.loads(path.read_text())


def evaluate_policy(
    policy_path: str | Path,
    output_dir: str | Path,
    episodes_per_peg: int = 10,
    seed: int = 1000,
    batch_size: int = 10,
    device: str = "cpu",
    episode_length: int | None = None,
    torch_threads: int = 1,
    shield: tuple[str | Path, str] | None = None,
) -> dict:
    """Evaluates the checkpoint at ``policy_path`` (a ``pretrained_model`` folder) on every source peg.

    Writes ``output_dir/evaluation.json`` (per peg and overall stage rates, per-episode stages) and
    ``output_dir/evaluation.md`` (the table); ``lerobot-eval``'s own output goes to
    ``output_dir/source_peg_<k>/``. ``shield``: (constraints file, mode) of a constraint shield that
    every command passes (``--env.shield_constraints``); the file is checked before any run. Returns the
    JSON's content.
    """
    policy_path, output_dir = Path(policy_path), Path(output_dir)
    if not (policy_path / "config.json").is_file():
        raise EvaluationError(
            f"{policy_path} is not a policy checkpoint (no config.json): pass a "
            "checkpoints/<step>/pretrained_model folder"
        )
    if episodes_per_peg <= 0:
        raise EvaluationError(f"episodes_per_peg must be positive, got {episodes_per_peg}")
    if torch_threads <= 0:
        raise EvaluationError(f"torch_threads must be positive, got {torch_threads}")
    if shield is not None:
        ConstraintShield(
            ConstraintSet.load(shield[0]), shield[1]
        )  # a bad file or mode fails here, not in a worker
        shield = (Path(shield[0]).resolve(), shield[1])
    output_dir.mkdir(parents=True, exist_ok=True)
    n_pegs = len(BoardLayout.simplified().source_pegs_m)
    pegs = [
        run_lerobot_eval(
            policy_path,
            peg,
            episodes_per_peg,
            seed,
            output_dir / f"source_peg_{peg}",
            min(batch_size, episodes_per_peg),
            device,
            episode_length,
            torch_threads,
            shield,
        )
        for peg in range(n_pegs)
    ]
    all_stages = [stage for peg in pegs for stage in peg.max_stages]
    report = {
        "policy_path": str(policy_path),
        "episodes_per_peg": episodes_per_peg,
        "seed": seed,
        "episode_length": episode_length,
        "torch_threads": torch_threads,
        "shield": None if shield is None else {"constraints": str(shield[0]), "mode": shield[1]},
        "stage_rates": {STAGE_NAMES[s]: stage_rate(all_stages, s) for s in REPORTED_STAGES},
        "stage_rates_per_source_peg": {
            str(p.source_peg): {STAGE_NAMES[s]: p.stage_rate(s) for s in REPORTED_STAGES} for p in pegs
        },
        "episodes": [asdict(p) for p in pegs],
    }
    (output_dir / "evaluation.json").write_text(json.dumps(report, indent=2))
    (output_dir / "evaluation.md").write_text(stage_table(report))
    return report


def episode_records(report: dict) -> list[dict]:
    """One record per episode of an ``evaluate_policy`` report, peg by peg: ``seed``, ``source_peg``,
    ``stage``, ``steps``, ``max_contact_force_n``, and the shield's figures (``steps_changed`` as
    ``shield_steps``, ``max_correction_m``, ``steps_below_band``, ``max_depth_below_band_m``,
    ``unexpected_jaw_events``) when a shield ran."""
    records = []
    for peg in report["episodes"]:
        shield = peg["shield"] or [None] * len(peg["seeds"])
        for seed, stage, steps, force, figures in zip(
            peg["seeds"], peg["max_stages"], peg["steps"], peg["max_contact_forces_n"], shield, strict=True
        ):
            record = {
                "seed": seed,
                "source_peg": peg["source_peg"],
                "stage": stage,
                "steps": steps,
                "max_contact_force_n": force,
            }
            if figures is not None:
                record |= {
                    "shield_steps": figures["steps_changed"],
                    "max_correction_m": figures["max_correction_m"],
                    "steps_below_band": figures["steps_below_band"],
                    "max_depth_below_band_m": figures["max_depth_below_band_m"],
                    "unexpected_jaw_events": figures["unexpected_jaw_events"],
                }
            records.append(record)
    return records


def stage_table(report: dict) -> str:
    """Markdown table of the fraction of episodes reaching each stage, per source peg and overall."""
    names = [STAGE_NAMES[s] for s in REPORTED_STAGES]
    lines = ["| source peg | episodes | " + " | ".join(names) + " |", "|---" * (len(names) + 2) + "|"]
    rows = [(peg, rates) for peg, rates in report["stage_rates_per_source_peg"].items()]
    rows.append(("all", report["stage_rates"]))
    for peg, rates in rows:
        n = report["episodes_per_peg"] * (len(rows) - 1 if peg == "all" else 1)
        lines.append(f"| {peg} | {n} | " + " | ".join(f"{rates[name]:.0%}" for name in names) + " |")
    return "\n".join(lines) + "\n"
