"""``fls experiment``: the spec, a tiny experiment end to end (lerobot-train, lerobot-eval), resume,
skip-if-done, the report rebuilt from result files, and the refusal to mix datasets."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lerobot_fls.cli import main
from lerobot_fls.collect import COLLECTION_MAX_ATTEMPTS
from lerobot_fls.experiment.report import STAGES, pooled, table_markdown
from lerobot_fls.experiment.runner import train_cell
from lerobot_fls.experiment.spec import SpecError, load_spec

pytestmark = pytest.mark.slow

TINY_SPEC = """
outputs = "{outputs}"
[collections.default]
seed = 0
episodes_per_peg = 1
[evaluation]
first_seed = 5000
episodes_per_peg = 1
batch_size = 1
episode_length = 8
latency_steps = 3
[policies.rnnpb]
type = "rnnpb"
steps = {steps}
batch_size = 2
save_freq = 2
num_workers = 0
args = ["--policy.sequence_length={{longest_episode_frames_minus_1}}", "--policy.autoencoder_steps=2"]
[[cells]]
policy = "rnnpb"
datasets = ["constrained", "normal"]
seeds = [0]
"""


def write_spec(folder: Path, steps: int = 4, outputs: Path | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "experiment.toml"
    path.write_text(TINY_SPEC.format(outputs=outputs or folder / "outputs", steps=steps))
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One cell of the tiny spec run by ``fls experiment run``, then reported."""
    folder = tmp_path_factory.mktemp("experiment")
    spec_path = write_spec(folder)
    assert main(["experiment", "run", "--spec", str(spec_path), "--cell", "rnnpb_constrained_s0"]) == 0
    assert main(["experiment", "report", "--spec", str(spec_path)]) == 0
    return load_spec(spec_path)


def test_spec_expands_cells_seed_major_with_their_names(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    assert [c.name for c in spec.cells] == ["rnnpb_constrained_s0", "rnnpb_normal_s0"]
    assert spec.result_path(spec.cells[0]) == tmp_path / "cells" / "rnnpb_constrained_s0.json"


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda s: s.replace('policy = "rnnpb"\n', 'policy = "act"\n'), "policy 'act' is not one of"),
        (
            lambda s: s.replace('"constrained", "normal"', '"constrained", "teleop"'),
            "dataset 'teleop' is not one of",
        ),
        (lambda s: s.replace("steps = 4", "steps = 0"), "steps must be a positive integer"),
        (
            lambda s: s.replace("[evaluation]", "[evaluation]\nepisodes = 3"),
            "unexpected keyword argument 'episodes'",
        ),
        (lambda s: s.replace("seeds = [0]", "seeds = [0, 0]"), "appear more than once"),
        (
            lambda s: s.replace("[collections.default]", "[collection.default]"),
            "has no \\[collections\\] entry",
        ),
        (lambda s: s + "[[cells\n", "is not valid TOML"),
    ],
)
def test_malformed_specs_are_refused_with_the_problem_named(tmp_path, edit, message):
    path = write_spec(tmp_path)
    path.write_text(edit(path.read_text()))
    with pytest.raises(SpecError, match=message):
        load_spec(path)


