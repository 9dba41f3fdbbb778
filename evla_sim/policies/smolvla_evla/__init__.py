"""E-VLA on LeRobot's SmolVLA: the hierarchical event adapter inside SmolVLM's SigLIP tower
(after layers 3, 6, 9, 12), the overlay variant and the image-only baseline, policy type
``"smolvla_evla"``.

Needs the ``smolvla`` and ``train`` extras (LeRobot's SmolVLA, transformers, timm); the parent
package does not import this one.

    from evla_sim.policies.smolvla_evla import SmolVLAEvlaConfig, SmolVLAEvlaPolicy
    from evla_sim.policies.smolvla_evla.tiny_vlm import tiny_smolvla_options, write_tiny_smolvlm
    policy = SmolVLAEvlaPolicy(SmolVLAEvlaConfig(**tiny_smolvla_options(write_tiny_smolvlm("tiny"))))

Modules: :mod:`.configuration_smolvla_evla`, :mod:`.modeling_smolvla_evla`,
:mod:`.processor_smolvla_evla`, :mod:`.rollout_policy` (the evla_sim Policy and the recipe
factory), :mod:`.tiny_vlm` (an offline, random SmolVLM-style folder).
"""

from evla_sim.policies.smolvla_evla.configuration_smolvla_evla import SmolVLAEvlaConfig
from evla_sim.policies.smolvla_evla.modeling_smolvla_evla import SmolVLAEvlaPolicy

__all__ = ["SmolVLAEvlaConfig", "SmolVLAEvlaPolicy"]
