"""A tiny LeRobotDataset made with LeRobot's API alone, so the policy plugin is tested without the env.

Two episodes of 40 frames at 10 fps: a 96x128 camera image (a bright blob moving over a gradient),
an 8-dimensional state that wanders smoothly (the last two dimensions binary, like jaw commands) and
the next state as the action.
"""

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import OBS_IMAGES

CAMERA = f"{OBS_IMAGES}.endoscope"
EPISODE_FRAMES = 40
HEIGHT, WIDTH = 96, 128


def _episode(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(T + 1, 8) states and (T, 96, 128, 3) uint8 images of one episode."""
    steps = rng.normal(0.0, 0.002, (EPISODE_FRAMES + 1, 6)).cumsum(axis=0) + rng.uniform(-0.03, 0.03, 6)
    jaws = (np.arange(EPISODE_FRAMES + 1)[:, None] >= rng.integers(5, EPISODE_FRAMES - 5, 2)).astype(float)
    states = np.concatenate([steps, jaws], axis=1).astype(np.float32)
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH]
    images = []
    for t in range(EPISODE_FRAMES):
        x, y = WIDTH / 2 + 800 * states[t, 0], HEIGHT / 2 + 800 * states[t, 1]
        blob = 200 * np.exp(-((cols - x) ** 2 + (rows - y) ** 2) / 60.0)
        base = 40 + 60 * cols / WIDTH
        images.append(
            np.clip(np.stack([base + blob, base, base + 0.5 * blob], axis=-1), 0, 255).astype(np.uint8)
        )
    return states, np.stack(images)


@pytest.fixture(scope="session")
def dataset_root(tmp_path_factory):
    """The dataset's folder (any repo id opens it)."""
    root = tmp_path_factory.mktemp("rnnpb_policy") / "data"
    features = {
        CAMERA: {"dtype": "video", "shape": (HEIGHT, WIDTH, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (8,), "names": None},
        "action": {"dtype": "float32", "shape": (8,), "names": None},
    }
    dataset = LeRobotDataset.create(
        "local/rnnpb_tiny", 10, features, root=root, use_videos=True, video_backend="pyav"
    )
    rng = np.random.default_rng(0)
    for _ in range(2):
        states, images = _episode(rng)
        for t in range(EPISODE_FRAMES):
            dataset.add_frame(
                {CAMERA: images[t], "observation.state": states[t], "action": states[t + 1], "task": "move"}
            )
        dataset.save_episode()
    dataset.finalize()
    return root
