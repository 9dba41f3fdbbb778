"""Any LeRobot ``PreTrainedPolicy`` checkpoint folder as an :class:`evla_sim.rollout.Policy`:
the recipe factory of ``evla-bench run --policy FOLDER`` (a recipe of kind ``"checkpoint"``,
:func:`evla_sim.policies.recipes.checkpoint_recipe`).

:func:`make_lerobot_policy` looks the checkpoint's type up in the registry of families
(:mod:`evla_sim.policies.families`): ``"evla"`` and ``"smolvla_evla"`` go through their own
factories (which build event frames and overlays from the raw events); any other type (ACT,
Diffusion, SmolVLA, ...) through :class:`LeRobotRolloutPolicy`, which maps the observation onto
the policy's input features by name: ``observation.images.wrist`` (the APS frame),
``observation.images.wrist_events`` (the event frame of the checkpoint's ``event_frame`` spec,
else :class:`~evla_sim.events.EventFrameSpec`'s default), ``observation.state`` and the task
string, frames resized to each feature's shape.

A stock policy trained on an evla-sim dataset of format 2 reads ``observation.events_index``
(LeRobot made that per-frame index into the raw-event file a state input; format 3 stores it
outside ``observation.*``). It is bookkeeping, which no env provides and no stock policy's model
uses (ACT and Diffusion take only ``observation.state`` as the robot state): the policy is scored
without it, and :attr:`LeRobotRolloutPolicy.notes` and the log say so.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from evla_sim.events.spec import EventFrameSpec
from evla_sim.features import EVENT_FRAME_KEY, IMAGE_KEY, LEGACY_EVENTS_INDEX_KEY, OBSERVATION_FIELD, STATE_KEY
from evla_sim.policies.families import FAMILIES, load_factory
from evla_sim.policies.lerobot_checkpoint import checkpoint_config, load_lerobot_checkpoint

BOOKKEEPING_INPUTS = (LEGACY_EVENTS_INDEX_KEY,)
"""Inputs that a policy trained on an older evla-sim dataset took from its bookkeeping columns:
dropped from the policy's inputs, with a note (module docstring)."""

log = logging.getLogger(__name__)


class LeRobotRolloutPolicy:
    """A generic LeRobot policy as an :class:`evla_sim.rollout.Policy` (module docstring).
    ``notes``: what was changed to score it (the bookkeeping inputs dropped)."""

    done = False

    def __init__(self, policy, preprocessor, postprocessor, event_frame: EventFrameSpec | None):
        features = policy.config.input_features
        self.notes: list[str] = []
        dropped = [k for k in features if k in BOOKKEEPING_INPUTS]
        if dropped:
            features = {k: v for k, v in features.items() if k not in dropped}
            policy.config.input_features = features
            self.notes.append(
                f"dropped the input(s) {dropped}: an older evla-sim dataset's bookkeeping, which LeRobot made a "
                "state input of this policy; no env provides it and the policy's model does not use it"
            )
            log.warning("scoring %s: %s", type(policy).__name__, self.notes[-1])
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
        self._shapes = {k: tuple(f.shape) for k, f in features.items() if k in (IMAGE_KEY, EVENT_FRAME_KEY)}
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
            frame = np.asarray(obs[OBSERVATION_FIELD[key]])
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
    family = FAMILIES.get(raw["type"])
    if family is not None:
        options = {} if device is None else {"device": device}
        return load_factory(family.factory)(env, event_frame, checkpoint=checkpoint, **options)
    policy, pre, post = load_lerobot_checkpoint(checkpoint, device=device)
    return LeRobotRolloutPolicy(policy, pre, post, event_frame)
