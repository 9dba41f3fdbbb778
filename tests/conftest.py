"""Shared pytest setup: headless rendering and offline hubs for every test process."""

import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
# LeRobot and the HF hub cache stay out of the user's home folder
_hf = Path(tempfile.gettempdir()) / "evla-sim-tests-hf"
os.environ.setdefault("HF_HOME", str(_hf))
os.environ.setdefault("HF_LEROBOT_HOME", str(_hf / "lerobot"))
os.environ.setdefault("SVT_LOG", "1")
os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
