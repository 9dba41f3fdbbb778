"""The E-VLA policy family (evla_sim.policies.evla) on a tiny config: training signal, checkpoints,
the adapter's identity at initialisation, image dropout, overlay's parameter count, input errors
and driving the real env. Random weights throughout; one thread, small tensors."""

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("timm")
pytest.importorskip("kornia")
pytest.importorskip("lerobot")

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.events import EventFrameBuilder, EventFrameSpec
from evla_sim.policies import load_recipe, make_policy
from evla_sim.policies.evla import EvlaConfig, EvlaPolicy
from evla_sim.policies.evla.augment import augment_images
from evla_sim.policies.evla.configuration_evla import (
    ACTION_KEY,
    EVENT_FRAME_KEY,
    IMAGE_KEY,
    OVERLAY_KEY,
    STATE_KEY,
    evenly_spaced_depths,
)
from evla_sim.policies.evla.enhance import clahe, gamma_correct, multiscale_retinex
from evla_sim.policies.evla.processor_evla import (
    load_evla_checkpoint,
    make_evla_pre_post_processors,
    observation_to_model_frames,
    observation_to_model_input,
    save_evla_checkpoint,
)
from evla_sim.policies.evla.rollout_policy import EvlaRolloutPolicy, make_evla_policy
from evla_sim.rollout import EventWindowView, RolloutObserver, check_policy, run_episode

FUSIONS = ("image", "overlay", "adapter", "events")
TINY = {
    "image_height": 24, "image_width": 32, "vit_dim": 32, "vit_depth": 2, "vit_heads": 2, "patch_size": 8,
    "chunk_size": 4, "n_action_steps": 4, "head_hidden_dim": 32, "device": "cpu",
}  # fmt: skip
B = 4


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny(fusion="image", **changes):
    return EvlaConfig(fusion=fusion, **{**TINY, **changes})


def make(config, seed=0):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return EvlaPolicy(config)


def batch_for(config, seed=0, with_action=True):
    g = torch.Generator().manual_seed(seed)
    out = {k: torch.rand(B, 3, config.image_height, config.image_width, generator=g) for k in config.image_keys}
    out[STATE_KEY] = torch.randn(B, 6, generator=g)
    if with_action:
        out[ACTION_KEY] = torch.randn(B, config.chunk_size, 6, generator=g)
    return out


def n_params(policy):
    return sum(p.numel() for p in policy.parameters())


STATS = {
    STATE_KEY: {"mean": torch.linspace(-10, 10, 6), "std": torch.full((6,), 20.0)},
    ACTION_KEY: {"mean": torch.linspace(-5, 5, 6), "std": torch.full((6,), 15.0)},
}


def observation(h=64, w=86, seed=0):
    rng = np.random.default_rng(seed)
    return {
        "image": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        "event_frame": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        "overlay": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        "state": rng.normal(0, 30, 6).astype(np.float32),
        "task": "pick",
    }


# --- training signal --------------------------------------------------------------------------
@pytest.mark.parametrize("fusion", FUSIONS)
def test_the_loss_falls_for_every_fusion_mode(fusion):
    config = tiny(fusion)
    policy = make(config)
    policy.train()
    batch = batch_for(config)
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=5e-3)
    losses = []
    for _ in range(20):
        loss, info = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(info["l1_loss"])
    assert losses[-1] < 0.8 * losses[0] and np.mean(losses[-5:]) < np.mean(losses[:5]), losses


def test_the_padded_steps_do_not_count():
    config = tiny()
    policy = make(config)
    batch = batch_for(config)
    pad = torch.zeros(B, config.chunk_size, dtype=torch.bool)
    pad[:, -1] = True
    padded = {**batch, "action_is_pad": pad}
    changed = {**padded, ACTION_KEY: batch[ACTION_KEY].clone()}
    changed[ACTION_KEY][:, -1] += 100.0
    assert torch.equal(policy.forward(padded)[0], policy.forward(changed)[0])


def test_augmentation_and_the_events_stage_train():
    policy = make(tiny("adapter", augment=True, train_stage="events"))
    policy.train()
    trainable = {n for n, p in policy.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith(("model.encoder.event_blocks.", "model.encoder.fuse.")) for n in trainable)
    loss, info = policy.forward(batch_for(policy.config))
    loss.backward()
    assert 0.0 <= info["augmented"] <= 1.0 and "image_dropped" in info


