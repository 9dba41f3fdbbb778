"""Policy recipes: files or names, strict fields with errors naming them, entry points, and the
variant overrides of the event frame."""

import json

import gymnasium as gym
import pytest

import evla_sim  # noqa: F401
from evla_sim.events import EventFrameSpec
from evla_sim.policies import load_recipe, make_policy
from evla_sim.policies.recipes import LEARNED_FACTORIES


def write(tmp_path, **fields):
    recipe = {
        "name": "mine",
        "kind": "entry_point",
        "entry_point": "tests.bench.probe_policy:make",
        "event_frame": {},
        "options": {"log_dir": str(tmp_path)},
        **fields,
    }
    path = tmp_path / f"{recipe['name']}.json"
    path.write_text(json.dumps(recipe))
    return str(path)


def test_the_scripted_expert_reads_no_event_frame():
    recipe = load_recipe("scripted_expert")
    assert recipe.kind == "scripted" and recipe.event_frame is None
    assert recipe.event_frame_for({"window_size": 500}) is None


def test_an_entry_point_recipe_builds_its_policy_with_the_variant_frame(tmp_path):
    recipe = load_recipe(write(tmp_path))
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        policy = make_policy(recipe, env, {"window_size": 500, "representation": "polarity_sum"})
        assert policy.event_frame == EventFrameSpec(window_size=500, representation="polarity_sum")
        assert make_policy(recipe, env).event_frame == EventFrameSpec()
    finally:
        env.close()


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"kind": "magic"}, "kind 'magic'"),
        ({"colour": "red"}, r"unknown field\(s\) \['colour'\]"),
        ({"event_frame": {"window": "sliding"}}, "bad event_frame.*sliding"),
        ({"entry_point": "no_colon"}, 'needs "entry_point"'),
        ({"name": "other"}, "named 'other'"),
        ({"checkpoint": "missing.pt"}, "checkpoint .*missing.pt.* does not exist"),
    ],
)
def test_bad_recipes_are_named(tmp_path, fields, message):
    path = write(tmp_path, **fields)
    if fields.get("name") == "other":  # the file keeps the name "mine"
        path = str(tmp_path / "mine.json")
        (tmp_path / "other.json").rename(path)
    with pytest.raises(ValueError, match=message):
        load_recipe(path)


def test_an_entry_point_that_does_not_load_is_named(tmp_path):
    recipe = load_recipe(write(tmp_path, entry_point="tests.bench.probe_policy:nope"))
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        with pytest.raises(ValueError, match="tests.bench.probe_policy:nope"):
            make_policy(recipe, env)
    finally:
        env.close()


def test_a_checkpoint_is_part_of_the_recipe_identity(tmp_path):
    (tmp_path / "weights.bin").write_bytes(b"a")
    first = load_recipe(write(tmp_path, checkpoint="weights.bin")).sha256
    (tmp_path / "weights.bin").write_bytes(b"b")
    assert load_recipe(write(tmp_path, checkpoint="weights.bin")).sha256 != first


def test_recipes_are_found_by_name_in_the_policy_path_first(tmp_path, monkeypatch):
    from evla_sim.policies.recipes import POLICY_PATH_ENV, available_recipes

    first, second = tmp_path / "first", tmp_path / "second"
    for folder in (first, second):
        folder.mkdir()
        write(folder)
    write(first, name="scripted_expert", kind="scripted", event_frame=None, options={})  # shadows the built-in
    monkeypatch.setenv(POLICY_PATH_ENV, f"{first}:{second}")
    assert {"mine", "scripted_expert"} <= set(available_recipes())
    assert load_recipe("mine").path == str(first / "mine.json")
    assert load_recipe("scripted_expert").path == str(first / "scripted_expert.json")
    monkeypatch.setenv(POLICY_PATH_ENV, str(second))
    assert load_recipe("mine").path == str(second / "mine.json") and "first" not in load_recipe("scripted_expert").path
    monkeypatch.delenv(POLICY_PATH_ENV)
    with pytest.raises(ValueError, match="unknown policy recipe 'mine'"):
        load_recipe("mine")


@pytest.mark.parametrize("entry_point", LEARNED_FACTORIES)
def test_a_learned_recipe_without_checkpoint_must_ask_for_random_weights(tmp_path, entry_point):
    """A forgotten checkpoint is refused when the recipe loads, not scored as random weights."""
    untrained = {"entry_point": entry_point, "checkpoint": None}
    with pytest.raises(ValueError, match=r'mine.json runs .* "checkpoint": null.*"random_weights": true'):
        load_recipe(write(tmp_path, **untrained, options={"fusion": "adapter"}))
    with pytest.raises(ValueError, match="mine.json: option \"random_weights\" must be true or false; got 'yes'"):
        load_recipe(write(tmp_path, **untrained, options={"random_weights": "yes"}))
    (tmp_path / "weights").mkdir()
    with pytest.raises(ValueError, match='option "random_weights" applies only without a "checkpoint"'):
        load_recipe(write(tmp_path, entry_point=entry_point, checkpoint="weights", options={"random_weights": True}))
    recipe = load_recipe(write(tmp_path, **untrained, options={"fusion": "adapter", "random_weights": True}))
    assert recipe.checkpoint is None and recipe.options["random_weights"] is True
    load_recipe(write(tmp_path, entry_point=entry_point, checkpoint="weights", options={}))  # trained: no option


@pytest.mark.parametrize("entry_point", LEARNED_FACTORIES)
def test_the_learned_factories_take_random_weights_only_as_true(entry_point):
    import importlib

    module, _, name = entry_point.partition(":")
    make = getattr(importlib.import_module(module), name)
    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        with pytest.raises(ValueError, match="random_weights must be True, or give a checkpoint; got random_weights=0"):
            make(env, None, random_weights=0)
    finally:
        env.close()


def test_check_recipe_names_the_file_of_a_variant_frame_that_does_not_apply(tmp_path):
    """The adapter recipes demosaic their count frame; a variant switching to the time surface
    (which has no demosaicked form) cannot apply to them."""
    from evla_sim.policies.recipes import RecipeError, check_recipe

    path = write(tmp_path, event_frame={"demosaic": True})
    with pytest.raises(RecipeError, match=rf"{path}: the variant's event-frame change .*time_surface.* does not apply"):
        check_recipe(load_recipe(path), None, [{}, {"representation": "time_surface"}])
    check_recipe(load_recipe(path), None, [{}, {"representation": "polarity_sum"}])


def test_check_recipe_builds_the_policy_once_and_names_the_file_when_it_does_not(tmp_path):
    from evla_sim.policies.recipes import RecipeError, check_recipe

    env = gym.make("EVLA/PickPlace-v0", width=86, height=64)
    try:
        check_recipe(load_recipe(write(tmp_path)), env, [{"window_size": 500}])
        path = write(tmp_path, options={"log_dir": str(tmp_path), "speed": 2})
        with pytest.raises(RecipeError, match=rf"{path}: its policy does not build: .*'speed'"):
            check_recipe(load_recipe(path), env)
        path = write(tmp_path, entry_point="tests.bench.probe_policy:FrameProbe.nope")
        with pytest.raises(RecipeError, match=rf"{path}: cannot load entry point"):
            check_recipe(load_recipe(path), env)
    finally:
        env.close()
