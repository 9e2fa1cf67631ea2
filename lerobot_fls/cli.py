"""The ``fls`` command line: oracle, demo, exemplar, collect, stats, plot, push, evaluate."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np
from lerobot.teleoperators.config import TeleoperatorConfig
from lerobot.utils.import_utils import register_third_party_plugins
from tqdm import tqdm

from lerobot_fls.collect import (
    COLLECTION_MAX_ATTEMPTS,
    MODES,
    SIDECAR,
    CollectionError,
    CollectionInterrupted,
    collect,
    collection_started,
    read_sidecar,
    run_exemplar,
    signals_as_interrupt,
)
from lerobot_fls.constants import CONTROL_PERIOD_S
from lerobot_fls.constraints import ConstraintSet
from lerobot_fls.dataset_card import LICENSE as CARD_LICENSE
from lerobot_fls.dataset_card import TAGS as CARD_TAGS
from lerobot_fls.dataset_card import build_card, card_kwargs
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.errors import FLSError
from lerobot_fls.evaluation import evaluate_policy, stage_table
from lerobot_fls.journal import CollectionJournal, journal_path
from lerobot_fls.oracle import EpisodeResult, run_oracle_episode
from lerobot_fls.plots import plot_z_trajectories
from lerobot_fls.recording import load_u_trajectories, open_dataset
from lerobot_fls.shield import SHIELD_MODES
from lerobot_fls.video import write_mp4
from lerobot_fls.zstats import trajectories_sigma_ave_mm2

PAPER_SPEC = "results/paper/experiment.toml"
"""The paper experiment's spec, relative to the repository root (``fls experiment --spec`` default)."""
DEFAULT_OPERATOR = "fls_simulated_surgeon"
"""``fls collect --operator`` default: the simulated surgeon."""
PUSH_IGNORED_PREFIXES = ("images/",)
"""What ``LeRobotDataset.push_to_hub`` leaves out of the upload (its ``ignore_patterns``)."""


def _run_oracle(episodes: int, seed: int, record: bool) -> list[EpisodeResult]:
    """Episodes cycle through the source pegs; episode i uses seed ``seed + i``."""
    env = PegTransferEnv()
    n_pegs = len(env.layout.source_pegs_m)
    try:
        return [
            run_oracle_episode(env, seed + i, source_peg=i % n_pegs, record=record)
            for i in tqdm(range(episodes), desc="oracle episodes", unit="ep")
        ]
    finally:
        env.close()


def _summary(results: list[EpisodeResult]) -> dict:
    per_peg: dict[int, list[bool]] = defaultdict(list)
    for r in results:
        per_peg[r.source_peg].append(r.success)
    return {
        "episodes": len(results),
        "success_rate": float(np.mean([r.success for r in results])),
        "success_rate_per_source_peg": {str(k): float(np.mean(v)) for k, v in sorted(per_peg.items())},
        "mean_steps": float(np.mean([r.steps for r in results])),
        "max_tip_error_m": max(r.max_tip_error_m for r in results),
        "max_port_error_m": max(r.max_port_error_m for r in results),
    }


def _print_summary(summary: dict) -> None:
    for peg, rate in summary["success_rate_per_source_peg"].items():
        print(f"source peg {peg}: success {rate:.1%}")
    print(
        f"overall: success {summary['success_rate']:.1%} over {summary['episodes']} episodes, "
        f"{summary['mean_steps']:.0f} steps on average"
    )
    print(
        f"max tip tracking error {summary['max_tip_error_m'] * 1e3:.2f} mm, "
        f"max port error {summary['max_port_error_m'] * 1e3:.2f} mm"
    )


def _check_output_file(path: str | Path | None, option: str) -> None:
    """Refuse, before any work, an output file ``path`` (given as ``option``) that cannot be written:
    a directory, or a file in a folder that does not exist."""
    if path is None:
        return
    target = Path(path)
    if target.is_dir():
        raise FLSError(f"{option} {path} is a directory: give a file name")
    if not target.parent.is_dir():
        raise FLSError(f"{option} {path}: the folder {target.parent} does not exist")


