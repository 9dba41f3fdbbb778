"""evla-record end to end: a small dataset recorded through the full env and read back with
LeRobot (delta_timestamps, a DataLoader batch), raw events replayed exactly, metadata, errors,
resume, discarded failures and an interrupted save rolled back."""

import dataclasses
import json
import os
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.data import (
    ACTION_KEY,
    EVENT_FRAME_KEY,
    EVENTS_INDEX_KEY,
    FPS,
    IMAGE_KEY,
    MOTOR_NAMES,
    STATE_KEY,
    EventStore,
    Recorder,
    RecordingError,
    RecordingSettings,
    paper_mix,
    read_episode_events,
)
from evla_sim.data.commit import EpisodeCommit
from evla_sim.data.writer import scheduling_kept
from evla_sim.events import EventBuffer, EventFrameSpec, RecentCount, count_frame, to_uint8

TASK = "EVLA/PickPlace-v0"
REPO = "evla-sim/test"


def _lerobot_dataset(root, **kwargs):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(REPO, root=root, **kwargs)


def _journal(root):
    lines = (root / "meta" / "evla_sim" / "episodes.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two Pick-Place demonstrations: home pose at 200 lux, random pose at 40 lux."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("rec") / "demos"
    slots = paper_mix([TASK], lux=(200.0, 40.0), episodes_per_lux=1, recovery_episodes=0)
    slots[1] = type(slots[1])(TASK, 40.0, "random", "demo", 0)
    policy_before = os.sched_getscheduler(0), os.sched_getparam(0)
    report = Recorder(root, RecordingSettings(), repo_id=REPO).record(slots, progress=False)
    report.scheduling = (policy_before, (os.sched_getscheduler(0), os.sched_getparam(0)))
    return root, slots, report


def test_recording_leaves_the_cpu_scheduling_policy_alone(recorded):
    """LeRobot's AV1 encoder (SVT-AV1) makes the thread that starts it real-time (SCHED_FIFO 99)
    when run as root; the recorder restores the policy, so it and its children stay ordinary."""
    before, after = recorded[2].scheduling
    assert after == before


def test_dataset_reads_back_through_lerobot(recorded):
    root, _slots, report = recorded
    assert report.total_episodes == 2 and report.tasks[TASK].saved == 2 and report.tasks[TASK].failed_attempts == 0
    delta = {ACTION_KEY: [i / FPS for i in range(4)], EVENT_FRAME_KEY: [-1 / FPS, 0.0], STATE_KEY: [-1 / FPS, 0.0]}
    ds = _lerobot_dataset(root, delta_timestamps=delta)
    assert ds.num_episodes == 2 and len(ds) == report.total_frames == sum(r["frames"] for r in _journal(root))
    assert ds.fps == FPS and ds.meta.robot_type == "so100_follower"
    assert ds.meta.features[STATE_KEY]["names"] == list(MOTOR_NAMES) == ds.meta.features[ACTION_KEY]["names"]
    assert ds.meta.features[IMAGE_KEY]["dtype"] == "video" and ds.meta.features[EVENT_FRAME_KEY]["dtype"] == "image"

    item = ds[0]  # first frame: the chunk's past is padding
    assert item[ACTION_KEY].shape == (4, 6) and item[EVENT_FRAME_KEY].shape == (2, 3, 260, 346)
    assert item[f"{STATE_KEY}_is_pad"].tolist() == [True, False]
    assert item["task"].startswith("Pick up the") and item["task"].endswith("place it in the cup.")
    last = ds[ds.meta.episodes[0]["dataset_to_index"] - 1]  # the chunk runs past the episode's end
    assert last[f"{ACTION_KEY}_is_pad"].tolist() == [False, True, True, True]

    loader = torch.utils.data.DataLoader(
        ds, batch_size=4, shuffle=True, num_workers=0, generator=torch.Generator().manual_seed(0)
    )
    batch = next(iter(loader))
    assert batch[IMAGE_KEY].shape == (4, 3, 260, 346) and batch[ACTION_KEY].shape == (4, 4, 6)
    assert batch[EVENTS_INDEX_KEY].shape == (4, 2) and len(batch["task"]) == 4
    assert (
        batch[IMAGE_KEY].dtype == torch.float32
        and 0.0 <= float(batch[IMAGE_KEY].min()) <= float(batch[IMAGE_KEY].max()) <= 1.0
    )


def test_replay_reproduces_raw_events_states_and_event_frames(recorded):
    """Re-running each episode from its journal seed with the dataset's actions gives back the
    stored raw events and states exactly; the stored event frames are the paper's count frame of
    the newest 2000 stored events at each frame's time (so frames, index and file agree)."""
    root, _, _ = recorded
    ds = _lerobot_dataset(root)
    store = EventStore(root)
    for record in [r for r in _journal(root) if r["status"] == "ok"]:
        episode = record["episode_index"]
        meta = ds.meta.episodes[episode]
        start, stop = meta["dataset_from_index"], meta["dataset_to_index"]
        events = read_episode_events(root, episode)
        env = gym.make(record["task"], **record["env_kwargs"])
        obs, info = env.reset(seed=record["seed"], options=record["reset_options"])
        assert env.unwrapped.episode["objects"] == record["episode"]["objects"]
        buffer, window = EventBuffer([RecentCount(2000)]), RecentCount(2000)
        for i in range(start, stop):
            item = ds.hf_dataset[i]
            a, b = (int(v) for v in item[EVENTS_INDEX_KEY])
            assert np.array_equal(np.asarray(obs["events"]), events[a:b])
            assert np.array_equal(np.asarray(item[STATE_KEY], dtype=np.float32), obs["state"])
            buffer.append(np.asarray(events[a:b]))
            expected = to_uint8(count_frame(buffer.select(window, info["t_us"]), 260, 346, bayer=True))
            stored = np.rint(np.asarray(item[EVENT_FRAME_KEY]).transpose(1, 2, 0) * 255.0).astype(np.uint8)
            assert np.array_equal(stored, expected), f"event frame {i - start} of episode {episode}"
            obs, _, terminated, _truncated, info = env.step(np.asarray(item[ACTION_KEY], dtype=np.float32))
        assert b == events.size and info["is_success"] and terminated  # the episode ends at success
        assert store.until_item({"episode_index": episode, EVENTS_INDEX_KEY: [a, b]}).size == events.size
        env.close()
        assert events.size > 10_000  # the moving arm makes events at 200 and at 40 lux


def test_aps_video_matches_the_observation(recorded):
    """The lossy AV1 video keeps the APS frame: mean absolute error under 3 of 255."""
    root, _, _ = recorded
    ds = _lerobot_dataset(root)
    record = _journal(root)[0]
    env = gym.make(record["task"], **record["env_kwargs"])
    obs, _ = env.reset(seed=record["seed"], options=record["reset_options"])
    for i in range(20):
        obs, *_ = env.step(np.asarray(ds.hf_dataset[i][ACTION_KEY], dtype=np.float32))
    decoded = ds[20][IMAGE_KEY].permute(1, 2, 0).numpy() * 255.0
    assert np.abs(decoded - obs["image"]).mean() < 3.0
    env.close()


def test_metadata_holds_env_spec_sensor_and_window(recorded):
    root, _, _ = recorded
    meta = json.loads((root / "meta" / "evla_sim" / "recording.json").read_text())
    spec = meta["env_specs"][TASK]
    assert spec["id"] == TASK and spec["max_episode_steps"] == 1800
    assert meta["event_frame"] == EventFrameSpec(demosaic=True).to_dict()  # resolved for the colour sensor
    assert (
        EventFrameSpec.from_dict(meta["event_frame"]).describe()
        == "count of the newest 2000 events, demosaicked (RGGB)"
    )
    assert meta["sensor"]["width"] == 346 and meta["sensor"]["aps"]["exposure_s"] == 0.010
    assert meta["sensor"]["dvs"]["refractory_us"] > 0
    env = gym.make(TASK, **_journal(root)[0]["env_kwargs"])
    assert meta["sensor"] == json.loads(
        json.dumps(dataclasses.asdict(env.unwrapped.sensor_config))
    )  # what the env used
    env.close()
    assert meta["settings"] == RecordingSettings().to_dict()
    records = _journal(root)
    assert [r["lux"] for r in records] == [200.0, 40.0]
    assert [r["reset_options"]["random_arm_pose"] for r in records] == [False, True]
    # the stored spec plus an episode's kwargs make the same env
    env = gym.make(spec["id"], **records[1]["env_kwargs"])
    assert env.unwrapped.lux == 40.0 and env.spec.max_episode_steps == spec["max_episode_steps"]
    env.close()


def test_existing_dataset_without_resume_and_bad_paths_are_clear_errors(recorded, tmp_path):
    root, _, _ = recorded
    with pytest.raises(RecordingError, match=r"already holds an evla-sim dataset \(2 episodes\); pass --resume"):
        Recorder(root, repo_id=REPO)
    a_file = tmp_path / "file.txt"
    a_file.write_text("keep me")
    with pytest.raises(RecordingError, match="is a file, not a folder"):
        Recorder(a_file)
    assert a_file.read_text() == "keep me"
    (tmp_path / "stuff").mkdir()
    (tmp_path / "stuff" / "notes.txt").write_text("x")
    with pytest.raises(RecordingError, match="not empty and holds no dataset"):
        Recorder(tmp_path / "stuff")
    with pytest.raises(RecordingError, match="cannot create the output folder"):
        Recorder(a_file / "sub")
    with pytest.raises(RecordingError, match="cannot resume: .* does not exist"):
        Recorder(tmp_path / "nothing", resume=True)
    with pytest.raises(RecordingError, match=r"other settings \(event_frame.window_size: dataset 2000, now 500\)"):
        Recorder(root, RecordingSettings(event_frame=EventFrameSpec(window_size=500)), repo_id=REPO, resume=True)


def test_cli_errors_exit_2_with_a_message(recorded, capsys):
    from evla_sim.data.cli import main

    root, _, _ = recorded
    assert main(["--out", str(root), "--task", TASK, "--episodes-per-lux", "1", "--no-progress"]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert main(["--out", str(root), "--task", "EVLA/Nope-v0"]) == 2
    assert "unknown task(s) ['EVLA/Nope-v0']" in capsys.readouterr().err
    assert main(["--out", str(root), "--episodes-per-lux", "-2"]) == 2
    assert "episodes_per_lux must be an integer >= 0; got -2" in capsys.readouterr().err
    assert main(["--out", str(root), "--width", "0"]) == 2
    assert "width must be an integer >= 1; got 0" in capsys.readouterr().err
    empty = root.parent / "empty"
    assert main(["--out", str(empty), "--episodes-per-lux", "0", "--recovery", "0"]) == 2
    assert "the plan has no episodes" in capsys.readouterr().err and not empty.exists()


def test_the_cli_exits_1_when_slots_are_given_up(tmp_path, capsys):
    """It exited 0 although every expert attempt failed and the dataset lacks the episode."""
    from evla_sim.data.cli import main

    argv = ["--out", str(tmp_path / "short"), "--task", TASK, "--lux", "200", "--episodes-per-lux", "1",
            "--recovery", "0", "--width", "86", "--height", "64", "--max-episode-steps", "4", "--max-attempts", "1",
            "--no-progress"]  # fmt: skip
    assert main(argv) == 1
    assert "1 episode slot(s) given up after --max-attempts 1" in capsys.readouterr().err


def test_the_cli_records_at_the_size_asked(tmp_path, capsys):
    """``--width``/``--height``: the frames a stock LeRobot policy reads at their stored size."""
    from evla_sim.data.cli import main

    root = tmp_path / "small"
    argv = ["--out", str(root), "--task", TASK, "--lux", "200", "--episodes-per-lux", "1", "--recovery", "0",
            "--width", "128", "--height", "96", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    ds = _lerobot_dataset(root)
    assert tuple(ds[0][IMAGE_KEY].shape) == (3, 96, 128)
    settings = json.loads((root / "meta" / "evla_sim" / "recording.json").read_text())["settings"]
    assert (settings["width"], settings["height"]) == (128, 96)
    assert {(r["env_kwargs"]["width"], r["env_kwargs"]["height"]) for r in _journal(root)} == {(128, 96)}


def test_resume_appends_new_slots_and_skips_done_ones(recorded, tmp_path):
    root, slots, _ = recorded
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    extra = type(slots[0])(TASK, 75.0, "home", "demo", 0)
    report = Recorder(copy, RecordingSettings(), repo_id=REPO, resume=True).record(slots + [extra], progress=False)
    assert report.skipped_done == 2 and report.tasks[TASK].saved == 1 and report.total_episodes == 3
    ds = _lerobot_dataset(copy)
    assert ds.num_episodes == 3 and ds.hf_dataset[len(ds) - 1]["episode_index"] == 2
    assert read_episode_events(copy, 2).size > 0
    assert [r["episode_index"] for r in _journal(copy)] == [0, 1, 2]


def test_expert_failures_are_not_saved(tmp_path):
    """A time limit too short for the expert: every attempt fails, is counted and logged, and
    nothing reaches the dataset."""
    root = tmp_path / "fails"
    settings = RecordingSettings(max_episode_steps=4, max_attempts=2, env_kwargs={"aps_noise": False})
    slots = paper_mix([TASK], lux=(200.0,), episodes_per_lux=1, recovery_episodes=0)
    report = Recorder(root, settings, repo_id=REPO).record(slots, progress=False)
    sensor = json.loads((root / "meta" / "evla_sim" / "recording.json").read_text())["sensor"]
    assert sensor["aps"]["noise"] is False and sensor["dvs"]["noise"] is True  # what the env used, not a default
    tally = report.tasks[TASK]
    assert (tally.saved, tally.failed_attempts, tally.given_up_slots) == (0, 2, 1)
    assert report.total_episodes == 0 and not (root / "data").exists() and not (root / "images").exists()
    records = _journal(root)
    assert [(r["status"], r["reason"], r["frames"]) for r in records] == [("failed", "time limit", 4)] * 2
    assert records[0]["seed"] != records[1]["seed"]
    # resuming does not retry spent seeds: both attempts are used up
    report = Recorder(root, settings, repo_id=REPO, resume=True).record(slots, progress=False)
    assert report.tasks[TASK].failed_attempts == 0 and report.tasks[TASK].given_up_slots == 1


def test_an_interrupted_save_is_rolled_back_on_resume(recorded, tmp_path):
    """The state a kill leaves after LeRobot wrote episode 2 but before the journal committed it:
    resume removes that episode, and the dataset loads with the committed two."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, _, _ = recorded
    copy = tmp_path / "crashed"
    shutil.copytree(root, copy)
    before = sorted(p.relative_to(copy) for p in copy.rglob("*") if p.is_file())
    EpisodeCommit(copy).begin(2)
    ds = LeRobotDataset.resume(REPO, root=copy)
    rng = np.random.default_rng(0)
    for i in range(5):
        ds.add_frame(
            {
                IMAGE_KEY: rng.integers(0, 255, (260, 346, 3), dtype=np.uint8),
                EVENT_FRAME_KEY: np.zeros((260, 346, 3), np.uint8),
                EVENTS_INDEX_KEY: np.array([0, 0]),
                STATE_KEY: np.zeros(6, np.float32),
                ACTION_KEY: np.zeros(6, np.float32),
                "task": "a task never committed",
            }
        )
    with scheduling_kept():  # the AV1 encoder would leave the test process real-time
        ds.save_episode()
        ds.finalize()
    assert json.loads((copy / "meta" / "info.json").read_text())["total_episodes"] == 3

    recorder = Recorder(copy, RecordingSettings(), repo_id=REPO, resume=True)
    assert recorder.rolled_back == 2
    after = sorted(p.relative_to(copy) for p in copy.rglob("*") if p.is_file())
    assert after == before
    back = _lerobot_dataset(copy)
    assert back.num_episodes == 2 and "a task never committed" not in back.meta.tasks.index


@pytest.mark.slow
def test_a_killed_recording_loses_only_the_episode_in_progress(tmp_path):
    """SIGKILL ``evla-record`` while it records its second episode: the first stays readable,
    and ``--resume`` records the second."""
    import os
    import signal
    import subprocess
    import sys
    import time

    root = tmp_path / "killed"
    args = [
        "--out",
        str(root),
        "--repo-id",
        REPO,
        "--task",
        TASK,
        "--lux",
        "200",
        "--episodes-per-lux",
        "2",
        "--recovery",
        "0",
        "--no-progress",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "evla_sim.data.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    journal = root / "meta" / "evla_sim" / "episodes.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_text().count('"status": "ok"') == 1:
            break
        time.sleep(0.2)
    time.sleep(3.0)  # well into the second episode's rollout (an episode takes ~10 s)
    assert proc.poll() is None, "the recording ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()

    assert [r["episode_index"] for r in _journal(root)] == [0]
    assert _lerobot_dataset(root).num_episodes == 1
    from evla_sim.data.cli import main

    assert main([*args, "--resume"]) == 0
    ds = _lerobot_dataset(root)
    assert ds.num_episodes == 2 and not (root / "images").exists()
    assert [r["episode_index"] for r in _journal(root)] == [0, 1]


def test_dart_noise_moves_the_arm_while_the_stored_actions_stay_the_experts(tmp_path):
    """With action_noise_deg, the env executes the stored action plus the episode's noise: the
    stored states replay exactly with the noise added back and not without it, so the stored
    action is the expert's clean one (the DART label); the journal says how it was made."""
    from evla_sim.data.dart import ActionNoise

    root = tmp_path / "dart"
    settings = RecordingSettings(width=86, height=64, action_noise_deg=3.0)
    slots = paper_mix([TASK], lux=(200.0,), episodes_per_lux=1, recovery_episodes=0)
    Recorder(root, settings, repo_id=REPO).record(slots[:1], progress=False)
    (record,) = [r for r in _journal(root) if r["status"] == "ok"]
    assert "N(0, 3 deg) per arm joint (DART)" in record["made_by"]["executed"]
    ds = _lerobot_dataset(root)
    actions = np.stack([np.asarray(ds.hf_dataset[i][ACTION_KEY], np.float32) for i in range(len(ds))])
    states = np.stack([np.asarray(ds.hf_dataset[i][STATE_KEY], np.float32) for i in range(len(ds))])
    gaps = {}
    for noisy in (True, False):
        env = gym.make(record["task"], **record["env_kwargs"])
        noise = ActionNoise.for_episode(3.0, record["seed"])
        obs, _ = env.reset(seed=record["seed"], options=record["reset_options"])
        seen = []
        for a in actions:
            seen.append(obs["state"].copy())
            obs, *_ = env.step(noise(a) if noisy else a)
        env.close()
        gaps[noisy] = float(np.abs(np.stack(seen) - states).max())
    assert gaps[True] == 0.0 and gaps[False] > 0.5, gaps  # degrees
    assert (
        json.loads((root / "meta" / "evla_sim" / "recording.json").read_text())["settings"]["action_noise_deg"] == 3.0
    )


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"exposure_s": 5.0}, "exposure_s must be at most 1 s; got 5.0"),
        ({"device_seed": -1}, "device_seed must be an integer >= 0; got -1"),
    ],
)
def test_settings_the_sensor_would_refuse_are_refused_before_any_episode(changes, message, capsys):
    from evla_sim.data.cli import main

    with pytest.raises(ValueError, match=message):
        RecordingSettings(**changes)
    flag, value = next(iter(changes.items()))
    assert main(["--out", "never", f"--{flag.replace('_', '-')}", str(value), "--plan"]) == 2  # --plan too
    assert message in capsys.readouterr().err


