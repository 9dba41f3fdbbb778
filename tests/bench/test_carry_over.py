"""Which episodes a stale evaluation keeps: only those of unchanged policies, and only when
nothing else about the evaluation changed; failed episodes always run again."""

import json

from evla_sim.bench.paper.carry_over import carry_over, reusable_policies
from evla_sim.records import ResultsFile

INPUTS = {
    "plan": {"name": "lowlight", "policies": ["a", "b"], "seeds": [0, 1]},
    "preset": {"name": "lowlight"},
    "policies": {"a": "hash-a", "b": "hash-b"},
    "eval_version": 3,
    "code": {"sensor": {"threshold": 0.2}},
}


def changed(**parts) -> dict:
    return json.loads(json.dumps({**INPUTS, **parts}))


def test_only_the_unchanged_policies_are_reusable():
    assert reusable_policies(INPUTS, changed(policies={"a": "hash-a", "b": "new"})) == ["a"]
    added = changed(plan={**INPUTS["plan"], "policies": ["a", "b", "c"]}, policies={**INPUTS["policies"], "c": "c"})
    assert reusable_policies(INPUTS, added) == ["a", "b"]
    assert reusable_policies(None, INPUTS) == []
    as_planned = {**INPUTS, "plan": {**INPUTS["plan"], "seeds": (0, 1)}}  # the plan's tuples, the stamp's lists
    assert reusable_policies(INPUTS, as_planned) == ["a", "b"]


def test_nothing_is_reusable_when_anything_but_the_policies_changed():
    assert reusable_policies(INPUTS, changed(code={"sensor": {"threshold": 0.25}})) == []
    assert reusable_policies(INPUTS, changed(plan={**INPUTS["plan"], "seeds": [0]})) == []
    assert reusable_policies(INPUTS, changed(preset={"name": "lowlight", "lux": [20]})) == []
    assert reusable_policies(INPUTS, changed(eval_version=4)) == []


def test_carry_over_keeps_the_ok_records_of_the_named_policies(tmp_path):
    old = ResultsFile(tmp_path / "old.jsonl")
    for key, policy, status in (("1", "a", "ok"), ("2", "a", "failed"), ("3", "b", "ok")):
        old.append({"key": key, "status": status, "job": {"policy": policy}})
    assert carry_over(old.path, tmp_path / "new" / "results.jsonl", ["a"]) == 1
    assert list(ResultsFile(tmp_path / "new" / "results.jsonl").load()) == ["1"]
    assert carry_over(tmp_path / "missing.jsonl", tmp_path / "x.jsonl", ["a"]) == 0
