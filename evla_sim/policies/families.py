"""The policy families evla-sim builds itself, one entry per LeRobot policy ``type``: where the
family registers its config and policy classes with LeRobot, and the recipe factory that makes
a runnable policy of it. Every other LeRobot type (ACT, Diffusion, SmolVLA, ...) runs through
the generic adapter of :mod:`evla_sim.policies.checkpoint_policy`.

The registry holds module paths, not imports: it sits under the families, so a family may use
the shared checkpoint loading (:mod:`evla_sim.policies.lerobot_checkpoint`) without an import
circle, and a new family is one entry here (CONTRIBUTING.md, "Add a policy family").

A factory is called as ``factory(env, event_frame, checkpoint=None, **options)`` (the recipe
``entry_point`` convention of :mod:`evla_sim.policies.recipes`): ``checkpoint`` None builds an
untrained policy with random weights, which a recipe must ask for (``"random_weights": true``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class PolicyFamily:
    """``type``: the LeRobot config type name (``config.json``'s ``"type"``); ``package``: the
    module whose import registers the type with LeRobot; ``factory``: ``"module:function"``."""

    type: str
    package: str
    factory: str


FAMILIES: dict[str, PolicyFamily] = {
    f.type: f
    for f in (
        PolicyFamily("evla", "evla_sim.policies.evla", "evla_sim.policies.evla.rollout_policy:make_evla_policy"),
        PolicyFamily(
            "smolvla_evla",
            "evla_sim.policies.smolvla_evla",
            "evla_sim.policies.smolvla_evla.rollout_policy:make_smolvla_evla_policy",
        ),
    )
}

LEARNED_FACTORIES = tuple(f.factory for f in FAMILIES.values())
"""The families' recipe entry points."""


def register(policy_type: str) -> PolicyFamily | None:
    """Import the family of ``policy_type`` so that LeRobot knows its config and policy classes;
    its :class:`PolicyFamily`, or None for a type evla-sim does not define (LeRobot's own, whose
    configs ``lerobot.policies`` registers on import: without it a fresh process knows none)."""
    family = FAMILIES.get(policy_type)
    importlib.import_module(family.package if family is not None else "lerobot.policies")
    return family


def load_factory(entry_point: str) -> Callable:
    """The callable named by ``"package.module:function"`` (ImportError, AttributeError as raised)."""
    module, _, attr = entry_point.partition(":")
    return getattr(importlib.import_module(module), attr)
