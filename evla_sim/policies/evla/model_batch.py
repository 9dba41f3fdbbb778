"""The model batch of :class:`~evla_sim.policies.evla.EvlaPolicy`: its check (keys, shapes,
instructions), the current frame of LeRobot's stacked history, and the per-sample replacement of
an input (the image and event dropout). Shapes as in :mod:`evla_sim.policies.evla.modeling_evla`.
"""

from __future__ import annotations

import torch
from torch import Tensor

from evla_sim.policies.evla.config_checks import task_indices
from evla_sim.policies.evla.configuration_evla import ACTION_DIM, ACTION_KEY, STATE_DIM, STATE_KEY, EvlaConfig


def check_batch(batch: dict, config: EvlaConfig, with_action: bool) -> int:
    """Validate a model batch; returns the batch size. ValueError naming the key and shape."""
    if not isinstance(batch, dict):
        raise ValueError(f"the batch must be a dict of tensors; got {type(batch).__name__}")
    expected = {key: (3, config.image_height, config.image_width) for key in config.image_keys}
    expected[STATE_KEY] = (2, STATE_DIM) if config.motion_steps else (STATE_DIM,)
    if with_action:
        expected[ACTION_KEY] = (config.chunk_size, ACTION_DIM)
    size = None
    for key, shape in expected.items():
        if key not in batch:
            raise ValueError(f"the batch lacks {key!r} (fusion={config.fusion!r}; keys: {sorted(batch)})")
        value = batch[key]
        if not isinstance(value, Tensor) or value.ndim != len(shape) + 1 or tuple(value.shape[1:]) != shape:
            got = tuple(value.shape) if isinstance(value, Tensor) else type(value).__name__
            raise ValueError(f"batch {key!r} must have shape (B, {', '.join(map(str, shape))}); got {got}")
        if size is None:
            size = value.shape[0]
        elif value.shape[0] != size:
            raise ValueError(f"batch {key!r} has batch size {value.shape[0]}, the others {size}")
    if config.tasks:
        if "task" not in batch:
            raise ValueError(
                f"the batch lacks 'task': the policy is conditioned on the instructions {config.tasks} "
                "(EvlaConfig.tasks)"
            )
        task_indices(config.tasks, batch["task"], int(size))
    return int(size)


def current_frames(batch: dict, config: EvlaConfig) -> dict:
    """``batch`` with each image input at its current frame: LeRobot's dataset, given
    ``observation_delta_indices`` for the motion input, returns every observation key with its
    history (B, 2, 3, H, W); the model reads the images' last frame only."""
    stacked = [k for k in config.image_keys if isinstance(batch.get(k), Tensor) and batch[k].ndim == 5]
    if not stacked:
        return batch
    batch = dict(batch)
    for key in stacked:
        batch[key] = batch[key][:, -1]
    return batch


def replace_samples(inputs: Tensor, replacement, mask: Tensor, key: str, replacement_key: str) -> Tensor:
    """``inputs`` (B, C, H, W) with the samples of the (B,) bool ``mask`` taken from
    ``replacement``, which must have ``inputs``' shape (ValueError naming both keys)."""
    if not isinstance(replacement, Tensor) or replacement.shape != inputs.shape:
        got = tuple(replacement.shape) if isinstance(replacement, Tensor) else type(replacement).__name__
        raise ValueError(f"batch {replacement_key!r} must have the shape of {key!r}, {tuple(inputs.shape)}; got {got}")
    where = mask.to(inputs.device)[:, None, None, None]
    return torch.where(where, replacement.to(device=inputs.device, dtype=inputs.dtype), inputs)
