"""The Markovian scripted expert: it solves the tasks, its action is a function of the state
alone, and as an oracle it completes the task from states it did not reach itself."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

import evla_sim.envs  # noqa: F401  (registers the EVLA/* envs)
from evla_sim import experts
from evla_sim.data.dart import ActionNoise
from evla_sim.experts import MarkovianExpert, TrackingParams
from evla_sim.policies.recipes import load_recipe, make_policy
from evla_sim.robot import ARM_JOINT_NAMES, CONTROL_DT_S

SMALL = {"width": 86, "height": 64, "lux": 200}
TRACKING = TrackingParams()
MAX_ARM_JUMP_DEG = 2 * np.degrees(TRACKING.joint_lead_rad)  # per control step: the lead, and the arm's own motion
MAX_GRIPPER_JUMP = 2 * TRACKING.grip_lead_rad * 100.0 / (1.75 + 0.174)  # gripper units: 0-100 over its joint range


@pytest.fixture(scope="module")
def envs():
    made = {}

    def get(task):
        if task not in made:
            made[task] = gym.make(task, **SMALL)
        return made[task]

    yield get
    for env in made.values():
        env.close()


def _finish(env, expert, obs=None, steps=600):
    """Step ``expert`` until the env terminates (success) or ``steps`` pass; the largest change
    of any action component from one step to the next."""
    jump, prev = np.zeros(6), None
    for _ in range(steps):
        action = expert(obs)
        if prev is not None:
            jump = np.maximum(jump, np.abs(action - prev))
        prev = action
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated:
            return True, jump
        if truncated:
            break
    return False, jump


@pytest.mark.parametrize(
    "task, configs",
    [("EVLA/PickPlace-v0", range(10)), ("EVLA/Sorting-v0", range(3)), ("EVLA/Stacking-v0", range(3))],
)
def test_it_solves_the_fixed_configurations_smoothly(envs, task, configs):
    env = envs(task)
    for config in configs:
        obs, _ = env.reset(seed=config, options={"config": config})
        expert = experts.for_env(env, kind="markovian")
        ok, jump = _finish(env, expert, obs)
        assert ok, f"{task} configuration {config}: not solved (last phase {expert.phase!r})"
        # No target jumps by more than twice its largest lead from one step to the next.
        assert np.all(jump[:5] <= MAX_ARM_JUMP_DEG) and jump[5] <= MAX_GRIPPER_JUMP, (config, jump)


def test_its_action_is_a_function_of_the_state_alone(envs):
    """A fresh expert on a copy of the state gives the same action as the one that drove the
    arm there: no plan, timer or counter; and not the last command either (MjData.ctrl), which
    a policy cannot observe."""
    env = envs("EVLA/PickPlace-v0")
    obs, _ = env.reset(seed=0, options={"config": 4})
    base = env.unwrapped
    expert = experts.for_env(env, kind="markovian")
    phases = set()
    for step in range(200):
        action = expert(obs)
        phases.add(expert.phase)
        if step % 7 == 0:
            state = copy.copy(base.data)
            state.ctrl[:] = 0.0  # another last command
            twin = MarkovianExpert(base.model, state, expert.jobs, table_height_m=expert.table_height_m).action()
            np.testing.assert_array_equal(twin, action, err_msg=f"step {step}, phase {expert.phase}")
        obs, _, terminated, _, _ = env.step(action)
        if terminated:
            break
    assert {"approach", "descend", "close", "lift", "carry", "release"} <= phases, phases


def test_the_oracle_completes_the_task_from_the_timed_experts_states(envs):
    """Handed the arm mid-approach, mid-grasp and mid-carry by the timed expert (states on
    another path than its own), the Markovian expert finishes the job."""
    env = envs("EVLA/PickPlace-v0")
    for handover in (30, 95, 150):
        obs, _ = env.reset(seed=1, options={"config": 2})
        timed = experts.for_env(env)
        for _ in range(handover):
            obs, *_ = env.step(timed(obs))
        phase = timed.phase
        ok, _ = _finish(env, experts.for_env(env, kind="markovian"), obs)
        assert ok, f"not solved after a handover in the timed expert's phase {phase!r}"


def test_the_oracle_recovers_from_pushes_off_its_path_and_from_random_arm_poses(envs):
    """Strong persistent noise on the executed targets for the first 2 s (5 degrees, 0.5 s
    correlation: the arm several cm off the path), then the oracle alone; and starts from
    random arm poses."""
    env = envs("EVLA/PickPlace-v0")
    for seed in range(3):
        obs, _ = env.reset(seed=seed, options={"config": seed + 5})
        expert = experts.for_env(env, kind="markovian")
        noise = ActionNoise.for_episode(5.0, seed, correlation_s=0.5)
        for _ in range(int(2.0 / CONTROL_DT_S)):
            obs, _, terminated, _, _ = env.step(noise(expert(obs)))
            assert not terminated
        assert _finish(env, expert, obs)[0], f"seed {seed}: not solved after the pushes"
    env_random = gym.make("EVLA/PickPlace-v0", random_arm_pose=True, **SMALL)
    try:
        for seed in range(3):
            obs, _ = env_random.reset(seed=seed, options={"config": seed})
            assert _finish(env_random, experts.for_env(env_random, kind="markovian"), obs)[0], seed
    finally:
        env_random.close()


def test_the_markovian_recipe_builds_it_and_bad_kinds_are_named(envs, tmp_path):
    env = envs("EVLA/PickPlace-v0")
    env.reset(seed=0)
    assert isinstance(make_policy(load_recipe("markovian_expert"), env), MarkovianExpert)
    with pytest.raises(
        ValueError, match=r"expert must be one of \['timed', 'markovian', 'markovian_settled'\]; got 'oracle'"
    ):
        experts.for_env(env, kind="oracle")
    bad = tmp_path / "mine.json"
    bad.write_text('{"name": "mine", "kind": "scripted", "options": {"expert": "oracle"}}')
    with pytest.raises(ValueError, match="option expert must be one of"):
        load_recipe(str(bad))
    bad.write_text('{"name": "mine", "kind": "scripted", "options": {"speed": 2}}')
    with pytest.raises(ValueError, match=r"takes only the option 'expert'; got \['speed'\]"):
        load_recipe(str(bad))


@pytest.mark.parametrize("name", [f.name for f in __import__("dataclasses").fields(TrackingParams)])
def test_tracking_params_refuse_non_positive_values_by_name(name):
    with pytest.raises(ValueError, match=f"{name} must be a finite number > 0; got -1"):
        TrackingParams(**{name: -1})


def test_the_settled_expert_closes_and_opens_the_jaw_only_with_the_arm_at_rest(envs):
    """``markovian_settled``: the first step of ``close`` and of ``release`` comes after a
    ``settle`` phase, with every arm joint slower than ``settle_rad_s``; the task is still solved."""
    env = envs("EVLA/PickPlace-v0")
    obs, _ = env.reset(seed=2, options={"config": 2})
    expert = experts.for_env(env, kind="markovian_settled")
    limit = expert.tracking.settle_rad_s
    base = env.unwrapped
    dofs = [base.model.jnt_dofadr[base.model.joint(name).id] for name in ARM_JOINT_NAMES]
    phases, speeds_at_start = [], {}
    for _ in range(600):
        action = expert(obs)
        if not phases or phases[-1] != expert.phase:
            phases.append(expert.phase)
            speeds_at_start.setdefault(expert.phase, float(np.max(np.abs(base.data.qvel[dofs]))))
        obs, _, terminated, _, _ = env.step(action)
        if terminated:
            break
    assert terminated, phases
    for phase in ("close", "release"):
        assert phases[phases.index(phase) - 1] == "settle", phases
        assert speeds_at_start[phase] <= limit, (phase, speeds_at_start[phase])
    assert TrackingParams().settle_rad_s is None  # the plain Markovian expert does not wait
