"""The fls command line: oracle summary and the demo's videos."""

import json

import av

from lerobot_fls.cli import main


def test_fls_oracle_prints_success_per_source_peg(tmp_path, capsys):
    summary_path = tmp_path / "summary.json"
    assert main(["oracle", "--episodes", "3", "--seed", "0", "--json", str(summary_path)]) == 0
    out = capsys.readouterr().out
    for peg in range(3):
        assert f"source peg {peg}: success 100.0%" in out
    assert "overall: success 100.0% over 3 episodes" in out
    summary = json.loads(summary_path.read_text())
    assert summary["success_rate"] == 1.0 and summary["max_port_error_m"] < 1e-3


def test_fls_demo_runs_the_pipeline(tmp_path):
    assert main(["demo", "--out", str(tmp_path), "--episodes", "1", "--episodes-per-peg", "1"]) == 0
    for name in ("constraints.json", "constraints.png", "sigma_ave.md", "sigma_ave.json", "z_trajectories.png",
                 "z_trajectories.pdf", "datasets/constrained/meta/info.json", "datasets/normal/meta/info.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    table = (tmp_path / "sigma_ave.md").read_text()
    assert "| Constrained |" in table and "| Normal |" in table
    for name, size in (("overview", (320, 240)), ("endoscope", (128, 96))):
        with av.open(str(tmp_path / f"oracle_{name}.mp4")) as container:
            frames = list(container.decode(video=0))
        assert len(frames) > 50
        assert (frames[0].width, frames[0].height) == size
    assert json.loads((tmp_path / "oracle_summary.json").read_text())["episodes"] == 1
