"""Small LeRobot checkpoints for tests (not a test module)."""

from pathlib import Path


def tiny_act_checkpoint(folder: Path, legacy_events_index: bool = False) -> None:
    """ACT on the APS camera and the state, 86x64, 3 training steps on random data;
    ``legacy_events_index``: also on ``observation.events_index``, as ``lerobot-train`` made it on
    a format 2 evla-sim dataset (a STATE input of shape (2,))."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.act.processor_act import make_act_pre_post_processors

    image = "observation.images.wrist"
    config = ACTConfig(
        pretrained_backbone_weights=None,  # the default downloads ResNet-18 weights
        dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1, n_decoder_layers=1,
        chunk_size=4, n_action_steps=4, use_vae=False, device="cpu",
        input_features={
            image: PolicyFeature(FeatureType.VISUAL, (3, 64, 86)),
            "observation.state": PolicyFeature(FeatureType.STATE, (6,)),
            **({"observation.events_index": PolicyFeature(FeatureType.STATE, (2,))} if legacy_events_index else {}),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (6,))},
    )  # fmt: skip
    stats = {
        "observation.state": {"mean": torch.zeros(6), "std": torch.full((6,), 30.0)},
        "action": {"mean": torch.zeros(6), "std": torch.full((6,), 30.0)},
        image: {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 0.25)},
    }
    if legacy_events_index:
        stats["observation.events_index"] = {"mean": torch.full((2,), 1e5), "std": torch.full((2,), 1e5)}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        policy = ACTPolicy(config)
    pre, post = make_act_pre_post_processors(config, stats)
    g = torch.Generator().manual_seed(0)
    batch = pre(
        {
            image: torch.rand(2, 3, 64, 86, generator=g),
            "observation.state": torch.randn(2, 6, generator=g),
            "action": torch.randn(2, 4, 6, generator=g),
            "action_is_pad": torch.zeros(2, 4, dtype=torch.bool),
            **({"observation.events_index": torch.tensor([[0, 900], [900, 2000]])} if legacy_events_index else {}),
        }
    )
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-4)
    policy.train()
    for _ in range(3):
        loss, _ = policy.forward(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    for part in (policy, pre, post):
        part.save_pretrained(folder)
