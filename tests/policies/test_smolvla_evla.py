"""E-VLA on SmolVLA (evla_sim.policies.smolvla_evla), offline: a project-written tiny SmolVLM-style
folder, the adapter's size at the paper's dimensions, identity at initialisation, what trains in
each stage, a few CPU training steps, save / load, and driving the env. Random weights; one thread."""

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("timm")
pytest.importorskip("transformers")
pytest.importorskip("lerobot")

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.events import EventFrameSpec
from evla_sim.features import EVENT_FRAME_KEY, IMAGE_KEY, OVERLAY_KEY, STATE_KEY
from evla_sim.policies import load_recipe, make_policy
from evla_sim.policies.lerobot_checkpoint import load_lerobot_checkpoint
from evla_sim.policies.smolvla_evla import SmolVLAEvlaConfig, SmolVLAEvlaPolicy
from evla_sim.policies.smolvla_evla.modeling_smolvla_evla import SiglipEventAdapter
from evla_sim.policies.smolvla_evla.processor_smolvla_evla import make_smolvla_evla_pre_post_processors
from evla_sim.policies.smolvla_evla.rollout_policy import SmolVLAEvlaRolloutPolicy, make_smolvla_evla_policy
from evla_sim.policies.smolvla_evla.tiny_vlm import tiny_smolvla_options, write_tiny_smolvlm
from evla_sim.rollout import check_policy, run_episode

pytestmark = pytest.mark.usefixtures("one_torch_thread")
CHUNK = 4
STATS = {
    STATE_KEY: {"mean": torch.linspace(-10, 10, 6), "std": torch.full((6,), 20.0)},
    "action": {"mean": torch.linspace(-5, 5, 6), "std": torch.full((6,), 15.0)},
}


@pytest.fixture(scope="module")
def vlm_dir(tmp_path_factory):
    return write_tiny_smolvlm(tmp_path_factory.mktemp("tiny_smolvlm"))


def tiny(vlm_dir, fusion="adapter", **changes):
    options = {**tiny_smolvla_options(vlm_dir), "chunk_size": CHUNK, "n_action_steps": CHUNK, "device": "cpu"}
    return SmolVLAEvlaConfig(fusion=fusion, **{**options, **changes})


def make(config, seed=0):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return SmolVLAEvlaPolicy(config)


def batch_for(config, size=2, seed=0, with_action=True):
    g = torch.Generator().manual_seed(seed)
    batch = {key: torch.rand(size, 3, 64, 86, generator=g) for key in config.model_image_keys}
    batch[STATE_KEY] = torch.randn(size, 6, generator=g)
    if with_action:
        batch["action"] = torch.randn(size, CHUNK, 6, generator=g)
    batch["task"] = ["pick up the red cube and place it in the cup"] * size
    return batch


def n_params(module):
    return sum(p.numel() for p in module.parameters())


def test_the_paper_sized_adapter_has_13_3_million_parameters():
    """384-d, 4 blocks, fused into a 768-d SigLIP after layers 3/6/9/12: the paper's 13.3 M (Tab. S3)."""
    config = SmolVLAEvlaConfig()
    assert config.adapter_layers == [3, 6, 9, 12] and config.adapter_dim == 384 and config.image_dropout == 0.5
    adapter = SiglipEventAdapter(config, image_dim=768)
    assert n_params(adapter) == 13_297_536
    assert len(adapter.event_blocks) == 4 and adapter.event_blocks[0].attn.qkv.in_features == 384


def test_the_stages_set_the_papers_learning_rates():
    assert SmolVLAEvlaConfig(train_stage="events").optimizer_lr == 5e-4
    assert SmolVLAEvlaConfig(train_stage="joint").optimizer_lr == 1e-4
    assert SmolVLAEvlaConfig(train_stage="joint", optimizer_lr=3e-4).get_optimizer_preset().lr == 3e-4


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"fusion": "events"}, "fusion must be one of"),
        ({"fusion": "image", "train_stage": "events"}, "trains the adapter only"),
        ({"adapter_layers": [6, 3]}, "strictly increasing"),
        ({"adapter_dim": 30, "adapter_heads": 4}, "divisible"),
        ({"image_dropout": 1.5}, r"image_dropout must be in \[0, 1\]"),
        ({"train_expert_only": False}, "keeps the VLM frozen"),
        ({"train_stage": "action"}, "train_stage must be one of"),
    ],
)
def test_a_bad_config_names_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        SmolVLAEvlaConfig(**changes)


def test_the_event_frame_is_no_vlm_camera_and_extra_dataset_features_are_dropped(vlm_dir):
    from lerobot.configs.types import FeatureType, PolicyFeature

    config = tiny(vlm_dir)
    config.validate_features()  # a config built in code: the fusion mode's features
    assert list(config.image_features) == [IMAGE_KEY]
    assert set(config.input_features) == {IMAGE_KEY, EVENT_FRAME_KEY, STATE_KEY}
    # features as lerobot-train fills them from an evla-sim dataset (image fusion: no event input)
    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 96, 128))
    config = tiny(vlm_dir, "image")
    config.input_features = {
        IMAGE_KEY: image,
        EVENT_FRAME_KEY: image,
        "observation.events_index": PolicyFeature(type=FeatureType.STATE, shape=(2,)),
        STATE_KEY: PolicyFeature(type=FeatureType.STATE, shape=(6,)),
    }
    config.validate_features()
    assert set(config.input_features) == {IMAGE_KEY, STATE_KEY} and config.input_features[IMAGE_KEY].shape == (
        3,
        96,
        128,
    )
    overlay = tiny(vlm_dir, "overlay")
    overlay.validate_features()
    assert list(overlay.image_features) == [OVERLAY_KEY]