# --- checkpoints ------------------------------------------------------------------------------
@pytest.mark.parametrize("fusion", ["image", "adapter"])
def test_save_then_load_gives_identical_actions(tmp_path, fusion, capsys):
    config = tiny(fusion)
    policy = make(config, seed=3)
    pre, post = make_evla_pre_post_processors(config, STATS)
    save_evla_checkpoint(tmp_path, policy, pre, post)
    capsys.readouterr()
    loaded, pre2, post2 = load_evla_checkpoint(tmp_path)
    assert capsys.readouterr().out == ""  # LeRobot's "Loading weights ..." line, once per sweep episode, is dropped
    assert isinstance(loaded, EvlaPolicy) and loaded.config.fusion == fusion
    assert loaded.config.event_frame == config.event_frame and loaded.config.fusion_depths == config.fusion_depths

    obs = observation()
    actions = []
    for p, a, b in ((policy, pre, post), (loaded, pre2, post2)):
        p.reset()
        torch.manual_seed(0)
        batch = a(observation_to_model_input(obs, p.config))
        actions.append(b(p.predict_action_chunk(batch)))
    assert torch.equal(actions[0], actions[1])
    # the statistics travelled: the post-processor un-normalises with the dataset's std
    raw = policy.predict_action_chunk(batch)
    assert torch.allclose(post2(raw), raw * 15.0 + torch.linspace(-5, 5, 6), atol=1e-4)


# --- the adapter and overlay ------------------------------------------------------------------
def test_the_adapter_passes_the_image_path_through_at_initialisation():
    image_only, adapter = make(tiny("image"), seed=1), make(tiny("adapter"), seed=2)
    missing, unexpected = adapter.model.encoder.load_state_dict(image_only.model.encoder.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith(("event_blocks.", "fuse.")) for k in missing)
    batch = batch_for(adapter.config, with_action=False)
    image_only.eval(), adapter.eval()
    with torch.no_grad():
        expected = image_only.model.encoder(batch[IMAGE_KEY])
        got = adapter.model.encoder(batch[IMAGE_KEY], batch[EVENT_FRAME_KEY])
        other_events = adapter.model.encoder(batch[IMAGE_KEY], torch.rand_like(batch[EVENT_FRAME_KEY]))
    assert torch.equal(got, expected) and torch.equal(other_events, expected)


def test_overlay_adds_no_parameters_and_the_adapter_some():
    counts = {f: n_params(make(tiny(f))) for f in FUSIONS}
    assert counts["overlay"] == counts["image"] == counts["events"] < counts["adapter"]


@pytest.mark.parametrize("patch_embed", ["conv_stem", "linear"])
@pytest.mark.parametrize("pooling", ["flatten", "mean"])
def test_the_patch_embeddings_and_readouts_give_their_shapes(patch_embed, pooling):
    """Both patch embeddings give the (H/p) x (W/p) token grid; the flattened readout keeps one
    token_dim slice per token, in grid order, so moving content in the frame moves it there."""
    policy = make(tiny(patch_embed=patch_embed, pooling=pooling, token_dim=5))
    encoder = policy.model.encoder
    image = torch.rand(B, 3, 24, 32)
    assert encoder.embed(image).shape == (B, 3 * 4, 32)
    want = 3 * 4 * 5 if pooling == "flatten" else 32
    assert encoder.feature_dim == want and encoder(image).shape == (B, want)
    assert policy.predict_action_chunk(batch_for(policy.config)).shape == (B, 4, 6)


def test_temporal_ensembling_averages_every_chunks_prediction_for_the_step():
    """Coefficient 0 weighs all predictions alike: with a constant input every chunk is the same
    c, so step t executes the mean of c[0..t] (ACT's Algorithm 2); coefficient None re-plans
    synchronously instead (step 0 and 1 are c[0] and c[1])."""
    config = tiny("image", n_action_steps=1, temporal_ensemble_coeff=0.0)
    policy = make(config)
    batch = batch_for(config, with_action=False)
    batch = {k: v[:1] for k, v in batch.items()}
    chunk = policy.predict_action_chunk(batch)[0]  # (4, 6)
    got = torch.stack([policy.select_action(batch)[0] for _ in range(4)])
    want = torch.stack([chunk[: t + 1].mean(0) for t in range(4)])
    assert torch.allclose(got, want, atol=1e-6)
    policy.reset()  # a new episode starts a new ensemble
    assert torch.allclose(policy.select_action(batch)[0], chunk[0], atol=1e-6)


