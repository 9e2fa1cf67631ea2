"""Demonstrations as LeRobotDatasets (v3): one frame per control step at 10 fps.

Frame t holds the endoscope image and u_t (``observation.state``, the command in force) observed before
the step, and u_{t+1} (``action``, the command sent at the step). Extra per-frame columns (phase,
constraint bounds, feedback force) can be declared with ``extra_features``; their keys sit outside
``observation.*`` / ``action`` so no policy reads them.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.configs.video import RGBEncoderConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_fls.constants import CONTROL_RATE_HZ, EPISODE_STEPS, IMAGE_KEY, IMAGE_SIZE, U_NAMES
from lerobot_fls.env import PegTransferEnv
from lerobot_fls.errors import DatasetError
from lerobot_fls.oracle import ScriptedOracle
from lerobot_fls.quiet import quiet_fd
from lerobot_fls.task import task_string

ROBOT_TYPE = "fls_dual_panda_forceps"
VIDEO_CODEC = (
    "h264"  # AV1 (LeRobot's default) is slow to encode on a CPU and unreadable by some OpenCV builds
)
VIDEO_BACKEND = "pyav"  # torchcodec needs a system FFmpeg


def dataset_features(
    image_size: tuple[int, int] = IMAGE_SIZE, extra_features: dict[str, dict] | None = None
) -> dict[str, dict]:
    """LeRobot feature spec; ``image_size`` is (width, height) in pixels."""
    width, height = image_size
    features = {
        IMAGE_KEY: {"dtype": "video", "shape": (height, width, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (len(U_NAMES),), "names": list(U_NAMES)},
        "action": {"dtype": "float32", "shape": (len(U_NAMES),), "names": list(U_NAMES)},
    }
    features.update(extra_features or {})
    return features


class DemonstrationWriter:
    """Appends episodes to a LeRobotDataset at ``root`` (created, or resumed when ``resume``)."""

    def __init__(
        self, root: str | Path, repo_id: str, features: dict[str, dict], resume: bool = False
    ) -> None:
        encoder = RGBEncoderConfig(vcodec=VIDEO_CODEC)
        if resume:
            self.dataset = LeRobotDataset.resume(
                repo_id, root=root, rgb_encoder=encoder, video_backend=VIDEO_BACKEND
            )
        else:
            self.dataset = LeRobotDataset.create(
                repo_id,
                CONTROL_RATE_HZ,
                features,
                root=root,
                robot_type=ROBOT_TYPE,
                use_videos=True,
                rgb_encoder=encoder,
                video_backend=VIDEO_BACKEND,
            )

    def add_step(
        self, obs: dict[str, Any], action: np.ndarray, task: str, extra: dict[str, Any] | None = None
    ) -> None:
        """One frame from an env observation (before the step) and the action taken at the step."""
        frame = {
            IMAGE_KEY: obs["pixels"]["endoscope"],
            "observation.state": np.asarray(obs["agent_pos"], dtype=np.float32),
            "action": np.asarray(action, dtype=np.float32),
            "task": task,
        }
        frame.update(extra or {})
        self.dataset.add_frame(frame)

    def add_episode(self, columns: dict[str, np.ndarray], task: str) -> None:
        """Add and save one episode given as frame columns (feature key -> array, one row per frame)."""
        for t in range(len(columns[IMAGE_KEY])):
            self.dataset.add_frame({key: column[t] for key, column in columns.items()} | {"task": task})
        self.save_episode()

    def save_episode(self) -> None:
        """Encode and write the episode; FFmpeg's encoder statistics on stderr are silenced."""
        with quiet_fd(2):
            self.dataset.save_episode()

    def discard_episode(self) -> None:
        self.dataset.clear_episode_buffer()

    def finalize(self) -> None:
        """Finish the dataset's files; drops the frame folder ``images/`` that video encoding leaves empty."""
        with quiet_fd(2):
            self.dataset.finalize()
        images = Path(self.dataset.root) / "images"
        if images.is_dir() and not any(p.is_file() for p in images.rglob("*")):
            shutil.rmtree(images)


def record_oracle_dataset(root: str | Path, repo_id: str, episodes: int, seed: int = 0) -> LeRobotDataset:
    """Scripted-oracle demonstrations, episode i from seed ``seed + i`` and source peg ``i % 3``.

    Only successful episodes are kept. Returns the dataset opened for reading (PyAV video decoding:
    torchcodec needs a system FFmpeg).
    """
    env = PegTransferEnv()
    writer = DemonstrationWriter(root, repo_id, dataset_features(env.image_size))
    n_pegs = len(env.layout.source_pegs_m)
    try:
        for i in range(episodes):
            source_peg = i % n_pegs
            obs, _ = env.reset(seed=seed + i, options={"source_peg": source_peg})
            oracle = ScriptedOracle(env)
            for _ in range(EPISODE_STEPS):
                action = oracle.act()
                writer.add_step(obs, action, task_string(source_peg))
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            if info["is_success"]:
                writer.save_episode()
            else:
                writer.discard_episode()
    finally:
        writer.finalize()
        env.close()
    return LeRobotDataset(repo_id, root=root, video_backend=VIDEO_BACKEND)


def open_dataset(root: str | Path, repo_id: str = "local/dataset") -> LeRobotDataset:
    """The LeRobotDataset at the local folder ``root`` (PyAV decoding); ``DatasetError`` says why there is
    none (instead of LeRobot's attempt to download a missing local dataset from the hub)."""
    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise DatasetError(f"no LeRobot dataset at {root}: {root / 'meta' / 'info.json'} is missing")
    try:
        return LeRobotDataset(repo_id, root=root, video_backend=VIDEO_BACKEND)
    except Exception as exc:  # LeRobot falls back to the hub on any unreadable local file
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DatasetError(f"no readable LeRobot dataset at {root}: {reason}") from exc


def load_u_trajectories(root: str | Path, repo_id: str = "local/dataset") -> list[np.ndarray]:
    """Per episode, the commands u (T + 1, 8): ``observation.state`` of every frame and the last action.

    Reads only the tabular data (no video decoding).
    """
    dataset = open_dataset(root, repo_id)
    # Through pandas: the numpy format of ``datasets`` converts these list columns row by row (~1 ms a row).
    table = dataset.hf_dataset.select_columns(["episode_index", "observation.state", "action"]).to_pandas()
    episodes = table["episode_index"].to_numpy()
    states = np.stack(table["observation.state"].to_numpy())
    actions = np.stack(table["action"].to_numpy())
    trajectories = []
    for episode in np.unique(episodes):
        rows = np.flatnonzero(episodes == episode)
        trajectories.append(np.vstack([states[rows], actions[rows[-1]][None]]))
    return trajectories
