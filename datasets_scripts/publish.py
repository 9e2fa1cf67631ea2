"""Validate a dataset, then push it and its card with `fls push` (LeRobot's push_to_hub); --dry-run shows
the card and the files instead.

    .venv/bin/python datasets_scripts/publish.py --root outputs/paper_datasets/constrained --repo-id me/fls_constrained --dry-run
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lerobot_fls.cli import main as fls
from lerobot_fls.validation import validate_dataset


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, required=True)
    parser.add_argument("--repo-id", required=True)
    parser.add_argument("--private", action="store_true")
    parser.add_argument("--dry-run", action="store_true")
    parser.add_argument("--venv", type=Path, default=Path("outputs/.venv-lerobot-doctor"))
    args = parser.parse_args()
    if validate_dataset(args.root, args.venv)["overall"] == "FAIL":
        print(f"{args.root} fails validation: not published", file=sys.stderr)
        return 1
    push = ["push", "--root", str(args.root), "--repo-id", args.repo_id]
    return fls(push + ["--private"] * args.private + ["--dry-run"] * args.dry_run)


if __name__ == "__main__":
    sys.exit(main())
