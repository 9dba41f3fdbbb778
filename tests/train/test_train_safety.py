"""evla-train does not lose or hide a run's data: it refuses to train afresh into a folder that
holds another run's checkpoints, writes ``loss.csv`` before each checkpoint (a kill right after a
checkpoint keeps its loss rows), and stops with an error on a non-finite loss before saving a
checkpoint of it. A synthetic in-memory cache (random frames) keeps these fast: nothing is
recorded."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import evla_sim.train.cache as cache_module
from evla_sim.data import ACTION_KEY, IMAGE_KEY, STATE_KEY
from evla_sim.policies.evla.configuration_evla import EvlaConfig
from evla_sim.policies.evla.processor_evla import load_evla_checkpoint
from evla_sim.train import loop
from evla_sim.train.cache import TrainingCache
from evla_sim.train.cli import main
from evla_sim.train.loop import checkpoint_dirs, read_losses, train

TINY = {
    "image_height": 24, "image_width": 32, "vit_dim": 32, "vit_depth": 2, "vit_heads": 2, "patch_size": 8,
    "chunk_size": 8, "n_action_steps": 8, "head_hidden_dim": 32, "device": "cpu", "optimizer_lr": 1e-3,
}  # fmt: skip

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> TrainingCache:
    """32 random frames in the layout of a built image-fusion cache."""
    rng = np.random.default_rng(0)
    n = 32
    return TrainingCache(
        path=tmp_path_factory.mktemp("cache"),
        manifest={
            "stats": {
                STATE_KEY: {"mean": [0.0] * 6, "std": [1.0] * 6},
                ACTION_KEY: {"mean": [0.0] * 6, "std": [1.0] * 6},
            }
        },
        images={IMAGE_KEY: rng.integers(0, 256, (n, 3, 24, 32), dtype=np.uint8)},
        state=rng.standard_normal((n, 6)).astype(np.float32),
        action=rng.standard_normal((n, 8, 6)).astype(np.float32),
        action_is_pad=np.zeros((n, 8), dtype=bool),
        episode_index=np.zeros(n, dtype=np.int64),
    )


def tiny(**changes) -> EvlaConfig:
    return EvlaConfig(**{**TINY, **changes, "fusion": "image"})


def steps_of(out: Path) -> list[int]:
    return [int(r[0]) for r in read_losses(out / "loss.csv")]


def test_a_fresh_run_into_a_folder_with_checkpoints_is_refused(cache, tmp_path):
    out = tmp_path / "run"
    train(cache, tiny(), out, steps=4, batch_size=8, checkpoint_every=2, progress=False)
    before = (out / "loss.csv").read_text()
    with pytest.raises(ValueError, match="already holds") as err:
        train(cache, tiny(), out, steps=2, batch_size=8, checkpoint_every=2, progress=False)
    assert str(out) in str(err.value) and "--resume" in str(err.value) and "--out" in str(err.value)
    assert [p.name for p in checkpoint_dirs(out)] == ["000002", "000004"]  # the old run is untouched
    assert (out / "loss.csv").read_text() == before


def test_the_cli_refuses_a_fresh_run_into_a_folder_with_checkpoints(tmp_path, capsys):
    out = tmp_path / "run"
    (out / "checkpoints" / "000500").mkdir(parents=True)
    (out / "checkpoints" / "000500" / loop.STATE_FILE).write_bytes(b"")
    assert main(["--dataset", str(tmp_path / "nowhere"), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "already holds" in err and str(out) in err and "--resume" in err and "Traceback" not in err
    assert not (out / "cache").exists()  # refused before any work


def test_a_kill_after_a_checkpoint_keeps_its_loss_rows(cache, tmp_path, monkeypatch):
    """A kill right after the step-4 checkpoint is written: loss.csv already holds rows 1-4, and
    a resume to 6 completes rows 1-6 (before: rows 3-4 were lost and never written again)."""
    out = tmp_path / "run"
    save = loop.save_checkpoint

    def save_then_die(out_, step, *args, **kwargs):
        path = save(out_, step, *args, **kwargs)
        if step == 4:
            raise KeyboardInterrupt("killed")
        return path

    monkeypatch.setattr(loop, "save_checkpoint", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(cache, tiny(), out, steps=6, batch_size=8, checkpoint_every=2, progress=False)
    assert checkpoint_dirs(out)[-1].name == "000004" and steps_of(out) == [1, 2, 3, 4]
    monkeypatch.setattr(loop, "save_checkpoint", save)
    train(cache, tiny(), out, steps=6, batch_size=8, checkpoint_every=2, resume=True, progress=False)
    assert steps_of(out) == [1, 2, 3, 4, 5, 6]


def test_a_non_finite_loss_stops_before_its_checkpoint(cache, tmp_path):
    out = tmp_path / "run"
    config = tiny(optimizer_lr=1e6)
    with pytest.raises(RuntimeError, match="non-finite") as err:  # before: NaN checkpoints, no error
        train(cache, config, out, steps=20, batch_size=8, checkpoint_every=1, progress=False, lr_schedule="constant")
    message, bad_step = str(err.value), err.value.step
    assert f"step {bad_step}" in message and "1e+06" in message and ("nan" in message or "inf" in message)
    found = checkpoint_dirs(out)
    assert bad_step >= 1 and (not found or int(found[-1].name) < bad_step)
    for checkpoint in found:  # every checkpoint kept has finite weights
        policy, _, _ = load_evla_checkpoint(checkpoint / loop.MODEL_DIR)
        assert all(p.isfinite().all() for p in policy.parameters())


def test_the_cli_reports_a_non_finite_loss_as_an_error(cache, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cache_module, "read_recording", lambda root: {})
    monkeypatch.setattr(cache_module, "build_cache", lambda *args, **kwargs: cache)
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps(TINY))
    argv = ["--dataset", str(tmp_path / "demos"), "--out", str(tmp_path / "run"), "--config-json", str(cfg),
            "--lr", "1e6", "--lr-schedule", "constant", "--steps", "20", "--batch-size", "8",
            "--checkpoint-every", "1", "--threads", "1", "--no-progress"]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("evla-train: error:") and "1e+06" in err and "Traceback" not in err


def test_non_finite_weights_stop_the_run_before_their_checkpoint(cache, tmp_path, monkeypatch):
    """A finite loss whose step left a NaN in the weights (an overflowing gradient) is caught at
    the checkpoint step: the error names the parameter, and the previous checkpoint stays newest."""
    out = tmp_path / "run"
    check = loop._non_finite_parameter
    found = iter([None, "model.head.weight"])  # the step-2 checkpoint is clean, step 4's is not
    monkeypatch.setattr(loop, "_non_finite_parameter", lambda policy: next(found))
    with pytest.raises(RuntimeError, match=r"step 4: non-finite weights in 'model.head.weight'") as err:
        train(cache, tiny(), out, steps=6, batch_size=8, checkpoint_every=2, progress=False)
    assert err.value.step == 4 and [p.name for p in checkpoint_dirs(out)] == ["000002"]
    assert steps_of(out) == [1, 2, 3, 4]

    policy = loop.EvlaPolicy(tiny())
    assert check(policy) is None
    name, param = next(iter(policy.named_parameters()))
    with torch.no_grad():
        param.view(-1)[0] = float("inf")
    assert check(policy) == name
