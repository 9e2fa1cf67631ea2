"""The fls command line: oracle summary, the demo's videos, output paths it refuses."""

import json
import signal
from pathlib import Path

import av
import pytest

from lerobot_fls.cli import main
from lerobot_fls.collect import MODES, SIDECAR
from lerobot_fls.experiment.datasets import dataset_hash
from lerobot_fls.journal import journal_path


def test_fls_oracle_prints_success_per_source_peg(tmp_path, capsys):
    summary_path = tmp_path / "summary.json"
    assert main(["oracle", "--episodes", "3", "--seed", "0", "--json", str(summary_path)]) == 0
    out = capsys.readouterr().out
    for peg in range(3):
        assert f"source peg {peg}: success 100.0%" in out
    assert "overall: success 100.0% over 3 episodes" in out
    summary = json.loads(summary_path.read_text())
    assert summary["success_rate"] == 1.0 and summary["max_port_error_m"] < 1e-3


@pytest.mark.parametrize(
    "command",
    [["oracle", "--episodes", "1"], ["stats", "--root", "no_dataset_here"]],
    ids=["oracle", "stats"],
)
@pytest.mark.parametrize("target", ["missing_folder", "directory"])
def test_an_output_file_that_cannot_be_written_is_refused_before_any_work(tmp_path, capsys, command, target):
    path = tmp_path / "missing" / "out.json" if target == "missing_folder" else tmp_path
    assert main([*command, "--json", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "", "nothing ran"
    (line,) = captured.err.strip().splitlines()
    assert f"--json {path}" in line
    assert ("does not exist" if target == "missing_folder" else "is a directory") in line


@pytest.mark.slow
def test_fls_demo_runs_the_pipeline(tmp_path):
    assert main(["demo", "--out", str(tmp_path), "--episodes", "1", "--episodes-per-peg", "1"]) == 0
    for name in (
        "constraints.json",
        "constraints.png",
        "sigma_ave.md",
        "sigma_ave.json",
        "z_trajectories.png",
        "z_trajectories.pdf",
        "datasets/constrained/meta/info.json",
        "datasets/normal/meta/info.json",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    table = (tmp_path / "sigma_ave.md").read_text()
    assert "| Constrained |" in table and "| Normal |" in table
    for name, size in (("video", (640, 260)), ("endoscope", (128, 96))):
        with av.open(str(tmp_path / f"oracle_{name}.mp4")) as container:
            frames = list(container.decode(video=0))
        assert len(frames) > 50
        assert (frames[0].width, frames[0].height) == size
    assert json.loads((tmp_path / "oracle_summary.json").read_text())["episodes"] == 1

    # A second run keeps what the first collected, and a user's file beside it; an edited constraints file
    # is refused rather than overwritten.
    note = tmp_path / "datasets" / "constrained" / "notes.txt"
    note.write_text("mine")
    hashes = {mode: dataset_hash(tmp_path / "datasets" / mode) for mode in ("constrained", "normal")}
    assert main(["demo", "--out", str(tmp_path), "--episodes", "1", "--episodes-per-peg", "1"]) == 0
    assert note.read_text() == "mine"
    assert {mode: dataset_hash(tmp_path / "datasets" / mode) for mode in hashes} == hashes
    edited = (
        (tmp_path / "constraints.json").read_text().replace('"k_p_n_per_m": 300.0', '"k_p_n_per_m": 250.0')
    )
    (tmp_path / "constraints.json").write_text(edited)
    assert main(["demo", "--out", str(tmp_path), "--episodes", "1", "--episodes-per-peg", "1"]) == 2
    assert (tmp_path / "constraints.json").read_text() == edited


def _processes_naming(text: str) -> list[int]:
    """PIDs of the live processes whose command line contains ``text``."""
    pids = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if text in cmdline.read_bytes().decode(errors="replace"):
                pids.append(int(cmdline.parent.name))
        except OSError:  # ended meanwhile
            pass
    return pids


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_during_the_side_by_side_collections_stops_both_and_a_rerun_finishes(
    tmp_path, signal_once_journaled, signum
):
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--episodes", "1", "--episodes-per-peg", "1"]
    attempts = {journal_path(out / "datasets" / mode) / "attempts": 1 for mode in MODES}
    returncode, stderr = signal_once_journaled(args, attempts, signum)  # both collections are under way
    assert returncode == 128 + signum
    assert "rerun the same command" in stderr and "Traceback" not in stderr
    assert _processes_naming(str(out)) == [], "no collection goes on after the demo stopped"
    assert main(args) == 0
    for mode in MODES:
        sidecar = json.loads((out / "datasets" / mode / SIDECAR).read_text())
        assert len(sidecar["episodes"]) == 3
