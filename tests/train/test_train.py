"""evla-train end to end on a tiny recorded dataset (two Pick-Place demonstrations at 86x64,
real LeRobot reading, real torch): the cache is built once, reused, rebuilt on change, and
holds exactly what the env path would give the policy; the loss falls; a resumed run equals an
uninterrupted one; the CLI's errors; a trained checkpoint drives the env."""

import itertools
import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.data import (
    ACTION_KEY,
    EVENT_FRAME_KEY,
    FPS,
    IMAGE_KEY,
    STATE_KEY,
    EventStore,
    Recorder,
    RecordingSettings,
    paper_mix,
)
from evla_sim.data.metadata import FORMAT_VERSION
from evla_sim.events import EventFrameBuilder, EventFrameSpec
from evla_sim.policies.evla.configuration_evla import OVERLAY_KEY, EvlaConfig
from evla_sim.policies.evla.processor_evla import load_evla_checkpoint, observation_to_model_input
from evla_sim.policies.evla.rollout_policy import make_evla_policy
from evla_sim.robot import step_time_us
from evla_sim.rollout import run_episode
from evla_sim.train.cache import build_cache
from evla_sim.train.cli import main
from evla_sim.train.loop import checkpoint_dirs, learning_rate, train

TASK = "EVLA/PickPlace-v0"
REPO = "evla-sim/train-test"
TINY = {
    "image_height": 24, "image_width": 32, "vit_dim": 32, "vit_depth": 2, "vit_heads": 2, "patch_size": 8,
    "chunk_size": 8, "n_action_steps": 8, "head_hidden_dim": 32, "device": "cpu", "optimizer_lr": 1e-3,
}  # fmt: skip


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Two Pick-Place demonstrations at 200 lux, 86x64 frames (~450 frames)."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("train") / "demos"
    slots = paper_mix([TASK], lux=(200.0,), episodes_per_lux=2, recovery_episodes=0)
    Recorder(root, RecordingSettings(width=86, height=64), repo_id=REPO).record(slots, progress=False)
    return root


def tiny(fusion="image", dataset_root=None, **changes):
    fields = {**TINY, **changes, "fusion": fusion}
    if fusion != "image" and dataset_root is not None:  # the dataset's stored event-frame spec
        fields.setdefault(
            "event_frame", json.loads((dataset_root / "meta/evla_sim/recording.json").read_text())["event_frame"]
        )
    return EvlaConfig(**fields)


def _lerobot(root, **kwargs):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(REPO, root=root, **kwargs)


def _uint8(chw_float):
    return (np.asarray(chw_float).transpose(1, 2, 0) * 255).round().astype(np.uint8)


def test_the_cache_is_built_once_and_rebuilt_on_change(dataset, tmp_path):
    config = tiny("image")
    first = build_cache(dataset, config, tmp_path / "cache", progress=False)
    stamp = (first.path / "manifest.json").stat().st_mtime_ns
    again = build_cache(dataset, config, tmp_path / "cache", progress=False)
    assert again.path == first.path and (again.path / "manifest.json").stat().st_mtime_ns == stamp  # a no-op
    assert len(first) == first.manifest["frames"] and first.manifest["episodes"] == 2
    assert first.images[IMAGE_KEY].shape == (len(first), 3, 24, 32) and first.images[IMAGE_KEY].dtype == np.uint8
    assert first.action.shape == (len(first), 8, 6) and first.action_is_pad.shape == (len(first), 8)
    bigger = build_cache(dataset, tiny("image", image_height=32, image_width=40), tmp_path / "cache", progress=False)
    assert bigger.path != first.path and bigger.images[IMAGE_KEY].shape[2:] == (32, 40)
    enhanced = build_cache(dataset, tiny("image", enhance="gamma"), tmp_path / "cache", progress=False)
    assert enhanced.path not in (first.path, bigger.path)
    adapter = build_cache(dataset, tiny("adapter", dataset), tmp_path / "cache", progress=False)
    window = build_cache(
        dataset,
        tiny("adapter", event_frame=EventFrameSpec(window_size=500).to_dict()),
        tmp_path / "cache",
        progress=False,
    )
    assert window.path != adapter.path and sorted(adapter.images) == sorted(window.images) == [
        IMAGE_KEY,
        EVENT_FRAME_KEY,
    ]
    copy = tmp_path / "copy"
    shutil.copytree(dataset, copy)
    same = build_cache(copy, config, tmp_path / "cache", progress=False)
    info = copy / "meta" / "info.json"
    info.write_text(info.read_text() + " ")  # the dataset changed
    changed = build_cache(copy, config, tmp_path / "cache", progress=False)
    assert changed.path != same.path
    assert not [p for p in (tmp_path / "cache").iterdir() if p.name.startswith(".")]  # no temporary folders left