def cmd_oracle(args: argparse.Namespace) -> int:
    _check_output_file(args.json, "--json")
    summary = _summary(_run_oracle(args.episodes, args.seed, record=False))
    _print_summary(summary)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The pipeline end to end with its default configuration; everything lands under ``--out``."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("== 1. scripted oracle: success rate and videos")
    results = _run_oracle(args.episodes, args.seed, record=True)
    summary = _summary(results)
    _print_summary(summary)
    fps = PegTransferEnv.metadata["render_fps"]
    for name in ("video", "endoscope"):
        frames = [f for r in results for f in getattr(r, f"{name}_frames")]
        print(f"wrote {write_mp4(out / f'oracle_{name}.mp4', frames, fps)}")
    (out / "oracle_summary.json").write_text(json.dumps(summary, indent=2))

    print("== 2. exemplary demonstration -> phases -> constraints")
    constraints_path = out / "constraints.json"
    with tempfile.TemporaryDirectory(dir=out) as scratch:
        fresh = Path(scratch) / constraints_path.name
        cmd_exemplar(argparse.Namespace(out=fresh, seed=args.seed, source_peg=0))
        if constraints_path.exists() and constraints_path.read_bytes() != fresh.read_bytes():
            raise FLSError(
                f"{constraints_path} differs from the constraints this demo makes (an earlier run with "
                "other settings, or an edited file): move it away or choose another --out"
            )
        for made in (fresh, fresh.with_suffix(".png")):
            made.replace(out / made.name)

    roots = {mode: out / "datasets" / mode for mode in MODES}
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    print(
        f"== 3. constrained and normal collection side by side, one process each "
        f"(3 source pegs x {args.episodes_per_peg} trials; progress in {logs})"
    )
    status = _collect_side_by_side(
        {
            mode: [
                "--mode",
                mode,
                "--constraints",
                str(constraints_path),
                "--root",
                str(root),
                "--repo-id",
                f"local/fls_peg_transfer_{mode}",
                "--episodes-per-peg",
                str(args.episodes_per_peg),
                "--seed",
                str(args.seed),
                *(["--resume"] if collection_started(root) else []),  # an interrupted run goes on
            ]
            for mode, root in roots.items()  # a finished dataset of an earlier run is kept
        },
        logs,
    )
    if status:
        return status

    print("== 4. sigma_ave table and z_ref figure")
    stats_path = out / "sigma_ave.json"
    cmd_stats(argparse.Namespace(root=[str(roots[mode]) for mode in MODES], json=stats_path))
    rows = json.loads(stats_path.read_text())
    _write_sigma_table(
        out / "sigma_ave.md", {mode: rows[str(roots[mode])]["sigma_ave_mm2"] for mode in MODES}
    )
    for suffix in (".png", ".pdf"):
        cmd_plot(
            argparse.Namespace(
                constrained=roots["constrained"], normal=roots["normal"], out=out / f"z_trajectories{suffix}"
            )
        )
    print(f"== done: results under {out}")
    return 0


