"""Validate datasets with lerobot-doctor (installed on first use in its own venv, since it brings its own
LeRobot); the findings go to each dataset's meta/fls_validation.json, which its card then reports.
Exits 1 if a check fails.

    .venv/bin/python datasets_scripts/validate.py outputs/paper_datasets/constrained outputs/paper_datasets/normal
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lerobot_fls.validation import VALIDATION_FILE, validate_dataset


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", type=Path, help="dataset folders")
    parser.add_argument("--venv", type=Path, default=Path("outputs/.venv-lerobot-doctor"))
    args = parser.parse_args()
    failed = False
    for root in args.roots:
        findings = validate_dataset(root, args.venv)
        print(
            f"{root}: {findings['overall']} ({', '.join(f'{c["name"]} {c["severity"]}' for c in findings['checks'])})"
        )
        print(f"  wrote {root / VALIDATION_FILE}")
        failed |= findings["overall"] == "FAIL"
    return int(failed)


if __name__ == "__main__":
    sys.exit(main())
