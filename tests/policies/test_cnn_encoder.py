"""The CNN encoder of the E-VLA family (``EvlaConfig.encoder="cnn"``): its shapes and readouts,
the adapter equal to the image encoder at initialisation, training signal for every fusion mode,
a checkpoint round trip, the parameter budget at the study's size, and bad config values."""

import re

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("lerobot")

from evla_sim.policies.evla import EvlaConfig, EvlaPolicy
from evla_sim.policies.evla.cnn_encoder import SpatialSoftmax
from evla_sim.policies.evla.configuration_evla import ACTION_KEY, EVENT_FRAME_KEY, IMAGE_KEY, STATE_KEY
from evla_sim.policies.evla.processor_evla import (
    load_evla_checkpoint,
    make_evla_pre_post_processors,
    save_evla_checkpoint,
)

TINY = {
    "encoder": "cnn", "cnn_channels": [8, 16, 16], "image_height": 24, "image_width": 32,
    "chunk_size": 4, "n_action_steps": 4, "head_hidden_dim": 32, "token_dim": 4, "device": "cpu",
}  # fmt: skip
B = 3
FUSIONS = ("image", "overlay", "adapter", "events")

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny(fusion="image", **changes):
    return EvlaConfig(fusion=fusion, **{**TINY, **changes})


def make(config, seed=0):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return EvlaPolicy(config)


def batch_for(config, seed=0):
    g = torch.Generator().manual_seed(seed)
    out = {k: torch.rand(B, 3, config.image_height, config.image_width, generator=g) for k in config.image_keys}
    out[STATE_KEY] = torch.randn(B, 6, generator=g)
    out[ACTION_KEY] = torch.randn(B, config.chunk_size, 6, generator=g)
    return out


@pytest.mark.parametrize("pooling, want", [("flatten", 4 * 3 * 4), ("spatial_softmax", 2 * 4), ("mean", 16)])
def test_each_readout_gives_its_feature_size(pooling, want):
    """Three stages: total stride 8, so 24x32 input gives a 3x4 map of the last width (16)."""
    policy = make(tiny(pooling=pooling))
    encoder = policy.model.encoder
    assert encoder.feature_dim == want
    assert encoder(torch.rand(B, 3, 24, 32)).shape == (B, want)
    assert policy.predict_action_chunk(batch_for(policy.config)).shape == (B, 4, 6)


def test_spatial_softmax_finds_a_peak():
    """A single hot pixel gives its own coordinates in [-1, 1] (x left to right, y top to bottom)."""
    maps = torch.full((1, 2, 3, 5), -50.0)
    maps[0, 0, 0, 4] = 50.0  # top right
    maps[0, 1, 2, 0] = 50.0  # bottom left
    xy = SpatialSoftmax(3, 5)(maps).view(2, 2)
    assert torch.allclose(xy, torch.tensor([[1.0, -1.0], [-1.0, 1.0]]), atol=1e-4)


@pytest.mark.parametrize("cnn_fuse", ["linear", "mlp"])
def test_the_cnn_adapter_equals_the_cnn_image_encoder_at_initialisation(cnn_fuse):
    image_only, adapter = make(tiny("image"), seed=1), make(tiny("adapter", cnn_fuse=cnn_fuse), seed=2)
    missing, unexpected = adapter.model.encoder.load_state_dict(image_only.model.encoder.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith(("event_stages.", "fuse.")) for k in missing)
    batch = batch_for(adapter.config)
    image_only.eval(), adapter.eval()
    with torch.no_grad():
        expected = image_only.model.encoder(batch[IMAGE_KEY])
        got = adapter.model.encoder(batch[IMAGE_KEY], batch[EVENT_FRAME_KEY])
        other = adapter.model.encoder(batch[IMAGE_KEY], torch.rand_like(batch[EVENT_FRAME_KEY]))
    assert torch.equal(got, expected) and torch.equal(other, expected)


@pytest.mark.parametrize("cnn_fuse", ["linear", "mlp"])
def test_after_training_the_cnn_adapter_reads_the_events(cnn_fuse):
    policy = make(tiny("adapter", cnn_fuse=cnn_fuse))
    policy.train()
    batch = batch_for(policy.config)
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=5e-3)
    for _ in range(5):
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    with torch.no_grad():
        a = policy.model.encoder(batch[IMAGE_KEY], batch[EVENT_FRAME_KEY])
        b = policy.model.encoder(batch[IMAGE_KEY], torch.zeros_like(batch[EVENT_FRAME_KEY]))
    assert not torch.allclose(a, b)


