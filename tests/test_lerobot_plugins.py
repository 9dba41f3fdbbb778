"""LeRobot's own tools on evla-sim through the plugins in plugins/: the env wrapper's LeRobot
observation, ``lerobot-eval --env.type=evla`` scoring a tiny ACT checkpoint trained a few steps,
and ``lerobot-train --policy.type=evla`` on a recorded evla-sim dataset."""

import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.envs.lerobot_obs import LeRobotObservation, make_lerobot_env
from evla_sim.events import EventFrameBuilder, EventFrameSpec
from tests.lerobot_helpers import tiny_act_checkpoint

SMALL = {"width": 86, "height": 64}
BIN = Path(sys.executable).parent


def test_the_wrapper_gives_lerobots_observation_and_takes_its_reset_option():
    env = make_lerobot_env(
        "EVLA/PickPlace-v0", event_frame=EventFrameSpec(window_size=500).to_dict(), config=0, **SMALL
    )
    try:
        assert isinstance(env, LeRobotObservation) and env.render_mode == "rgb_array"
        obs, info = env.reset(seed=0, options={"lerobot_new_rollout": True})
        assert env.observation_space.contains(obs)
        assert set(obs["pixels"]) == {"wrist", "wrist_events"} and obs["agent_pos"].dtype == np.float32
        assert env.task_description == env.unwrapped.task and "cube" in env.task_description
        for _ in range(3):
            obs, _, _, _, info = env.step(obs["agent_pos"].copy())
        assert env.observation_space.contains(obs) and "is_success" in info
        assert env.render().shape[2] == 3
        with pytest.raises(ValueError):
            env.reset(seed=0, options={"not_an_option": 1})  # the env's own check still holds
    finally:
        env.close()


def test_the_wrapper_event_camera_is_the_builders_frame():
    """pixels/wrist_events equals EventFrameBuilder's frame over the same raw events."""
    raw = gym.make("EVLA/PickPlace-v0", **SMALL)
    wrapped = make_lerobot_env("EVLA/PickPlace-v0", config=0, **SMALL)
    try:
        obs, info = raw.reset(seed=3, options={"config": 0})
        w_obs, _ = wrapped.reset(seed=3)
        builder = EventFrameBuilder(EventFrameSpec(), 64, 86, raw.unwrapped.sensor_config.bayer)
        builder.append(obs["events"])
        for _ in range(4):
            action = obs["state"].copy()
            obs, _, _, _, info = raw.step(action)
            w_obs, *_ = wrapped.step(action)
            builder.append(obs["events"])
        np.testing.assert_array_equal(w_obs["agent_pos"], obs["state"])
        np.testing.assert_array_equal(w_obs["pixels"]["wrist_events"], builder.frame(info["t_us"]))
    finally:
        raw.close()
        wrapped.close()


