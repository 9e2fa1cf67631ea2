"""Test-wide settings (headless EGL rendering, no Hugging Face Hub access) and shared fixtures.

The settings are made before any test module imports mujoco or huggingface_hub; AsyncVectorEnv workers
inherit them.
"""

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ["HF_HUB_OFFLINE"] = "1"


@pytest.fixture(scope="session")
def exemplar(tmp_path_factory):
    """The seed-0 exemplar: (constraints file path, ConstraintSet, its u (T, 8))."""
    from lerobot_fls.collect import run_exemplar

    path = tmp_path_factory.mktemp("exemplar") / "constraints.json"
    constraint_set, u = run_exemplar(path, seed=0)
    return path, constraint_set, u
