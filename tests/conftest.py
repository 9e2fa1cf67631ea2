"""Test-wide settings (headless EGL rendering, no Hugging Face Hub access) and shared fixtures.

The settings are made before any test module imports mujoco or huggingface_hub; AsyncVectorEnv workers
inherit them.
"""

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ["HF_HUB_OFFLINE"] = "1"


@pytest.fixture(scope="session")
def exemplar(tmp_path_factory):
    """The seed-0 exemplar: (constraints file path, ConstraintSet, its u (T, 8))."""
    from lerobot_fls.collect import run_exemplar

    path = tmp_path_factory.mktemp("exemplar") / "constraints.json"
    constraint_set, u = run_exemplar(path, seed=0)
    return path, constraint_set, u


def _signal_once_journaled(
    fls_args: list[str], attempts: dict[Path, int], signum: int = signal.SIGTERM
) -> tuple[int, str]:
    """Run ``fls <fls_args>`` in a process of its own; once every journal attempts folder holds its count of
    attempt records, send it ``signum``. Returns its exit status and standard error. The process starts
    with SIGINT at its default (a suite started in the background inherits it ignored, and Python then
    leaves it so)."""
    process = subprocess.Popen(
        [sys.executable, "-m", "lerobot_fls.cli", *fls_args],
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        for _ in range(1500):
            if all(len(list(folder.glob("*.json"))) >= n for folder, n in attempts.items()):
                break
            if process.poll() is not None:
                pytest.fail(f"fls {fls_args[0]} ended before it could be interrupted")
            time.sleep(0.2)
        process.send_signal(signum)
        _, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    return process.returncode, stderr


@pytest.fixture
def signal_once_journaled() -> Callable[..., tuple[int, str]]:
    """``_signal_once_journaled``: stop an ``fls`` command mid-collection."""
    return _signal_once_journaled
