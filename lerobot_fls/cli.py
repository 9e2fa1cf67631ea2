"""The ``fls`` command line: ``fls oracle`` (success rate of the scripted expert), ``fls demo``."""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_fls.env import PegTransferEnv
from lerobot_fls.oracle import EpisodeResult, run_oracle_episode
from lerobot_fls.video import write_mp4


def _run_oracle(episodes: int, seed: int, record: bool) -> list[EpisodeResult]:
    """Episodes cycle through the source pegs; episode i uses seed ``seed + i``."""
    env = PegTransferEnv()
    n_pegs = len(env.layout.source_pegs_m)
    try:
        return [run_oracle_episode(env, seed + i, source_peg=i % n_pegs, record=record)
                for i in tqdm(range(episodes), desc="oracle episodes", unit="ep")]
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
    print(f"overall: success {summary['success_rate']:.1%} over {summary['episodes']} episodes, "
          f"{summary['mean_steps']:.0f} steps on average")
    print(f"max tip tracking error {summary['max_tip_error_m'] * 1e3:.2f} mm, "
          f"max port error {summary['max_port_error_m'] * 1e3:.2f} mm")


def cmd_oracle(args: argparse.Namespace) -> int:
    summary = _summary(_run_oracle(args.episodes, args.seed, record=False))
    _print_summary(summary)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    results = _run_oracle(args.episodes, args.seed, record=True)
    summary = _summary(results)
    _print_summary(summary)
    fps = PegTransferEnv.metadata["render_fps"]
    out.mkdir(parents=True, exist_ok=True)
    for name in ("overview", "endoscope"):
        frames = [f for r in results for f in getattr(r, f"{name}_frames")]
        print(f"wrote {write_mp4(out / f'oracle_{name}.mp4', frames, fps)}")
    (out / "oracle_summary.json").write_text(json.dumps(summary, indent=2))
    print(f"wrote {out / 'oracle_summary.json'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fls", description="FLS peg transfer in simulation")
    sub = parser.add_subparsers(dest="command", required=True)
    oracle = sub.add_parser("oracle", help="run the scripted expert and print its success rate per source peg")
    oracle.add_argument("--episodes", type=int, default=30)
    oracle.add_argument("--seed", type=int, default=0)
    oracle.add_argument("--json", help="also write the summary to this JSON file")
    oracle.set_defaults(func=cmd_oracle)
    demo = sub.add_parser("demo", help="run the pipeline's demo: oracle episodes with videos under --out")
    demo.add_argument("--out", default="outputs/demo")
    demo.add_argument("--episodes", type=int, default=3)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=cmd_demo)
    args = parser.parse_args(argv)
    if getattr(args, "episodes", 1) <= 0:
        parser.error("--episodes must be positive")
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
