"""Processors of :class:`~evla_sim.policies.smolvla_evla.SmolVLAEvlaPolicy`.

:func:`make_smolvla_evla_pre_post_processors` is SmolVLA's pipeline (LeRobot 0.6.1,
``lerobot/policies/smolvla/processor_smolvla.py``: rename, batch dim, the task string tokenised
with the VLM's tokenizer, device, mean/std normalisation of state and action); LeRobot finds it by
the policy type's name. :func:`observation_to_smolvla_input` turns one env observation into that
pipeline's input: the frames the fusion mode reads at the camera's size, float in [0, 1]
channels first (SmolVLA pads and resizes them itself), the state and the task string.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from lerobot.policies.smolvla.processor_smolvla import make_smolvla_pre_post_processors

from evla_sim.features import OBSERVATION_FIELD, STATE_KEY
from evla_sim.policies.observation import observation_frame, observation_state, to_tensor


def make_smolvla_evla_pre_post_processors(config, dataset_stats=None):
    """SmolVLA's pre/post-processor pipelines for a :class:`SmolVLAEvlaConfig` (module docstring)."""
    return make_smolvla_pre_post_processors(config, dataset_stats)


def observation_to_smolvla_input(obs: Mapping[str, Any], config) -> dict[str, Any]:
    """The pre-processor's input for one step: ``{key: (3, H, W) float32}`` for each of
    ``config.model_image_keys`` (from ``obs["image"]``, ``obs["event_frame"]`` or
    ``obs["overlay"]``), ``observation.state`` (6,) float32 and ``task`` (the instruction).

    Raises:
        ValueError: naming a missing field or a wrong shape or dtype.
    """
    out: dict[str, Any] = {
        key: to_tensor(observation_frame(obs, OBSERVATION_FIELD[key])) for key in config.model_image_keys
    }
    out[STATE_KEY] = observation_state(obs)
    out["task"] = str(obs.get("task", ""))
    return out