def test_the_adapter_is_the_identity_at_initialisation_and_only_it_trains_in_the_events_stage(vlm_dir):
    policy = make(tiny(vlm_dir, train_stage="events"))
    assert len(policy.vision_model.encoder.layers) == 12
    trainable = {n for n, p in policy.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith("event_adapter.") for n in trainable)
    joint = make(tiny(vlm_dir, train_stage="joint"))
    names = {n for n, p in joint.named_parameters() if p.requires_grad}
    assert any(n.startswith("event_adapter.") for n in names)
    assert any(".lm_expert." in n for n in names) and "model.action_out_proj.weight" in names
    assert not any(".vlm." in n for n in names)  # the VLM (SigLIP included) stays frozen

    batch = make_smolvla_evla_pre_post_processors(policy.config, STATS)[0](batch_for(policy.config))
    images, _ = policy.prepare_images(batch)  # arms the adapter with the event frame
    fused = policy.model.vlm_with_expert.embed_image(images[0])
    plain = policy.model.vlm_with_expert.embed_image(images[0])  # the adapter disarmed itself
    assert policy.event_adapter._tokens is None
    torch.testing.assert_close(fused, plain, rtol=0, atol=0)


def test_a_few_cpu_steps_train_the_adapter_then_save_and_load(vlm_dir, tmp_path):
    import time

    config = tiny(vlm_dir, train_stage="joint", image_dropout=0.5)
    policy = make(config)
    pre, post = make_smolvla_evla_pre_post_processors(config, STATS)
    batch = pre(batch_for(config, size=2))
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-3)
    policy.train()
    block = policy.event_adapter.event_blocks[0].attn.qkv.weight
    before = block.detach().clone()
    seconds = []
    for _ in range(4):
        start = time.perf_counter()
        loss, info = policy.forward(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        seconds.append(time.perf_counter() - start)
        assert np.isfinite(info["loss"])
    assert not torch.equal(block, before)  # gradients reached the event branch through the frozen SigLIP
    assert float(policy.event_adapter.fuse[0].mlp[-1].weight.detach().abs().sum()) > 0
    print(f"tiny SmolVLA E-VLA: {n_params(policy)} parameters, {1000 * min(seconds):.0f} ms per batch-2 step")

    folder = tmp_path / "ckpt"
    policy.save_pretrained(folder)
    pre.save_pretrained(folder)
    post.save_pretrained(folder)
    loaded, pre2, _post2 = load_lerobot_checkpoint(folder, device="cpu")
    assert isinstance(loaded, SmolVLAEvlaPolicy) and loaded.config.fusion == "adapter"
    eval_batch = pre2(batch_for(config, size=1, seed=1, with_action=False))
    noise = torch.randn(1, CHUNK, config.max_action_dim, generator=torch.Generator().manual_seed(3))
    policy.eval()
    want = policy.predict_action_chunk(dict(eval_batch), noise=noise.clone())
    got = loaded.predict_action_chunk(dict(eval_batch), noise=noise.clone())
    torch.testing.assert_close(got, want, rtol=0, atol=0)


@pytest.mark.parametrize("fusion", ["image", "overlay", "adapter"])
def test_each_fusion_mode_drives_the_env(vlm_dir, fusion):
    spec = None if fusion == "image" else EventFrameSpec(window_size=500)
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        options = {**tiny_smolvla_options(vlm_dir), "chunk_size": 3, "n_action_steps": 3}
        policy = make_smolvla_evla_policy(env, spec, fusion=fusion, **options)
        check_policy(policy)
        outcome = run_episode(env, policy, seed=0, options={"config": 0}, max_steps=4)
        assert policy.queued_actions == 2  # synchronous chunks of 3: predicted at steps 0 and 3
    finally:
        env.close()
    assert outcome.steps == 4 and (outcome.event_frame is None) == (fusion == "image")


def test_a_saved_checkpoint_folder_is_a_policy_for_evla_bench(vlm_dir, tmp_path):
    config = tiny(vlm_dir, event_frame=EventFrameSpec(window_size=700).to_dict())
    policy = make(config)
    pre, post = make_smolvla_evla_pre_post_processors(config, STATS)
    for part in (policy, pre, post):
        part.save_pretrained(tmp_path / "ckpt")
    recipe = load_recipe(str(tmp_path / "ckpt"))
    assert recipe.kind == "checkpoint" and recipe.event_frame == EventFrameSpec(window_size=700)
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        runner = make_policy(recipe, env)
        assert isinstance(runner, SmolVLAEvlaRolloutPolicy)
        outcome = run_episode(env, runner, seed=0, options={"config": 0}, max_steps=2)
    finally:
        env.close()
    assert outcome.steps == 2