def test_dart_noise_is_refused_unless_finite_and_not_negative():
    for bad in (-1.0, float("nan"), True):
        with pytest.raises(ValueError, match="action_noise_deg must be a finite number >= 0"):
            RecordingSettings(action_noise_deg=bad)
    assert "action_noise_deg" not in RecordingSettings().to_dict()  # older datasets resume unchanged
    assert "action_noise_correlation_s" not in RecordingSettings().to_dict()
    with pytest.raises(ValueError, match="action_noise_correlation_s must be a finite number >= 0; got -1"):
        RecordingSettings(action_noise_deg=1.0, action_noise_correlation_s=-1)
    with pytest.raises(ValueError, match="action_noise_correlation_s=0.5 needs action_noise_deg > 0"):
        RecordingSettings(action_noise_correlation_s=0.5)
    correlated = RecordingSettings(action_noise_deg=1.5, action_noise_correlation_s=0.5)
    assert RecordingSettings.from_dict(correlated.to_dict()) == correlated
    with pytest.raises(ValueError, match="device_seed must be an integer >= 0; got 1.5"):
        RecordingSettings(device_seed=1.5)


def test_evla_sim_opens_its_datasets_without_the_torchcodec_traceback(recorded, caplog):
    """Given no decoder, LeRobot logs torchcodec's whole loading traceback wherever torchcodec
    does not load (no FFmpeg libraries); evla-sim passes the choice itself, so reading a dataset
    for training logs none, and the frames decode."""
    import logging

    from evla_sim.data.writer import video_backend
    from evla_sim.train.cache import open_dataset, read_recording

    root = recorded[0]
    with caplog.at_level(logging.WARNING):
        ds = open_dataset(root, read_recording(root))
        image = ds[0][IMAGE_KEY]
    assert not [r for r in caplog.records if "torchcodec" in r.getMessage()]
    assert ds._video_backend == video_backend() in ("torchcodec", "pyav")
    assert image.shape[0] == 3 and float(image.max()) > 0


