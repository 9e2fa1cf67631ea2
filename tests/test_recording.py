"""Oracle demonstrations round-trip through LeRobotDataset v3."""

import numpy as np
import torch

from lerobot_fls.constants import IMAGE_KEY, U_NAMES
from lerobot_fls.recording import record_oracle_dataset


def _columns(dataset):
    return {
        key: torch.stack([dataset[i][key] for i in range(dataset.num_frames)])
        for key in ("observation.state", "action", "episode_index")
    }


def test_oracle_dataset_round_trip_and_determinism(tmp_path):
    first = record_oracle_dataset(tmp_path / "a", "local/fls_oracle_a", episodes=1, seed=4)
    assert first.num_episodes == 1 and first.fps == 10
    assert first.features["observation.state"]["names"] == list(U_NAMES)
    item = first[0]
    assert item[IMAGE_KEY].shape == (3, 96, 128)
    assert item["task"] == "transfer the ring from source peg 0 to the target peg"
    columns = _columns(first)
    # action at t is the command in force at t + 1
    torch.testing.assert_close(columns["action"][:-1], columns["observation.state"][1:])
    second = record_oracle_dataset(tmp_path / "b", "local/fls_oracle_b", episodes=1, seed=4)
    for key, values in _columns(second).items():
        assert torch.equal(values, columns[key]), key
    assert np.isclose(columns["action"][:, 7].max().item(), 1.0)  # the right jaw closed at some point
