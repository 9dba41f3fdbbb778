"""Task conditioning of the small family (``EvlaConfig.tasks``): one policy of several tasks
reads the instruction as a learned vector that is zero at initialisation, acts on each task's
own vector (through LeRobot's own pre-processor, which batches the instruction), survives a
save and load, warm-starts only from a policy of the same instructions, and names an
instruction it was not trained on."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("lerobot")

from evla_sim.policies.evla import EvlaConfig, EvlaPolicy
from evla_sim.policies.evla.configuration_evla import ACTION_KEY, IMAGE_KEY, STATE_KEY
from evla_sim.policies.evla.processor_evla import (
    load_evla_checkpoint,
    make_evla_pre_post_processors,
    observation_to_model_input,
    save_evla_checkpoint,
)
from evla_sim.policies.evla.rollout_policy import EvlaRolloutPolicy
from evla_sim.train.warm_start import WarmStartError, warm_start

TINY = {
    "encoder": "cnn", "cnn_channels": [8, 16], "image_height": 24, "image_width": 32, "chunk_size": 4,
    "n_action_steps": 4, "head_hidden_dim": 32, "device": "cpu",
}  # fmt: skip
SORT = "Put the red cube in the left cup and the green cube in the right cup."
STACK = "Stack the red cube on the green cube."
B = 3

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make(config, seed=0):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return EvlaPolicy(config)


def batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    return {IMAGE_KEY: torch.rand(B, 3, 24, 32, generator=g), STATE_KEY: torch.randn(B, 6, generator=g)}


def with_random_tasks(policy, seed=3):
    with torch.no_grad():
        weight = policy.model.task_embedding.weight
        weight.copy_(torch.randn(weight.shape, generator=torch.Generator().manual_seed(seed)))
    return policy


def test_at_initialisation_the_instruction_changes_nothing():
    policy = make(EvlaConfig(**TINY, tasks=[SORT, STACK]))
    sort = policy.predict_action_chunk({**batch(), "task": SORT})
    assert torch.equal(sort, policy.predict_action_chunk({**batch(), "task": STACK}))
    plain = make(EvlaConfig(**TINY))
    weights = {k: v for k, v in policy.model.state_dict().items() if not k.startswith("task_embedding.")}
    plain.model.load_state_dict(weights)
    assert torch.equal(sort, plain.predict_action_chunk(batch()))


def test_each_sample_acts_on_its_own_instruction():
    policy = with_random_tasks(make(EvlaConfig(**TINY, tasks=[SORT, STACK])))
    mixed = policy.predict_action_chunk({**batch(), "task": [SORT, STACK, SORT]})
    sort = policy.predict_action_chunk({**batch(), "task": SORT})
    stack = policy.predict_action_chunk({**batch(), "task": [STACK] * B})
    assert not torch.allclose(sort, stack)
    assert torch.equal(mixed[[0, 2]], sort[[0, 2]]) and torch.equal(mixed[1], stack[1])


def test_the_instruction_vectors_learn_only_from_their_own_samples():
    policy = make(EvlaConfig(**TINY, tasks=[SORT, STACK]))
    policy.train()
    loss, _ = policy.forward({**batch(), ACTION_KEY: torch.randn(B, 4, 6), "task": [STACK] * B})
    loss.backward()
    grad = policy.model.task_embedding.weight.grad
    assert grad[1].abs().sum() > 0 and grad[0].abs().sum() == 0


def test_the_rollout_gives_the_observations_instruction_through_lerobots_preprocessor():
    config = EvlaConfig(**TINY, tasks=[SORT, STACK])
    policy = with_random_tasks(make(config))
    pre, post = make_evla_pre_post_processors(config)
    rollout = EvlaRolloutPolicy(policy, pre, post, None)
    rng = np.random.default_rng(0)
    obs = {"image": rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), "state": rng.normal(size=6).astype(np.float32)}
    actions = {}
    for task in (SORT, STACK):
        rollout.reset()
        actions[task] = rollout({**obs, "task": task})
        model_input = pre(observation_to_model_input({**obs, "task": task}, config))
        assert model_input["task"] == [task]
        expected = post(policy.predict_action_chunk(model_input)[:, 0])
        np.testing.assert_array_equal(actions[task], np.asarray(expected).reshape(-1))
    assert not np.array_equal(actions[SORT], actions[STACK])
    rollout.reset()
    with pytest.raises(ValueError, match=r"needs 'task'.*got None"):
        rollout(obs)


def test_an_instruction_it_was_not_trained_on_is_named():
    policy = make(EvlaConfig(**TINY, tasks=[SORT, STACK]))
    with pytest.raises(ValueError, match=r"unknown \['Pick up the red cube and place it in the cup.'\]"):
        policy.predict_action_chunk({**batch(), "task": [SORT, "Pick up the red cube and place it in the cup.", SORT]})
    with pytest.raises(ValueError, match=r"lacks 'task'"):
        policy.predict_action_chunk(batch())
    with pytest.raises(ValueError, match=r"a list of 3; got 2 items"):
        policy.predict_action_chunk({**batch(), "task": [SORT, STACK]})


@pytest.mark.parametrize("bad", ["Stack the red cube.", [SORT, ""], [SORT, 3], [SORT, SORT]])
def test_bad_tasks_are_named(bad):
    with pytest.raises(ValueError, match=r"EvlaConfig\.tasks"):
        EvlaConfig(**TINY, tasks=bad)


def test_the_instructions_survive_save_and_load(tmp_path):
    config = EvlaConfig(**TINY, tasks=[SORT, STACK])
    policy = with_random_tasks(make(config))
    pre, post = make_evla_pre_post_processors(config)
    save_evla_checkpoint(tmp_path / "both", policy, pre, post)
    loaded, _, _ = load_evla_checkpoint(tmp_path / "both")
    assert loaded.config.tasks == [SORT, STACK]
    for task in (SORT, STACK):
        assert torch.equal(
            loaded.predict_action_chunk({**batch(), "task": task}),
            policy.predict_action_chunk({**batch(), "task": task}),
        )


def test_a_warm_start_keeps_the_instructions_and_refuses_other_ones(tmp_path):
    source = with_random_tasks(make(EvlaConfig(**TINY, tasks=[SORT, STACK]), seed=5))
    pre, post = make_evla_pre_post_processors(source.config)
    save_evla_checkpoint(tmp_path / "image_only", source, pre, post)
    adapter = make(EvlaConfig(**TINY, tasks=[SORT, STACK], fusion="adapter", train_stage="events"), seed=9)
    warm_start(adapter, tmp_path / "image_only")
    events = {"observation.images.wrist_events": torch.rand(B, 3, 24, 32)}
    assert torch.equal(
        adapter.predict_action_chunk({**batch(), **events, "task": STACK}),
        source.predict_action_chunk({**batch(), "task": STACK}),
    )
    assert not adapter.model.task_embedding.weight.requires_grad  # the Event stage trains the adapter only
    swapped = make(EvlaConfig(**TINY, tasks=[STACK, SORT], fusion="adapter", train_stage="events"))
    with pytest.raises(WarmStartError, match=r"conditioned on the instructions .*same order"):
        warm_start(swapped, tmp_path / "image_only")
    unconditioned = make(EvlaConfig(**TINY))
    pre, post = make_evla_pre_post_processors(unconditioned.config)
    save_evla_checkpoint(tmp_path / "plain", unconditioned, pre, post)
    conditioned = make(EvlaConfig(**TINY, tasks=[SORT, STACK]))
    record = warm_start(conditioned, tmp_path / "plain")  # the new vectors start at zero
    assert record["new_parameters"] == 2 * TINY["head_hidden_dim"]