@pytest.mark.parametrize("fusion", FUSIONS)
def test_the_loss_falls_for_every_fusion_mode(fusion):
    policy = make(tiny(fusion))
    policy.train()
    batch = batch_for(policy.config)
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=5e-3)
    losses = []
    for _ in range(20):
        loss, info = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(info["l1_loss"])
    assert losses[-1] < 0.8 * losses[0] and np.mean(losses[-5:]) < np.mean(losses[:5]), losses


def test_the_events_stage_trains_only_the_event_branch_and_the_fusion():
    policy = make(tiny("adapter", train_stage="events"))
    encoder = policy.model.encoder
    trainable = {id(p) for p in policy.get_optim_params()}
    adapter = {id(p) for p in (*encoder.event_stages.parameters(), *encoder.fuse.parameters())}
    assert adapter and trainable == adapter
    frozen = [*encoder.stem.parameters(), *encoder.stages.parameters(), *policy.model.head.parameters()]
    assert frozen and not any(p.requires_grad for p in frozen)


def test_a_cnn_checkpoint_round_trips(tmp_path):
    config = tiny("adapter", pooling="spatial_softmax")
    policy = make(config)
    stats = {
        STATE_KEY: {"mean": torch.zeros(6), "std": torch.ones(6)},
        ACTION_KEY: {"mean": torch.zeros(6), "std": torch.ones(6)},
    }
    pre, post = make_evla_pre_post_processors(config, stats)
    save_evla_checkpoint(tmp_path / "ckpt", policy, pre, post)
    loaded, _, _ = load_evla_checkpoint(tmp_path / "ckpt")
    assert loaded.config.encoder == "cnn" and loaded.config.pooling == "spatial_softmax"
    batch = batch_for(config)
    assert torch.equal(policy.predict_action_chunk(batch), loaded.predict_action_chunk(batch))


def test_the_study_size_stays_within_the_parameter_budget():
    """At the study's 128x96 input, the default widths: at most 5 M parameters even with the
    event branch (the issue's budget per policy)."""
    for fusion in ("image", "adapter"):
        config = EvlaConfig(fusion=fusion, encoder="cnn", device="cpu")
        count = sum(p.numel() for p in make(config).parameters())
        assert count <= 5_000_000, (fusion, count)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"encoder": "resnet50"}, "EvlaConfig.encoder must be one of .*'resnet50'"),
        ({"cnn_channels": [8, 12]}, r"EvlaConfig.cnn_channels .*\[8, 12\]"),
        ({"cnn_channels": []}, r"EvlaConfig.cnn_channels .*\[\]"),
        ({"cnn_blocks": 0}, "EvlaConfig.cnn_blocks must be a positive integer; got 0"),
        ({"image_width": 36}, r"EvlaConfig.image_width \(36\) must be a multiple of 2 \*\* len\(cnn_channels\) \(8\)"),
        ({"pretrained_vision_weights": "/x/vit.pth"}, "needs encoder='vit'"),
        ({"encoder": "vit", "pooling": "spatial_softmax", "patch_size": 8}, "spatial_softmax' needs encoder='cnn'"),
    ],
)
def test_a_bad_cnn_config_names_the_value(changes, message):
    with pytest.raises(ValueError, match=message):
        EvlaConfig(**{**TINY, **changes})


def test_the_mlp_fusion_is_the_papers_concat_mlp_and_a_bad_form_is_named():
    """Fuse_k = Conv1x1(2C -> 2C), GELU, Conv1x1(2C -> C), the last zero: a nonlinear function of
    the concatenated image and event features (the paper's MLP(Concat)); the linear form is one
    1x1 convolution, as the checkpoints trained before it hold."""
    mlp = make(tiny("adapter", cnn_fuse="mlp")).model.encoder.fuse[1]
    assert [type(m).__name__ for m in mlp] == ["Conv2d", "GELU", "Conv2d"]
    assert (mlp[0].in_channels, mlp[0].out_channels, mlp[2].out_channels) == (32, 32, 16)
    assert not mlp[2].weight.any() and mlp[0].weight.any()
    linear = make(tiny("adapter")).model.encoder.fuse[1]
    assert isinstance(linear, torch.nn.Conv2d) and (linear.in_channels, linear.out_channels) == (32, 16)
    with pytest.raises(ValueError, match=r"cnn_fuse must be one of \('linear', 'mlp'\); got 'gated'"):
        tiny("adapter", cnn_fuse="gated")


