"""The dataset recipes run as documented."""

import subprocess
import sys
from pathlib import Path

import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_fls.recording import VIDEO_BACKEND

pytestmark = pytest.mark.slow

SCRIPTS = Path(__file__).resolve().parents[1] / "datasets_scripts"


def test_the_oracle_recipe_builds_a_dataset_and_a_rerun_keeps_it(tmp_path):
    command = [
        sys.executable,
        str(SCRIPTS / "build_oracle_dataset.py"),
        "--out",
        str(tmp_path),
        "--episodes-per-peg",
        "1",
    ]
    for _ in range(2):  # the second run finds the finished dataset and leaves it
        result = subprocess.run(command, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stderr[-2000:]
        assert "oracle: 3 demonstrations" in result.stdout
    assert LeRobotDataset("local/x", root=tmp_path / "oracle", video_backend=VIDEO_BACKEND).num_episodes == 3
