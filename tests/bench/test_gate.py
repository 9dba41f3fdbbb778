"""The CI benchmark gate fails for the right reason: a deliberately broken policy, under the
committed baseline's recipe name, regresses against benchmarks/results/baselines/smoke_expert,
while the baseline compared with itself passes."""

import json
from pathlib import Path

from evla_sim.bench.cli import main
from evla_sim.bench.sweeps.presets import GENERAL_PRESETS
from evla_sim.bench.sweeps.run_sweep import run_sweep

BASELINE = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "baselines" / "smoke_expert"


def test_the_committed_baseline_passes_against_itself(tmp_path):
    assert main(["compare", str(BASELINE), str(BASELINE), "--markdown", str(tmp_path / "c.md")]) == 0
    assert "regressed" not in (tmp_path / "c.md").read_text().replace("0 regressed", "")


def test_a_broken_policy_fails_the_gate(tmp_path, capsys):
    # the recipe keeps the baseline's name, as a change that breaks the policy in place would
    recipe = tmp_path / "scripted_expert.json"
    recipe.write_text(
        json.dumps(
            {
                "name": "scripted_expert",
                "kind": "entry_point",
                "entry_point": "tests.bench.probe_policy:make_still",
                "event_frame": None,
            }
        )
    )
    # same cells as the baseline; episodes cut at 5 steps (the still arm would only time out)
    run_sweep(
        GENERAL_PRESETS["smoke"],
        [str(recipe)],
        tmp_path / "broken",
        configs=list(range(10)),
        env_kwargs={"width": 172, "height": 130, "max_episode_steps": 5},
        executor="inprocess",
        progress=False,
    )
    code = main(["compare", str(tmp_path / "broken"), str(BASELINE), "--markdown", str(tmp_path / "c.md")])
    out = capsys.readouterr().out
    assert code == 1
    assert out.count("regressed") >= 2  # both lux cells
    assert "regressed" in (tmp_path / "c.md").read_text()