def _collect_side_by_side(arguments: dict[str, list[str]], logs: Path) -> int:
    """Run ``fls collect`` with each mode's arguments, all at once in processes of their own (each
    collection is seeded on its own, so the datasets are those of runs one after the other). Prints each
    one's summary; its progress goes to ``logs/collect_<mode>.log``. Returns the first non-zero exit status.
    SIGINT or SIGTERM to this process is passed on to each collection once, as SIGTERM (they run in a
    process group of their own, so a terminal's Ctrl-C reaches them only this way; SIGTERM, unlike SIGINT,
    is never ignored by a background start), and each keeps what it has journaled."""
    runs = {}
    for mode, argv in arguments.items():
        with (logs / f"collect_{mode}.log").open("w") as log:
            runs[mode] = subprocess.Popen(  # -P: the installed package, never a same-named folder of the cwd
                [sys.executable, "-P", "-m", "lerobot_fls.cli", "collect", *argv],
                stdout=subprocess.PIPE,
                stderr=log,
                text=True,
                process_group=0,
            )
    try:
        with signals_as_interrupt():
            outputs = {mode: process.communicate()[0] for mode, process in runs.items()}
    except KeyboardInterrupt as interrupt:
        for process in runs.values():
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in runs.values():
            process.wait()
        raise CollectionInterrupted(
            f"interrupted: each collection keeps what it has journaled (logs in {logs}); rerun the same "
            "command to continue",
            getattr(interrupt, "signum", signal.SIGINT),
        ) from interrupt
    status = 0
    for mode, process in runs.items():
        print(outputs[mode], end="")
        if process.returncode:
            error = (logs / f"collect_{mode}.log").read_text().strip().splitlines()[-1:]
            print(f"{mode} collection failed (exit {process.returncode}): {''.join(error)}", file=sys.stderr)
            status = status or process.returncode
    return status


def _write_sigma_table(path: Path, sigma_by_mode: dict[str, dict[str, float]]) -> None:
    """The paper's table as Markdown: sigma_ave (mm^2) per mode and arm, and the paper's values."""
    lines = ["| data collection | sigma_ave left (mm^2) | sigma_ave right (mm^2) |", "|---|---|---|"]
    for mode, sigma in sigma_by_mode.items():
        lines.append(f"| {mode.capitalize()} | {sigma['left']:.2f} | {sigma['right']:.2f} |")
    lines.append("| paper, Constrained / Normal | 5.65 / 6.56 | 2.74 / 4.78 |")
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")


def cmd_exemplar(args: argparse.Namespace) -> int:
    constraint_set, u = run_exemplar(args.out, seed=args.seed, source_peg=args.source_peg)
    print(
        f"exemplar: {len(u)} frames ({len(u) * CONTROL_PERIOD_S:.1f} s), {len(constraint_set.phases)} phases"
    )
    for phase in constraint_set.phases:
        (l_lo, l_hi), (r_lo, r_hi) = phase.z_bounds_m * 1e3
        print(
            f"  {phase.index} {phase.name:18s} frames {phase.start_frame:4d}-{phase.end_frame:4d} "
            f"ends {phase.trigger:17s} z left [{l_lo:5.1f}, {l_hi:5.1f}] right [{r_lo:5.1f}, {r_hi:5.1f}] mm"
        )
    print(f"wrote {args.out} and {Path(args.out).with_suffix('.png')}")
    return 0


def _operator_config(operator_type: str) -> TeleoperatorConfig | None:
    """The default config of a registered Teleoperator type (the project's, or an installed
    ``lerobot_teleoperator_*`` plugin's); None for the default simulated surgeon, which ``collect``
    seeds with the collection's seed."""
    if operator_type == DEFAULT_OPERATOR:
        return None
    register_third_party_plugins()  # installed lerobot_teleoperator_* devices register their types
    try:
        return TeleoperatorConfig.get_choice_class(operator_type)()
    except KeyError as exc:
        known = ", ".join(sorted(TeleoperatorConfig.get_known_choices()))
        raise FLSError(f"unknown operator {operator_type!r}; registered Teleoperator types: {known}") from exc


