"""Constrained data collection end to end: exemplar -> constraints -> datasets, resume, bad input."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_fls.cli import main
from lerobot_fls.collect import (
    COLLECTION_MAX_ATTEMPTS,
    EXEMPLAR_PHASE_NAMES,
    SIDECAR,
    CollectionError,
    collect,
)
from lerobot_fls.constants import IMAGE_KEY
from lerobot_fls.constraints import ConstraintsError, ConstraintSet
from lerobot_fls.journal import journal_path
from lerobot_fls.recording import VIDEO_BACKEND, load_u_trajectories


def test_exemplar_splits_into_the_documented_phases(exemplar):
    path, constraint_set, u = exemplar
    assert [p.name for p in constraint_set.phases] == list(EXEMPLAR_PHASE_NAMES)
    assert constraint_set.expected_triggers == (
        "still",
        "right_jaw_closed",
        "still",
        "still",
        "left_jaw_closed",
        "right_jaw_opened",
        "still",
        "left_jaw_opened",
        "end",
    )
    assert ConstraintSet.load(path).to_json_dict() == constraint_set.to_json_dict()
    assert path.with_suffix(".png").stat().st_size > 10_000
    lower = constraint_set.phases[1].z_bounds_m[1]  # right arm while lowering to the grasp
    assert lower[0] < 0.008 < 0.012 < lower[1], "the right grasp band spans the descent onto the ring"


def _collect(tmp_path, constraints, mode, name, **kwargs):
    return collect(mode, constraints, tmp_path / name, f"local/{name}", progress=False, **kwargs)


def test_collection_writes_a_lerobot_dataset_with_phases_bounds_and_forces(tmp_path, exemplar):
    path, constraints, _ = exemplar
    report = _collect(tmp_path, constraints, "constrained", "constrained", episodes_per_peg=1, seed=3)
    assert report.kept == 3 and len(report.episodes) == 3
    dataset = LeRobotDataset("local/constrained", root=tmp_path / "constrained", video_backend=VIDEO_BACKEND)
    assert dataset.num_episodes == 3 and dataset.fps == 10
    item = dataset[10]
    assert item[IMAGE_KEY].shape == (3, 96, 128)
    assert item["task"].startswith("transfer the ring from source peg")
    table = dataset.hf_dataset.with_format("numpy")
    phases = np.asarray(table["phase"]).reshape(-1)
    assert phases.min() == 0 and phases.max() == len(constraints.phases) - 1
    bounds = np.stack(table["z_bounds"])
    np.testing.assert_allclose(
        bounds, np.stack([constraints.bounds_for(int(p)).reshape(4) for p in phases]), atol=1e-6
    )
    forces = np.stack(table["feedback_force_z"])
    assert np.abs(forces).max() > 0.05, "constrained collection must push the surgeon at some point"
    sidecar = json.loads((tmp_path / "constrained" / SIDECAR).read_text())
    assert sidecar["mode"] == "constrained" and sidecar["constraints"] == constraints.to_json_dict()
    assert sorted(e["source_peg"] for e in sidecar["episodes"]) == [0, 1, 2]
    card = (tmp_path / "constrained" / "README.md").read_text()
    assert "feedback_force_z" in card and "constrained" in card
    assert not (tmp_path / "constrained" / "images").exists(), "the empty frame folder must not stay"


def test_stats_and_push_dry_run_read_a_collected_dataset(tmp_path, exemplar, capsys):
    from lerobot_fls.cli import main

    _, constraints, _ = exemplar
    root = tmp_path / "normal"
    _collect(tmp_path, constraints, "normal", "normal", episodes_per_peg=1, seed=3)
    assert main(["stats", "--root", str(root), "--json", str(tmp_path / "stats.json")]) == 0
    sigma = json.loads((tmp_path / "stats.json").read_text())[str(root)]["sigma_ave_mm2"]
    assert sigma["left"] > 0 and sigma["right"] > 0
    assert main(["push", "--root", str(root), "--repo-id", "someone/fls", "--dry-run"]) == 0
    listed = capsys.readouterr().out
    for name in (SIDECAR, "README.md", "meta/info.json", "data/", "videos/"):
        assert name in listed, name
    card = listed.split("then the dataset card (README.md), last:\n", 1)[1]
    for part in (
        "task_categories:\n- robotics",
        "configs:",
        "- lerobot-fls",
        "**someone/fls**",
        "### How it was made",
        "### Simulation, and its limits",
        "kawaharazuka2024fls",
        "right_lower_grasp",
    ):
        assert part in card, part
    push_with_a_fake_hub(root, card, capsys)

    # Validation findings beside the data (lerobot_fls.validation's file) are reported by the card.
    findings = {
        "tool": "lerobot-doctor",
        "version": "0.2.0",
        "overall": "WARN",
        "checks": [
            {
                "name": "Data Distribution",
                "severity": "WARN",
                "messages": ["feedback_force_z[0]: zero variance (constant value 0.0000)"],
            }
        ],
    }
    (root / "meta" / "fls_validation.json").write_text(json.dumps(findings))
    assert main(["push", "--root", str(root), "--repo-id", "someone/fls", "--dry-run"]) == 0
    listed = capsys.readouterr().out
    assert "meta/fls_validation.json" in listed
    assert "| Data Distribution | WARN | feedback_force_z[0]: zero variance" in listed
    assert "zero by design" in listed

    # An episode the sidecar marks as failed (what --keep-failures keeps) is left out of sigma_ave.
    sidecar = json.loads((root / SIDECAR).read_text())
    sidecar["episodes"][1]["success"] = False
    (root / SIDECAR).write_text(json.dumps(sidecar))
    assert main(["stats", "--root", str(root), "--json", str(tmp_path / "stats.json")]) == 0
    assert json.loads((tmp_path / "stats.json").read_text())[str(root)]["episodes"] == 2
    assert "failed episodes [1] left out" in capsys.readouterr().err


@pytest.mark.slow
def test_fls_commands_say_what_a_lerobot_dataset_edit_left_behind(tmp_path, exemplar, capsys):
    from lerobot_fls.cli import main

    _collect(tmp_path, exemplar[1], "normal", "source", episodes_per_peg=1, seed=3)
    edited = tmp_path / "edited"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "lerobot.scripts.lerobot_edit_dataset",
            "--repo_id",
            "local/source",
            "--root",
            str(tmp_path / "source"),
            "--new_repo_id",
            "local/edited",
            "--new_root",
            str(edited),
            "--operation.type",
            "delete_episodes",
            "--operation.episode_indices",
            "[1]",
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    assert main(["stats", "--root", str(edited), "--json", str(tmp_path / "stats.json")]) == 0
    assert json.loads((tmp_path / "stats.json").read_text())[str(edited)]["episodes"] == 2
    assert "dropped by a LeRobot dataset edit" in capsys.readouterr().err
    assert main(["push", "--root", str(edited), "--repo-id", "someone/fls", "--dry-run"]) == 2
    assert "lerobot-edit-dataset" in capsys.readouterr().err


def test_a_source_peg_left_short_exits_1_naming_it_and_keeps_what_was_collected(tmp_path, exemplar, capsys):
    from lerobot_fls.cli import main

    path, _, _ = exemplar
    root = tmp_path / "short"
    # With one attempt per slot, seed 3's demonstration from source peg 0 fails.
    assert (
        main(
            [
                "collect",
                "--mode",
                "normal",
                "--constraints",
                str(path),
                "--root",
                str(root),
                "--repo-id",
                "local/short",
                "--episodes-per-peg",
                "1",
                "--seed",
                "3",
                "--max-attempts",
                "1",
            ]
        )
        == 1
    )
    assert "source peg(s) {'0': 1}" in capsys.readouterr().err
    assert LeRobotDataset("local/short", root=root, video_backend=VIDEO_BACKEND).num_episodes == 2


def test_the_default_attempt_limit_fills_the_slot_one_attempt_leaves_short(tmp_path, exemplar):
    assert COLLECTION_MAX_ATTEMPTS > 3, "a documented limit above the 3 attempts of the first protocol"
    report = collect("normal", exemplar[1], tmp_path / "full", "local/full", episodes_per_peg=1, seed=3)
    assert report.kept == 3 and report.failures_per_peg["0"] >= 1
    assert not any(report.missing_per_peg.values())
    protocol = json.loads((tmp_path / "full" / SIDECAR).read_text())["protocol"]
    assert protocol["max_attempts"] == COLLECTION_MAX_ATTEMPTS


@pytest.mark.parametrize("broken", ["missing", "empty", "no_data"])
def test_push_dry_run_and_stats_refuse_a_root_without_a_readable_dataset(tmp_path, exemplar, capsys, broken):
    from lerobot_fls.cli import main

    root = tmp_path / "root"
    if broken != "missing":
        root.mkdir()
    if broken == "no_data":
        _collect(tmp_path, exemplar[1], "normal", "made", episodes_per_peg=1, seed=3)
        (tmp_path / "made").rename(root)
        for parquet in (root / "data").rglob("*.parquet"):
            parquet.write_bytes(b"")
    for command in (
        ["push", "--root", str(root), "--repo-id", "someone/fls", "--dry-run"],
        ["stats", "--root", str(root)],
    ):
        assert main(command) == 2
        error = capsys.readouterr().err
        assert f"no {'readable ' if broken == 'no_data' else ''}LeRobot dataset at {root}" in error, error


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d["phases"][0]["z_bounds_m"].update(left=[4.0, 5.0]), "leaves the tips' workspace"),
        (lambda d: d["phases"][1]["z_bounds_m"].update(right=[-0.02, 0.01]), "leaves the tips' workspace"),
        (lambda d: d.update(k_p_n_per_m=1e300), "stiffer than the haptic device"),
    ],
)
def test_implausible_constraints_are_refused_before_anything_is_written(tmp_path, exemplar, change, message):
    _, constraints, _ = exemplar
    document = constraints.to_json_dict()
    change(document)
    with pytest.raises(CollectionError, match=message):
        _collect(tmp_path, ConstraintSet.from_json_dict(document), "normal", "implausible")
    assert list(tmp_path.iterdir()) == []


def push_with_a_fake_hub(root, dry_run_card, capsys):
    """The real push with the Hub client's network methods replaced: the folder goes up, then the card
    the dry run showed, last and unchanged."""
    import huggingface_hub
    from huggingface_hub import repocard

    from lerobot_fls.cli import main

    calls = []
    fake = {
        "create_repo": lambda self, repo_id, **kw: calls.append(("create_repo", repo_id)),
        "upload_folder": lambda self, **kw: calls.append(
            ("upload_folder", kw["repo_id"], kw["ignore_patterns"])
        ),
        "create_tag": lambda self, repo_id, **kw: calls.append(("create_tag", repo_id)),
        "delete_tag": lambda self, repo_id, **kw: None,
    }
    with pytest.MonkeyPatch.context() as patch:
        for name, method in fake.items():
            patch.setattr(huggingface_hub.HfApi, name, method)
        patch.setattr(repocard.RepoCard, "validate", lambda self, repo_type=None: None)
        patch.setattr(
            repocard,
            "upload_file",
            lambda path_or_fileobj, path_in_repo, repo_id, **kw: calls.append(
                ("upload_file", path_in_repo, repo_id, Path(path_or_fileobj).read_text())
            ),
        )
        assert main(["push", "--root", str(root), "--repo-id", "someone/fls"]) == 0
    assert "pushed" in capsys.readouterr().out
    assert [c[0] for c in calls] == ["create_repo", "upload_folder", "upload_file", "create_tag"]
    assert calls[1] == ("upload_folder", "someone/fls", ["images/"])
    _, path_in_repo, repo_id, sent_card = calls[2]
    assert (path_in_repo, repo_id) == ("README.md", "someone/fls")
    assert sent_card.strip() == dry_run_card.strip()
    assert (root / "README.md").read_text().strip() == dry_run_card.strip()


def test_normal_collection_applies_no_force_and_is_deterministic(tmp_path, exemplar):
    _, constraints, _ = exemplar
    runs = []
    for name in ("normal_a", "normal_b"):
        _collect(tmp_path, constraints, "normal", name, episodes_per_peg=1, seed=5)
        dataset = LeRobotDataset(f"local/{name}", root=tmp_path / name, video_backend=VIDEO_BACKEND)
        table = dataset.hf_dataset.with_format("numpy")
        assert np.all(np.stack(table["feedback_force_z"]) == 0.0)
        runs.append(
            (load_u_trajectories(tmp_path / name), torch.stack([dataset[i][IMAGE_KEY] for i in (0, 50)]))
        )
    (u_a, images_a), (u_b, images_b) = runs
    for a, b in zip(u_a, u_b, strict=True):
        np.testing.assert_array_equal(a, b)
    torch.testing.assert_close(images_a, images_b)


def test_a_finished_root_is_kept_and_a_resume_with_other_arguments_is_refused(tmp_path, exemplar):
    _, constraints, _ = exemplar
    _collect(tmp_path, constraints, "normal", "done", episodes_per_peg=1, seed=7)
    root = tmp_path / "done"
    assert json.loads((root / SIDECAR).read_text())["complete"] is True
    assert not journal_path(root).exists()  # removed once the collection is done
    before = {p: p.stat().st_mtime_ns for p in root.rglob("*")}
    with pytest.raises(CollectionError, match="already exists"):
        _collect(tmp_path, constraints, "normal", "done", episodes_per_peg=1, seed=7)
    with pytest.raises(CollectionError, match="normal demonstrations, not constrained"):
        _collect(tmp_path, constraints, "constrained", "done", episodes_per_peg=1, seed=7, resume=True)
    with pytest.raises(CollectionError, match=r"episodes_per_peg: 1 -> 2; .*; seed: 7 -> 8\)"):
        _collect(tmp_path, constraints, "normal", "done", episodes_per_peg=2, seed=8, resume=True)
    report = _collect(tmp_path, constraints, "normal", "done", episodes_per_peg=1, seed=7, resume=True)
    assert report.already_complete and report.kept == 3
    assert {p: p.stat().st_mtime_ns for p in root.rglob("*")} == before  # nothing written
    with pytest.raises(CollectionError, match="nothing to resume"):
        _collect(tmp_path, constraints, "normal", "absent", resume=True)


def test_resume_refuses_a_dataset_of_another_schema(tmp_path, exemplar):
    from lerobot_fls.recording import record_oracle_dataset

    _, constraints, _ = exemplar
    record_oracle_dataset(tmp_path / "oracle", "local/oracle", episodes=1)
    before = sorted(p.name for p in (tmp_path / "oracle").rglob("*"))
    with pytest.raises(CollectionError, match="another schema"):
        _collect(tmp_path, constraints, "normal", "oracle", resume=True)
    assert sorted(p.name for p in (tmp_path / "oracle").rglob("*")) == before  # nothing written


def test_malformed_constraints_file_is_a_clear_error_and_writes_nothing(tmp_path):
    bad = tmp_path / "constraints.json"
    bad.write_text('{"format": "lerobot_fls.constraints", "version": 1, "phases": []}')
    root = tmp_path / "dataset"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "lerobot_fls.cli",
            "collect",
            "--mode",
            "normal",
            "--constraints",
            str(bad),
            "--root",
            str(root),
            "--repo-id",
            "local/x",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2
    assert "constraints.json" in result.stderr and "transition_condition" in result.stderr
    assert "Traceback" not in result.stderr
    assert not root.exists()
    with pytest.raises(ConstraintsError):
        ConstraintSet.load(bad)


def test_a_root_that_cannot_be_made_is_one_line_that_claims_nothing_kept(tmp_path, exemplar, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    root = blocker / "dataset"  # below a file: no folder can be made there, whatever the user's rights
    args = ["collect", "--mode", "normal", "--constraints", str(exemplar[0]), "--root", str(root)]
    assert main([*args, "--repo-id", "local/x", "--episodes-per-peg", "1"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"cannot start a collection at {root}" in line and "nothing was written" in line
    assert "--resume" not in line
    assert blocker.read_text() == ""


@pytest.mark.slow
def test_sigterm_keeps_every_finished_episode_and_says_how_to_resume(
    tmp_path, exemplar, signal_once_journaled
):
    path, _, _ = exemplar
    root = tmp_path / "interrupted"
    args = ["collect", "--mode", "normal", "--constraints", str(path), "--root", str(root)]
    returncode, stderr = signal_once_journaled(  # two attempts journaled: stopped mid-episode
        [*args, "--repo-id", "local/interrupted", "--seed", "1"], {journal_path(root) / "attempts": 2}
    )
    assert returncode == 128 + signal.SIGTERM
    assert "--resume" in stderr and "Traceback" not in stderr
    kept = json.loads((root / SIDECAR).read_text())["episodes"]
    assert 1 <= len(kept) < 12
    dataset = LeRobotDataset("local/interrupted", root=root, video_backend=VIDEO_BACKEND)
    assert dataset.num_episodes == len(kept)
    dataset[dataset.num_frames - 1]  # the last frame decodes
