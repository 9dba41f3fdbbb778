"""An :class:`~evla_sim.policies.evla.EvlaPolicy` as an :class:`evla_sim.rollout.Policy`, and the
recipe factory :func:`make_evla_policy`.

Per control step: the observation (``run_episode``'s :func:`~evla_sim.rollout.policy_input`)
-> :func:`~evla_sim.policies.evla.processor_evla.observation_to_model_input` -> the
pre-processor (batch dim, normalisation) -> ``EvlaPolicy.select_action`` (a new 40-step chunk
only when the queue is empty) -> the post-processor (unnormalise) -> float32 (6,) joint targets
in LeRobot SO100 units.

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
from evla_sim.policies.evla.configuration_evla import ACTION_KEY, EvlaConfig
from evla_sim.policies.evla.modeling_evla import EvlaPolicy
from evla_sim.policies.evla.processor_evla import (
    load_evla_checkpoint,
    make_evla_pre_post_processors,
    observation_to_model_input,
)


class EvlaRolloutPolicy:
    """The :class:`evla_sim.rollout.Policy` around an EvlaPolicy and its processors.

    Args:
        policy, preprocessor, postprocessor: from :func:`load_evla_checkpoint` or
            :func:`make_evla_pre_post_processors`.
        event_frame: the spec of the event input to read (None exactly for ``fusion="image"``);
            may differ from the checkpoint's (a benchmark variant changes the window or the
            representation).
        sensor: (height, width, bayer) of the camera; needed for overlay fusion.
        clock: returns the current time in microseconds; needed for overlay fusion.
    """

    done = False

    def __init__(
        self,
        policy: EvlaPolicy,
        preprocessor,
        postprocessor,
        event_frame: EventFrameSpec | None,
        sensor: tuple[int, int, bool] | None = None,
        clock: Callable[[], int] | None = None,
    ):
        fusion = policy.config.fusion
        if (event_frame is None) != (fusion == "image"):
            raise ValueError(
                f"an EvlaPolicy with fusion={fusion!r} reads "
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
        for overlay fusion); a subclass for another policy family overrides it."""
        return observation_to_model_input(obs, self.policy.config)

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


CHECKPOINT_OPTIONS = ("device", "n_action_steps", "temporal_ensemble_coeff")
"""The recipe options that apply to a trained checkpoint: how it executes, not what it learned."""


def make_evla_policy(env, event_frame: EventFrameSpec | None, checkpoint: str | None = None, **options):
    """A runnable EvlaPolicy for ``env`` (the recipe ``entry_point`` convention,
    ``factory(env=, event_frame=, **options)``; see :mod:`evla_sim.policies.recipes`).

    Args:
        env: an EVLA/* env (its ``unwrapped.sensor_config`` and clock serve overlay fusion).
        event_frame: the spec of the event input (the recipe's, with a benchmark variant's
            changes); None for an image-only policy.
        checkpoint: a folder of :func:`~evla_sim.policies.evla.processor_evla.save_evla_checkpoint`;
            None builds an untrained policy (random weights, seeded by ``seed``, identity
            normalisation), for smoke tests: a recipe must then ask for it with the option
            ``"random_weights": true`` (:data:`evla_sim.policies.recipes.LEARNED_FACTORIES`).
        options: with a checkpoint only :data:`CHECKPOINT_OPTIONS`: ``device``,
            ``n_action_steps`` (actions executed from each predicted chunk before the next is
            predicted, 1 ... ``chunk_size``; default: the checkpoint's) and
            ``temporal_ensemble_coeff`` (ACT's temporal ensembling, with ``n_action_steps`` 1;
            see :class:`EvlaConfig`); without, ``random_weights`` (True, the default: the one
            allowed value) and :class:`EvlaConfig` fields (e.g. a tiny size). ``fusion``
            defaults to ``"image"`` when ``event_frame`` is None and to ``"adapter"`` otherwise;
            ``event_frame`` of the config follows ``event_frame``.
    """
    cfg = env.unwrapped.sensor_config
    if checkpoint is not None:
        extra = sorted(set(options) - set(CHECKPOINT_OPTIONS))
        if extra:
            raise ValueError(
                f"make_evla_policy with a checkpoint takes only {', '.join(map(repr, CHECKPOINT_OPTIONS))} as "
                f"options; got {extra}"
            )
        policy, pre, post = load_evla_checkpoint(checkpoint, device=options.get("device"))
        if "n_action_steps" in options:
            n = options["n_action_steps"]
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= policy.config.chunk_size:
                raise ValueError(
                    f"n_action_steps must be an integer in 1 ... {policy.config.chunk_size} (the checkpoint's "
                    f"chunk_size); got {n!r}"
                )
            policy.config.n_action_steps = n
        if "temporal_ensemble_coeff" in options:
            coeff = options["temporal_ensemble_coeff"]
            if coeff is not None and (isinstance(coeff, bool) or not isinstance(coeff, (int, float))):
                raise ValueError(f"temporal_ensemble_coeff must be None or a number; got {coeff!r}")
            if coeff is not None and policy.config.n_action_steps != 1:
                raise ValueError(
                    f"temporal_ensemble_coeff={coeff!r} needs n_action_steps=1 (a chunk every step); the policy "
                    f"executes {policy.config.n_action_steps} (give the option n_action_steps: 1 too)"
                )
            policy.config.temporal_ensemble_coeff = None if coeff is None else float(coeff)
        policy.reset()
    else:
        options = dict(options)
        random_weights = options.pop("random_weights", True)
        if random_weights is not True:
            raise ValueError(
                "make_evla_policy without a checkpoint builds an untrained policy (random weights): "
                f"random_weights must be True, or give a checkpoint; got random_weights={random_weights!r}"
            )
        options.setdefault("fusion", "image" if event_frame is None else "adapter")
        if event_frame is not None:
            options.setdefault("event_frame", event_frame.to_dict())
        options.setdefault("device", "cpu")
        config = EvlaConfig(**options)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            policy = EvlaPolicy(config)
        pre, post = make_evla_pre_post_processors(config, dataset_stats=None)
    return EvlaRolloutPolicy(
        policy,
        pre,
        post,
        event_frame,
        sensor=(cfg.height, cfg.width, cfg.bayer),
        clock=lambda: env.unwrapped.time_us,
    )
