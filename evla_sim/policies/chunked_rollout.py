"""The env side of the learned families: a LeRobot policy that predicts action chunks, as an
:class:`evla_sim.rollout.Policy`, and the shared handling of a recipe without a checkpoint.

Per control step: the observation (``run_episode``'s :func:`~evla_sim.rollout.policy_input`)
-> the family's ``model_input`` -> the pre-processor (batch dim, normalisation) ->
``policy.select_action`` (a new chunk only when the queue is empty) -> the post-processor
(unnormalise) -> float32 (6,) joint targets in LeRobot SO100 units. Between chunks a policy
that reads the state at every step (``reads_state_every_step``: the motion input's history)
gets the pre-processed state alone.

Overlay fusion (Eqs. 4-5) needs the raw events of the window, not the event representation:
the adapter puts ``obs["event_window"].overlay(obs["image"])`` in ``obs["overlay"]``, from the
episode's one event window that :func:`~evla_sim.rollout.run_episode` owns
(:class:`~evla_sim.rollout.EventWindowView`). Training builds the same image from a dataset's
raw-event side file through the same :class:`~evla_sim.events.EventFrameBuilder`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from evla_sim.events.spec import EventFrameSpec
from evla_sim.features import ACTION_KEY, STATE_KEY
from evla_sim.policies.observation import observation_state
from evla_sim.values import finite_number


class ChunkedRolloutPolicy:
    """The :class:`evla_sim.rollout.Policy` around a chunk-predicting policy and its processors
    (module docstring); a family subclasses it with its :meth:`model_input`.

    Args:
        policy, preprocessor, postprocessor: a policy with ``config.fusion``, ``reset()``,
            ``queued_actions`` and ``select_action``, and its LeRobot processor pipelines.
        event_frame: the spec of the event input to read (None exactly for ``fusion="image"``);
            may differ from the checkpoint's (a benchmark variant changes the window or the
            representation).
        action_resolution: round every action value to a multiple of this (> 0, LeRobot SO100
            units: degrees for the arm joints, 0-100 for the gripper); None: as predicted.
            Rounding far below the servo's resolution (the STS3215's 360 / 4096 = 0.088 degree
            per encoder step) does not change what the arm can do, and it absorbs the last-bit
            differences between torch's CPU kernel levels, so runs on machines with other
            instruction sets stay identical in most episodes.
    """

    done = False

    def __init__(
        self,
        policy,
        preprocessor,
        postprocessor,
        event_frame: EventFrameSpec | None,
        action_resolution: float | None = None,
    ):
        fusion = policy.config.fusion
        if (event_frame is None) != (fusion == "image"):
            raise ValueError(
                f"a policy with fusion={fusion!r} reads "
                f"{'no event frame' if fusion == 'image' else 'an event frame'}; got event_frame={event_frame!r}"
            )
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.event_frame = event_frame
        self.action_resolution = (
            None if action_resolution is None else finite_number("action_resolution", action_resolution, positive=True)
        )
        self.policy.eval()
        self.reset()

    def reset(self) -> None:
        self.policy.reset()

    @property
    def queued_actions(self) -> int:
        return self.policy.queued_actions

    @property
    def reads_observation(self) -> bool:
        """Whether the next call reads its observation: only when it predicts a new chunk (the
        queue is empty); between chunks it returns a queued action."""
        return self.policy.queued_actions == 0

    def replan(self) -> None:
        """Drop the queued actions: the next call predicts a new chunk (the policy's
        ``drop_queued_actions`` where it has one, which keeps what else it remembers of the
        episode, such as the motion input's state history; else its ``reset``)."""
        getattr(self.policy, "drop_queued_actions", self.policy.reset)()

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
        if self.policy.queued_actions == 0:
            if self.fusion == "overlay":
                window = obs.get("event_window")
                if window is None:
                    raise ValueError(
                        "overlay fusion paints the step's event window over the APS frame: the observation needs "
                        f"'event_window' (evla_sim.rollout.run_episode gives it; keys: {sorted(obs)})"
                    )
                obs = dict(obs)
                obs["overlay"] = window.overlay(np.asarray(obs["image"]))
            batch = self.preprocessor(self.model_input(obs))
            action = self.postprocessor(self.policy.select_action(batch))
        elif getattr(self.policy, "reads_state_every_step", False):  # the motion input's history
            action = self.postprocessor(
                self.policy.select_action(self.preprocessor({STATE_KEY: observation_state(obs)}))
            )
        else:
            action = self.postprocessor(self.policy.select_action({}))
        if isinstance(action, dict):
            action = action[ACTION_KEY]
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        if self.action_resolution is not None:
            action = (np.round(action / self.action_resolution) * self.action_resolution).astype(np.float32)
        return action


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