def _env():
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    env.update(HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1")
    return env


def _plugins_installed():
    names = {d.metadata["Name"] for d in importlib.metadata.distributions()}
    return {"lerobot_env_evla", "lerobot_policy_evla"} <= names


needs_plugins = pytest.mark.skipif(
    not _plugins_installed(), reason="the plugins are not installed (pip install -e plugins/lerobot_env_evla ...)"
)


@needs_plugins
@pytest.mark.slow
def test_lerobot_finds_both_plugins():
    code = (
        "from lerobot.utils.import_utils import register_third_party_plugins as r; r();"
        "from lerobot.envs.configs import EnvConfig; from lerobot.configs.policies import PreTrainedConfig;"
        "print(sorted(set(EnvConfig.get_known_choices()) & {'evla'}), "
        "sorted(set(PreTrainedConfig.get_known_choices()) & {'evla', 'smolvla_evla'}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), check=False, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "['evla'] ['evla', 'smolvla_evla']"


@needs_plugins
@pytest.mark.slow
def test_lerobot_eval_scores_an_act_checkpoint_on_an_evla_env(tmp_path):
    tiny_act_checkpoint(tmp_path / "act")
    cmd = [
        str(BIN / "lerobot-eval"),
        f"--policy.path={tmp_path / 'act'}",
        "--policy.device=cpu",
        "--env.type=evla",
        "--env.task=PickPlace-v0",
        "--env.lux=40",
        "--env.width=86",
        "--env.height=64",
        "--env.episode_length=5",
        "--env.fixed_config=0",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        f"--output_dir={tmp_path / 'eval'}",
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(), check=False, timeout=600)
    assert out.returncode == 0, out.stderr[-4000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and info["overall"]["pc_success"] == 0.0
    assert Path(info["overall"]["video_paths"][0]).is_file()  # rendered through render_mode="rgb_array"


@needs_plugins
def test_the_plugin_env_config_builds_the_features_and_kwargs():
    from lerobot_env_evla import EvlaEnvConfig

    cfg = EvlaEnvConfig(task="EVLA/Sorting-v0", lux=20.0, exposure_s=0.1, event_window_size=500, width=86, height=64)
    assert cfg.task == "Sorting-v0" and cfg.gym_id == "lerobot_env_evla/Sorting-v0"
    assert cfg.features_map["pixels/wrist_events"] == "observation.images.wrist_events"
    assert cfg.features["pixels/wrist"].shape == (64, 86, 3)
    assert cfg.gym_kwargs["event_frame"]["window_size"] == 500 and cfg.gym_kwargs["exposure_s"] == 0.1
    assert "pixels/wrist_events" not in EvlaEnvConfig(events=False).features
    with pytest.raises(ValueError, match="task must be one of"):
        EvlaEnvConfig(task="Pusht-v0")
    # lerobot-eval cuts each task where evla-bench's study does
    assert EvlaEnvConfig().gym_kwargs["max_episode_steps"] == 600
    assert cfg.gym_kwargs["max_episode_steps"] == 1200
    assert EvlaEnvConfig(episode_length=40).gym_kwargs["max_episode_steps"] == 40
    for bad in (0, -5, 2.5, True):
        with pytest.raises(ValueError, match=f"episode_length must be an integer >= 1 or None; got {bad!r}"):
            EvlaEnvConfig(episode_length=bad)
    envs = cfg.create_envs(n_envs=1)
    vec = envs["evla"][0]
    try:
        obs, _ = vec.reset(seed=0)
        assert obs["pixels"]["wrist_events"].shape == (1, 64, 86, 3)
    finally:
        vec.close()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """One Pick-Place demonstration at 200 lux, recorded at 128x96 (the small family's default
    input size, which ``lerobot-train`` feeds it unresized)."""
    import torch

    from evla_sim.data import Recorder, RecordingSettings, paper_mix

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("plugin_data") / "demos"
    slots = paper_mix(["EVLA/PickPlace-v0"], lux=(200.0,), episodes_per_lux=1, recovery_episodes=0)
    Recorder(root, RecordingSettings(width=128, height=96), repo_id="evla-sim/test").record(slots, progress=False)
    return root


def _lerobot_train(dataset_root: Path, out: Path, policy_args: list[str]) -> Path:
    cmd = [
        str(BIN / "lerobot-train"),
        "--dataset.repo_id=evla-sim/test",
        f"--dataset.root={dataset_root}",
        *policy_args,
        "--policy.chunk_size=4",
        "--policy.n_action_steps=4",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--steps=2",
        "--batch_size=2",
        "--num_workers=0",
        "--save_freq=2",
        "--log_freq=1",
        "--wandb.enable=false",
        f"--output_dir={out}",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, env=_env(), check=False, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    return out / "checkpoints" / "last" / "pretrained_model"


def _score_with_evla_bench(checkpoint: Path, steps: int = 2):
    from evla_sim.policies import load_recipe, make_policy
    from evla_sim.rollout import run_episode

    recipe = load_recipe(str(checkpoint))
    env = gym.make("EVLA/PickPlace-v0", width=128, height=96)
    try:
        outcome = run_episode(env, make_policy(recipe, env), seed=0, options={"config": 0}, max_steps=steps)
    finally:
        env.close()
    return recipe, outcome


@needs_plugins
@pytest.mark.slow
@pytest.mark.parametrize("motion_steps", [0, 2])
def test_lerobot_train_trains_the_small_family_on_an_evla_dataset(dataset, tmp_path, motion_steps):
    """With the motion input LeRobot's dataset gives the state's (and the images') history
    through ``observation_delta_indices``; evla-bench then runs it past one chunk."""
    tiny = ["--policy.vit_dim=32", "--policy.vit_depth=2", "--policy.vit_heads=2", "--policy.head_hidden_dim=32"]
    policy = ["--policy.type=evla", "--policy.fusion=adapter", f"--policy.motion_steps={motion_steps}", *tiny]
    ckpt = _lerobot_train(dataset, tmp_path / "train", policy)
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "evla" and not {"events_index", "observation.events_index"} & set(config["input_features"])
    assert config["motion_steps"] == motion_steps
    recipe, outcome = _score_with_evla_bench(ckpt, steps=6)
    assert recipe.event_frame is not None and outcome.steps == 6


@needs_plugins
@pytest.mark.slow
def test_lerobot_train_trains_smolvla_with_the_event_adapter(dataset, tmp_path):
    from evla_sim.policies.smolvla_evla.tiny_vlm import write_tiny_smolvlm

    vlm = write_tiny_smolvlm(tmp_path / "tiny_vlm")
    args = [
        "--policy.type=smolvla_evla",
        f"--policy.vlm_model_name={vlm}",
        "--policy.num_vlm_layers=2",
        "--policy.resize_imgs_with_padding=[64,64]",
        "--policy.adapter_dim=16",
        "--policy.adapter_heads=2",
        "--policy.train_stage=events",
    ]
    ckpt = _lerobot_train(dataset, tmp_path / "train", args)
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "smolvla_evla" and config["optimizer_lr"] == 5e-4
    features = config["input_features"]
    assert set(features) == {"observation.images.wrist", "observation.images.wrist_events", "observation.state"}
    assert features["observation.images.wrist"]["shape"] == [3, 96, 128]  # the dataset's, from lerobot-train
    _recipe, outcome = _score_with_evla_bench(ckpt)
    assert outcome.steps == 2
    # and lerobot-eval scores it on the env plugin, the event frame as its second camera
    cmd = [
        str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--policy.device=cpu", "--env.type=evla",
        "--env.width=128", "--env.height=96", "--env.episode_length=3", "--eval.n_episodes=1",
        "--eval.batch_size=1", f"--output_dir={tmp_path / 'eval'}",
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, env=_env(), check=False, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    assert json.loads((tmp_path / "eval" / "eval_info.json").read_text())["overall"]["n_episodes"] == 1


DOCS = Path(__file__).resolve().parent.parent / "docs" / "smolvla_and_lerobot.md"
SMALL_SIZES = {
    "evla-record": {"--episodes-per-lux": "1", "--recovery": "0"},
    "lerobot-train": {"--steps": "2", "--batch_size": "2", "--num_workers": "0", "--save_freq": "2"},
    "evla-bench": {"--lux": "200", "--configs": "0", "--seeds": "0", "--max-episode-steps": "3", "--workers": "1"},
    "lerobot-eval": {"--eval.n_episodes": "1", "--env.episode_length": "3"},
}
"""The documented round trip's sizes, cut for a test: the same commands on one episode, two
training steps and three-step episodes."""


def documented_commands(marker: str = "<!-- the round-trip commands: tested -->") -> list[list[str]]:
    """The commands of the bash block after ``marker`` in the docs, one argv each."""
    import shlex

    text = DOCS.read_text().split(marker, 1)[1]
    block = text.split("```bash\n", 1)[1].split("```", 1)[0]
    return [shlex.split(line) for line in block.replace("\\\n", " ").splitlines() if line.strip()]


def cut_to_size(argv: list[str]) -> list[str]:
    """``argv`` with the flags of :data:`SMALL_SIZES` set to their small values (``--flag=v``
    and ``--flag v v ...`` forms), and the size flags it lacks added."""
    sizes = dict(SMALL_SIZES[argv[0]])
    out, i = [argv[0]], 1
    while i < len(argv):
        flag, eq, _ = argv[i].partition("=")
        if flag in sizes:
            value = sizes.pop(flag)
            out.append(f"{flag}={value}" if eq else flag)
            if not eq:
                out.append(value)
                i += 1
                while i < len(argv) and not argv[i].startswith("--"):
                    i += 1  # the flag's documented values
                continue
        else:
            out.append(argv[i])
        i += 1
    for flag, value in sizes.items():
        out += [f"{flag}={value}"] if argv[0].startswith("lerobot") else [flag, value]
    return out


def test_cut_to_size_replaces_the_documented_sizes_only():
    argv = ["evla-bench", "run", "--lux", "200", "20", "--policy", "a", "--configs", "all"]
    assert cut_to_size(argv) == ["evla-bench", "run", "--lux", "200", "--policy", "a", "--configs", "0",
                                 "--seeds", "0", "--max-episode-steps", "3", "--workers", "1"]  # fmt: skip
    assert cut_to_size(["lerobot-eval", "--eval.n_episodes=10"]) == [
        "lerobot-eval", "--eval.n_episodes=1", "--env.episode_length=3"
    ]  # fmt: skip


@needs_plugins
@pytest.mark.slow
def test_the_documented_act_and_diffusion_commands_run(tmp_path):
    """docs/smolvla_and_lerobot.md's round trip as written, sizes cut: record -> lerobot-train ACT
    and Diffusion Policy -> evla-bench run and lerobot-eval score the checkpoints."""
    commands = documented_commands()
    assert [c[0] for c in commands] == ["evla-record", "lerobot-train", "lerobot-train", "evla-bench", "lerobot-eval"]
    for argv in commands:
        argv = cut_to_size(argv)
        done = subprocess.run(
            [str(BIN / argv[0]), *argv[1:]],
            check=False,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            env=_env(),
            timeout=900,
        )
        assert done.returncode == 0, (argv, done.stderr[-4000:])
        assert "Traceback" not in done.stderr, (argv, done.stderr[-4000:])
    results = json.loads((tmp_path / "evla-runs" / "stock_policies" / "results.json").read_text())
    assert {r["status"] for r in results["records"]} == {"ok"} and len(results["records"]) == 2
    for name in ("act", "diffusion"):
        config = json.loads(
            (tmp_path / "runs" / name / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text()
        )
        assert config["type"] == name
        assert set(config["input_features"]) == {"observation.images.wrist", "observation.images.wrist_events",
                                                 "observation.state"}  # fmt: skip
    info = json.loads((tmp_path / "runs" / "act_eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
