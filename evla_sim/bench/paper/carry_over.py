"""Keeping the episodes a stale evaluation still holds good.

An evaluation goes stale when any of its inputs changes (:meth:`StudyState.evaluation_inputs`),
most often one retrained policy among several. Each episode is a deterministic function of its
job (task, condition, configuration, seed, env settings), its policy and the code settings, so
the successful episodes of every policy whose identity is unchanged, under the same plan (but for
its list of policies), preset, evaluation version and code settings, are the episodes a re-run
would make again (on the same pinned packages and torch CPU capability,
``benchmarks/results/reproduction``). The pipeline copies them into the new results and runs
only the rest; failed episodes always run again.
"""

from __future__ import annotations

import json
from pathlib import Path

from evla_sim.records import ResultsFile


def _without_policies(inputs: dict) -> dict:
    """``inputs`` as its stamp stores them (JSON: tuples as lists), less the policies."""
    inputs = json.loads(json.dumps(inputs, sort_keys=True, default=str))
    plan = {k: v for k, v in inputs.get("plan", {}).items() if k != "policies"}
    return {**{k: v for k, v in inputs.items() if k != "policies"}, "plan": plan}


def reusable_policies(old_inputs: dict | None, new_inputs: dict) -> list[str]:
    """The policies of ``new_inputs`` whose episodes under ``old_inputs`` (a stale stamp's
    inputs; None: no stamp) can be kept: the same identity, and everything else but the policy
    list the same. Empty when anything else changed."""
    if not old_inputs or _without_policies(old_inputs) != _without_policies(new_inputs):
        return []
    old = old_inputs.get("policies", {})
    return [name for name, identity in new_inputs["policies"].items() if old.get(name) == identity]


def carry_over(old_results: Path, new_results: Path, policies: list[str]) -> int:
    """Append to ``new_results`` the successful (``"ok"``) records of ``policies`` in
    ``old_results`` (results.jsonl files); returns how many were kept."""
    if not policies or not Path(old_results).is_file():
        return 0
    keep = set(policies)
    target = ResultsFile(new_results)
    kept = 0
    for record in ResultsFile(old_results).load().values():
        if record["status"] == "ok" and record.get("job", {}).get("policy") in keep:
            target.append(record)
            kept += 1
    return kept
