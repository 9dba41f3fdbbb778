"""Input building and normalisation for :class:`~evla_sim.policies.evla.EvlaPolicy`.

Two stages, as in LeRobot 0.6.1's policies (``lerobot/policies/act/processor_act.py``):

1. :func:`observation_to_model_input`: one env observation (the dict of
   :func:`evla_sim.rollout.policy_input`, or the same fields read from a dataset frame) ->
   the model's unbatched tensors: frames resized to the configured size (OpenCV ``INTER_AREA``),
   the APS frame enhanced (:mod:`.enhance`) (:func:`observation_to_model_frames`, still uint8),
   then uint8 -> float32 in [0, 1], channels first; state float32. The one function used both to
   build training inputs and in the env; the training cache stores its uint8 stage and converts
   to float once, when it loads a batch.
2. :func:`make_evla_pre_post_processors`: LeRobot's processor pipelines (add batch dim ->
   device -> normalise state/action with the dataset's mean/std; unnormalise -> CPU), saved
   next to the weights as ``policy_preprocessor.json`` / ``policy_postprocessor.json`` plus
   their statistics, exactly as ``lerobot-train`` saves them.

The event frame itself is never built here: it comes from
:class:`evla_sim.events.EventFrameBuilder` (``obs["event_frame"]``; for overlay fusion
``obs["overlay"]`` = ``EventFrameBuilder.overlay``, Eqs. 4-5).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from evla_sim.features import IMAGE_KEY, OBSERVATION_FIELD, STATE_KEY
from evla_sim.policies.evla.configuration_evla import EvlaConfig
from evla_sim.policies.evla.enhance import enhance
from evla_sim.policies.evla.modeling_evla import EvlaPolicy
from evla_sim.policies.lerobot_checkpoint import load_pretrained_policy, load_processors, verify_weights
from evla_sim.policies.observation import observation_frame, observation_state, to_tensor


def resize_frame(frame: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W, 3) uint8 -> (height, width, 3) uint8 by pixel-area averaging (OpenCV INTER_AREA,
    the recommended interpolation for decimation)."""
    if frame.shape[:2] == (height, width):
        return frame
    return cv2.resize(np.ascontiguousarray(frame), (width, height), interpolation=cv2.INTER_AREA)


def observation_to_model_frames(obs: Mapping[str, Any], config: EvlaConfig) -> dict[str, np.ndarray]:
    """The model's image inputs for one step before the float conversion: ``{key:
    (image_height, image_width, 3) uint8}`` for each of ``config.image_keys``, each frame
    resized and the APS frame enhanced (module docstring, stage 1). ``obs`` as for
    :func:`observation_to_model_input`; ValueError naming a missing field or a wrong shape or
    dtype."""
    if not isinstance(obs, Mapping):
        raise ValueError(f"the observation must be a dict; got {type(obs).__name__}")
    image_shape = observation_frame(obs, "image").shape if "image" in obs or IMAGE_KEY in config.image_keys else None
    out: dict[str, np.ndarray] = {}
    for key in config.image_keys:
        frame = observation_frame(obs, OBSERVATION_FIELD[key], image_shape)
        frame = resize_frame(frame, config.image_height, config.image_width)
        out[key] = enhance(frame, config) if key == IMAGE_KEY else frame
    return out


def observation_to_model_input(obs: Mapping[str, Any], config: EvlaConfig) -> dict[str, torch.Tensor]:
    """The model's unbatched input for one step (module docstring, stage 1).

    Args:
        obs: ``image`` (H, W, 3) uint8 APS frame, ``state`` (6,) joints in LeRobot SO100 units,
            and what the fusion mode reads: ``event_frame`` (adapter, events) or ``overlay``
            (overlay), (H, W, 3) uint8 of the APS frame's size.
        config: the policy's :class:`EvlaConfig`.

    Returns:
        ``{key: (3, image_height, image_width) float32 in [0, 1]}`` for each of
        ``config.image_keys`` (:func:`observation_to_model_frames` as float) and
        ``observation.state``: (6,) float32 (not yet normalised); with ``config.tasks`` also
        ``task``, the observation's instruction (a string; LeRobot's pre-processor batches it).

    Raises:
        ValueError: naming a missing field or a wrong shape or dtype.
    """
    out: dict[str, torch.Tensor] = {k: to_tensor(f) for k, f in observation_to_model_frames(obs, config).items()}
    out[STATE_KEY] = observation_state(obs)
    if config.tasks:
        task = obs.get("task")
        if not isinstance(task, str):
            raise ValueError(
                f"the policy is conditioned on the instructions {config.tasks}: the observation needs 'task', the "
                f"instruction string (evla_sim.rollout.policy_input gives it); got {task!r}"
            )
        out["task"] = task
    return out


def make_evla_pre_post_processors(
    config: EvlaConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """The pre/post-processor pipelines (LeRobot's defaults, as for ACT): Rename -> AddBatchDim
    -> Device -> Normalize, and Unnormalize -> Device(cpu). ``dataset_stats``: LeRobot's
    ``{key: {"mean": ..., "std": ...}}`` for ``observation.state`` and ``action`` (images are
    IDENTITY-normalised)."""
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)


def save_evla_checkpoint(directory: str | Path, policy, preprocessor, postprocessor) -> Path:
    """Save a policy and its processors in one folder, LeRobot's ``pretrained_model`` layout
    (``config.json``, ``model.safetensors``, ``policy_preprocessor.json``, ...)."""
    directory = Path(directory)
    policy.save_pretrained(directory)
    preprocessor.save_pretrained(directory)
    postprocessor.save_pretrained(directory)
    return directory


def load_evla_checkpoint(directory: str | Path, device: str | None = None):
    """(policy, preprocessor, postprocessor) from a folder written by :func:`save_evla_checkpoint`
    (or by ``lerobot-train``), local files only. ``device``: where to run (None: the saved
    config's device, or what LeRobot falls back to when that one is absent here)."""
    directory = Path(directory)
    if not (directory / "config.json").is_file():
        raise ValueError(f"{str(directory)!r} is not an EvlaPolicy checkpoint folder (no config.json)")
    verify_weights(directory)
    policy = load_pretrained_policy(EvlaPolicy, directory)
    if device is not None:  # e.g. a checkpoint trained on CUDA, scored on a CPU-only machine
        policy.config.device = device
        policy.to(device)
    return (policy, *load_processors(directory, policy.config.device))