def test_no_lerobot_policy_takes_the_event_index_as_an_input(recorded):
    """Format 3 stores the per-frame event index outside observation.*: LeRobot's own feature
    mapping (what lerobot-train builds a policy's inputs from) leaves it out."""
    from lerobot.utils.feature_utils import dataset_to_policy_features

    ds = _lerobot_dataset(recorded[0])
    assert EVENTS_INDEX_KEY == "events_index" and EVENTS_INDEX_KEY in ds.meta.features
    assert set(dataset_to_policy_features(ds.meta.features)) == {IMAGE_KEY, EVENT_FRAME_KEY, STATE_KEY, ACTION_KEY}


def test_a_format_2_dataset_is_refused_by_name_with_how_to_re_record_it(recorded, tmp_path):
    from evla_sim.data.aedat4_export import export_episode_aedat4
    from evla_sim.train.cache import DatasetError, read_recording

    old = tmp_path / "old"
    shutil.copytree(recorded[0], old)
    meta = old / "meta" / "evla_sim" / "recording.json"
    recording = json.loads(meta.read_text())
    meta.write_text(json.dumps({**recording, "format_version": 2}))
    message = "is evla-sim dataset format 2; this evla-sim reads format 3 .*Re-record it: `evla-bench pipeline"
    with pytest.raises(DatasetError, match=message):
        read_recording(old)
    with pytest.raises(RecordingError, match="cannot resume: .*" + message):
        Recorder(old, RecordingSettings(), repo_id=REPO, resume=True)
    with pytest.raises(RecordingError, match=message):
        export_episode_aedat4(old, 0, tmp_path / "ep0.aedat4")