def test_the_fusion_depths_are_evenly_spaced():
    assert evenly_spaced_depths(6, 3) == [2, 4, 6] and evenly_spaced_depths(12, 4) == [3, 6, 9, 12]
    assert EvlaConfig(fusion="adapter", device="cpu").fusion_depths == [1, 3, 4]  # the default depth 4


@pytest.mark.parametrize("rate", [0.5, 0.2])
def test_image_dropout_drops_at_its_rate_in_training_only(rate):
    policy = make(tiny("adapter", image_dropout=rate))
    policy.train()
    masks = torch.stack([policy.sample_image_dropout(1000) for _ in range(10)])
    # 10 000 Bernoulli draws: standard error <= 0.005; 5 sigma
    assert abs(masks.float().mean().item() - rate) < 0.025
    assert 0 < masks.float().mean(dim=1).min() and masks.float().mean(dim=1).max() < 1  # per batch, not all-or-nothing
    policy.eval()
    assert policy.sample_image_dropout(1000) is None
    assert make(tiny("image")).train().sample_image_dropout(10) is None


def test_a_dropped_sample_sees_a_black_frame():
    policy = make(tiny("adapter"))
    batch = batch_for(policy.config, with_action=False)
    drop = torch.tensor([True, False, True, False])
    with torch.no_grad():
        dropped = policy.model(batch, drop)
        black = policy.model({**batch, IMAGE_KEY: torch.zeros_like(batch[IMAGE_KEY])})
        kept = policy.model(batch)
    assert torch.allclose(dropped[drop], black[drop]) and torch.allclose(dropped[~drop], kept[~drop])


# --- input checks -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "fusion, change, message",
    [
        ("adapter", {"event_frame": None}, "lacks 'event_frame'"),
        ("overlay", {"overlay": None}, "lacks 'overlay'"),
        ("image", {"image": None}, "lacks 'image'"),
        ("image", {"state": None}, "lacks 'state'"),
        ("image", {"state": np.zeros(5, np.float32)}, r"'state' must have shape \(6,\)"),
        ("image", {"image": np.zeros((64, 86), np.uint8)}, r"'image' must be an \(H, W, 3\) uint8"),
        ("adapter", {"event_frame": np.zeros((60, 86, 3), np.uint8)}, "'event_frame' has shape"),
        ("image", {"image": np.zeros((64, 86, 3), np.float32)}, "'image' .*float32"),
    ],
)
def test_a_bad_observation_is_named(fusion, change, message):
    obs = observation()
    for k, v in change.items():
        if v is None:
            del obs[k]
        else:
            obs[k] = v
    with pytest.raises(ValueError, match=message):
        observation_to_model_input(obs, tiny(fusion))


