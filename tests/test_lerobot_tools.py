"""LeRobot's own tools on a dataset the project collects: the viewer and a Diffusion Policy training."""

import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_fls.collect import collect

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def dataset(exemplar, tmp_path_factory):
    root = tmp_path_factory.mktemp("tools") / "normal"
    collect("normal", exemplar[1], root, "local/tools", episodes_per_peg=1, seed=3, progress=False)
    return root


def test_lerobot_dataset_viz_saves_a_rerun_recording(dataset, tmp_path):
    subprocess.run(
        [
            str(BIN / "lerobot-dataset-viz"),
            "--repo-id",
            "local/tools",
            "--root",
            str(dataset),
            "--episode-index",
            "0",
            "--save",
            "1",
            "--output-dir",
            str(tmp_path),
            "--num-workers",
            "0",
        ],
        check=True,
        capture_output=True,
        timeout=600,
    )
    (recording,) = tmp_path.glob("*.rrd")
    assert recording.stat().st_size > 100_000


def test_lerobot_train_runs_diffusion_on_the_dataset(dataset, tmp_path):
    result = subprocess.run(
        [
            str(BIN / "lerobot-train"),
            "--policy.type=diffusion",
            "--dataset.repo_id=local/tools",
            f"--dataset.root={dataset}",
            "--dataset.video_backend=pyav",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.pretrained_backbone_weights=null",
            "--policy.horizon=16",
            "--policy.n_action_steps=8",
            "--policy.crop_shape=[88,120]",
            "--policy.down_dims=[64,128,256]",
            "--batch_size=2",
            "--num_workers=0",
            "--steps=3",
            "--save_freq=3",
            "--wandb.enable=false",
            f"--output_dir={tmp_path / 'train'}",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (
        tmp_path / "train" / "checkpoints" / "000003" / "pretrained_model" / "model.safetensors"
    ).is_file()