def cmd_collect(args: argparse.Namespace) -> int:
    """Exit status 1 when a demonstration slot ended without a success after its attempts."""
    constraint_set = ConstraintSet.load(args.constraints)
    try:
        report = collect(
            args.mode,
            constraint_set,
            args.root,
            args.repo_id,
            episodes_per_peg=args.episodes_per_peg,
            seed=args.seed,
            keep_failures=args.keep_failures,
            resume=args.resume,
            max_attempts=args.max_attempts,
            operator=_operator_config(args.operator),
        )
    except OSError as error:  # disk full, read-only folder, ...: what is journaled stays
        journal = journal_path(args.root)
        if not CollectionJournal(journal).exists():
            raise FLSError(
                f"cannot start a collection at {args.root}: {error}; nothing was written"
            ) from error
        raise FLSError(
            f"{error}; every finished demonstration is kept in {journal}: "
            "fix the cause and rerun the same command with --resume"
        ) from error
    if report.already_complete:
        print(
            f"{args.mode}: {args.root} already holds this collection ({report.kept} demonstrations); nothing to do"
        )
        return 0
    failures = sum(report.failures_per_peg.values())
    print(
        f"{args.mode}: kept {report.kept} demonstrations in {report.seconds:.1f} s; "
        f"{failures} failed attempts (per source peg {report.failures_per_peg})"
    )
    print(f"wrote {args.root}")
    missing = {peg: n for peg, n in report.missing_per_peg.items() if n}
    if missing:
        print(
            f"fls collect: error: source peg(s) {missing} (peg: count) have fewer demonstrations than the "
            f"protocol's {args.episodes_per_peg}: every attempt allowed failed",
            file=sys.stderr,
        )
        return 1
    return 0


def _demonstrations(root: str | Path) -> list[np.ndarray]:
    """u (T + 1, 8) of every successful demonstration at ``root``; says what it leaves out or cannot know."""
    trajectories = load_u_trajectories(root)
    try:
        episodes = read_sidecar(Path(root))["episodes"]
    except CollectionError:
        print(
            f"note: {root} has no {SIDECAR} (not made by fls collect, or dropped by a LeRobot dataset edit): "
            "every episode is counted, successful or not",
            file=sys.stderr,
        )
        return trajectories
    if len(episodes) != len(trajectories):
        raise CollectionError(
            f"{root}: {SIDECAR} describes {len(episodes)} episodes, the dataset holds "
            f"{len(trajectories)} (edited after collection?)"
        )
    failed = [e["episode_index"] for e in episodes if not e["success"]]
    if failed:
        print(f"note: {root}: failed episodes {failed} left out", file=sys.stderr)
    return [u for u, e in zip(trajectories, episodes, strict=True) if e["success"]]