def test_a_bad_batch_is_named():
    policy = make(tiny("adapter"))
    batch = batch_for(policy.config)
    with pytest.raises(ValueError, match=EVENT_FRAME_KEY):
        policy.forward({k: v for k, v in batch.items() if k != EVENT_FRAME_KEY})
    with pytest.raises(ValueError, match=r"'action' must have shape \(B, 4, 6\)"):
        policy.forward({**batch, ACTION_KEY: batch[ACTION_KEY][:, :3]})
    with pytest.raises(ValueError, match=r"'observation.images.wrist' must have shape \(B, 3, 24, 32\)"):
        policy.predict_action_chunk({**batch, IMAGE_KEY: torch.zeros(B, 3, 48, 64)})


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"fusion": "late"}, "EvlaConfig.fusion .*'late'"),
        ({"image_dropout": 1.5}, "EvlaConfig.image_dropout .*1.5"),
        ({"fusion": "adapter", "fusion_depths": [2, 1]}, r"EvlaConfig.fusion_depths .*\[2, 1\]"),
        ({"image_width": 30}, r"EvlaConfig.image_width \(30\) must be a multiple of patch_size"),
        ({"enhance": "hdr"}, "EvlaConfig.enhance .*'hdr'"),
        ({"fusion": "adapter", "event_frame": {"window": "sliding"}}, "EvlaConfig.event_frame .*sliding"),
        ({"event_frame": {}}, "EvlaConfig.event_frame must be None for fusion='image'"),
        ({"augment_blur_px": [4, 15]}, r"EvlaConfig.augment_blur_px .*\[4, 15\]"),
        ({"pretrained_vision_weights": "https://x/y.pth"}, "EvlaConfig.pretrained_vision_weights"),
        ({"train_stage": "events"}, "train_stage='events' applies to fusion='adapter' only"),
        ({"n_action_steps": 5}, r"EvlaConfig.n_action_steps \(5\) must be <= chunk_size \(4\)"),
        ({"patch_embed": "hybrid"}, "EvlaConfig.patch_embed .*'hybrid'"),
        ({"patch_size": 6, "image_width": 36}, "patch_size must be a power of two for patch_embed='conv_stem'; got 6"),
        ({"pooling": "max"}, "EvlaConfig.pooling .*'max'"),
        ({"token_dim": 0}, "EvlaConfig.token_dim must be a positive integer; got 0"),
        ({"n_action_steps": 1, "temporal_ensemble_coeff": "0.01"}, "temporal_ensemble_coeff .*'0.01'"),
        ({"temporal_ensemble_coeff": 0.01}, "temporal_ensemble_coeff=0.01 needs n_action_steps=1"),
    ],
)
def test_a_bad_config_names_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        EvlaConfig(**{**TINY, **changes})


def test_numpy_numbers_are_accepted_and_saved_as_plain_json(tmp_path):
    """A config built from numpy values (a sweep script's np.int64 seed, an np.float32 rate)
    validates like Python numbers and writes a config.json that loads back (json cannot encode
    numpy scalars)."""
    config = EvlaConfig(
        **{**TINY, "seed": np.int64(3), "image_dropout": np.float32(0.25), "fusion": "adapter"},
        fusion_depths=[np.int64(1), 2],
    )
    assert type(config.seed) is int and type(config.image_dropout) is float and config.fusion_depths == [1, 2]
    config._save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["seed"] == 3 and saved["image_dropout"] == 0.25 and saved["fusion_depths"] == [1, 2]
    with pytest.raises(ValueError, match="EvlaConfig.seed must be an integer; got True"):
        EvlaConfig(**{**TINY, "seed": np.bool_(True)})


# --- images -----------------------------------------------------------------------------------
def test_augmentation_follows_its_generator_and_rate():
    images = torch.rand(200, 3, 24, 32, generator=torch.Generator().manual_seed(0))
    a, mask_a = augment_images(images, torch.Generator().manual_seed(5))
    b, mask_b = augment_images(images, torch.Generator().manual_seed(5))
    assert torch.equal(a, b) and torch.equal(mask_a, mask_b)
    assert 0.7 < mask_a.float().mean() < 0.9
    assert torch.equal(a[~mask_a], images[~mask_a])
    assert (a[mask_a].mean(dim=(1, 2, 3)) < images[mask_a].mean(dim=(1, 2, 3))).all()  # gamma > 1 darkens


def test_random_shift_moves_every_input_of_a_sample_alike():
    """A sample's APS and event frames get the same offset, so a pixel marked in both lands at
    the same place; offsets stay within the pad, and pad 0 leaves the batch as it is."""
    from evla_sim.policies.evla.augment import random_shift

    a = torch.zeros(16, 3, 24, 32)
    a[:, :, 12, 16] = 1.0
    b = a.clone() * 2
    sa, sb = random_shift([a, b], 3, torch.Generator().manual_seed(0))
    assert sa.shape == a.shape and torch.equal(sb, 2 * sa)
    for i in range(16):
        y, x = (sa[i, 0] == 1.0).nonzero()[0].tolist()
        assert abs(y - 12) <= 3 and abs(x - 16) <= 3
    assert len({tuple((sa[i, 0] == 1.0).nonzero()[0].tolist()) for i in range(16)}) > 1  # offsets vary
    assert random_shift([a], 0, torch.Generator())[0] is a
    with pytest.raises(ValueError, match="random_shift_px must be an integer in 0 ... 6 .*got 7"):
        tiny(random_shift_px=7)


