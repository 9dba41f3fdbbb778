"""The main job: the sim's version of Tab. 1 of "E-VLA: Event-Augmented Vision-Language-Action
Model for Dark and Blurred Scenes" (Pick-Place in low light), from the committed policies.

The committed image-only, overlay and adapter policies (trained on the paper's 200/100/75/40-lux
mix) and the scripted expert (the ceiling row) are scored on the 10 fixed Pick-Place
configurations at four of the paper's six low-light levels, one seed each, episodes cut at 600
control steps (20 s at 30 Hz) as in the full study (:mod:`evla_sim.bench.paper.study`). That is 160
episodes, about half an hour on two cores; ``evla-bench pipeline`` runs the full table (all six
levels, two seeds, five methods) into ``benchmarks/results/lowlight/``.
"""

from __future__ import annotations

from pathlib import Path

from evla_sim.bench.paper.evaluations import LOWLIGHT

POLICIES: tuple[str, ...] = ("image_only", "overlay", "adapter", "scripted_expert")
LUX: tuple[float, ...] = (75.0, 40.0, 30.0, 20.0)
MAX_EPISODE_STEPS = 600
"""Control steps (30 Hz) per episode, as in the study's sweeps: about twice the expert's episode."""


def run(
    out: Path,
    *,
    lux: tuple[float, ...] = LUX,
    configs: list[int] | None = None,
    seeds: tuple[int, ...] = (0,),
    max_episode_steps: int = MAX_EPISODE_STEPS,
    workers: int | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """Run (or, with ``resume``, finish) the main job into ``out``; returns the sweep's summary
    (what ``results.json`` holds). ``lux`` must be levels of the ``lowlight`` preset (75, 40, 35,
    30, 25, 20); a ValueError names any other."""
    from evla_sim.bench.sweeps.run_sweep import Sweep

    sweep = Sweep(
        LOWLIGHT.with_lux(lux),
        tuple(POLICIES),
        configs=configs,
        seeds=seeds,
        env_kwargs={"max_episode_steps": max_episode_steps},
    )
    return sweep.run(Path(out), executor="pool", workers=workers, resume=resume, progress=progress)


def paper_table(result: dict, out: Path) -> str:
    """The run's success rates beside the paper's Tab. 1, as Markdown."""
    from evla_sim.bench.paper import paper_comparison

    table = paper_comparison.compare_evaluation("lowlight", result, str(out))
    table["rows"] = [r for r in table["rows"] if r["row"] in POLICIES]
    return paper_comparison.to_markdown({"lowlight": table})
