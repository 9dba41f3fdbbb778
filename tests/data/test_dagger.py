"""DAgger recording (evla_sim.data.dagger): the learner acts, the Markovian oracle labels every
visited state, and every episode is kept."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim import experts
from evla_sim.data import ACTION_KEY, STATE_KEY, Recorder, RecordingSettings, paper_mix
from evla_sim.data.dagger import DaggerRollout
from evla_sim.experts import MarkovianExpert

TASK = "EVLA/PickPlace-v0"
REPO = "evla-sim/test"
SMALL = {"width": 86, "height": 64}


class HoldStill:
    """A policy that keeps every servo target where the joints are: it never finishes a task."""

    event_frame = None
    queued_actions = 0
    done = False

    def reset(self):
        pass

    def __call__(self, obs):
        return np.asarray(obs["state"], np.float32).copy()


def _journal(root):
    return [json.loads(line) for line in (root / "meta" / "evla_sim" / "episodes.jsonl").read_text().splitlines()]


def _column(root, key=ACTION_KEY):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO, root=root)
    return np.stack([np.asarray(ds.hf_dataset[i][key], np.float32) for i in range(len(ds))])


def test_the_labels_are_the_oracles_actions_at_the_states_the_learner_visited(tmp_path):
    """A DAgger recording with the timed expert as the learner (a policy the Markovian oracle
    did not drive): replaying the learner's actions visits the recorded states, and at each the
    oracle's action is the stored label; the journal says how the episode was made."""
    root = tmp_path / "dagger"
    settings = RecordingSettings(**SMALL, expert="markovian", dagger_policy="scripted_expert")
    slots = paper_mix([TASK], lux=(200.0,), episodes_per_lux=1, recovery_episodes=0)
    Recorder(root, settings, repo_id=REPO).record(slots[:1], progress=False)
    (record,) = _journal(root)
    assert record["status"] == "ok" and record["success"] and record["oracle_steps"] == 0
    made = record["made_by"]
    assert made["policy"] == "DAgger(PickAndPlaceExpert)" and made["learner_recipe"]["name"] == "scripted_expert"
    assert made["labels"].startswith("MarkovianExpert")
    labels = _column(root)
    env = gym.make(record["task"], **record["env_kwargs"])
    try:
        obs, _ = env.reset(seed=record["seed"], options=record["reset_options"])
        learner = experts.for_env(env)
        base = env.unwrapped
        oracle = experts.for_env(env, kind="markovian")
        for k, label in enumerate(labels):
            np.testing.assert_array_equal(oracle.action(), label, err_msg=f"frame {k}")
            obs, *_ = env.step(learner(obs))
        assert isinstance(oracle, MarkovianExpert) and base.data is oracle.data
        executed_differs = not np.allclose(labels[10:40], [learner(obs)] * 30)
        assert executed_differs
    finally:
        env.close()


def test_a_learners_failed_episodes_are_kept_and_cut_at_the_step_limit(tmp_path):
    root = tmp_path / "dagger_fail"
    settings = RecordingSettings(**SMALL, expert="markovian", max_episode_steps=40)
    recorder = Recorder(
        root,
        settings,
        repo_id=REPO,
        policy_factory=lambda env: DaggerRollout(HoldStill(), experts.for_env(env, kind="markovian")),
    )
    recorder.record(paper_mix([TASK], lux=(200.0,), episodes_per_lux=1, recovery_episodes=0)[:1], progress=False)
    (record,) = _journal(root)
    assert record["status"] == "ok" and not record["success"] and record["frames"] == 40
    assert record["learner_steps"] == 40
    labels, states = _column(root), _column(root, STATE_KEY)
    assert len(labels) == 40
    # The arm was held while every label asked it to move on towards the cube.
    assert np.abs(labels[:, :5] - states[:, :5]).max(axis=1).min() > 1.0  # degrees


def test_the_mixture_executes_the_oracle_with_probability_beta_deterministically():
    env = gym.make(TASK, lux=200, **SMALL)
    try:
        counts = []
        for beta, seed in ((0.0, 3), (1.0, 3), (0.5, 3), (0.5, 3), (0.5, 4)):
            obs, _ = env.reset(seed=0)
            rollout = DaggerRollout(HoldStill(), experts.for_env(env, kind="markovian"), beta)
            rollout.reset()
            rollout.start_episode(seed)
            picks = []
            for _ in range(200):
                label = rollout({"state": obs["state"]})
                picks.append(np.array_equal(rollout.execute(label), label))
            counts.append((rollout.oracle_steps, picks))
        assert counts[0][0] == 0 and counts[1][0] == 200
        assert 70 <= counts[2][0] <= 130 and counts[2][1] == counts[3][1] != counts[4][1]
    finally:
        env.close()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"dagger_policy": "image_only"}, "dagger_policy='image_only' needs a Markovian expert"),
        ({"dagger_beta": 0.5, "expert": "markovian"}, "dagger_beta=0.5 needs a dagger_policy"),
        ({"dagger_policy": "x", "expert": "markovian", "dagger_beta": 1.5}, "dagger_beta must be a probability"),
        ({"dagger_policy": "", "expert": "markovian"}, "dagger_policy must be a policy recipe name or file"),
        ({"expert": "oracle"}, r"expert must be one of \['timed', 'markovian', 'markovian_settled'\]; got 'oracle'"),
    ],
)
def test_bad_dagger_settings_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RecordingSettings(**kwargs)


def test_default_settings_store_no_dagger_or_expert_fields_and_round_trip():
    assert not {"expert", "dagger_policy", "dagger_beta"} & set(RecordingSettings().to_dict())
    dagger = RecordingSettings(expert="markovian", dagger_policy="image_only", dagger_beta=0.25)
    assert RecordingSettings.from_dict(dagger.to_dict()) == dagger
