"""Stage rates and the table of ``fls evaluate`` (the lerobot-eval runs are in test_rnnpb_cli)."""

import pytest

from lerobot_fls.evaluation import EvaluationError, PegEvaluation, evaluate_policy, stage_table


def test_stage_rate_counts_episodes_at_or_beyond_the_stage():
    peg = PegEvaluation(
        source_peg=0,
        max_stages=[0, 1, 3, 2],
        seeds=[0, 1, 2, 3],
        steps=[400, 400, 120, 400],
        max_contact_forces_n=[0.0, 0.5, 0.1, 2.0],
    )
    assert [peg.stage_rate(s) for s in (1, 2, 3)] == [0.75, 0.5, 0.25]


def test_stage_table_has_a_row_per_peg_and_the_total():
    report = {
        "episodes_per_peg": 2,
        "stage_rates": {"lifted": 0.5, "handed_over": 0.25, "placed": 0.0},
        "stage_rates_per_source_peg": {
            "0": {"lifted": 1.0, "handed_over": 0.5, "placed": 0.0},
            "1": {"lifted": 0.0, "handed_over": 0.0, "placed": 0.0},
        },
    }
    lines = stage_table(report).splitlines()
    assert lines[0] == "| source peg | episodes | lifted | handed_over | placed |"
    assert lines[2:] == [
        "| 0 | 2 | 100% | 50% | 0% |",
        "| 1 | 2 | 0% | 0% | 0% |",
        "| all | 4 | 50% | 25% | 0% |",
    ]


def test_a_folder_without_a_checkpoint_is_refused_before_any_run(tmp_path):
    with pytest.raises(EvaluationError, match="is not a policy checkpoint"):
        evaluate_policy(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_thread_count_below_one_is_refused(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(EvaluationError, match="torch_threads must be positive"):
        evaluate_policy(tmp_path, tmp_path / "out", torch_threads=0)
    assert not (tmp_path / "out").exists()


def test_a_failing_lerobot_eval_is_one_line_with_a_pointer_to_its_output(tmp_path, capsys):
    from lerobot_fls.cli import main

    (tmp_path / "config.json").write_text('{"type": "no_such_policy"}')
    assert (
        main(
            [
                "evaluate",
                "--policy-path",
                str(tmp_path),
                "--out",
                str(tmp_path / "out"),
                "--episodes-per-peg",
                "1",
            ]
        )
        == 2
    )
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "lerobot-eval failed on source peg 0" in error, error
    assert "no_such_policy" in error and "lerobot_eval_stderr.log" in error
