"""A tiny study for the pipeline tests: two Pick-Place demonstrations, a tiny image policy
trained for a few steps, and a one-episode-per-policy sweep. ``python -m
tests.bench.pipeline_study ROOT [STAGE ...]`` runs its pipeline (the kill test's child)."""

import dataclasses
import sys

from evla_sim.bench.paper import study
from evla_sim.bench.sweeps.presets import GENERAL_PRESETS

TINY_CONFIG = {
    "image_height": 24, "image_width": 32, "vit_dim": 32, "vit_depth": 2, "vit_heads": 2, "patch_size": 8,
    "chunk_size": 8, "n_action_steps": 8, "head_hidden_dim": 32, "optimizer_lr": 1e-3,
}  # fmt: skip

DATASET = study.DatasetPlan("tiny_demos", (200.0,), 2)
POLICY = study.PolicyPlan(
    "tiny_image", ("tiny_demos",), "image", "a tiny test policy", TINY_CONFIG, steps=4, batch_size=4
)
EVALUATION = study.EvaluationPlan(
    "tiny_eval",
    GENERAL_PRESETS["smoke"],
    ("tiny_image", "scripted_expert"),
    seeds=(0,),
    lux=(200.0,),
    configs=(0,),
    max_episode_steps=30,
)
TINY_STUDY = study.Study((DATASET,), (POLICY,), (EVALUATION,))


def with_steps(steps: int, execution: dict | None = None) -> study.Study:
    """The tiny study with its policy trained for ``steps`` steps (and its recipe executing it
    with the options ``execution``)."""
    policy = dataclasses.replace(POLICY, steps=steps, execution=execution or {})
    return dataclasses.replace(TINY_STUDY, policies=(policy,))


if __name__ == "__main__":
    from evla_sim.bench.paper.pipeline import STAGES, Pipeline

    Pipeline(sys.argv[1], TINY_STUDY, progress=False).run(tuple(sys.argv[2:]) or STAGES, jobs=1, workers=1)