@pytest.fixture(scope="module")
def dark_dataset(tmp_path_factory):
    """Two Pick-Place demonstrations at 40 lux, monochrome, storing a 500-event window."""
    root = tmp_path_factory.mktemp("train") / "dark"
    slots = paper_mix([TASK], lux=(40.0,), episodes_per_lux=2, recovery_episodes=0)
    settings = RecordingSettings(width=86, height=64, bayer=False, event_frame=EventFrameSpec(window_size=500))
    Recorder(root, settings, repo_id=REPO).record(slots, progress=False)
    return root


def test_several_datasets_are_cached_as_their_concatenation(dataset, dark_dataset, tmp_path, capsys):
    config = tiny("adapter", event_frame=EventFrameSpec().to_dict())
    both = build_cache([dataset, dark_dataset], config, tmp_path / "cache", progress=False)
    parts = [build_cache(d, config, tmp_path / "cache", progress=False) for d in (dataset, dark_dataset)]
    assert both.path not in {p.path for p in parts}
    assert len(both) == sum(len(p) for p in parts) and both.manifest["episodes"] == 4
    assert [d["frames"] for d in both.manifest["datasets"]] == [len(p) for p in parts]
    for key in both.images:  # each dataset's rows, its own colour filter and raw events
        np.testing.assert_array_equal(both.images[key], np.concatenate([p.images[key] for p in parts]))
    np.testing.assert_array_equal(both.action, np.concatenate([p.action for p in parts]))
    np.testing.assert_array_equal(both.state, np.concatenate([p.state for p in parts]))
    assert sorted(set(both.episode_index.tolist())) == [0, 1, 2, 3]  # the second dataset's episodes follow
    state = np.asarray(both.state, np.float64)  # pooled statistics = statistics of all frames
    np.testing.assert_allclose(both.manifest["stats"][STATE_KEY]["mean"], state.mean(0), rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(both.manifest["stats"][STATE_KEY]["std"], state.std(0), rtol=1e-3, atol=1e-3)

    out = tmp_path / "o"  # the stored event frames differ (2000 vs 500 events): the CLI asks which
    assert main(["--dataset", str(dataset), str(dark_dataset), "--out", str(out), "--fusion", "adapter"]) == 2
    err = capsys.readouterr().err
    assert "record different event frames" in err and str(dark_dataset) in err and "Traceback" not in err
    assert main(["--dataset", str(dataset), str(dataset), "--out", str(out)]) == 2
    assert "given twice" in capsys.readouterr().err


@pytest.mark.parametrize("fusion", ["adapter", "overlay", "events"])
def test_cached_inputs_are_the_env_paths_inputs(dataset, tmp_path, fusion):
    """Each cached frame equals observation_to_model_input of the frame's stored observation
    read through LeRobot (the decoded APS frame, the stored event-frame PNG or the overlay of
    the raw events through EventFrameBuilder), and the action chunk equals LeRobot's
    delta_timestamps chunk with its padding."""
    config = tiny(fusion, dataset)
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    ds = _lerobot(dataset, delta_timestamps={ACTION_KEY: [k / FPS for k in range(config.chunk_size)]})
    store = EventStore(dataset)
    end = ds.meta.episodes[0]["dataset_to_index"]
    for i in (0, 17, end - 3, end + 5):
        item = ds[i]
        obs = {"image": _uint8(item[IMAGE_KEY]), "state": item[STATE_KEY].numpy()}
        if fusion in ("adapter", "events"):
            obs["event_frame"] = _uint8(item[EVENT_FRAME_KEY])
        else:
            builder = EventFrameBuilder(config.event_frame_spec, 64, 86, True)
            builder.append(store.until_item(item))
            obs["overlay"] = builder.overlay(obs["image"], step_time_us(int(item["frame_index"])))
        want = observation_to_model_input(obs, config)
        got = cache.batch(np.array([i]))
        for key in config.image_keys:
            assert torch.equal(got[key][0], want[key]), (i, key)
        assert torch.equal(got[STATE_KEY][0], want[STATE_KEY])
        assert torch.equal(got[ACTION_KEY][0], item[ACTION_KEY])
        assert torch.equal(got["action_is_pad"][0], item[f"{ACTION_KEY}_is_pad"])
    assert cache.action_is_pad[end - 3].tolist() == [False] * 3 + [True] * 5
    if fusion == "overlay":
        assert OVERLAY_KEY in cache.images


@pytest.mark.parametrize("fusion", ["image", "adapter"])
def test_the_loss_falls(dataset, tmp_path, fusion):
    config = tiny(fusion, dataset)
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    result = train(cache, config, tmp_path / "run", steps=60, batch_size=16, checkpoint_every=100, progress=False)
    assert len(result.losses) == 60 and all(np.isfinite(result.losses))
    assert np.mean(result.losses[-10:]) < 0.9 * np.mean(result.losses[:5])
    rows = (tmp_path / "run" / "loss.csv").read_text().splitlines()
    assert rows[0] == "step,loss,seconds" and len(rows) == 61
    assert (tmp_path / "run" / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bfloat16_autocast_trains_differs_from_float32_and_a_resume_keeps_it(dataset, tmp_path):
    """precision="bfloat16": the loss falls as in float32, but the losses are not float32's (the
    forward really ran in bfloat16) and the weights stay float32; a resume keeps the run's
    precision and refuses another."""
    config = tiny("image", dataset)
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    kwargs = {"steps": 40, "batch_size": 16, "checkpoint_every": 20, "progress": False}
    f32 = train(cache, config, tmp_path / "f32", **kwargs)
    bf16 = train(cache, tiny("image", dataset), tmp_path / "bf16", precision="bfloat16", **kwargs)
    assert bf16.precision == "bfloat16" and f32.precision == "float32"
    assert all(np.isfinite(bf16.losses)) and np.mean(bf16.losses[-5:]) < 0.9 * np.mean(bf16.losses[:5])
    assert bf16.losses != f32.losses
    assert bf16.losses[0] == pytest.approx(f32.losses[0], rel=0.05)  # the same model and batch, rounded
    policy, _, _ = load_evla_checkpoint(bf16.checkpoint)
    assert {p.dtype for p in policy.parameters()} == {torch.float32}
    with pytest.raises(ValueError, match="trains in bfloat16; got float32"):
        train(cache, config, tmp_path / "bf16", resume=True, precision="float32", **{**kwargs, "steps": 60})
    resumed = train(cache, config, tmp_path / "bf16", resume=True, **{**kwargs, "steps": 60})
    assert resumed.precision == "bfloat16" and resumed.step == 60
    with pytest.raises(ValueError, match="precision must be one of"):
        train(cache, config, tmp_path / "other", precision="float16", **kwargs)


def test_a_resumed_run_equals_an_uninterrupted_one(dataset, tmp_path):
    """6 steps in one go versus 3 steps, a kill (after 4: one step past the checkpoint is lost)
    and a resume to 6: the same losses and identical weights (adapter: image dropout draws
    from the policy's generator, restored from the checkpoint)."""
    config = tiny("adapter", dataset)
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    whole = train(cache, config, tmp_path / "whole", steps=6, batch_size=8, checkpoint_every=3, progress=False)
    part = train(cache, tiny("adapter", dataset), tmp_path / "part", steps=6, batch_size=8, checkpoint_every=3,
                 progress=False, stop_after=4)  # fmt: skip
    assert part.step == 4 and [p.name for p in checkpoint_dirs(tmp_path / "part")] == ["000003"]
    rest = train(cache, tiny("adapter", dataset), tmp_path / "part", steps=6, batch_size=8, checkpoint_every=3,
                 resume=True, progress=False)  # fmt: skip
    assert part.losses[:3] + rest.losses == whole.losses
    a, _, _ = load_evla_checkpoint(whole.checkpoint)
    b, _, _ = load_evla_checkpoint(rest.checkpoint)
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    steps = [int(r.split(",")[0]) for r in (tmp_path / "part" / "loss.csv").read_text().splitlines()[1:]]
    assert steps == [1, 2, 3, 4, 5, 6]


def _fake_dataset(root, features):
    (root / "meta" / "evla_sim").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps({"features": features}))
    (root / "meta" / "evla_sim" / "recording.json").write_text(
        json.dumps({"format_version": FORMAT_VERSION, "repo_id": REPO, "settings": {}})
    )
    return root


def test_the_cli_names_bad_input(tmp_path, capsys):
    missing = tmp_path / "nowhere"
    assert main(["--dataset", str(missing), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "does not exist" in err and "Traceback" not in err

    bare = _fake_dataset(tmp_path / "bare", {STATE_KEY: {}, ACTION_KEY: {}})
    assert main(["--dataset", str(bare), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert IMAGE_KEY in err and "lacks the features" in err

    plain = tmp_path / "plain"
    plain.mkdir()
    assert main(["--dataset", str(plain), "--out", str(tmp_path / "o")]) == 2
    assert "holds no evla-record dataset" in capsys.readouterr().err

    for bad in ("0", "-3", "x"):
        with pytest.raises(SystemExit) as exit_:
            main(["--dataset", str(plain), "--out", str(tmp_path / "o"), "--steps", bad])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert "--steps" in err and repr(bad) in err

    assert main(["--dataset", str(bare), "--out", str(tmp_path / "o"), "--resume"]) == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_the_cli_reports_bad_config_fields(dataset, tmp_path, capsys):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({**TINY, "vit_dim": 0}))
    assert main(["--dataset", str(dataset), "--out", str(tmp_path / "o"), "--config-json", str(cfg)]) == 2
    assert "vit_dim" in capsys.readouterr().err
    cfg.write_text(json.dumps({"no_such_field": 1}))
    assert main(["--dataset", str(dataset), "--out", str(tmp_path / "o"), "--config-json", str(cfg)]) == 2
    assert "no_such_field" in capsys.readouterr().err


@pytest.mark.parametrize(
    "damage, named",
    [
        ("data/chunk-000/file-001.parquet", "data/chunk-000/file-001.parquet"),
        ("videos/observation.images.wrist/chunk-000/file-000.mp4", "file-000.mp4"),
        ("events/chunk-000/episode_000001.npy", "episode_000001.npy"),
        ("meta/stats.json", "meta/stats.json"),
        ("journal", "episodes.jsonl"),
        ("pending", "evla-record --resume"),
    ],
)
def test_a_damaged_dataset_is_refused_naming_the_file(dataset, tmp_path, capsys, damage, named):
    """A lost data or video file made LeRobot try the Hugging Face Hub (offline: a network
    traceback), a lost stats.json a TypeError, a truncated journal trained silently."""
    copy = tmp_path / "demos"
    shutil.copytree(dataset, copy)
    if damage == "journal":  # the last episode's record lost
        journal = copy / "meta" / "evla_sim" / "episodes.jsonl"
        lines = journal.read_text().splitlines(keepends=True)
        journal.write_text("".join(lines[:-1]))
    elif damage == "pending":  # a kill during an episode's save
        (copy / "meta" / "evla_sim" / "pending").mkdir()
        (copy / "meta" / "evla_sim" / "pending" / "READY").write_bytes(b"")
    else:
        (copy / damage).unlink()
    assert main(["--dataset", str(copy), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "is damaged" in err and named in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # refused before any work


def test_an_output_that_is_a_file_is_refused(dataset, tmp_path, capsys):
    taken = tmp_path / "taken"
    taken.write_text("a user's file")
    for flag in ("--out", "--export", "--cache-dir"):
        argv = ["--dataset", str(dataset), "--out", str(tmp_path / "o"), flag, str(taken)]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert flag in err and str(taken) in err and "is a file" in err
    assert taken.read_text() == "a user's file"


def test_argument_errors_come_before_torch_and_lerobot_load():
    """``evla-train``'s argument errors took 15-20 s to appear: the module imported torch and
    LeRobot before parsing."""
    import subprocess
    import sys

    code = "import sys, evla_sim.train.cli; print(sorted({'torch', 'lerobot'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_trained_checkpoint_drives_the_env(dataset, tmp_path, capsys):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({**TINY, "n_action_steps": 3}))
    out = tmp_path / "run"
    argv = ["--dataset", str(dataset), "--out", str(out), "--fusion", "adapter", "--steps", "4", "--batch-size", "8",
            "--checkpoint-every", "2", "--config-json", str(cfg), "--threads", "1", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert [p.name for p in checkpoint_dirs(out)] == ["000002", "000004"]
    assert argv[7] == "4"
    resume = ["--dataset", str(dataset), "--out", str(out), "--steps", "6", "--batch-size", "8",
              "--checkpoint-every", "2", "--threads", "1", "--no-progress", "--resume"]  # fmt: skip
    assert main([*resume, "--fusion", "image"]) == 2  # a resumed run keeps the checkpoint's configuration
    assert "drop --fusion" in capsys.readouterr().err
    assert main(resume) == 0  # resume to 6 steps
    model = checkpoint_dirs(out)[-1] / "pretrained_model"
    assert model.parent.name == "000006"
    policy, _, _ = load_evla_checkpoint(model)
    assert policy.config.fusion == "adapter" and policy.config.n_action_steps == 3
    spec = EventFrameSpec.from_dict(policy.config.event_frame)
    env = gym.make(TASK, width=86, height=64)
    try:
        runner = make_evla_policy(env, spec, checkpoint=str(model))
        outcome = run_episode(env, runner, seed=0, options={"config": 0}, max_steps=4)
    finally:
        env.close()
    assert outcome.steps == 4


def test_the_learning_rate_warms_up_then_decays_by_cosine():
    lrs = [learning_rate(s, 1000, 1e-3) for s in range(1000)]
    assert lrs[0] == pytest.approx(1e-5) and lrs[99] == pytest.approx(1e-3)  # 100 warm-up steps
    assert all(a >= b for a, b in itertools.pairwise(lrs[99:]))  # then never rises
    assert lrs[-1] == pytest.approx(1e-4)  # to 10 % at the last step
    assert learning_rate(500, 1000, 1e-3, "constant") == 1e-3


def test_an_export_is_half_precision_and_acts_as_the_checkpoint(dataset, tmp_path, capsys):
    """--export writes the newest checkpoint with float16 weights and training.json; the
    exported policy's actions equal the float32 checkpoint's to float16 rounding; a resume may
    not switch the learning-rate schedule."""
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps(TINY))
    out, export = tmp_path / "run", tmp_path / "export"
    argv = ["--dataset", str(dataset), "--out", str(out), "--steps", "4", "--batch-size", "8",
            "--checkpoint-every", "4", "--threads", "1", "--no-progress"]  # fmt: skip
    assert main([*argv, "--config-json", str(cfg), "--export", str(export)]) == 0
    model = checkpoint_dirs(out)[-1] / "pretrained_model"
    half = load_file(str(export / "model.safetensors"))
    assert {v.dtype for v in half.values()} == {torch.float16}
    assert (export / "model.safetensors").stat().st_size < 0.6 * (model / "model.safetensors").stat().st_size
    info = json.loads((export / "training.json").read_text())
    assert info["steps"] == 4 and info["batch_size"] == 8 and info["lr_schedule"] == "cosine"
    assert info["dataset"] == dataset.name and info["dataset_frames"] > 400 and info["final_loss"] > 0
    assert info["parameters"] > 0 and info["config"]["fusion"] == "image"
    assert (export / "loss.csv").read_text() == (out / "loss.csv").read_text() and (export / "loss.png").is_file()
    full, pre, _ = load_evla_checkpoint(model)
    small, _, _ = load_evla_checkpoint(export)
    batch = pre({IMAGE_KEY: torch.rand(3, 24, 32), STATE_KEY: torch.zeros(6)})
    a, b = full.predict_action_chunk(batch), small.predict_action_chunk(batch)
    assert not torch.equal(a, b) and torch.allclose(a, b, atol=2e-2)
    assert main([*argv, "--steps", "6", "--resume", "--lr-schedule", "constant"]) == 2
    assert "lr_schedule 'cosine'" in capsys.readouterr().err
    other_batch = [a if a != "8" else "16" for a in argv]  # the batches would no longer be the run's
    assert main([*other_batch, "--steps", "6", "--resume"]) == 2
    assert "batch size 8; got 16" in capsys.readouterr().err
    no_batch = argv[:6] + argv[8:]  # without --batch-size a resumed run keeps its own
    assert main([*no_batch, "--steps", "6", "--resume", "--export", str(export)]) == 0
    assert json.loads((export / "training.json").read_text())["batch_size"] == 8


class _Spy:
    """The recorded expert's actions, while an EvlaRolloutPolicy of ``config`` (re-planning at
    every step) builds its model input from the same observation; keeps those inputs."""

    def __init__(self, env, config):
        from evla_sim.experts import for_env
        from evla_sim.policies.evla.modeling_evla import EvlaPolicy
        from evla_sim.policies.evla.processor_evla import make_evla_pre_post_processors
        from evla_sim.policies.evla.rollout_policy import EvlaRolloutPolicy

        self.expert = for_env(env)
        pre, post = make_evla_pre_post_processors(config)
        self.learned = EvlaRolloutPolicy(EvlaPolicy(config), self._keep(pre), post, config.event_frame_spec)
        self.event_frame = config.event_frame_spec
        self.config = config
        self.inputs: list[dict] = []
        self.events_only: list[torch.Tensor] = []

    def _keep(self, pre):
        def keep(model_input):
            self.inputs.append({k: v.clone() for k, v in model_input.items()})
            return pre(model_input)

        return keep

    def reset(self):
        self.expert.reset()
        self.learned.reset()

    @property
    def done(self):
        return self.expert.done

    queued_actions = 0

    def __call__(self, obs):
        self.learned(obs)
        if self.config.fusion == "overlay":  # the model pixels that the events alone decide
            window, image = obs["event_window"], np.asarray(obs["image"])
            black, white = (
                observation_to_model_input(
                    {"overlay": window.overlay(np.full_like(image, v)), "state": obs["state"]}, self.config
                )[OVERLAY_KEY]
                for v in (0, 255)
            )
            self.events_only.append((black == white).all(0))
        return self.expert(obs)


@pytest.mark.parametrize("fusion", ["adapter", "overlay"])
def test_the_env_gives_the_policy_the_frames_its_training_data_holds(dataset, tmp_path, fusion):
    """Replaying the first recorded episode in a fresh env (the journal's seed, options and env
    settings; the same expert) through an EvlaRolloutPolicy: at every step the event input it
    builds equals the training cache's row exactly (the event frame; the overlay's pixels that
    the events alone decide), and its APS frame (the overlay's other pixels) matches the decoded AV1 video to within the codec's error."""
    from evla_sim.data.recorder import GRACE_STEPS_AFTER_EXPERT_DONE

    config = tiny(fusion, dataset, n_action_steps=1)
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    journal = [json.loads(line) for line in (dataset / "meta/evla_sim/episodes.jsonl").read_text().splitlines()]
    first = next(r for r in journal if r["status"] == "ok" and r["episode_index"] == 0)
    env = gym.make(first["task"], **first["env_kwargs"])
    try:
        spy = _Spy(env, config)
        outcome = run_episode(env, spy, seed=first["seed"], options=first["reset_options"],
                              event_frame=config.event_frame_spec,
                              done_grace_steps=GRACE_STEPS_AFTER_EXPERT_DONE)  # fmt: skip
    finally:
        env.close()
    rows = np.flatnonzero(cache.episode_index == 0)
    assert outcome.is_success and len(spy.inputs) == len(rows) == first["frames"]
    aps_error = []
    for step, row in enumerate(rows):
        stored, seen = cache.batch(np.array([row])), spy.inputs[step]
        assert torch.equal(stored[STATE_KEY][0], seen[STATE_KEY]), step
        if fusion == "adapter":
            assert torch.equal(stored[EVENT_FRAME_KEY][0], seen[EVENT_FRAME_KEY]), step
            aps_error.append((stored[IMAGE_KEY][0] - seen[IMAGE_KEY]).abs().mean())
        else:
            mine, theirs, painted = seen[OVERLAY_KEY], stored[OVERLAY_KEY][0], spy.events_only[step]
            assert torch.equal(mine[:, painted], theirs[:, painted]), step
            aps_error.append((mine - theirs)[:, ~painted].abs().mean())
    if fusion == "overlay":
        assert sum(int(p.sum()) for p in spy.events_only) > 0  # events painted some pixels
    assert float(torch.stack(aps_error).mean()) < 2 / 255  # AV1's error on the APS frame, in [0, 1] units


STACK = "Stack the red cube on the green cube."


def test_a_task_conditioned_run_reads_each_frames_instruction_and_acts_on_the_envs(dataset, tmp_path, capsys):
    """``EvlaConfig.tasks``: the cache holds each frame's instruction as LeRobot's own dataset
    gives it, a dataset with an instruction the config lacks is refused naming it, and the
    trained policy acts in the env on the env's instruction."""
    ds = _lerobot(dataset)
    names = [str(ds.meta.tasks.iloc[i].name) for i in range(len(ds.meta.tasks))]
    config = tiny("image", tasks=[STACK, *names])
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    plain = build_cache(dataset, tiny("image"), tmp_path / "cache", progress=False)
    assert cache.path != plain.path and plain.task is None and cache.manifest["tasks"] == config.tasks
    rows = np.array([0, len(cache) // 2, len(cache) - 1])
    assert cache.batch(rows)["task"] == [ds[int(i)]["task"] for i in rows]

    err = tmp_path / "unknown"
    assert (
        main(
            ["--dataset", str(dataset), "--out", str(err), "--config-json", _json(tmp_path, {**TINY, "tasks": [STACK]})]
        )
        == 2
    )
    message = capsys.readouterr().err
    assert names[0] in message and "EvlaConfig.tasks" in message and "Traceback" not in message

    out = tmp_path / "run"
    argv = ["--dataset", str(dataset), "--out", str(out), "--steps", "4", "--batch-size", "8", "--checkpoint-every",
            "4", "--config-json", _json(tmp_path, {**TINY, "tasks": config.tasks}), "--threads", "1", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    model = checkpoint_dirs(out)[-1] / "pretrained_model"
    weight = load_file(str(model / "model.safetensors"))["model.task_embedding.weight"]
    assert weight.shape == (len(config.tasks), TINY["head_hidden_dim"])
    assert weight[0].abs().sum() == 0 and weight[1:].abs().sum() > 0  # only the trained instructions moved
    both = ["--dataset", str(dataset), "--steps", "2", "--batch-size", "4", "--checkpoint-every", "2", "--threads", "1",
            "--no-progress", "--condition-on-task"]  # fmt: skip
    assert (
        main([*both, "--out", str(tmp_path / "flag"), "--config-json", _json(tmp_path, {**TINY, "tasks": [STACK]})])
        == 2
    )
    assert "already gives 'tasks'" in capsys.readouterr().err
    assert main([*both, "--out", str(tmp_path / "flag"), "--config-json", _json(tmp_path, TINY)]) == 0
    flagged, _, _ = load_evla_checkpoint(checkpoint_dirs(tmp_path / "flag")[-1] / "pretrained_model")
    assert flagged.config.tasks == names  # the dataset's instructions, by task index
    trained = next(config_id for config_id, color in enumerate(("red", "yellow", "green")) if f" {color} " in names[0])
    env = gym.make(TASK, width=86, height=64)
    try:
        runner = make_evla_policy(env, None, checkpoint=str(model))
        outcome = run_episode(env, runner, seed=0, options={"config": trained}, max_steps=3)
        assert env.unwrapped.task == names[0]
    finally:
        env.close()
    assert outcome.steps == 3


def _json(folder, fields) -> str:
    path = folder / f"config_{len(list(folder.glob('config_*.json')))}.json"
    path.write_text(json.dumps(fields))
    return str(path)
