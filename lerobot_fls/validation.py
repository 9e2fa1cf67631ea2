"""Third-party validation of a dataset: lerobot-doctor's checks, run in a virtual environment of its own
(it installs its own LeRobot), with its findings kept beside the data for the dataset card.

``validate_dataset(root)`` writes ``meta/fls_validation.json``: the tool, its version, the overall
severity and every check with its messages, as lerobot-doctor's ``check --json`` reports them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from lerobot_fls.errors import ValidationError

VALIDATOR = "lerobot-doctor"
VALIDATOR_VERSION = "0.2.0"
VALIDATION_FILE = "meta/fls_validation.json"


def validator_executable(venv_dir: Path) -> Path:
    """lerobot-doctor in its own virtual environment at ``venv_dir``, created on first use."""
    executable = venv_dir / "bin" / VALIDATOR
    if not executable.is_file():
        for command in (
            [sys.executable, "-m", "venv", str(venv_dir)],
            [
                str(venv_dir / "bin" / "python"),
                "-m",
                "pip",
                "install",
                "-q",
                f"{VALIDATOR}=={VALIDATOR_VERSION}",
            ],
        ):
            completed = subprocess.run(command, capture_output=True, text=True)
            if completed.returncode != 0:
                raise ValidationError(
                    f"could not set up {VALIDATOR} in {venv_dir}: "
                    f"{completed.stderr.strip().splitlines()[-1:]}"
                )
    return executable


def validate_dataset(root: str | Path, venv_dir: str | Path) -> dict:
    """Run lerobot-doctor's checks on the dataset at ``root``; write and return its findings."""
    root = Path(root)
    completed = subprocess.run(
        [str(validator_executable(Path(venv_dir))), "check", str(root), "--json"],
        capture_output=True,
        text=True,
    )
    try:
        report = json.loads(completed.stdout)
    except json.JSONDecodeError as exc:
        raise ValidationError(
            f"{VALIDATOR} gave no report for {root} (rc {completed.returncode}): "
            f"{completed.stderr.strip()[-300:]}"
        ) from exc
    findings = {
        "tool": VALIDATOR,
        "version": VALIDATOR_VERSION,
        "overall": report["overall_severity"],
        "checks": [
            {
                "name": c["name"],
                "severity": c["severity"],
                "messages": [m["message"] for m in c["messages"] if m["severity"] != "PASS"],
            }
            for c in report["checks"]
        ],
    }
    (root / VALIDATION_FILE).write_text(json.dumps(findings, indent=2) + "\n")
    return findings


def read_validation(root: str | Path) -> dict | None:
    """The findings ``validate_dataset`` left at ``root``, or None."""
    path = Path(root) / VALIDATION_FILE
    return json.loads(path.read_text()) if path.is_file() else None
