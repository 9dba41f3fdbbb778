"""The motion input of the small family (``EvlaConfig.motion_steps``): the policy equals its
motion-free self at initialisation, reads state[t] - state[t - k] from the history it keeps
itself when acting (also between chunks) and from the training cache's clamped earlier frames
when training, and names bad values."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("lerobot")

from evla_sim.policies.evla import EvlaConfig, EvlaPolicy
from evla_sim.policies.evla.configuration_evla import ACTION_KEY, IMAGE_KEY, STATE_KEY
from evla_sim.policies.evla.processor_evla import make_evla_pre_post_processors, save_evla_checkpoint
from evla_sim.policies.evla.rollout_policy import EvlaRolloutPolicy
from evla_sim.train.cache import TrainingCache
from evla_sim.train.warm_start import warm_start

TINY = {
    "encoder": "cnn", "cnn_channels": [8, 16], "image_height": 24, "image_width": 32, "chunk_size": 4,
    "n_action_steps": 4, "head_hidden_dim": 32, "device": "cpu",
}  # fmt: skip
K = 3
B = 4

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make(config, seed=0):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return EvlaPolicy(config)


def images(seed=0):
    g = torch.Generator().manual_seed(seed)
    return {IMAGE_KEY: torch.rand(B, 3, 24, 32, generator=g)}


def state_pair(seed=1):
    return torch.randn(B, 2, 6, generator=torch.Generator().manual_seed(seed))


def with_random_motion(policy, seed=2):
    with torch.no_grad():
        policy.model.motion.weight.copy_(
            torch.randn(policy.model.motion.weight.shape, generator=torch.Generator().manual_seed(seed))
        )
    return policy


def test_at_initialisation_the_motion_changes_nothing():
    policy = make(EvlaConfig(**TINY, motion_steps=K))
    pair = state_pair()
    still = pair.clone()
    still[:, 0] = still[:, 1]
    moving = policy.predict_action_chunk({**images(), STATE_KEY: pair})
    assert torch.equal(moving, policy.predict_action_chunk({**images(), STATE_KEY: still}))
    plain = make(EvlaConfig(**TINY))
    plain.model.load_state_dict({k: v for k, v in policy.model.state_dict().items() if not k.startswith("motion.")})
    assert torch.equal(moving, plain.predict_action_chunk({**images(), STATE_KEY: pair[:, 1]}))


def test_a_warm_start_from_a_policy_without_motion_acts_as_that_policy(tmp_path):
    source = make(EvlaConfig(**TINY), seed=5)
    pre, post = make_evla_pre_post_processors(source.config)
    save_evla_checkpoint(tmp_path / "image_only", source, pre, post)
    target = make(EvlaConfig(**TINY, motion_steps=K, fusion="adapter", train_stage="events"), seed=9)
    record = warm_start(target, tmp_path / "image_only")
    assert record["new_parameters"] > 0
    trainable = {n for n, p in target.named_parameters() if p.requires_grad}
    assert "model.motion.weight" in trainable and not any(n.startswith("model.head.") for n in trainable)
    batch = {**images(), STATE_KEY: state_pair()}
    events = {"observation.images.wrist_events": torch.rand(B, 3, 24, 32)}
    assert torch.equal(
        target.predict_action_chunk({**batch, **events}),
        source.predict_action_chunk({**images(), STATE_KEY: batch[STATE_KEY][:, 1]}),
    )


def test_the_motion_input_learns():
    policy = make(EvlaConfig(**TINY, motion_steps=K))
    policy.train()
    batch = {**images(), STATE_KEY: state_pair(), ACTION_KEY: torch.randn(B, 4, 6)}
    loss, _ = policy.forward(batch)
    loss.backward()
    assert policy.model.motion.weight.grad.abs().sum() > 0


def test_acting_reads_the_state_k_steps_back_clamped_at_the_episode_start():
    config = EvlaConfig(**{**TINY, "n_action_steps": 1}, motion_steps=K)
    policy = with_random_motion(make(config))
    states = [torch.randn(1, 6, generator=torch.Generator().manual_seed(10 + t)) for t in range(7)]
    frame = {IMAGE_KEY: images()[IMAGE_KEY][:1]}
    policy.reset()
    for t, s in enumerate(states):
        action = policy.select_action({**frame, STATE_KEY: s})
        expected_pair = torch.stack([states[max(t - K, 0)], s], dim=1)
        expected = policy.predict_action_chunk({**frame, STATE_KEY: expected_pair})[:, 0]
        assert torch.equal(action, expected), t
    policy.reset()  # a new episode starts from its own first state
    first = policy.select_action({**frame, STATE_KEY: states[3]})
    assert torch.equal(
        first, policy.predict_action_chunk({**frame, STATE_KEY: torch.stack([states[3]] * 2, dim=1)})[:, 0]
    )


def test_between_chunks_the_rollout_gives_the_state_every_step():
    config = EvlaConfig(**TINY, motion_steps=K)
    policy = make(config)
    pre, post = make_evla_pre_post_processors(config)
    rollout = EvlaRolloutPolicy(policy, pre, post, None)
    rng = np.random.default_rng(0)
    for t in range(6):
        obs = {"image": rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), "state": np.full(6, float(t), np.float32)}
        rollout(obs)
        assert policy._states[-1].flatten().tolist() == [float(t)] * 6  # identity normalisation
    assert len(policy._states) == K + 1


def test_a_lerobot_batch_with_image_history_reads_the_current_frame():
    policy = make(EvlaConfig(**TINY, motion_steps=K))
    now = images(0)[IMAGE_KEY]
    before = images(7)[IMAGE_KEY]
    stacked = {IMAGE_KEY: torch.stack([before, now], dim=1), STATE_KEY: state_pair()}
    assert torch.equal(
        policy.predict_action_chunk(stacked),
        policy.predict_action_chunk({IMAGE_KEY: now, STATE_KEY: stacked[STATE_KEY]}),
    )
    assert policy.config.observation_delta_indices == [-K, 0]
    assert EvlaConfig(**TINY).observation_delta_indices is None


def test_the_training_cache_gives_the_earlier_state_within_the_episode():
    n = 7
    episode_index = np.array([0, 0, 0, 0, 0, 1, 1])
    state = np.arange(n, dtype=np.float32)[:, None].repeat(6, axis=1)
    cache = TrainingCache(
        path=None, manifest={}, images={IMAGE_KEY: np.zeros((n, 3, 2, 2), np.uint8)}, state=state,
        action=np.zeros((n, 4, 6), np.float32), action_is_pad=np.zeros((n, 4), bool), episode_index=episode_index,
    )  # fmt: skip
    assert cache.earlier_indices(np.array([0, 2, 4, 5, 6]), 3).tolist() == [0, 0, 1, 5, 5]
    batch = cache.batch(np.array([6, 4, 0]), motion_steps=3)
    assert batch[STATE_KEY].shape == (3, 2, 6)
    assert batch[STATE_KEY][:, :, 0].tolist() == [[5.0, 6.0], [1.0, 4.0], [0.0, 0.0]]
    assert cache.batch(np.array([6, 4]))[STATE_KEY].shape == (2, 6)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3", None])
def test_a_bad_motion_steps_is_named(bad):
    with pytest.raises(ValueError, match=r"EvlaConfig\.motion_steps must be 0 .*" + repr(bad).replace("(", r"\(")):
        EvlaConfig(**TINY, motion_steps=bad)


def test_a_batch_without_the_state_pair_is_named():
    policy = make(EvlaConfig(**TINY, motion_steps=K))
    with pytest.raises(ValueError, match=r"observation\.state.*\(B, 2, 6\)"):
        policy.predict_action_chunk({**images(), STATE_KEY: torch.zeros(B, 6)})


def test_replanning_keeps_the_state_history():
    config = EvlaConfig(**TINY, motion_steps=K)
    policy = make(config)
    pre, post = make_evla_pre_post_processors(config)
    rollout = EvlaRolloutPolicy(policy, pre, post, None)
    obs = {"image": np.zeros((48, 64, 3), np.uint8), "state": np.zeros(6, np.float32)}
    rollout(obs)
    rollout(obs)
    rollout.replan()
    assert rollout.queued_actions == 0 and len(policy._states) == 2
