"""LeRobot policy plugin for evla-sim (imported by LeRobot's plugin discovery, see pyproject.toml).

Registers the policy types ``"evla"`` (:mod:`evla_sim.policies.evla`) and ``"smolvla_evla"``
(:mod:`evla_sim.policies.smolvla_evla`), so ``lerobot-train --policy.type=evla
--dataset.repo_id=... --dataset.root=DATA`` trains them on an evla-sim dataset. LeRobot finds
each type's ``modeling_*`` and ``processor_*`` modules next to its configuration module.
"""

import evla_sim.policies.evla  # registers "evla"
import evla_sim.policies.smolvla_evla  # noqa: F401  (registers "smolvla_evla")
