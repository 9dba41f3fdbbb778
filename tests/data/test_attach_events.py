"""An evla-sim dataset through LeRobot's own ``lerobot-edit-dataset delete_episodes`` (the real
command): the edited dataset lacks the raw events and evla-sim's metadata, evla-train says how
to re-attach them, and ``evla-record attach-events`` gives each kept episode back its own."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from evla_sim.data import EventStore, Recorder, RecordingSettings, paper_mix, read_episode_events
from evla_sim.data.cli import main as record_main
from evla_sim.data.integrity import dataset_problems
from evla_sim.train.cli import main as train_main

TASK = "EVLA/PickPlace-v0"
REPO = "evla-sim/attach-test"
LEROBOT_EDIT = Path(sys.executable).parent / "lerobot-edit-dataset"


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """Three Pick-Place demonstrations at 200 lux, 86x64."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("attach") / "demos"
    slots = paper_mix([TASK], lux=(200.0,), episodes_per_lux=3, recovery_episodes=0)
    Recorder(root, RecordingSettings(width=86, height=64), repo_id=REPO).record(slots, progress=False)
    return root


def delete_episode(source: Path, out: Path, episode: int) -> Path:
    cmd = [str(LEROBOT_EDIT), f"--repo_id={REPO}", f"--root={source}", f"--new_repo_id={REPO}-edited",
           f"--new_root={out}", "--operation.type=delete_episodes", f"--operation.episode_indices=[{episode}]"]  # fmt: skip
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1")
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return out


@pytest.mark.slow
def test_attach_events_restores_an_edited_dataset(source, tmp_path, capsys):
    edited = delete_episode(source, tmp_path / "edited", 1)
    assert not (edited / "events").exists()  # what LeRobot's tools drop

    assert train_main(["--dataset", str(edited), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "evla-record attach-events --dataset" in err and "Traceback" not in err

    assert record_main(["attach-events", "--dataset", str(edited), "--source", str(source)]) == 0
    assert "of 2 episodes" in capsys.readouterr().out
    assert dataset_problems(edited) == []
    # kept episodes 0 and 2 are now 0 and 1, each with its own events and journal record
    for new, old in ((0, 0), (1, 2)):
        np.testing.assert_array_equal(read_episode_events(edited, new), read_episode_events(source, old))
    journal = [json.loads(line) for line in (edited / "meta/evla_sim/episodes.jsonl").read_text().splitlines()]
    original = [json.loads(line) for line in (source / "meta/evla_sim/episodes.jsonl").read_text().splitlines()]
    original = [r for r in original if r["status"] == "ok"]
    assert [r["seed"] for r in journal] == [original[0]["seed"], original[2]["seed"]]
    assert [r["episode_index"] for r in journal] == [0, 1]
    # a frame's event index still points at its own events
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    item = LeRobotDataset(f"{REPO}-edited", root=edited)[-1]  # the last frame of old episode 2
    old = LeRobotDataset(REPO, root=source, episodes=[2])[-1]
    np.testing.assert_array_equal(EventStore(edited).for_item(item), EventStore(source).for_item(old))

    assert record_main(["attach-events", "--dataset", str(edited), "--source", str(source)]) == 2
    assert "already has evla-sim metadata" in capsys.readouterr().err


@pytest.mark.slow
def test_attach_events_refuses_a_source_the_episodes_did_not_come_from(source, tmp_path, capsys):
    edited = delete_episode(source, tmp_path / "edited", 0)
    other = tmp_path / "other"
    slots = paper_mix([TASK], lux=(75.0,), episodes_per_lux=1, recovery_episodes=0)
    Recorder(other, RecordingSettings(width=86, height=64), repo_id=REPO).record(slots, progress=False)
    assert record_main(["attach-events", "--dataset", str(edited), "--source", str(other)]) == 2
    err = capsys.readouterr().err
    assert "matches no episode of" in err and str(other) in err
    assert not (edited / "meta" / "evla_sim").exists() and not (edited / "events").exists()  # nothing written