def test_the_enhancements_brighten_a_dark_frame():
    dark = np.random.default_rng(0).integers(0, 30, (24, 32, 3), dtype=np.uint8)
    for out in (gamma_correct(dark, 0.5), clahe(dark), multiscale_retinex(dark)):
        assert out.shape == dark.shape and out.dtype == np.uint8 and out.mean() > dark.mean()
    config = tiny("image", enhance="gamma")
    obs = observation()
    obs["image"] = np.full((64, 86, 3), 64, np.uint8)
    assert torch.allclose(observation_to_model_input(obs, config)[IMAGE_KEY], torch.tensor(128 / 255), atol=1 / 255)


def test_the_uint8_stage_is_the_model_input_before_its_one_float_conversion():
    """The training cache stores observation_to_model_frames; the float the model reads from it
    (uint8 / 255, channels first) is exactly the env path's observation_to_model_input."""
    obs = observation()
    obs["image"] = np.random.default_rng(1).integers(0, 256, (64, 86, 3), dtype=np.uint8)
    for fusion in FUSIONS:
        config = tiny(fusion, enhance="gamma") if fusion == "image" else tiny(fusion)
        frames, model_input = observation_to_model_frames(obs, config), observation_to_model_input(obs, config)
        assert set(frames) == set(config.image_keys) == set(model_input) - {STATE_KEY}
        for key, frame in frames.items():
            assert frame.dtype == np.uint8 and frame.shape == (24, 32, 3)
            cached = torch.from_numpy(np.ascontiguousarray(frame.transpose(2, 0, 1))).float() / 255.0
            assert torch.equal(cached, model_input[key])


def test_the_parent_package_does_not_load_the_family():
    code = "import sys, evla_sim.policies; assert 'evla_sim.policies.evla' not in sys.modules and 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


# --- in the env -------------------------------------------------------------------------------
class ActionLog(RolloutObserver):
    def __init__(self):
        self.actions, self.frames = [], []

    def on_action(self, step, action):
        self.actions.append(action)
        self.frames.append(step.event_frame)


def spec_for(fusion):
    return None if fusion == "image" else EventFrameSpec(window_size=500)


@pytest.mark.parametrize("fusion", FUSIONS)
def test_each_fusion_mode_drives_the_env(fusion):
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        policy = make_evla_policy(env, spec_for(fusion), fusion=fusion, **{**TINY, "n_action_steps": 3})
        check_policy(policy)
        assert policy.event_frame == spec_for(fusion) and policy.done is False
        log = ActionLog()
        queued, reads = [], []

        class Queue(RolloutObserver):
            def on_reset(self, step):
                reads.append(policy.reads_observation)

            def on_step(self, step):
                reads.append(policy.reads_observation)

            def on_action(self, step, action):
                queued.append(policy.queued_actions)

        outcome = run_episode(env, policy, seed=0, options={"config": 0}, max_steps=5, observers=[log, Queue()])
    finally:
        env.close()
    assert outcome.steps == 5 and len(log.actions) == 5
    assert all(a.shape == (6,) and a.dtype == np.float32 and np.isfinite(a).all() for a in log.actions)
    assert queued == [2, 1, 0, 2, 1]  # synchronous chunks of n_action_steps=3: re-planned only when empty
    assert reads == [True, False, False, True, False, False]  # it reads its observation only to re-plan
    assert (outcome.event_frame is None) == (fusion == "image")


def test_the_overlay_policy_sees_the_builders_overlay():
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        policy = make_evla_policy(env, EventFrameSpec(window_size=300), fusion="overlay", **TINY)
        seen = []
        inner = policy.policy.predict_action_chunk

        def spy(batch, **kw):
            seen.append(batch[OVERLAY_KEY].clone())
            return inner(batch, **kw)

        policy.policy.predict_action_chunk = spy
        obs, info = env.reset(seed=0, options={"config": 0})
        policy.reset()
        builder = EventFrameBuilder(EventFrameSpec(window_size=300), 64, 86, env.unwrapped.sensor_config.bayer)
        builder.reset()
        for _ in range(5):  # n_action_steps=4: predicts at calls 0 and 4
            builder.append(obs["events"])
            expected, aps = builder.overlay(obs["image"], info["t_us"]), obs["image"]
            policy({**obs, "task": "x", "event_window": EventWindowView(builder, info["t_us"])})
            obs, _, _, _, info = env.step(obs["state"].copy())  # hold still
        policy.reset()
        with pytest.raises(ValueError, match="needs 'event_window'"):  # no window of its own to fall back on
            policy({**obs, "task": "x"})
    finally:
        env.close()
    assert len(seen) == 2
    assert not np.array_equal(expected, aps)  # the window held events: the overlay changed pixels
    want = observation_to_model_input(
        {"overlay": expected, "image": expected, "state": np.zeros(6)}, policy.policy.config
    )
    assert torch.equal(seen[-1][0], want[OVERLAY_KEY])


