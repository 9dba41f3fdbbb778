"""The learned policies committed in policies/: each recipe loads its exported checkpoint (small,
float16, described by its training.json, reading the event frame its recipe names) and drives
the env through evla-bench, where the windows preset changes the frame it is given."""

import json
from pathlib import Path

import pytest
from safetensors.torch import load_file

from evla_sim.bench.paper.evaluations import WINDOWS
from evla_sim.bench.paper.study import PAPER_STUDY
from evla_sim.bench.sweeps.presets import Condition, Preset
from evla_sim.bench.sweeps.run_sweep import run_sweep
from evla_sim.events import EventFrameSpec
from evla_sim.policies import available_recipes, load_recipe

STUDY = {p.name: p.fusion for p in PAPER_STUDY.policies}
LEARNED = {name: fusion for name, fusion in STUDY.items() if name in set(available_recipes())}
"""The study's policies whose recipes are committed, with their fusion modes."""
MAX_CHECKPOINT_BYTES = 10 * 2**20

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_the_learned_recipes_are_committed():
    assert {"image_only_200lux", "overlay_200lux", "adapter_200lux"} <= set(LEARNED)


@pytest.mark.parametrize("name", sorted(LEARNED))
def test_a_committed_checkpoint_is_small_half_precision_and_described(name):
    recipe = load_recipe(name)
    folder = Path(recipe.checkpoint)
    assert sum(p.stat().st_size for p in folder.iterdir()) <= MAX_CHECKPOINT_BYTES
    assert {str(v.dtype) for v in load_file(str(folder / "model.safetensors")).values()} == {"torch.float16"}
    info = json.loads((folder / "training.json").read_text())
    config = json.loads((folder / "config.json").read_text())
    assert info["config"] == config and config["type"] == "evla" and config["fusion"] == LEARNED[name]
    assert info["steps"] > 0 and info["final_loss"] > 0 and info["dataset_frames"] > 0 and info["parameters"] > 0
    stamp = folder / "pipeline.json"  # an export of evla-bench pipeline names its finished inputs
    if stamp.is_file():
        assert json.loads(stamp.read_text())["complete"] and json.loads(stamp.read_text())["name"] == name
    if LEARNED[name] == "image":
        assert recipe.event_frame is None and config["event_frame"] is None
    else:
        assert recipe.event_frame == EventFrameSpec.from_dict(config["event_frame"])


def _untrained_events_recipe(folder: Path) -> str:
    """The fourth fusion mode, ``events`` (no committed checkpoint: a diagnostic), untrained and tiny."""
    tiny = {"image_height": 24, "image_width": 32, "vit_dim": 32, "vit_depth": 2, "vit_heads": 2, "patch_size": 8,
            "chunk_size": 4, "n_action_steps": 4, "head_hidden_dim": 32}  # fmt: skip
    recipe = {
        "name": "tiny_events",
        "kind": "entry_point",
        "description": "untrained tiny events-only policy (tests)",
        "event_frame": EventFrameSpec().resolve(bayer=True).to_dict(),
        "checkpoint": None,
        "entry_point": "evla_sim.policies.evla.rollout_policy:make_evla_policy",
        "options": {"fusion": "events", "random_weights": True, **tiny},
    }
    path = folder / "tiny_events.json"
    path.write_text(json.dumps(recipe))
    return str(path)


def test_each_fusion_mode_drives_the_env_through_evla_bench(tmp_path):
    """Three steps per episode at 86x64, two window variants: the event-reading policies are
    handed each variant's frame (its results row says which), the image-only one is noted."""
    variants = WINDOWS.variants[:2]
    preset = Preset("two-windows", "two window variants", (Condition("200 lux", 200.0),), variants=variants)
    events = _untrained_events_recipe(tmp_path)
    kinds = {**LEARNED, events: "events"}
    result = run_sweep(
        preset,
        [*sorted(LEARNED), events],
        tmp_path / "run",
        configs=[0],
        env_kwargs={"width": 86, "height": 64, "max_episode_steps": 3},
        executor="inprocess",
        progress=False,
    )
    rows = result["records"]
    assert len(rows) == 2 * len(kinds) and all(r["status"] == "ok" and r["steps"] == 3 for r in rows)
    for row in rows:
        name, variant = row["job"]["policy"], row["job"]["variant"]
        if kinds[name] == "image":
            assert row["event_frame"] is None
        else:
            want = load_recipe(name).event_frame.replace(**variant["event_frame"]).resolve(bayer=True)
            assert row["event_frame"] == want.to_dict()
    assert any("image_only_200lux reads no event frame" in n for n in result["notes"])
