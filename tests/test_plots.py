"""The exemplar and collection figures are written as requested."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lerobot_fls.phases import TransitionCondition, segment
from lerobot_fls.plots import plot_exemplar, plot_z_trajectories

CONDITION = TransitionCondition(n_stop=5)
MAGIC = {".png": b"\x89PNG", ".pdf": b"%PDF", ".svg": b"<?xml"}


def demonstration(delay: int = 0, z_offset_m: float = 0.0) -> np.ndarray:
    """u (T, 8): rest, lower the right tip 30 mm, settle, grasp, lift 40 mm, settle; left tip holds."""
    z_right = (
        np.concatenate(
            [
                np.full(5 + delay, 0.05),
                np.linspace(0.05, 0.02, 15),
                np.full(10, 0.02),
                np.linspace(0.02, 0.06, 15),
                np.full(10, 0.06),
            ]
        )
        + z_offset_m
    )
    u = np.zeros((z_right.size, 8))
    u[:, 2] = 0.04 + z_offset_m
    u[:, 5] = z_right
    u[5 + delay + 15 + 6 :, 7] = 1.0
    return u


@pytest.mark.parametrize("suffix", [".png", ".pdf"])
def test_plot_exemplar_writes_the_requested_file(tmp_path: Path, suffix: str) -> None:
    u = demonstration()
    phases = segment(u, CONDITION)
    path = tmp_path / "figures" / f"exemplar{suffix}"
    names = [f"step {phase.index}" for phase in phases]
    assert plot_exemplar(u, phases, CONDITION, path, phase_names=names) == path
    assert path.read_bytes().startswith(MAGIC[suffix]) and path.stat().st_size > 1000
    assert [p.name for p in path.parent.iterdir()] == [path.name]


def test_plot_exemplar_rejects_a_wrong_number_of_names(tmp_path: Path) -> None:
    u = demonstration()
    with pytest.raises(ValueError, match="phase names"):
        plot_exemplar(u, segment(u, CONDITION), CONDITION, tmp_path / "x.png", phase_names=["only one"])


@pytest.mark.parametrize("align, suffix", [(True, ".png"), (False, ".svg")])
def test_plot_z_trajectories_writes_the_requested_file(tmp_path: Path, align: bool, suffix: str) -> None:
    rng = np.random.default_rng(0)
    trials = {
        "Constrained": [
            demonstration(int(d), o)
            for d, o in zip(rng.integers(0, 6, 4), rng.normal(0, 0.001, 4), strict=True)
        ],
        "Normal": [
            demonstration(int(d), o)
            for d, o in zip(rng.integers(0, 6, 4), rng.normal(0, 0.003, 4), strict=True)
        ],
    }
    path = tmp_path / f"z{suffix}"
    assert plot_z_trajectories(trials, path, align=align) == path
    assert path.read_bytes().startswith(MAGIC[suffix]) and path.stat().st_size > 1000


def test_plot_z_trajectories_needs_two_trials_per_mode(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="'Normal' has 1 trial"):
        plot_z_trajectories(
            {"Constrained": [demonstration(), demonstration(2)], "Normal": [demonstration()]},
            tmp_path / "z.png",
        )
    with pytest.raises(ValueError, match="empty"):
        plot_z_trajectories({}, tmp_path / "z.png")