def test_an_entry_point_recipe_runs_the_family(tmp_path):
    recipe = {
        "name": "tiny_adapter",
        "kind": "entry_point",
        "description": "untrained tiny adapter (tests)",
        "event_frame": EventFrameSpec().to_dict(),
        "checkpoint": None,
        "entry_point": "evla_sim.policies.evla.rollout_policy:make_evla_policy",
        "options": {"fusion": "adapter", "random_weights": True, **TINY},
    }
    path = tmp_path / "tiny_adapter.json"
    path.write_text(json.dumps(recipe))
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        policy = make_policy(load_recipe(str(path)), env, {"window_size": 700})
        assert isinstance(policy, EvlaRolloutPolicy) and policy.event_frame == EventFrameSpec(window_size=700)
        outcome = run_episode(env, policy, seed=0, options={"config": 0}, max_steps=2)
    finally:
        env.close()
    assert outcome.steps == 2


def test_a_recipe_with_a_checkpoint_scores_and_times_it(tmp_path):
    """A recipe naming a checkpoint folder (relative to the recipe file) gets that checkpoint's
    policy, hashed into its identity; evla-bench speed's timing runs it on real observations."""
    from evla_sim.bench.perf.policy_bench import PolicyBenchConfig, time_recipe

    config = tiny("overlay")
    save_evla_checkpoint(tmp_path / "ckpt", make(config), *make_evla_pre_post_processors(config, STATS))
    recipe = {
        "name": "tiny_overlay",
        "kind": "entry_point",
        "description": "untrained tiny overlay (tests)",
        "event_frame": config.event_frame,
        "checkpoint": "ckpt",
        "entry_point": "evla_sim.policies.evla.rollout_policy:make_evla_policy",
        "options": {},
    }
    path = tmp_path / "tiny_overlay.json"
    path.write_text(json.dumps(recipe))
    loaded = load_recipe(str(path))
    assert loaded.checkpoint == str(tmp_path / "ckpt")
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        policy = make_policy(loaded, env)
    finally:
        env.close()
    assert policy.fusion == "overlay" and policy.parameter_count == n_params(make(config))
    timing = time_recipe(str(path), PolicyBenchConfig(steps=4, warmup=1))
    assert timing["fusion"] == "overlay" and timing["chunks"] == 3 and 0 < timing["median_ms"] <= timing["p90_ms"]
    (tmp_path / "ckpt" / "model.safetensors").write_bytes(b"changed")
    assert load_recipe(str(path)).sha256 != loaded.sha256


def test_a_checkpoint_drives_the_env(tmp_path):
    config = tiny("events")
    policy = make(config)
    save_evla_checkpoint(tmp_path, policy, *make_evla_pre_post_processors(config, STATS))
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        runner = make_evla_policy(env, config.event_frame_spec, checkpoint=str(tmp_path))
        outcome = run_episode(env, runner, seed=0, options={"config": 0}, max_steps=2)
        assert runner.queued_actions == 4 - 2  # the checkpoint's n_action_steps: the whole chunk
        shorter = make_evla_policy(env, config.event_frame_spec, checkpoint=str(tmp_path), n_action_steps=1)
        run_episode(env, shorter, seed=0, options={"config": 0}, max_steps=2)
        assert shorter.queued_actions == 0  # a new chunk at every step
        with pytest.raises(ValueError, match="only 'device', 'n_action_steps', 'temporal_ensemble_coeff'"):
            make_evla_policy(env, config.event_frame_spec, checkpoint=str(tmp_path), vit_dim=8)
        with pytest.raises(ValueError, match="temporal_ensemble_coeff=0.01 needs n_action_steps=1"):
            make_evla_policy(env, config.event_frame_spec, checkpoint=str(tmp_path), temporal_ensemble_coeff=0.01)
        ensembled = make_evla_policy(
            env, config.event_frame_spec, checkpoint=str(tmp_path), n_action_steps=1, temporal_ensemble_coeff=0.01
        )
        assert run_episode(env, ensembled, seed=0, options={"config": 0}, max_steps=3).steps == 3
        for bad in (0, 5, 2.0, True):
            with pytest.raises(ValueError, match=rf"n_action_steps must be an integer in 1 \.\.\. 4.*{bad!r}"):
                make_evla_policy(env, config.event_frame_spec, checkpoint=str(tmp_path), n_action_steps=bad)
        with pytest.raises(ValueError, match="fusion='events' reads an event frame"):
            make_evla_policy(env, None, checkpoint=str(tmp_path))
    finally:
        env.close()
    assert outcome.steps == 2


