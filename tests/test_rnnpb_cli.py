"""``--policy.type=rnnpb`` through LeRobot's commands on the fls env: plugin discovery, lerobot-train with
periodic env evaluation, --resume, lerobot-eval, and the latent-space figure (rnnpb-latent-pca)."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.configs import PreTrainedConfig
from lerobot.policies.factory import make_policy
from lerobot.utils.constants import OBS_IMAGES, OBS_STATE
from lerobot_env_fls import FLSEnvConfig
from lerobot_policy_rnnpb import RNNPBPolicy
from lerobot_policy_rnnpb.latent_pca import LatentPCAConfig, latent_pca_main
from safetensors.torch import load_file

from lerobot_fls.constants import TRAINING_ENV
from lerobot_fls.recording import record_oracle_dataset

pytestmark = pytest.mark.slow

REPO_ID = "local/rnnpb_cli"
BIN = Path(sys.executable).parent
# Small and short: 8-step prefixes, two autoencoder updates first, 10-step env episodes, synchronous eval envs.
EVAL_ARGS = [
    "--env.type=fls",
    "--env.episode_length=10",
    "--policy.device=cpu",
    "--eval.use_async_envs=false",
]


def run(*args: str) -> subprocess.CompletedProcess:
    result = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    return result


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rnnpb_cli") / "data"
    record_oracle_dataset(root, REPO_ID, episodes=2, seed=0)
    return root


@pytest.fixture(scope="module")
def train_dir(tmp_path_factory, dataset_root) -> Path:
    out = tmp_path_factory.mktemp("rnnpb_cli") / "train"
    run(
        str(BIN / "lerobot-train"),
        "--policy.type=rnnpb",
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={dataset_root}",
        *EVAL_ARGS,
        "--policy.push_to_hub=false",
        "--policy.sequence_length=8",
        "--policy.autoencoder_steps=2",
        f"--output_dir={out}",
        "--steps=4",
        "--save_freq=2",
        "--env_eval_freq=4",
        "--log_freq=2",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--batch_size=4",
        "--num_workers=0",
        "--seed=0",
    )
    return out


def test_plugin_is_discovered_in_a_fresh_interpreter():
    script = textwrap.dedent(
        """
        from lerobot.configs import PreTrainedConfig
        from lerobot.processor import ProcessorStepRegistry
        from lerobot.utils.import_utils import register_third_party_plugins

        assert "rnnpb" not in PreTrainedConfig.get_known_choices()
        register_third_party_plugins()
        print(PreTrainedConfig.get_choice_class("rnnpb").__module__)
        print(ProcessorStepRegistry.get("rnnpb_binarize_action_processor").__name__)
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-2:] == [
        "lerobot_policy_rnnpb.configuration_rnnpb",
        "BinarizeActionProcessorStep",
    ]