def test_unknown_cell_names_are_refused(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    with pytest.raises(SpecError, match="unknown cell"):
        spec.select(["rnnpb_constrained_s9"])


def test_cell_result_has_the_documented_keys_and_one_record_per_episode(tiny):
    result = json.loads(tiny.result_path(tiny.cells[0]).read_text())
    assert {
        "policy",
        "dataset",
        "seed",
        "updates",
        "train_seconds",
        "episodes",
        "dataset_hash",
        "code_commit",
        "versions",
        "machine",
        "select_action_ms",
        "policy_config",
    } <= set(result)
    assert (result["policy"], result["dataset"], result["seed"], result["updates"]) == (
        "rnnpb",
        "constrained",
        0,
        4,
    )
    assert result["train_command"][0] == "lerobot-train" and "--policy.sequence_length=" in " ".join(
        result["train_command"]
    )
    assert [(e["seed"], e["source_peg"]) for e in result["episodes"]] == [(5000, 0), (5000, 1), (5000, 2)]
    for episode in result["episodes"]:
        assert set(episode) == {"seed", "source_peg", "stage", "steps", "max_contact_force_n"}
        assert 0 <= episode["stage"] <= 3 and episode["max_contact_force_n"] >= 0.0
        assert 1 <= episode["steps"] <= 8


def test_report_is_rebuilt_byte_for_byte_from_the_result_files(tiny):
    table = (tiny.results_dir / "table.md").read_text()
    pdf = (tiny.results_dir / "success.pdf").read_bytes()
    assert main(["experiment", "report", "--spec", str(tiny.path)]) == 0
    assert (tiny.results_dir / "table.md").read_text() == table
    assert (tiny.results_dir / "success.pdf").read_bytes() == pdf
    assert "| rnnpb | constrained | 0 |" in table


def test_a_cell_with_a_result_is_not_run_again(tiny, capsys):
    assert main(["experiment", "run", "--spec", str(tiny.path), "--cell", "rnnpb_constrained_s0"]) == 0
    assert "0 cell(s) run" in capsys.readouterr().out


def test_dry_run_lists_done_and_pending_cells_and_runs_nothing(tiny, tmp_path, capsys):
    spec_path = write_spec(tmp_path, outputs=tmp_path / "outputs")
    (tmp_path / "cells").mkdir()
    done = tiny.result_path(tiny.cells[0])
    (tmp_path / "cells" / done.name).write_bytes(done.read_bytes())
    assert main(["experiment", "run", "--spec", str(spec_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "done    rnnpb_constrained_s0" in out and "to run  rnnpb_normal_s0" in out
    assert "1 cell(s) to train and evaluate; nothing was run" in out
    assert not (tmp_path / "outputs").exists()


def test_a_cell_whose_dataset_differs_from_its_committed_cells_is_refused(tiny, tmp_path, capsys):
    spec_path = write_spec(tmp_path, outputs=tiny.outputs_dir)  # the datasets made already
    spec_path.write_text(spec_path.read_text().replace("seeds = [0]", "seeds = [0, 1]"))
    result = json.loads(tiny.result_path(tiny.cells[0]).read_text())
    (tmp_path / "cells").mkdir()
    (tmp_path / "cells" / "rnnpb_constrained_s1.json").write_text(
        json.dumps(dict(result, seed=1, dataset_hash="0" * 64))
    )
    assert main(["experiment", "run", "--spec", str(spec_path), "--cell", "rnnpb_constrained_s0"]) == 2
    assert "differs from the one rnnpb_constrained_s1.json was trained on" in capsys.readouterr().err
    assert not (tmp_path / "cells" / "rnnpb_constrained_s0.json").exists()


def test_cells_trained_on_different_data_are_not_pooled(tiny):
    result = json.loads(tiny.result_path(tiny.cells[0]).read_text())
    other = dict(result, seed=1, dataset_hash="f" * 64)
    with pytest.raises(SpecError, match="cannot be pooled"):
        pooled([result, other])


def test_constrained_minus_normal_rows_come_from_the_episodes(tiny):
    result = json.loads(tiny.result_path(tiny.cells[0]).read_text())
    every = [dict(e, stage=3) for e in result["episodes"]]
    none = [dict(e, stage=0) for e in result["episodes"]]
    table = table_markdown([dict(result, episodes=every), dict(result, dataset="normal", episodes=none)])
    (row,) = [line for line in table.splitlines() if line.startswith("| rnnpb | 0 (n = 3 each)")]
    assert row.count("+100% [") == len(STAGES) and "p = 0.1" in row


def test_interrupted_training_resumes_from_its_last_checkpoint(tiny, tmp_path):
    short = load_spec(write_spec(tmp_path / "short", steps=2, outputs=tiny.outputs_dir))
    cell = next(c for c in short.cells if c.dataset == "normal")
    root = tiny.outputs_dir / "collections" / "default" / "normal"
    first = train_cell(short, cell, root)
    assert [s["from_step"] for s in first["progress"]["segments"]] == [0]
    longer = load_spec(write_spec(tmp_path / "long", steps=4, outputs=tiny.outputs_dir))
    second = train_cell(longer, next(c for c in longer.cells if c.dataset == "normal"), root)
    assert [s["from_step"] for s in second["progress"]["segments"]] == [0, 2]
    state = json.loads((second["checkpoint"].parent / "training_state" / "training_step.json").read_text())
    assert state["step"] == 4


def test_depth_sweep_collects_each_depth_and_seed_once_and_reports(tmp_path, capsys):
    spec_path = write_spec(tmp_path)
    spec_path.write_text(
        spec_path.read_text() + "[depth_sweep]\ndepth_bias_std_m = [0.0]\nseeds = [0]\nepisodes_per_peg = 1\n"
    )
    assert main(["experiment", "sweep", "--spec", str(spec_path)]) == 0
    sweep = json.loads((tmp_path / "depth_sweep.json").read_text())
    (row,) = sweep["rows"]
    assert (row["depth_bias_std_m"], row["seed"]) == (0.0, 0)
    for mode in ("constrained", "normal"):
        assert row[mode]["kept"] == 3 and row[mode]["sigma_ave_mm2"]["left"] >= 0.0
    table = (tmp_path / "depth_sweep.md").read_text()
    assert table.count("| 0 | 0 |") == 2  # one row per arm
    shutil.rmtree(tmp_path / "outputs")  # a finished sweep collects nothing again
    assert main(["experiment", "sweep", "--spec", str(spec_path)]) == 0
    assert not (tmp_path / "outputs").exists()
    assert json.loads((tmp_path / "depth_sweep.json").read_text()) == sweep
    assert sweep["sweep"]["max_attempts"] == COLLECTION_MAX_ATTEMPTS
    spec_path.write_text(spec_path.read_text() + "max_attempts = 2\n")  # rows of another protocol
    assert main(["experiment", "sweep", "--spec", str(spec_path)]) == 2
    assert "max_attempts=2: remove it" in capsys.readouterr().err
    assert json.loads((tmp_path / "depth_sweep.json").read_text()) == sweep


def test_a_sweep_without_its_table_in_the_spec_is_refused(tmp_path, capsys):
    assert main(["experiment", "sweep", "--spec", str(write_spec(tmp_path))]) == 2
    assert "has no [depth_sweep] table" in capsys.readouterr().err


def test_peg_separation_tells_distinct_from_shared_trajectories():
    from lerobot_fls.experiment.latent import peg_separation

    groups = ["peg 0", "peg 0", "peg 1", "peg 1", "peg 2", "peg 2"]
    t = np.linspace(0.0, 1.0, 40)
    shared = np.stack([t, t**2, np.zeros_like(t), np.zeros_like(t)], axis=-1)  # (40, 4): one path in time
    offsets = np.repeat(np.eye(3, 4), 2, axis=0)[:, None, :]  # (6, 1, 4): one offset per peg
    lengths = np.full(6, 40)
    one_path = np.repeat(shared[None], 6, axis=0)
    assert peg_separation(one_path, lengths, groups, steps=10) == pytest.approx(0.0)
    assert peg_separation(one_path + offsets, lengths, groups, steps=10) > 1.0


def test_latent_figure_draws_both_cells_side_by_side(tiny, capsys):
    assert main(["experiment", "latent", "--spec", str(tiny.path), "--normal", "rnnpb_constrained_s0"]) == 0
    summary = json.loads((tiny.results_dir / "latent_pca.json").read_text())
    assert summary["rnnpb_constrained_s0"]["peg_separation"] >= 0.0
    assert (tiny.results_dir / "latent_pca.png").stat().st_size > 0


def test_latent_figure_of_a_cell_outside_the_spec_is_refused(tiny, capsys):
    assert main(["experiment", "latent", "--spec", str(tiny.path), "--normal", "rnnpb_normal_s9"]) == 2
    assert "unknown cell(s) ['rnnpb_normal_s9']" in capsys.readouterr().err


def test_shield_runs_a_finished_cell_in_each_mode_and_reports(tiny, tmp_path, capsys):
    spec_path = write_spec(tmp_path, outputs=tiny.outputs_dir)
    shutil.copytree(tiny.cells_dir, tmp_path / "cells")
    spec_path.write_text(
        spec_path.read_text() + '[shield]\ncells = ["rnnpb_constrained_s0", "rnnpb_normal_s0"]\n'
        'modes = ["none", "hard"]\nresults = "shield"\n'
    )
    assert main(["experiment", "shield", "--spec", str(spec_path)]) == 0
    assert "skipped rnnpb_normal_s0: it has no result" in capsys.readouterr().out
    paper = json.loads((tmp_path / "cells" / "rnnpb_constrained_s0.json").read_text())
    for mode in ("none", "hard"):
        result = json.loads((tmp_path / "shield" / f"rnnpb_constrained_s0_{mode}.json").read_text())
        assert result["shield"] == mode
        assert {"policy", "dataset", "seed", "updates", "train_seconds", "episodes"} <= set(result)
        assert {
            "shield_steps",
            "steps_below_band",
            "max_depth_below_band_m",
            "max_contact_force_n",
            "stage",
        } <= set(result["episodes"][0])
    none = json.loads((tmp_path / "shield" / "rnnpb_constrained_s0_none.json").read_text())
    assert [e["stage"] for e in none["episodes"]] == [e["stage"] for e in paper["episodes"]]
    assert all(e["shield_steps"] == 0 for e in none["episodes"])
    assert "| rnnpb | constrained | 0 | hard |" in (tmp_path / "shield" / "table.md").read_text()
    assert (tmp_path / "shield" / "safety.png").stat().st_size > 0


def test_a_training_started_with_other_settings_is_not_resumed(tiny, tmp_path):
    spec_path = write_spec(tmp_path, steps=2, outputs=tiny.outputs_dir)
    spec_path.write_text(
        spec_path.read_text()
        .replace("[policies.rnnpb]", "[policies.rnnpb_b]")
        .replace('policy = "rnnpb"', 'policy = "rnnpb_b"')
    )
    spec = load_spec(spec_path)
    cell = next(c for c in spec.cells if c.dataset == "normal")
    root = tiny.outputs_dir / "collections" / "default" / "normal"
    train_cell(spec, cell, root)
    spec_path.write_text(
        spec_path.read_text()
        .replace("steps = 2", "steps = 4")
        .replace('"--policy.autoencoder_steps=2"', '"--policy.autoencoder_steps=3"')
    )
    changed = load_spec(spec_path)
    with pytest.raises(SpecError, match="was started with other settings.*autoencoder_steps"):
        train_cell(changed, next(c for c in changed.cells if c.dataset == "normal"), root)
