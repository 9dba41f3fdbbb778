"""The one rollout loop: the policy contract is checked, observers see every step in order, the
policy and the observers get the same event frame, and the loop ends for the stated reason."""

import gymnasium as gym
import numpy as np
import pytest

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.events import EventBuffer, EventFrameSpec, RecentCount, count_frame, to_uint8
from evla_sim.experts import for_env
from evla_sim.rollout import Policy, RolloutObserver, check_policy, run_episode

SMALL = {"width": 86, "height": 64, "max_renders_per_step": 2}


class Recorder(RolloutObserver):
    def __init__(self):
        self.calls = []

    def on_reset(self, step):
        self.calls.append(("reset", step.index, step.event_frame))

    def on_action(self, step, action):
        self.calls.append(("action", step.index, step.event_frame))

    def on_step(self, step):
        self.calls.append(("step", step.index, step.event_frame))

    def on_end(self, outcome):
        self.calls.append(("end", outcome.steps, outcome))


class SeeingExpert:
    """The expert's actions; keeps the inputs it was given (reads the default event frame)."""

    queued_actions = 0

    def __init__(self, env, spec=EventFrameSpec()):
        self.expert, self.event_frame, self.inputs = for_env(env), spec, []

    @property
    def done(self):
        return self.expert.done

    def reset(self):
        self.expert.reset()

    def __call__(self, obs):
        self.inputs.append(obs)
        return self.expert(obs)


@pytest.fixture()
def env():
    e = gym.make("EVLA/PickPlace-v0", **SMALL)
    yield e
    e.close()


def test_the_expert_and_a_learned_style_policy_satisfy_the_contract(env):
    assert isinstance(for_env(env), Policy) and isinstance(SeeingExpert(env), Policy)
    check_policy(for_env(env))


def test_a_policy_missing_members_is_refused_with_their_names(env):
    with pytest.raises(TypeError, match=r"lacks \['event_frame', 'reset', 'done', 'queued_actions'\]"):
        run_episode(env, lambda obs: np.zeros(6))

    with pytest.raises(TypeError, match="EventFrameSpec or None"):
        check_policy(SeeingExpert(env, spec={"window": "recent_count"}))


def test_observers_and_policy_see_the_same_frames_in_order(env):
    policy, obs_log = SeeingExpert(env), Recorder()
    outcome = run_episode(env, policy, seed=0, options={"config": 3}, observers=[obs_log], max_steps=12)
    assert outcome.steps == 12 and outcome.end == "max steps"
    kinds = [c[0] for c in obs_log.calls]
    assert kinds == ["reset"] + ["action", "step"] * 12 + ["end"]
    actions = [c for c in obs_log.calls if c[0] == "action"]
    assert [c[1] for c in actions] == list(range(12))
    for given, (_, _, frame) in zip(policy.inputs, actions):
        assert given["event_frame"] is frame  # one frame, built once, for the policy and the observers
        assert given["task"] == env.unwrapped.task
        assert set(given) == {"image", "events", "state", "task", "event_frame", "event_window"}
        assert given["event_window"].spec == outcome.event_frame  # the rollout's one window
    assert outcome.event_frame == EventFrameSpec().resolve(bayer=True)


def test_the_frame_is_the_spec_frame_of_the_episode_events(env):
    """The frame at each step is the count frame of the newest 2000 events the env produced."""
    policy, seen = SeeingExpert(env), []

    class Events(RolloutObserver):
        def on_reset(self, step):
            seen.append((step.obs["events"], step.info["t_us"], step.event_frame))

        def on_step(self, step):
            seen.append((step.obs["events"], step.info["t_us"], step.event_frame))

    run_episode(env, policy, seed=1, observers=[Events()], max_steps=20)
    buf = EventBuffer([RecentCount(2000)])
    for events, t_us, frame in seen:
        buf.append(events)
        np.testing.assert_array_equal(
            frame, to_uint8(count_frame(buf.select(RecentCount(2000), t_us), 64, 86, bayer=True))
        )


class ChunkingExpert(SeeingExpert):
    """Reads its observation every ``every`` calls only, like a chunked policy between chunks."""

    def __init__(self, env, every=5):
        super().__init__(env)
        self.every, self.calls = every, 0

    @property
    def reads_observation(self):
        return self.calls % self.every == 0

    def __call__(self, obs):
        self.calls += 1
        return super().__call__(obs)


def test_without_observers_the_frame_is_built_only_where_the_policy_reads_it(env):
    """A policy that reads its observation every 5th step gets the event frame exactly there,
    the same frame an observed rollout builds at that step; the window is there at every step."""
    lazy = ChunkingExpert(env)
    run_episode(env, lazy, seed=2, max_steps=12)
    given = [("event_frame" in obs, "event_window" in obs) for obs in lazy.inputs]
    assert given == [(i % 5 == 0, True) for i in range(12)]
    watched, log = ChunkingExpert(env), Recorder()
    run_episode(env, watched, seed=2, observers=[log], max_steps=12)
    assert all("event_frame" in obs for obs in watched.inputs)  # observers need every frame
    for i in (0, 5, 10):
        np.testing.assert_array_equal(lazy.inputs[i]["event_frame"], watched.inputs[i]["event_frame"])


def test_no_frame_is_built_for_a_policy_that_reads_none_unless_asked(env):
    log = Recorder()
    run_episode(env, for_env(env), seed=0, observers=[log], max_steps=2)
    assert all(c[2] is None for c in log.calls if c[0] != "end")
    log = Recorder()
    outcome = run_episode(env, for_env(env), seed=0, observers=[log], max_steps=2, event_frame=EventFrameSpec())
    assert all(c[2].shape == (64, 86, 3) for c in log.calls if c[0] != "end")
    assert outcome.event_frame is None  # the row says what the policy read: nothing


def test_asking_for_another_frame_than_the_policy_reads_is_an_error(env):
    with pytest.raises(ValueError, match="the policy reads the event frame"):
        run_episode(env, SeeingExpert(env), max_steps=1, event_frame=EventFrameSpec(window_size=500))
    run_episode(env, SeeingExpert(env), max_steps=1, event_frame=EventFrameSpec(demosaic=True))  # the same, resolved


def test_the_episode_ends_at_success_or_after_the_done_grace(env):
    outcome = run_episode(env, for_env(env), seed=0, options={"config": 3})
    assert outcome.end == "success" and outcome.is_success and outcome.score == 1.0

    class GivesUp(SeeingExpert):
        @property
        def done(self):
            return True  # "done" from the start: the loop stops after the grace steps

    outcome = run_episode(env, GivesUp(env), seed=0, options={"config": 3}, done_grace_steps=5)
    assert outcome.end == "policy done" and outcome.steps == 6 and not outcome.is_success


@pytest.mark.parametrize("kwargs, bad", [({"max_steps": -1}, "-1"), ({"done_grace_steps": 1.5}, "1.5")])
def test_bad_limits_are_named(env, kwargs, bad):
    with pytest.raises(ValueError, match=bad):
        run_episode(env, for_env(env), **kwargs)


def test_same_seed_same_episode(env):
    a = run_episode(env, for_env(env), seed=7, max_steps=30)
    b = run_episode(env, for_env(env), seed=7, max_steps=30)
    assert (a.events, a.score, a.stages) == (b.events, b.score, b.stages)