def test_make_rnnpb_runs_lerobot_train_in_the_training_env():
    repository = Path(__file__).resolve().parents[1]
    result = subprocess.run(
        ["make", "-n", "rnnpb", f"VENV={sys.prefix}"],
        cwd=repository,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    train_line = next(line for line in result.stdout.splitlines() if "lerobot-train" in line)
    settings = " ".join(f"{k}={v}" for k, v in TRAINING_ENV.items())
    assert train_line.startswith(settings + " "), train_line


def test_train_writes_checkpoints_with_their_normalization_and_evaluates(train_dir):
    checkpoints = train_dir / "checkpoints"
    assert {"000002", "000004", "last"} <= {p.name for p in checkpoints.iterdir()}
    model = checkpoints / "last" / "pretrained_model"
    config = json.loads((model / "config.json").read_text())
    assert config["type"] == "rnnpb" and config["num_train_episodes"] == 2
    stats = load_file(model / "policy_preprocessor_step_3_normalizer_processor.safetensors")
    assert {f"{OBS_STATE}.min", f"{OBS_STATE}.max", "action.min", "action.max"} <= stats.keys()
    unnormalizer = load_file(model / "policy_postprocessor_step_0_unnormalizer_processor.safetensors")
    assert torch.equal(unnormalizer["action.max"], stats["action.max"])
    state = load_file(model / "model.safetensors")
    assert state["parametric_bias"].shape == (2, 4) and torch.count_nonzero(state["noise_covariance"]) > 0
    assert state["training_updates"] == 4, "two autoencoder updates, then two of the RNN"
    assert (train_dir / "eval" / "videos_step_000004").is_dir(), "the env evaluation at step 4 did not run"


def test_resume_continues_from_the_last_checkpoint(train_dir):
    run(
        str(BIN / "lerobot-train"),
        f"--config_path={train_dir / 'checkpoints/last/pretrained_model/train_config.json'}",
        "--resume=true",
        "--steps=6",
    )
    step = json.loads(
        (train_dir / "checkpoints" / "last" / "training_state" / "training_step.json").read_text()
    )
    assert step["step"] == 6
    resumed = load_file(train_dir / "checkpoints/000006/pretrained_model/model.safetensors")
    before = load_file(train_dir / "checkpoints/000004/pretrained_model/model.safetensors")
    assert resumed["noise_covariance_batches"] == before["noise_covariance_batches"] + 2


def test_eval_runs_the_checkpoint(train_dir, tmp_path):
    model = train_dir / "checkpoints" / "000004" / "pretrained_model"
    run(
        str(BIN / "lerobot-eval"),
        f"--policy.path={model}",
        *EVAL_ARGS,
        "--eval.n_episodes=2",
        "--eval.batch_size=2",
        f"--output_dir={tmp_path}",
    )
    overall = json.loads((tmp_path / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 2


def test_cli_loading_and_from_pretrained_give_identical_actions(train_dir):
    model = train_dir / "checkpoints" / "000004" / "pretrained_model"
    cfg = PreTrainedConfig.from_pretrained(model)
    cfg.pretrained_path = model
    by_cli = make_policy(cfg, env_cfg=FLSEnvConfig()).eval()  # what lerobot-eval does
    direct = RNNPBPolicy.from_pretrained(model)
    obs = {f"{OBS_IMAGES}.endoscope": torch.rand(2, 3, 96, 128), OBS_STATE: torch.rand(2, 8) * 2 - 1}
    for _ in range(3):
        assert torch.equal(by_cli.select_action(obs), direct.select_action(obs))


def test_latent_pca_draws_one_trajectory_per_source_peg(train_dir, tmp_path):
    model = train_dir / "checkpoints" / "000004" / "pretrained_model"
    policy_cfg = PreTrainedConfig.from_pretrained(model)
    policy_cfg.pretrained_path = model
    cfg = LatentPCAConfig(
        env=FLSEnvConfig(episode_length=8), policy=policy_cfg, n_episodes=4, output_dir=tmp_path
    )
    summary = latent_pca_main(cfg)
    assert all(group.startswith("source_peg ") for group in summary["groups"])
    assert [summary["groups"][i] for i in summary["drawn"]] == list(dict.fromkeys(summary["groups"]))
    assert (tmp_path / "latent_pca.png").stat().st_size > 0
    data = np.load(tmp_path / "latent_pca.npz")
    assert data["hidden"].shape == (4, 8, 200) and data["projected"].shape == (4, 8, 2)
    assert (data["lengths"] <= 8).all() and 0 < data["explained_ratio"].sum() <= 1 + 1e-9


def test_fls_evaluate_runs_lerobot_eval_on_every_source_peg(train_dir, tmp_path):
    model = train_dir / "checkpoints" / "000004" / "pretrained_model"
    run(
        str(BIN / "fls"),
        "evaluate",
        f"--policy-path={model}",
        f"--out={tmp_path}",
        "--episodes-per-peg=2",
        "--batch-size=2",
        "--episode-length=10",
        "--torch-threads=2",
    )
    report = json.loads((tmp_path / "evaluation.json").read_text())
    assert report["torch_threads"] == 2 and report["episode_length"] == 10
    assert [e["source_peg"] for e in report["episodes"]] == [0, 1, 2]
    assert all(len(e["max_stages"]) == 2 and set(e["max_stages"]) <= {0, 1, 2, 3} for e in report["episodes"])
    for peg in range(3):
        info = json.loads((tmp_path / f"source_peg_{peg}" / "eval_info.json").read_text())
        assert info["overall"]["n_episodes"] == 2
    assert "| all | 6 |" in (tmp_path / "evaluation.md").read_text()
