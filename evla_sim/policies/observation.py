"""An evla-sim observation (the dict of :func:`evla_sim.rollout.policy_input`) read into model
tensors, checked on the way: the pieces every policy family's input building shares."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from evla_sim.robot import MOTOR_NAMES


def observation_frame(obs: Mapping[str, Any], name: str, like: tuple[int, ...] | None = None) -> np.ndarray:
    """``obs[name]`` as an (H, W, 3) uint8 frame, of shape ``like`` when given (the APS frame's).

    Raises:
        ValueError: naming a missing field, or a wrong shape or dtype.
    """
    if name not in obs:
        raise ValueError(f"the observation lacks {name!r} (keys: {sorted(obs)})")
    a = np.asarray(obs[name])
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"observation {name!r} must be an (H, W, 3) uint8 frame; got shape {a.shape} dtype {a.dtype}")
    if like is not None and a.shape != like:
        raise ValueError(f"observation {name!r} has shape {a.shape} but the APS image has {like}")
    return a


def observation_state(obs: Mapping[str, Any]) -> torch.Tensor:
    """``obs["state"]``: (6,) float32 joint positions in LeRobot SO100 units (ValueError naming
    a missing field or a wrong shape)."""
    if "state" not in obs:
        raise ValueError(f"the observation lacks 'state' (keys: {sorted(obs)})")
    state = np.asarray(obs["state"], dtype=np.float32)
    if state.shape != (len(MOTOR_NAMES),):
        raise ValueError(f"observation 'state' must have shape ({len(MOTOR_NAMES)},); got {state.shape}")
    return torch.from_numpy(state.copy())


def to_tensor(frame: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(frame.transpose(2, 0, 1))).float().div_(255.0)