def cmd_stats(args: argparse.Namespace) -> int:
    """sigma_ave over the successful demonstrations of each dataset."""
    _check_output_file(args.json, "--json")
    rows = {}
    print(f"{'dataset':40s} {'K':>3s} {'sigma_ave left':>15s} {'sigma_ave right':>16s}   (mm^2)")
    for root in args.root:
        trials = _demonstrations(root)
        sigma = trajectories_sigma_ave_mm2(trials)
        rows[root] = {"episodes": len(trials), "sigma_ave_mm2": {"left": sigma[0], "right": sigma[1]}}
        print(f"{root:40s} {rows[root]['episodes']:3d} {sigma[0]:15.2f} {sigma[1]:16.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    _check_output_file(args.out, "--out")
    trials = {"Constrained": _demonstrations(args.constrained), "Normal": _demonstrations(args.normal)}
    print(f"wrote {plot_z_trajectories(trials, args.out)}")
    return 0


def cmd_push(args: argparse.Namespace) -> int:
    """Upload the folder with LeRobot's ``push_to_hub``, which then sends the card; the dry run lists the
    same files and prints the same card, built by the same code."""
    root = Path(args.root)
    dataset = open_dataset(root, args.repo_id)  # the same checks for the dry run as for the real push
    sidecar = read_sidecar(root)
    meta = dataset.meta
    card = build_card(meta, args.repo_id, sidecar)
    files = sorted(
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.is_file() and not p.relative_to(root).as_posix().startswith(PUSH_IGNORED_PREFIXES)
    )
    if args.dry_run:
        print(f"would upload {len(files)} files from {root} to {args.repo_id}:")
        for name in files:
            print(f"  {name}")
        print("then the dataset card (README.md), last:")
        print(card.content)
        return 0
    (root / "README.md").write_text(card.content)  # the folder's card is the one the hub keeps
    dataset.push_to_hub(
        private=args.private, tags=CARD_TAGS, license=CARD_LICENSE, **card_kwargs(meta, args.repo_id, sidecar)
    )
    print(f"pushed {len(files)} files and the dataset card to {args.repo_id}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    report = evaluate_policy(
        args.policy_path,
        args.out,
        episodes_per_peg=args.episodes_per_peg,
        seed=args.seed,
        batch_size=args.batch_size,
        device=args.device,
        episode_length=args.episode_length,
        torch_threads=args.torch_threads,
        shield=None if args.shield_constraints is None else (args.shield_constraints, args.shield_mode),
    )
    print(stage_table(report), end="")
    print(f"wrote {Path(args.out) / 'evaluation.json'} and {Path(args.out) / 'evaluation.md'}")
    return 0


def cmd_experiment_run(args: argparse.Namespace) -> int:
    from lerobot_fls.experiment.runner import pending_cells, run
    from lerobot_fls.experiment.spec import load_spec

    spec = load_spec(args.spec, args.outputs)
    if args.dry_run:
        pending = pending_cells(spec, args.cell)
        for cell in spec.select(args.cell):
            print(f"{'to run' if cell in pending else 'done  '}  {cell.name}  ({spec.result_path(cell)})")
        print(f"{len(pending)} cell(s) to train and evaluate; nothing was run")
        return 0
    written = run(spec, args.cell)
    print(f"{len(written)} cell(s) run; results under {spec.cells_dir}")
    return 0


def cmd_experiment_sweep(args: argparse.Namespace) -> int:
    from lerobot_fls.experiment.depth_sweep import run_sweep, write_sweep_report
    from lerobot_fls.experiment.spec import load_spec

    spec = load_spec(args.spec, args.outputs)
    print(f"wrote {run_sweep(spec)}")
    for path in write_sweep_report(spec):
        print(f"wrote {path}")
    return 0


def cmd_experiment_latent(args: argparse.Namespace) -> int:
    from lerobot_fls.experiment.latent import write_latent_figure
    from lerobot_fls.experiment.spec import load_spec

    spec = load_spec(args.spec, args.outputs)
    for path in write_latent_figure(spec, {"Constrained": args.constrained, "Normal": args.normal}):
        print(f"wrote {path}")
    return 0


def cmd_experiment_shield(args: argparse.Namespace) -> int:
    from lerobot_fls.experiment.shield_eval import run_shield, write_shield_report
    from lerobot_fls.experiment.spec import load_spec

    spec = load_spec(args.spec, args.outputs)
    for path in [*run_shield(spec), *write_shield_report(spec)]:
        print(f"wrote {path}")
    return 0


def cmd_experiment_report(args: argparse.Namespace) -> int:
    from lerobot_fls.experiment.depth_sweep import write_sweep_report
    from lerobot_fls.experiment.report import write_report
    from lerobot_fls.experiment.shield_eval import write_shield_report
    from lerobot_fls.experiment.spec import load_spec

    spec = load_spec(args.spec)
    for path in [*write_report(spec), *write_sweep_report(spec), *write_shield_report(spec)]:
        print(f"wrote {path}")
    return 0


def _experiment_command(
    subparsers: argparse._SubParsersAction,
    name: str,
    help_text: str,
    func: Callable[[argparse.Namespace], int],
    outputs_help: str | None = None,
) -> argparse.ArgumentParser:
    """``fls experiment <name>`` with its ``--spec`` (and ``--outputs`` where ``outputs_help`` says what it holds)."""
    command = subparsers.add_parser(name, help=help_text)
    command.add_argument("--spec", default=PAPER_SPEC, help="experiment spec (TOML)")
    if outputs_help is not None:
        command.add_argument("--outputs", help=outputs_help)
    command.set_defaults(func=func)
    return command


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fls", description="FLS peg transfer in simulation")
    sub = parser.add_subparsers(dest="command", required=True)
    oracle = sub.add_parser(
        "oracle", help="run the scripted expert and print its success rate per source peg"
    )
    oracle.add_argument("--episodes", type=int, default=30)
    oracle.add_argument("--seed", type=int, default=0)
    oracle.add_argument("--json", help="also write the summary to this JSON file")
    oracle.set_defaults(func=cmd_oracle)
    demo = sub.add_parser(
        "demo", help="the whole pipeline with its default configuration, results under --out"
    )
    demo.add_argument("--out", default="outputs/demo")
    demo.add_argument("--episodes", type=int, default=3)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--episodes-per-peg", type=int, default=4, help="collection trials per source peg")
    demo.set_defaults(func=cmd_demo)
    exemplar = sub.add_parser(
        "exemplar", help="one slow, careful demonstration -> phases -> constraints file + figure"
    )
    exemplar.add_argument(
        "--out", required=True, help="constraints JSON to write (the figure goes beside it, .png)"
    )
    exemplar.add_argument("--seed", type=int, default=0)
    exemplar.add_argument("--source-peg", type=int, default=0)
    exemplar.set_defaults(func=cmd_exemplar)
    collect_cmd = sub.add_parser(
        "collect", help="demonstrations with (constrained) or without (normal) feedback"
    )
    collect_cmd.add_argument("--mode", choices=MODES, required=True)
    collect_cmd.add_argument("--constraints", required=True, help="constraints file from `fls exemplar`")
    collect_cmd.add_argument("--root", required=True, help="dataset folder (must not exist, unless --resume)")
    collect_cmd.add_argument("--repo-id", required=True)
    collect_cmd.add_argument("--episodes-per-peg", type=int, default=4)
    collect_cmd.add_argument("--seed", type=int, default=0)
    collect_cmd.add_argument("--keep-failures", action="store_true", help="also store failed demonstrations")
    collect_cmd.add_argument(
        "--max-attempts",
        type=int,
        default=COLLECTION_MAX_ATTEMPTS,
        help="attempts per demonstration slot; a source peg still short after them makes "
        "the command exit 1 (the dataset keeps what was collected)",
    )
    collect_cmd.add_argument(
        "--operator",
        default=DEFAULT_OPERATOR,
        help="registered LeRobot Teleoperator type that demonstrates, with its default config "
        "(fls_simulated_surgeon, fls_scripted_oracle, or a device following "
        "lerobot_fls.operators)",
    )
    collect_cmd.add_argument(
        "--resume",
        action="store_true",
        help="continue the interrupted collection at --root (with the same arguments)",
    )
    collect_cmd.set_defaults(func=cmd_collect)
    stats = sub.add_parser("stats", help="sigma_ave per arm (mm^2) of collected datasets")
    stats.add_argument("--root", action="append", required=True, help="dataset folder (repeatable)")
    stats.add_argument("--json", help="also write the table to this JSON file")
    stats.set_defaults(func=cmd_stats)
    plot = sub.add_parser("plot", help="z_ref trajectories per arm, Constrained beside Normal")
    plot.add_argument("--constrained", required=True)
    plot.add_argument("--normal", required=True)
    plot.add_argument("--out", required=True, help="figure path (.png, .pdf or .svg)")
    plot.set_defaults(func=cmd_plot)
    push = sub.add_parser("push", help="upload a dataset and its sidecar to a hub with LeRobot's push_to_hub")
    push.add_argument("--root", required=True)
    push.add_argument("--repo-id", required=True)
    push.add_argument("--private", action="store_true")
    push.add_argument("--dry-run", action="store_true", help="list what would be uploaded, upload nothing")
    push.set_defaults(func=cmd_push)
    evaluate = sub.add_parser(
        "evaluate", help="lerobot-eval a trained policy on every source peg; stage rates"
    )
    evaluate.add_argument("--policy-path", required=True, help="a checkpoints/<step>/pretrained_model folder")
    evaluate.add_argument(
        "--out", required=True, help="folder for evaluation.json / .md and lerobot-eval's output"
    )
    evaluate.add_argument("--episodes-per-peg", type=int, default=10)
    evaluate.add_argument("--seed", type=int, default=1000, help="first episode seed (the same on every peg)")
    evaluate.add_argument("--batch-size", type=int, default=10, help="envs stepped together (lerobot-eval)")
    evaluate.add_argument("--device", default="cpu")
    evaluate.add_argument("--episode-length", type=int, help="env steps per episode (default: the env's 400)")
    evaluate.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="OMP_NUM_THREADS of each lerobot-eval: results are reproducible for a fixed count",
    )
    evaluate.add_argument(
        "--shield-constraints", help="constraints file: run the policy behind a constraint shield"
    )
    evaluate.add_argument(
        "--shield-mode",
        default="hard",
        choices=SHIELD_MODES,
        help="hard: clamp z into the phase's band; soft: the feedback law as a virtual fixture; "
        "none: track the safety figures only",
    )
    evaluate.set_defaults(func=cmd_evaluate)
    experiment = sub.add_parser("experiment", help="the paper's experiment: train and evaluate cells, report")
    experiment_sub = experiment.add_subparsers(dest="experiment_command", required=True)
    checkpoints = "folder holding the cells' checkpoints (default: the spec's)"
    experiment_run = _experiment_command(
        experiment_sub,
        "run",
        "train (lerobot-train) and evaluate (lerobot-eval) every cell without a result file; resumes "
        "interrupted training",
        cmd_experiment_run,
        outputs_help="folder for datasets and checkpoints (default: the spec's)",
    )
    experiment_run.add_argument("--cell", action="append", help="run only this cell (repeatable)")
    experiment_run.add_argument(
        "--dry-run",
        action="store_true",
        help="list which cells have a result and which would run; run nothing",
    )
    _experiment_command(
        experiment_sub,
        "sweep",
        "sigma_ave Constrained vs Normal over the surgeon's depth error ([depth_sweep] of the spec); no training",
        cmd_experiment_sweep,
        outputs_help="folder for the collected datasets (default: the spec's)",
    )
    experiment_latent = _experiment_command(
        experiment_sub,
        "latent",
        "the paper's latent-space figure: PCA of the LSTM states of two trained RNNPB cells during rollouts",
        cmd_experiment_latent,
        outputs_help=checkpoints,
    )
    experiment_latent.add_argument(
        "--constrained", default="rnnpb_constrained_s0", help="cell of the left panel"
    )
    experiment_latent.add_argument("--normal", default="rnnpb_normal_s0", help="cell of the right panel")
    _experiment_command(
        experiment_sub,
        "shield",
        "evaluate the [shield] cells behind the constraint shield in each mode; safety table and figure",
        cmd_experiment_shield,
        outputs_help=checkpoints,
    )
    _experiment_command(
        experiment_sub, "report", "table and figures from the result files alone", cmd_experiment_report
    )
    args = parser.parse_args(argv)
    if getattr(args, "episodes", 1) <= 0:
        parser.error("--episodes must be positive")
    try:
        return args.func(args)
    except FLSError as error:  # bad input: say what is wrong, without a traceback
        print(f"fls {args.command}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # a path that cannot be written or read (missing folder, a directory, full disk)
        print(f"fls {args.command}: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as interrupt:  # Ctrl-C or kill: 128 + the signal number, as a shell reports it
        print(f"fls {args.command}: {interrupt or 'interrupted'}", file=sys.stderr)
        return 128 + getattr(interrupt, "signum", signal.SIGINT)


if __name__ == "__main__":
    raise SystemExit(main())
