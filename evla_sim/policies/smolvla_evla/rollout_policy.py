"""A :class:`~evla_sim.policies.smolvla_evla.SmolVLAEvlaPolicy` as an
:class:`evla_sim.rollout.Policy`, and the recipe factory :func:`make_smolvla_evla_policy`.

The shared chunked adapter (:class:`~evla_sim.policies.chunked_rollout.ChunkedRolloutPolicy`:
action queue, overlay from the rollout's event window) with SmolVLA's input:
:func:`~evla_sim.policies.smolvla_evla.processor_smolvla_evla.observation_to_smolvla_input`
(frames at the camera's size plus the task string, tokenised by the pre-processor).
"""

from __future__ import annotations

from typing import Any

from evla_sim.events.spec import EventFrameSpec
from evla_sim.policies.chunked_rollout import ChunkedRolloutPolicy, seeded, untrained_config_fields
from evla_sim.policies.lerobot_checkpoint import load_lerobot_checkpoint
from evla_sim.policies.smolvla_evla.configuration_smolvla_evla import SmolVLAEvlaConfig
from evla_sim.policies.smolvla_evla.modeling_smolvla_evla import SmolVLAEvlaPolicy
from evla_sim.policies.smolvla_evla.processor_smolvla_evla import (
    make_smolvla_evla_pre_post_processors,
    observation_to_smolvla_input,
)


class SmolVLAEvlaRolloutPolicy(ChunkedRolloutPolicy):
    """:class:`ChunkedRolloutPolicy` with SmolVLA's model input (module docstring)."""

    def model_input(self, obs: dict[str, Any]) -> dict[str, Any]:
        return observation_to_smolvla_input(obs, self.policy.config)


def make_smolvla_evla_policy(env, event_frame: EventFrameSpec | None, checkpoint: str | None = None, **options):
    """A runnable SmolVLAEvlaPolicy for ``env`` (the recipe ``entry_point`` convention).

    Args:
        env: an EVLA/* env.
        event_frame: the event input's spec; None for ``fusion="image"``.
        checkpoint: a ``save_pretrained`` folder with its processors (``lerobot-train``'s
            ``pretrained_model``); None builds an untrained policy from ``options``
            (:class:`SmolVLAEvlaConfig` fields; ``vlm_model_name`` must then name a local folder
            offline, e.g. :func:`~evla_sim.policies.smolvla_evla.tiny_vlm.write_tiny_smolvlm`'s);
            a recipe must then ask for it with the option ``"random_weights": true``
            (:data:`evla_sim.policies.recipes.LEARNED_FACTORIES`).
        options: with a checkpoint only ``device``; without, ``random_weights`` (True, the
            default: the one allowed value) and :class:`SmolVLAEvlaConfig` fields.
    """
    if checkpoint is not None:
        extra = sorted(set(options) - {"device"})
        if extra:
            raise ValueError(f"make_smolvla_evla_policy with a checkpoint takes only 'device'; got {extra}")
        policy, pre, post = load_lerobot_checkpoint(checkpoint, device=options.get("device"))
    else:
        config = SmolVLAEvlaConfig(**untrained_config_fields("make_smolvla_evla_policy", options, event_frame))
        policy = seeded(SmolVLAEvlaPolicy, config)
        pre, post = make_smolvla_evla_pre_post_processors(config, dataset_stats=None)
    return SmolVLAEvlaRolloutPolicy(policy, pre, post, event_frame)
