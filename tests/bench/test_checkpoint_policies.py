"""``evla-bench run`` scores a LeRobot checkpoint folder (any ``PreTrainedPolicy`` saved with its
processors) beside the recipes: a tiny E-VLA checkpoint, one short episode."""

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("timm")
pytest.importorskip("lerobot")

from evla_sim.bench.sweeps.presets import Condition, Preset
from evla_sim.bench.sweeps.run_sweep import run_sweep
from evla_sim.policies import load_recipe

SMALL = {"width": 86, "height": 64, "max_episode_steps": 3}
ONE = Preset("one", "one condition", (Condition("200 lux", 200.0),))
TINY = {
    "image_height": 24, "image_width": 32, "vit_dim": 32, "vit_depth": 2, "vit_heads": 2, "patch_size": 8,
    "chunk_size": 4, "n_action_steps": 4, "head_hidden_dim": 32, "device": "cpu",
}  # fmt: skip


def save_tiny_checkpoint(folder, fusion):
    from evla_sim.policies.evla import EvlaConfig, EvlaPolicy
    from evla_sim.policies.evla.processor_evla import make_evla_pre_post_processors, save_evla_checkpoint

    config = EvlaConfig(fusion=fusion, **TINY)
    torch.manual_seed(0)
    save_evla_checkpoint(folder, EvlaPolicy(config), *make_evla_pre_post_processors(config, None))
    return config


@pytest.mark.usefixtures("one_torch_thread")
def test_a_checkpoint_folder_is_scored_beside_a_recipe(tmp_path):
    config = save_tiny_checkpoint(tmp_path / "ckpt", "adapter")
    folder = str(tmp_path / "ckpt")
    recipe = load_recipe(folder)
    assert recipe.kind == "checkpoint" and recipe.event_frame == config.event_frame_spec
    result = run_sweep(
        ONE,
        [folder, "scripted_expert"],
        tmp_path / "run",
        tasks=["EVLA/PickPlace-v0"],
        configs=[0],
        env_kwargs=SMALL,
        executor="inprocess",
        progress=False,
    )
    assert result["failed"] == 0 and result["episodes"] == 2
    rows = [r for r in result["records"] if r["job"]["policy"] == folder]
    assert len(rows) == 1 and rows[0]["steps"] == 3 and rows[0]["event_frame"] is not None
    assert result["policies"][folder]["kind"] == "checkpoint"


def test_a_folder_that_is_no_checkpoint_is_named(tmp_path):
    with pytest.raises(ValueError, match="no LeRobot policy checkpoint"):
        load_recipe(str(tmp_path))


@pytest.mark.usefixtures("one_torch_thread")
def assert_one_short_episode_runs(folder: str, out) -> None:
    """``folder``'s checkpoint scores one 3-step Pick-Place episode through the sweep, no failure."""
    result = run_sweep(
        ONE, [folder], out, tasks=["EVLA/PickPlace-v0"], configs=[0], env_kwargs=SMALL,
        executor="inprocess", progress=False,
    )  # fmt: skip
    assert result["failed"] == 0 and result["records"][0]["steps"] == 3


def test_a_stock_lerobot_checkpoint_is_scored_too(tmp_path):
    """ACT (no event input) through the generic adapter: APS frame, state and instruction."""
    from evla_sim.policies.checkpoint_policy import LeRobotRolloutPolicy
    from tests.lerobot_helpers import tiny_act_checkpoint

    tiny_act_checkpoint(tmp_path / "act")
    folder = str(tmp_path / "act")
    assert load_recipe(folder).event_frame is None
    assert_one_short_episode_runs(folder, tmp_path / "run")
    import gymnasium as gym

    from evla_sim.policies import make_policy

    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        assert isinstance(make_policy(load_recipe(folder), env), LeRobotRolloutPolicy)
    finally:
        env.close()


@pytest.mark.usefixtures("one_torch_thread")
def test_a_stock_checkpoint_trained_on_a_format_2_dataset_is_scored_without_its_bookkeeping_input(tmp_path, caplog):
    """ACT trained on a format 2 dataset reads observation.events_index (LeRobot made it a state
    input); the envs do not provide it and ACT's model does not use it: the episode runs, and
    the policy's notes and the log say what was dropped."""
    import logging

    import gymnasium as gym

    from evla_sim.policies import make_policy
    from tests.lerobot_helpers import tiny_act_checkpoint

    tiny_act_checkpoint(tmp_path / "act", legacy_events_index=True)
    folder = str(tmp_path / "act")
    assert_one_short_episode_runs(folder, tmp_path / "run")
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        with caplog.at_level(logging.WARNING):
            policy = make_policy(load_recipe(folder), env)
        obs, _ = env.reset(seed=0)
        action = policy({"image": obs["image"], "state": obs["state"], "task": "pick"})
    finally:
        env.close()
    assert action.shape == (6,)
    assert "observation.events_index" in policy.notes[0] and "observation.events_index" in caplog.text


def test_a_fresh_process_knows_lerobots_own_policy_types(tmp_path):
    """``evla-bench`` checks a stock checkpoint's config before anything else imported LeRobot's
    policies: in a fresh interpreter ``act`` must still be a known type (it once was not, and only
    a test that built the checkpoint in its own process ran, which registered the type)."""
    import subprocess
    import sys

    from tests.lerobot_helpers import tiny_act_checkpoint

    tiny_act_checkpoint(tmp_path / "act")
    code = "import sys; from evla_sim.policies.recipes import check_checkpoint_config as c; c(__import__('pathlib').Path(sys.argv[1]))"
    done = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "act")], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
