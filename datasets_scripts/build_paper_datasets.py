"""The paper's Constrained / Normal pair: one exemplar -> constraints, then 3 source pegs x N demonstrations
with and without force feedback, by the simulated surgeon. Interrupted? Run it again: it resumes.

    .venv/bin/python datasets_scripts/build_paper_datasets.py --out outputs/paper_datasets [--seed 0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lerobot_fls.collect import MODES, collect, collection_started, run_exemplar
from lerobot_fls.constraints import ConstraintSet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, required=True, help="folder for constraints.json and the datasets"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes-per-peg", type=int, default=4)
    parser.add_argument("--repo-prefix", default="local/fls_peg_transfer", help="repo ids: <prefix>_<mode>")
    args = parser.parse_args()
    constraints_path = args.out / "constraints.json"
    if not constraints_path.is_file():
        run_exemplar(constraints_path, seed=args.seed)
    constraints = ConstraintSet.load(constraints_path)
    for mode in MODES:
        root = args.out / mode
        report = collect(
            mode,
            constraints,
            root,
            f"{args.repo_prefix}_{mode}",
            episodes_per_peg=args.episodes_per_peg,
            seed=args.seed,
            resume=collection_started(root),
        )
        print(f"{mode}: {report.kept} demonstrations in {root}")


if __name__ == "__main__":
    main()
