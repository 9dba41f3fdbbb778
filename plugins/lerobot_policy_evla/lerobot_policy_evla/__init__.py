"""LeRobot policy plugin for evla-sim (imported by LeRobot's plugin discovery, see pyproject.toml).

Registers every policy type of evla-sim's registry of families (:mod:`evla_sim.policies.families`:
``"evla"``, ``"smolvla_evla"``), so ``lerobot-train --policy.type=evla --dataset.repo_id=...
--dataset.root=DATA`` trains them on an evla-sim dataset. LeRobot finds each type's
``modeling_*`` and ``processor_*`` modules next to its configuration module.
"""

from evla_sim.policies.families import FAMILIES, register

for _type in FAMILIES:
    register(_type)
