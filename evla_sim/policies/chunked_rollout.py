"""The env side of the learned families: a LeRobot policy that predicts action chunks, as an
:class:`evla_sim.rollout.Policy`, and the shared handling of a recipe without a checkpoint.

Per control step: the observation (``run_episode``'s :func:`~evla_sim.rollout.policy_input`)
-> the family's ``model_input`` -> the pre-processor (batch dim, normalisation) ->
``policy.select_action`` (a new chunk only when the queue is empty) -> the post-processor
(unnormalise) -> float32 (6,) joint targets in LeRobot SO100 units.

Overlay fusion (Eqs. 4-5) needs the raw events of the window, not the event representation:
this adapter keeps its own :class:`~evla_sim.events.EventFrameBuilder` for the policy's spec,
appends every step's ``obs["events"]`` (it is called once per observation, as ``run_episode``
calls it) and puts ``EventFrameBuilder.overlay(obs["image"], t_us)`` in ``obs["overlay"]``, with
``t_us`` the env's clock (``env.unwrapped.time_us``, the ``info["t_us"]`` of the step). Training
builds the same image from a dataset's raw-event side file through the same builder.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from evla_sim.events.spec import EventFrameBuilder, EventFrameSpec
from evla_sim.features import ACTION_KEY


class ChunkedRolloutPolicy:
    """The :class:`evla_sim.rollout.Policy` around a chunk-predicting policy and its processors
    (module docstring); a family subclasses it with its :meth:`model_input`.

    Args:
        policy, preprocessor, postprocessor: a policy with ``config.fusion``, ``reset()``,
            ``queued_actions`` and ``select_action``, and its LeRobot processor pipelines.
        event_frame: the spec of the event input to read (None exactly for ``fusion="image"``);
            may differ from the checkpoint's (a benchmark variant changes the window or the
            representation).
        sensor: (height, width, bayer) of the camera; needed for overlay fusion.
        clock: returns the current time in microseconds; needed for overlay fusion.
    """

    done = False

    def __init__(
        self,
        policy,
        preprocessor,
        postprocessor,
        event_frame: EventFrameSpec | None,
        sensor: tuple[int, int, bool] | None = None,
        clock: Callable[[], int] | None = None,
    ):
        fusion = policy.config.fusion
        if (event_frame is None) != (fusion == "image"):
            raise ValueError(
                f"a policy with fusion={fusion!r} reads "
                f"{'no event frame' if fusion == 'image' else 'an event frame'}; got event_frame={event_frame!r}"
            )
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.event_frame = event_frame
        self._overlay = None
        if fusion == "overlay":
            if sensor is None or clock is None:
                raise ValueError("overlay fusion needs the sensor (height, width, bayer) and the env clock")
            self._overlay = EventFrameBuilder(event_frame, *sensor)
            self._clock = clock
        self.policy.eval()
        self.reset()

    def reset(self) -> None:
        self.policy.reset()
        if self._overlay is not None:
            self._overlay.reset()

    @property
    def queued_actions(self) -> int:
        return self.policy.queued_actions

    def replan(self) -> None:
        """Drop the queued actions (the event window is kept): the next call predicts a new chunk."""
        self.policy.reset()

    @property
    def fusion(self) -> str:
        return self.policy.config.fusion

    @property
    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.policy.parameters())

    def model_input(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The pre-processor's input for one observation (with ``obs["overlay"]`` already set
        for overlay fusion): the family's own input building."""
        raise NotImplementedError

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        if self._overlay is not None:
            if "events" not in obs:
                raise ValueError(f"overlay fusion needs the observation's 'events' (keys: {sorted(obs)})")
            self._overlay.append(obs["events"])
        if self.policy.queued_actions == 0:
            if self._overlay is not None:
                obs = dict(obs)
                obs["overlay"] = self._overlay.overlay(np.asarray(obs["image"]), int(self._clock()))
            batch = self.preprocessor(self.model_input(obs))
            action = self.postprocessor(self.policy.select_action(batch))
        else:
            action = self.postprocessor(self.policy.select_action({}))
        if isinstance(action, dict):
            action = action[ACTION_KEY]
        return np.asarray(action, dtype=np.float32).reshape(-1)


def untrained_config_fields(factory: str, options: dict, event_frame: EventFrameSpec | None) -> dict:
    """The config fields of an untrained policy from a recipe's ``options`` (no checkpoint):
    ``random_weights`` must be True (the default, the one allowed value); ``fusion`` defaults to
    ``"image"`` without an event frame and to ``"adapter"`` with one; the config's
    ``event_frame`` follows ``event_frame``; ``device`` defaults to the CPU.

    Raises:
        ValueError: naming ``factory`` and the bad ``random_weights``.
    """
    options = dict(options)
    random_weights = options.pop("random_weights", True)
    if random_weights is not True:
        raise ValueError(
            f"{factory} without a checkpoint builds an untrained policy (random weights): "
            f"random_weights must be True, or give a checkpoint; got random_weights={random_weights!r}"
        )
    options.setdefault("fusion", "image" if event_frame is None else "adapter")
    if event_frame is not None:
        options.setdefault("event_frame", event_frame.to_dict())
    options.setdefault("device", "cpu")
    return options


def seeded(policy_class, config):
    """``policy_class(config)`` with its weights drawn under ``config.seed`` (torch's global
    generator is left as it was)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        return policy_class(config)
