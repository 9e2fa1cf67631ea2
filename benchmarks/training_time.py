"""Wall time of RNNPB training by stock ``lerobot-train`` on this machine, for ``make rnnpb``'s schedule.
Target: the full run (400 autoencoder + 1800 RNN updates) in at most 12 minutes on 2 cores.

A short run of each stage (``--ae-updates`` autoencoder, then ``--rnn-updates`` RNN updates) with the
command of the experiment's ``rnnpb`` cells (results/paper/experiment.toml, what ``make rnnpb`` runs) is
timed from lerobot-train's own per-update figures (``updt_s`` + ``data_s``, averaged over each logged
block of 10 updates, a stage's first block left out as its warm-up) and scaled to the full schedule; the
run's time outside its updates (start-up, the final checkpoint, exit), measured, is added. Reference, in the same run: the same
short run with ``OMP_NUM_THREADS=1`` alone, lerobot-train's memory allocation left at its defaults,
against the project's ``TRAINING_ENV``; the runs alternate (``--pairs``), and the two checkpoints are
compared byte for byte.

    MUJOCO_GL=egl python benchmarks/training_time.py [--dataset-root DIR] [--pairs 1]

``--dataset-root`` defaults to ``make rnnpb``'s dataset (``outputs/demo/datasets/constrained``); without
one there, the demo's Constrained dataset is collected into a temporary folder first (about 30 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import os
import re
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from lerobot_policy_rnnpb import RNNPBConfig

from lerobot_fls.collect import collect, run_exemplar
from lerobot_fls.constants import TRAINING_ENV
from lerobot_fls.experiment.runner import train_command
from lerobot_fls.experiment.spec import load_spec

TARGET_MIN = 12.0
REPOSITORY = Path(__file__).resolve().parents[1]
SPEC = REPOSITORY / "results" / "paper" / "experiment.toml"
DEFAULT_DATASET = REPOSITORY / "outputs" / "demo" / "datasets" / "constrained"
FULL_AUTOENCODER_UPDATES = RNNPBConfig.autoencoder_steps
LOG_EVERY = 10
LOG_LINE = re.compile(r"step:(\d+) .*updt_s:([\d.]+) data_s:([\d.]+)")


@dataclasses.dataclass
class StageTimes:
    """One short run: seconds per update of each stage, seconds outside the updates, the checkpoint's digest."""

    autoencoder_s: float
    rnn_s: float
    overhead_s: float
    checkpoint: str

    def full_run_min(self, total_updates: int) -> float:
        rnn_updates = total_updates - FULL_AUTOENCODER_UPDATES
        return (
            self.overhead_s + FULL_AUTOENCODER_UPDATES * self.autoencoder_s + rnn_updates * self.rnn_s
        ) / 60


def short_run(command: list[str], env: dict[str, str], ae_updates: int, output_dir: Path) -> StageTimes:
    """Run ``command`` (a lerobot-train command writing to ``output_dir``) and read its per-update times."""
    start = time.perf_counter()
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    wall_s = time.perf_counter() - start
    if result.returncode:
        raise SystemExit(f"lerobot-train failed (exit {result.returncode}):\n{result.stderr[-3000:]}")
    blocks = {int(s): float(u) + float(d) for s, u, d in LOG_LINE.findall(result.stdout + result.stderr)}
    autoencoder = [t for step, t in blocks.items() if LOG_EVERY < step <= ae_updates]
    rnn = [t for step, t in blocks.items() if step > ae_updates + LOG_EVERY]
    if not autoencoder or not rnn:
        raise SystemExit(f"lerobot-train logged no timed blocks of both stages: {sorted(blocks)}")
    model = output_dir / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"
    return StageTimes(
        autoencoder_s=statistics.mean(autoencoder),
        rnn_s=statistics.mean(rnn),
        overhead_s=wall_s - LOG_EVERY * sum(blocks.values()),
        checkpoint=hashlib.sha256(model.read_bytes()).hexdigest()[:12],
    )