def test_the_action_resolution_rounds_each_action_and_names_a_bad_value(tmp_path):
    """``action_resolution`` (a checkpoint option): every action value a multiple of it, within
    half a step of the unrounded action, so cross-kernel last-bit differences vanish."""
    config = tiny("image")
    save_evla_checkpoint(tmp_path, make(config), *make_evla_pre_post_processors(config, STATS))
    obs = observation()
    plain = make_evla_policy(None, None, checkpoint=str(tmp_path))
    rounded = make_evla_policy(None, None, checkpoint=str(tmp_path), action_resolution=0.25)
    a, b = plain(obs), rounded(obs)
    assert b.dtype == np.float32 and np.allclose(b / 0.25, np.round(b / 0.25), atol=1e-4)
    assert np.all(np.abs(a - b) <= 0.125 + 1e-5) and not np.array_equal(a, b)
    assert plain.action_resolution is None
    for bad in (0, -0.01, float("nan"), "0.01", True):
        with pytest.raises(ValueError, match=rf"action_resolution must be a finite number > 0; got {bad!r}"):
            make_evla_policy(None, None, checkpoint=str(tmp_path), action_resolution=bad)


def test_local_vision_weights_load_with_a_resampled_grid(tmp_path):
    from safetensors.torch import save_file
    from timm.models.vision_transformer import VisionTransformer

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(7)
        source = VisionTransformer(img_size=32, patch_size=8, embed_dim=32, depth=2, num_heads=2, num_classes=10)
    path = tmp_path / "vit.safetensors"
    save_file({k: v.contiguous() for k, v in source.state_dict().items()}, str(path))
    policy = make(tiny("adapter", patch_embed="linear", pretrained_vision_weights=str(path)))
    vit = policy.model.encoder.vit
    assert torch.equal(vit.patch_embed.proj.weight, source.patch_embed.proj.weight)
    assert torch.equal(vit.blocks[1].mlp.fc2.weight, source.blocks[1].mlp.fc2.weight)
    assert vit.pos_embed.shape == (1, 3 * 4, 32)  # 4x4 grid + class token -> 3x4, no class token
    # the convolutional stem has no counterpart in a plain ViT: the blocks load, the stem keeps its init
    stem = make(tiny(pretrained_vision_weights=str(path))).model.encoder.vit
    assert torch.equal(stem.blocks[1].mlp.fc2.weight, source.blocks[1].mlp.fc2.weight)
    assert isinstance(stem.patch_embed.proj, torch.nn.Sequential)
    with pytest.raises(ValueError, match="does not exist"):
        make(tiny(pretrained_vision_weights=str(tmp_path / "none.pth")))
    with pytest.raises(ValueError, match="blocks.0.*shape"):
        make(tiny(pretrained_vision_weights=str(path), vit_dim=64))


def test_lerobots_factory_finds_the_family_by_its_type():
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    config = tiny("overlay")
    assert config.type == "evla" and PreTrainedConfig.get_choice_class("evla") is EvlaConfig
    assert get_policy_class("evla") is EvlaPolicy
    pre, _post = make_pre_post_processors(config, dataset_stats=STATS)
    batch = pre(observation_to_model_input(observation(), config))
    assert batch[STATE_KEY].shape == (1, 6) and batch[OVERLAY_KEY].shape == (1, 3, 24, 32)
    assert torch.allclose(
        batch[STATE_KEY][0], (torch.from_numpy(observation()["state"]) - STATS[STATE_KEY]["mean"]) / 20.0
    )
