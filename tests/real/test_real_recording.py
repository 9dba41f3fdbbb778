"""Teleoperated recording on the real driver (AEDAT4 replay, fake follower and leader) in the
sim's dataset format, read back with LeRobot and the raw-event store; and the AEDAT4 export of
a recorded episode (evla-record export-aedat4), whose events are the episode's exactly."""

import json

import numpy as np
import pytest

from evla_sim.data import (
    ACTION_KEY,
    EVENT_FRAME_KEY,
    EVENTS_INDEX_KEY,
    IMAGE_KEY,
    MOTOR_NAMES,
    STATE_KEY,
    EventStore,
    RecordingSettings,
    read_episode_events,
)
from evla_sim.data.cli import main as record_main
from evla_sim.data.real_recorder import RealRecorder
from evla_sim.events import EventFrameBuilder, EventFrameSpec
from evla_sim.real.aedat4 import read_aedat4
from evla_sim.real.camera import Aedat4Replay
from evla_sim.real.env import RealSo100Env
from evla_sim.robot import step_time_us

REPO = "evla-sim/real-test"


@pytest.fixture
def recorded(tmp_path, replay_file, fake_arm, fake_leader, one_torch_thread):
    path, events, frames = replay_file
    arm, _follower = fake_arm
    leader, leader_chain = fake_leader
    leader_chain.servo("shoulder_pan").position = 2048 + 60  # the hand holds the leader off centre
    env = RealSo100Env(arm, Aedat4Replay(path), task="Pick up the red cube and place it in the cup.")
    root = tmp_path / "real_demos"
    settings = RecordingSettings(max_episode_steps=5)
    with env:
        report = RealRecorder(root, env, leader, settings, repo_id=REPO, image_writer_threads=0).record_episodes(
            2, progress=False
        )
    return root, report, events, frames, leader


def test_real_episodes_are_in_the_sims_format(recorded):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, report, events, _frames, _leader = recorded
    assert report.total_episodes == 2 and report.total_frames == 10
    ds = LeRobotDataset(REPO, root=root)
    assert ds.meta.robot_type == "so100_follower" and ds.fps == 30
    assert ds.meta.features[IMAGE_KEY]["dtype"] == "video" and ds.meta.features[EVENT_FRAME_KEY]["dtype"] == "image"
    assert ds.meta.features[STATE_KEY]["names"] == list(MOTOR_NAMES) == ds.meta.features[ACTION_KEY]["names"]
    meta = json.loads((root / "meta" / "evla_sim" / "recording.json").read_text())
    assert meta["source"] == "real" and meta["sensor"]["width"] == 346 and meta["event_frame"]["demosaic"] is True
    journal = [json.loads(x) for x in (root / "meta" / "evla_sim" / "episodes.jsonl").read_text().splitlines()]
    assert [r["episode_index"] for r in journal] == [0, 1] and all(r["source"] == "real" for r in journal)
    # episode 0 holds steps 0..4 of the replay; episode 1 continues the recording from step 5
    ep0 = read_episode_events(root, 0)
    assert np.array_equal(ep0, events[(events["t"] > 0) & (events["t"] <= step_time_us(4))])
    item = ds[3]
    assert item["task"] == "Pick up the red cube and place it in the cup."
    assert float(item[ACTION_KEY][0]) == pytest.approx(60 * 360 / 4095, abs=1e-3)  # the leader's pan
    store = EventStore(root)
    assert np.array_equal(store.until_item(item), ep0[: int(item[EVENTS_INDEX_KEY][1])])
    builder = EventFrameBuilder(EventFrameSpec(), 260, 346, bayer=True)
    builder.append(store.until_item(item))
    stored = np.rint(np.moveaxis(np.asarray(item[EVENT_FRAME_KEY]), 0, -1) * 255).astype(np.uint8)
    assert np.array_equal(stored, builder.frame(step_time_us(3)))  # what the policy would see


