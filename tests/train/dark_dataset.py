"""The small dataset and configs of the dark-frame and dark-event tests: one Pick-Place
demonstration at 200 lux on an 86x64 Bayer camera (~220 frames), a tiny adapter config that reads
its stored event frame, the camera it was recorded with, and a recorder of the encoder's inputs."""

import json
from pathlib import Path

from evla_sim.data import Recorder, RecordingSettings, paper_mix
from evla_sim.policies.evla.configuration_evla import EvlaConfig
from evla_sim.sensors import ApsConfig, Davis346Config, DvsConfig

TASK = "EVLA/PickPlace-v0"
LUX = 200.0
TINY = {
    "image_height": 24, "image_width": 32, "vit_dim": 32, "vit_depth": 2, "vit_heads": 2, "patch_size": 8,
    "chunk_size": 8, "n_action_steps": 8, "head_hidden_dim": 32, "device": "cpu",
}  # fmt: skip


def record_demo(root: Path, repo_id: str, episodes: int = 1) -> Path:
    """Record the demonstration (or ``episodes`` of them) into ``root``; returns ``root``."""
    slots = paper_mix([TASK], lux=(LUX,), episodes_per_lux=episodes, recovery_episodes=0)
    Recorder(root, RecordingSettings(width=86, height=64), repo_id=repo_id).record(slots, progress=False)
    return root


def recording(root: Path) -> dict:
    return json.loads((root / "meta/evla_sim/recording.json").read_text())


def adapter(root: Path, **changes) -> EvlaConfig:
    """The tiny adapter config on ``root``'s stored event frame, with ``changes``."""
    return EvlaConfig(**{**TINY, "fusion": "adapter", "event_frame": recording(root)["event_frame"], **changes})


def camera_of(root: Path) -> Davis346Config:
    """The simulated camera ``root`` was recorded with (``recording.json``'s ``sensor``)."""
    sensor = recording(root)["sensor"]
    rest = {k: v for k, v in sensor.items() if k not in ("aps", "dvs")}
    return Davis346Config(**rest, aps=ApsConfig(**sensor["aps"]), dvs=DvsConfig(**sensor["dvs"]))


def encoder_inputs(policy) -> list[tuple]:
    """Every later encoder call's positional inputs (APS frame, event frame), detached copies."""
    seen: list[tuple] = []
    policy.model.encoder.register_forward_pre_hook(
        lambda _m, args: seen.append(tuple(a.detach().clone() for a in args))
    )
    return seen
