"""An :class:`~evla_sim.policies.evla.EvlaPolicy` as an :class:`evla_sim.rollout.Policy`, and the
recipe factory :func:`make_evla_policy`: the shared chunked adapter
(:mod:`evla_sim.policies.chunked_rollout`: action queue, overlay from the raw events) with
:func:`~evla_sim.policies.evla.processor_evla.observation_to_model_input` as the model input.
"""

from __future__ import annotations

from typing import Any

from evla_sim.events.spec import EventFrameSpec
from evla_sim.policies.chunked_rollout import ChunkedRolloutPolicy, seeded, untrained_config_fields
from evla_sim.policies.evla.configuration_evla import EvlaConfig
from evla_sim.policies.evla.modeling_evla import EvlaPolicy
from evla_sim.policies.evla.processor_evla import (
    load_evla_checkpoint,
    make_evla_pre_post_processors,
    observation_to_model_input,
)


class EvlaRolloutPolicy(ChunkedRolloutPolicy):
    """:class:`~evla_sim.policies.chunked_rollout.ChunkedRolloutPolicy` with the small family's
    model input (:func:`~evla_sim.policies.evla.processor_evla.observation_to_model_input`)."""

    def model_input(self, obs: dict[str, Any]) -> dict[str, Any]:
        return observation_to_model_input(obs, self.policy.config)


CHECKPOINT_OPTIONS = ("device", "n_action_steps", "temporal_ensemble_coeff", "action_resolution")
"""The recipe options that apply to a trained checkpoint: how it executes, not what it learned."""


def make_evla_policy(env, event_frame: EventFrameSpec | None, checkpoint: str | None = None, **options):
    """A runnable EvlaPolicy for ``env`` (the recipe ``entry_point`` convention,
    ``factory(env=, event_frame=, **options)``; see :mod:`evla_sim.policies.recipes`).

    Args:
        env: an EVLA/* env (unused: the policy's inputs come with each observation).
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
            see :class:`EvlaConfig`) and ``action_resolution`` (round each action to a multiple
            of it; :class:`~evla_sim.policies.chunked_rollout.ChunkedRolloutPolicy`); without, ``random_weights`` (True, the default: the one
            allowed value) and :class:`EvlaConfig` fields (e.g. a tiny size). ``fusion``
            defaults to ``"image"`` when ``event_frame`` is None and to ``"adapter"`` otherwise;
            ``event_frame`` of the config follows ``event_frame``.
    """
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
        resolution = options.get("action_resolution")
    else:
        config = EvlaConfig(**untrained_config_fields("make_evla_policy", options, event_frame))
        policy = seeded(EvlaPolicy, config)
        pre, post = make_evla_pre_post_processors(config, dataset_stats=None)
        resolution = None
    return EvlaRolloutPolicy(policy, pre, post, event_frame, resolution)