def test_export_aedat4_holds_the_episodes_events(recorded, tmp_path, capsys):
    root = recorded[0]
    out = tmp_path / "ep1.aedat4"
    assert record_main(["export-aedat4", "--dataset", str(root), "--episode", "1", "--out", str(out)]) == 0
    assert "5 APS frames" in capsys.readouterr().out
    rec = read_aedat4(out)
    assert rec.bayer is True  # the dataset's colour sensor, recorded in the file
    assert np.array_equal(rec.events, read_episode_events(root, 1))
    assert [f.t_us for f in rec.frames] == [step_time_us(i) for i in range(5)]
    assert all(f.exposure_us == 10_000 and f.image.shape == (260, 346, 3) for f in rec.frames)
    # a plain dv-processing reader sees the times shifted by the exposure, and the file says so
    import dv_processing as dv

    plain = dv.io.MonoCameraRecording(str(out))
    assert plain.getNextFrame().timestamp == 0  # the reset frame's exposure starts the file
    description = plain.getStreamMetadataValue("events", "description")
    assert "+ 10000 us" in description and "evla_time_offset_us" in description
    # the APS frames are the dataset's (lossy AV1 video) frames as LeRobot decodes them, exactly
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO, root=root, episodes=[1])
    for i, frame in enumerate(rec.frames):
        decoded = np.rint(np.moveaxis(np.asarray(ds[i][IMAGE_KEY]), 0, -1) * 255).astype(np.uint8)
        assert np.array_equal(frame.image, decoded)
    assert (
        record_main(["export-aedat4", "--dataset", str(root), "--episode", "9", "--out", str(tmp_path / "x.aedat4")])
        == 2
    )
    assert "episode must be an integer in 0 ... 1" in capsys.readouterr().err
    assert record_main(["export-aedat4", "--dataset", str(tmp_path), "--episode", "0", "--out", str(out)]) == 2
    assert "holds no evla-sim dataset" in capsys.readouterr().err


def test_evla_record_real_on_a_replay_with_fake_arms(replay_file, tmp_path, capsys, one_torch_thread):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = tmp_path / "real"
    argv = ["--real", "--fake-arms", "--replay", str(replay_file[0]), "--out", str(out), "--episodes", "1",
            "--episode-time-s", "0.2", "--instruction", "Stack the cubes.", "--repo-id", REPO,
            "--image-writer-threads", "0", "--no-progress", "--calibration-dir", str(tmp_path / "cal")]  # fmt: skip
    assert record_main(argv) == 0
    ds = LeRobotDataset(REPO, root=out)
    assert ds.num_episodes == 1 and len(ds) == 6 and ds[0]["task"] == "Stack the cubes."
    assert record_main([*argv[:-2], "--calibration-dir", str(tmp_path / "cal2")]) == 2  # the folder holds a dataset
    assert "already holds an evla-sim dataset" in capsys.readouterr().err
    assert record_main(["--real", "--out", str(tmp_path / "y"), "--fake-arms", "--replay", str(replay_file[0])]) == 2
    assert "--instruction" in capsys.readouterr().err


def test_a_real_dataset_resumes_with_the_same_settings_only(recorded, replay_file, tmp_path, one_torch_thread):
    from evla_sim.data import RecordingError
    from evla_sim.real.arm import ArmConfig, So100Arm
    from evla_sim.real.fake_bus import make_fake_follower

    root, leader = recorded[0], recorded[4]
    config = ArmConfig(port="/dev/fake-2", robot_id="two", calibration_dir=str(tmp_path / "cal2"))
    env = RealSo100Env(So100Arm(config, make_fake_follower(config)), Aedat4Replay(replay_file[0]), task="Again.")
    with env:
        with pytest.raises(RecordingError, match="max_episode_steps: dataset 5, now 4"):
            RealRecorder(root, env, leader, RecordingSettings(max_episode_steps=4), repo_id=REPO, resume=True)
        recorder = RealRecorder(
            root, env, leader, RecordingSettings(max_episode_steps=5), repo_id=REPO, resume=True, image_writer_threads=0
        )
        report = recorder.record_episodes(1, progress=False)
    assert report.total_episodes == 3 and report.total_frames == 15
    with pytest.raises(RecordingError, match="not the camera's"):
        RealRecorder(tmp_path / "other", env, leader, RecordingSettings(exposure_s=0.02), repo_id=REPO)
