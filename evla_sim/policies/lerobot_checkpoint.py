"""Any LeRobot ``PreTrainedPolicy`` checkpoint folder as an :class:`evla_sim.rollout.Policy`.

A checkpoint folder is what ``save_pretrained`` writes (``lerobot-train``'s
``checkpoints/<step>/pretrained_model``, ``evla-train --export``): ``config.json`` with the
policy ``type``, the weights and, when saved with them, the pre/post-processor pipelines
(``policy_preprocessor.json``, ``policy_postprocessor.json``). ``evla-bench run --policy FOLDER``
scores one beside the recipes (:func:`evla_sim.policies.recipes.load_recipe`).

:func:`make_lerobot_policy` (the recipe factory) dispatches on the type: ``"evla"`` and
``"smolvla_evla"`` go through their own adapters (which build event frames and overlays from
the raw events); any other type (ACT, Diffusion, SmolVLA, ...) through
:class:`LeRobotRolloutPolicy`, which maps the observation onto the policy's input features by
name: ``observation.images.wrist`` (the APS frame), ``observation.images.wrist_events`` (the
event frame of the checkpoint's ``event_frame`` spec, else :class:`~evla_sim.events.EventFrameSpec`'s
default), ``observation.state`` and the task string, frames resized to each feature's shape.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from evla_sim.events.spec import EventFrameSpec

IMAGE_KEY = "observation.images.wrist"
EVENT_FRAME_KEY = "observation.images.wrist_events"
STATE_KEY = "observation.state"
_OBS_OF = {IMAGE_KEY: "image", EVENT_FRAME_KEY: "event_frame"}
_REGISTERING_MODULES = {"evla": "evla_sim.policies.evla", "smolvla_evla": "evla_sim.policies.smolvla_evla"}


def checkpoint_config(directory: str | Path) -> dict | None:
    """The parsed ``config.json`` of a LeRobot policy checkpoint folder, or None when
    ``directory`` is not one (no folder, no ``config.json``, or no ``type`` in it)."""
    path = Path(directory).expanduser() / "config.json"
    if not path.is_file():
        return None
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return raw if isinstance(raw, dict) and isinstance(raw.get("type"), str) else None


def checkpoint_event_frame(raw: dict) -> EventFrameSpec | None:
    """The event-frame spec a checkpoint reads: its config's ``event_frame`` (the E-VLA types),
    else the default spec when it has an event-frame input, else None."""
    if raw.get("event_frame") is not None:
        return EventFrameSpec.from_dict(raw["event_frame"])
    if EVENT_FRAME_KEY in (raw.get("input_features") or {}):
        return EventFrameSpec()
    return None


def load_lerobot_checkpoint(directory: str | Path, device: str | None = None):
    """(policy, preprocessor, postprocessor) from a checkpoint folder, local files only.
    ``device``: where to run (None: the saved config's device, or LeRobot's fallback)."""
    import importlib

    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from lerobot.utils.constants import POLICY_PREPROCESSOR_DEFAULT_NAME

    directory = Path(directory).expanduser()
    raw = checkpoint_config(directory)
    if raw is None:
        raise ValueError(f"{str(directory)!r} is not a LeRobot policy checkpoint folder (no config.json with a type)")
    if raw["type"] in _REGISTERING_MODULES:
        importlib.import_module(_REGISTERING_MODULES[raw["type"]])
    config = PreTrainedConfig.from_pretrained(directory, local_files_only=True)
    if device is not None:
        config.device = device
    policy = get_policy_class(raw["type"]).from_pretrained(directory, config=config, local_files_only=True)
    policy.to(policy.config.device)
    pre_file = directory / f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json"
    if not pre_file.is_file():
        raise ValueError(f"{str(directory)!r} has no {pre_file.name}: save the processors with the policy")
    return (policy, *load_processors(directory, policy.config.device))


def load_processors(directory: Path, device: str):
    """(preprocessor, postprocessor) saved in a checkpoint folder, the preprocessor moving
    inputs to ``device`` (where the policy now runs, not where it was trained)."""
    from lerobot.processor import PolicyProcessorPipeline
    from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
    from lerobot.utils.constants import POLICY_POSTPROCESSOR_DEFAULT_NAME, POLICY_PREPROCESSOR_DEFAULT_NAME

    pre = PolicyProcessorPipeline.from_pretrained(
        directory,
        config_filename=f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json",
        overrides={"device_processor": {"device": device}},
    )
    post = PolicyProcessorPipeline.from_pretrained(
        directory,
        config_filename=f"{POLICY_POSTPROCESSOR_DEFAULT_NAME}.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return pre, post


class LeRobotRolloutPolicy:
    """A generic LeRobot policy as an :class:`evla_sim.rollout.Policy` (module docstring)."""

    done = False

    def __init__(self, policy, preprocessor, postprocessor, event_frame: EventFrameSpec | None):
        features = policy.config.input_features
        unknown = sorted(set(features) - {IMAGE_KEY, EVENT_FRAME_KEY, STATE_KEY})
        if unknown:
            raise ValueError(
                f"the checkpoint's policy reads {unknown}, which evla-sim's envs do not provide "
                f"(they provide {IMAGE_KEY}, {EVENT_FRAME_KEY} and {STATE_KEY})"
            )
        if (event_frame is None) == (EVENT_FRAME_KEY in features):
            raise ValueError(
                f"the checkpoint {'reads' if EVENT_FRAME_KEY in features else 'reads no'} event frame; "
                f"got event_frame={event_frame!r}"
            )
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.event_frame = event_frame
        self._shapes = {k: tuple(f.shape) for k, f in features.items() if k in _OBS_OF}
        self.policy.eval()

    def reset(self) -> None:
        self.policy.reset()

    @property
    def queued_actions(self) -> int:
        queue = getattr(self.policy, "_action_queue", None)
        if queue is None:
            queue = getattr(self.policy, "_queues", {}).get("action", ())
        return len(queue)

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        import cv2
        import torch

        batch: dict[str, Any] = {}
        for key, (_c, h, w) in self._shapes.items():
            frame = np.asarray(obs[_OBS_OF[key]])
            if frame.shape[:2] != (h, w):
                frame = cv2.resize(np.ascontiguousarray(frame), (w, h), interpolation=cv2.INTER_AREA)
            batch[key] = torch.from_numpy(np.ascontiguousarray(frame.transpose(2, 0, 1))).float().div_(255.0)
        batch[STATE_KEY] = torch.as_tensor(np.asarray(obs["state"], dtype=np.float32))
        batch["task"] = str(obs.get("task", ""))
        with torch.no_grad():
            action = self.postprocessor(self.policy.select_action(self.preprocessor(batch)))
        if isinstance(action, dict):
            action = action["action"]
        return np.asarray(action, dtype=np.float32).reshape(-1)


def make_lerobot_policy(env, event_frame: EventFrameSpec | None, checkpoint: str, device: str | None = None):
    """A runnable policy for ``env`` from a checkpoint folder (the recipe ``entry_point``
    convention; module docstring)."""
    raw = checkpoint_config(checkpoint)
    if raw is None:
        raise ValueError(f"{checkpoint!r} is not a LeRobot policy checkpoint folder (no config.json with a type)")
    options = {} if device is None else {"device": device}
    if raw["type"] == "evla":
        from evla_sim.policies.evla.rollout_policy import make_evla_policy

        return make_evla_policy(env, event_frame, checkpoint=checkpoint, **options)
    if raw["type"] == "smolvla_evla":
        from evla_sim.policies.smolvla_evla.rollout_policy import make_smolvla_evla_policy

        return make_smolvla_evla_policy(env, event_frame, checkpoint=checkpoint, **options)
    policy, pre, post = load_lerobot_checkpoint(checkpoint, device=device)
    return LeRobotRolloutPolicy(policy, pre, post, event_frame)