def collect_demo_dataset(folder: Path) -> Path:
    """The demo's Constrained dataset (seed 0), collected into ``folder``; returns its root."""
    constraints, _ = run_exemplar(folder / "constraints.json", seed=0)
    root = folder / "constrained"
    collect("constrained", constraints, root, "local/fls_benchmark", seed=0, progress=False)
    return root


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset-root", type=Path, default=DEFAULT_DATASET)
    parser.add_argument("--ae-updates", type=int, default=30)
    parser.add_argument("--rnn-updates", type=int, default=60)
    parser.add_argument("--pairs", type=int, default=1, help="reference/TRAINING_ENV runs, alternating")
    args = parser.parse_args()
    if any(n < 2 * LOG_EVERY or n % LOG_EVERY for n in (args.ae_updates, args.rnn_updates)):
        parser.error(
            f"--ae-updates and --rnn-updates must be multiples of {LOG_EVERY} and at least {2 * LOG_EVERY}: "
            f"lerobot-train logs every {LOG_EVERY} updates, and each stage needs a warm-up block and a timed one"
        )
    spec = load_spec(SPEC)
    cell = next(c for c in spec.cells if c.policy.name == "rnnpb" and c.dataset == "constrained")
    full_steps = cell.policy.steps
    steps = args.ae_updates + args.rnn_updates
    short = dataclasses.replace(
        cell.policy,
        steps=steps,
        save_freq=steps,
        args=(*cell.policy.args, f"--policy.autoencoder_steps={args.ae_updates}", f"--log_freq={LOG_EVERY}"),
    )
    cell = dataclasses.replace(cell, policy=short, seed=0)
    inherited = {k: v for k, v in os.environ.items() if k not in TRAINING_ENV}
    reference_env = {**inherited, "OMP_NUM_THREADS": "1"}
    training_env = {**inherited, **TRAINING_ENV}
    runs: dict[str, list[StageTimes]] = {"reference": [], "TRAINING_ENV": []}
    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataset_root
        if not (root / "meta" / "info.json").is_file():
            print(f"no dataset at {root}: collecting the demo's Constrained dataset")
            root = collect_demo_dataset(Path(tmp) / "data")
        for pair in range(args.pairs):
            order = ["reference", "TRAINING_ENV"] if pair % 2 == 0 else ["TRAINING_ENV", "reference"]
            for name in order:
                output_dir = Path(tmp) / f"{name}_{pair}"
                env = reference_env if name == "reference" else training_env
                times = short_run(train_command(cell, root, output_dir), env, args.ae_updates, output_dir)
                runs[name].append(times)
                print(
                    f"{name}: autoencoder {times.autoencoder_s:.2f} s/update, RNN {times.rnn_s:.2f} s/update, "
                    f"outside the updates {times.overhead_s:.0f} s -> {times.full_run_min(full_steps):.1f} min",
                    flush=True,
                )
    estimate = {
        name: statistics.median(t.full_run_min(full_steps) for t in times) for name, times in runs.items()
    }
    same = {t.checkpoint for times in runs.values() for t in times}
    settings = " ".join(f"{k}={v}" for k, v in TRAINING_ENV.items())
    print(f"make rnnpb ({full_steps} updates), estimated: {estimate['TRAINING_ENV']:.1f} min with {settings}")
    print(
        f"  reference (OMP_NUM_THREADS=1 alone): {estimate['reference']:.1f} min; "
        f"x{estimate['reference'] / estimate['TRAINING_ENV']:.2f} faster; target {TARGET_MIN:.0f} min: "
        f"{'met' if estimate['TRAINING_ENV'] <= TARGET_MIN else 'NOT met'}"
    )
    print(f"  checkpoints of all {2 * args.pairs} runs byte-identical: {'yes' if len(same) == 1 else 'NO'}")


if __name__ == "__main__":
    main()
