"""Test-wide settings: headless EGL rendering and no Hugging Face Hub access.

Set before any test module imports mujoco or huggingface_hub; AsyncVectorEnv workers inherit them.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ["HF_HUB_OFFLINE"] = "1"
