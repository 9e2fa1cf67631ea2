"""A dataset of the scripted oracle's demonstrations (privileged, near-optimal), collected through the same
journaled path as the surgeon's, without feedback; useful as an upper reference for imitation.

    .venv/bin/python datasets_scripts/build_oracle_dataset.py --out outputs/oracle_dataset [--episodes-per-peg 10]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lerobot_fls.collect import collect, collection_started, run_exemplar
from lerobot_fls.constraints import ConstraintSet
from lerobot_fls.operators import ScriptedOracleOperatorConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for constraints.json and the dataset")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes-per-peg", type=int, default=10)
    parser.add_argument("--repo-id", default="local/fls_peg_transfer_oracle")
    args = parser.parse_args()
    constraints_path = args.out / "constraints.json"  # phases and bands are recorded, not enforced
    if not constraints_path.is_file():
        run_exemplar(constraints_path, seed=args.seed)
    root = args.out / "oracle"
    report = collect(
        "normal",
        ConstraintSet.load(constraints_path),
        root,
        args.repo_id,
        episodes_per_peg=args.episodes_per_peg,
        seed=args.seed,
        resume=collection_started(root),
        operator=ScriptedOracleOperatorConfig(),
    )
    print(f"oracle: {report.kept} demonstrations in {root}")


if __name__ == "__main__":
    main()