def test_the_joint_frozen_image_stage_trains_all_but_the_image_encoder():
    """The paper's Joint stage keeps its VLM frozen: here the stem (shared with the event
    branch) and the image stages stay, the adapter, the readout and the action head train."""
    policy = make(tiny("adapter", train_stage="joint_frozen_image", cnn_fuse="mlp"))
    encoder = policy.model.encoder
    trainable = {id(p) for p in policy.get_optim_params()}
    frozen = {id(p) for p in (*encoder.stem.parameters(), *encoder.stages.parameters())}
    assert frozen and trainable == {id(p) for p in policy.parameters()} - frozen
    assert {id(p) for p in (*encoder.readout.parameters(), *policy.model.head.parameters())} <= trainable
    with pytest.raises(ValueError, match="train_stage='joint_frozen_image' applies to fusion='adapter' only"):
        tiny("image", train_stage="joint_frozen_image")


def _perturbed_fusion(policy, seed=3):
    """Give every fusion's last convolution random weights (it starts at zero)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        for fuse in policy.model.encoder.fuse:
            last = fuse[-1] if isinstance(fuse, torch.nn.Sequential) else fuse
            torch.nn.init.normal_(last.weight, std=0.2)


def test_the_lit_fusion_penalty_is_the_event_terms_energy_in_the_kept_samples():
    """With ``image_dropout=0`` every sample is lit: the loss is the L1 loss plus the penalty
    times the mean relative energy that :meth:`CnnEncoder.forward` reports, which is zero for
    the zero-initialised fusion and equals a by-hand sum of the fusion terms' mean squares."""
    config = tiny("adapter", cnn_fuse="mlp", image_dropout=0.0, lit_fusion_penalty=2.0)
    policy = make(config)
    batch = batch_for(config)
    policy.train()
    loss, info = policy.forward(batch)
    assert info["lit_fusion_energy"] == 0.0 and float(loss) == pytest.approx(info["l1_loss"])
    _perturbed_fusion(policy)
    encoder = policy.model.encoder
    with torch.no_grad():
        f, e = encoder.stem(batch[IMAGE_KEY]), encoder.stem(batch[EVENT_FRAME_KEY])
        by_hand = []
        for stage, event_stage, fuse in zip(encoder.stages, encoder.event_stages, encoder.fuse):
            f, e = stage(f), event_stage(e)
            term = fuse(torch.cat([f, e], dim=1))
            by_hand.append((term**2).mean(dim=(1, 2, 3)) / (f**2).mean(dim=(1, 2, 3)))
            f = f + term
        _, energy = encoder(batch[IMAGE_KEY], batch[EVENT_FRAME_KEY], fusion_energy=True)
    assert torch.allclose(energy, torch.stack(by_hand).mean(dim=0))
    loss, info = policy.forward(batch)
    assert info["lit_fusion_energy"] > 0
    assert info["lit_fusion_energy"] == pytest.approx(float(energy.mean()), rel=1e-5)
    assert float(loss) == pytest.approx(info["l1_loss"] + 2.0 * info["lit_fusion_energy"], rel=1e-5)
    loss.backward()
    assert policy.model.encoder.fuse[0][-1].weight.grad.abs().sum() > 0


def test_the_lit_fusion_penalty_skips_the_dropped_samples():
    """``image_dropout=1``: every sample's frame is dropped (dark), none is lit, so the penalty
    adds nothing, however large the event term."""
    config = tiny("adapter", cnn_fuse="mlp", image_dropout=1.0, lit_fusion_penalty=5.0)
    policy = make(config)
    _perturbed_fusion(policy)
    policy.train()
    loss, info = policy.forward(batch_for(config))
    assert info["image_dropped"] == 1.0 and info["lit_fusion_energy"] == 0.0
    assert float(loss) == pytest.approx(info["l1_loss"])


@pytest.mark.parametrize("bad", [-0.5, float("nan"), float("inf"), "1", True])
def test_a_bad_lit_fusion_penalty_is_named(bad):
    with pytest.raises(
        ValueError, match=re.escape(f"EvlaConfig.lit_fusion_penalty must be a finite number >= 0; got {bad!r}")
    ):
        tiny("adapter", lit_fusion_penalty=bad)


@pytest.mark.parametrize("changes", [{"fusion": "image"}, {"fusion": "adapter", "encoder": "vit", "patch_size": 8}])
def test_the_lit_fusion_penalty_needs_the_cnn_adapter(changes):
    with pytest.raises(ValueError, match="lit_fusion_penalty=1.0 applies to fusion='adapter' with encoder='cnn' only"):
        EvlaConfig(**{**TINY, **changes, "lit_fusion_penalty": 1.0})
