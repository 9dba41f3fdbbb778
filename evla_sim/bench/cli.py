"""evla-bench: evla-sim's benchmarks.

Usage::

    evla-bench table1                       # the main job: the sim's Tab. 1 from the committed
                                            # policies (image only, overlay, adapter, expert)
    evla-bench expert                       # scripted expert, 10 fixed configurations of each task
                                            # at 200, 75, 40 and 20 lux: the partial-credit tables
    evla-bench expert --task EVLA/PickPlace-v0 --seeds 50 --lux 200 20   # 50 random spawns
    evla-bench run --preset lowlight --out runs/ll   # a sweep: tables, heatmap PNG, JSON, CSV
    evla-bench run --preset lowlight --out runs/ll --resume   # finish a killed run
    evla-bench run --executor ray --address auto     # the same sweep on a Ray cluster
    evla-bench run --preset smoke --rerun rrd/       # ... and one Rerun recording per episode
    evla-bench run --preset smoke --policy outputs/train/act/checkpoints/last/pretrained_model
                                            # any LeRobot checkpoint folder beside the recipes
    evla-bench compare runs/ll benchmarks/results/main   # CI gate: exit 1 if a cell regressed
    evla-bench pipeline                     # the paper study: record, train, evaluate, tables
    evla-bench pipeline --status            # what is done, partial, stale or to do
    evla-bench env --json out.json          # env speed (pipeline vs rendering) and memory
    evla-bench speed                        # sensor and env speed, each against its reference
    evla-bench sensors --json out.json      # DAVIS346 calibration, event rates and speed
    evla-bench sensors --quick              # shorter streams and fewer repeats (CI)

Every ``--json`` result records its context (commit, package versions, CPU, MUJOCO_GL).
``run`` checks all its arguments before any work starts (:func:`evla_sim.bench.run_command.check_run_args`): a bad value,
recipe or checkpoint is one ``evla-bench run: error: ...`` naming the flag, exit status 2.
``sensors`` needs no rendering and finishes in well under a minute on two cores; ``expert``
with the defaults (120 episodes) takes about 10-15 minutes on two cores, ``table1`` (160
episodes) about half an hour.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from evla_sim.bench.commands import run_compare, run_env, run_expert, run_pipeline, run_sensors, run_speed, run_table1
from evla_sim.bench.run_command import UsageError, check_run_args, run_sweep_command
from evla_sim.envs import TASK_IDS
from evla_sim.values import finite_number


def _alpha(value: str) -> float:
    try:
        alpha = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"alpha must be a number; got {value!r}") from None
    if not 0 < alpha < 1:
        raise argparse.ArgumentTypeError(f"alpha must be in (0, 1); got {value!r}")
    return alpha


def _check_task(value: str) -> str:
    from evla_sim.envs import registered_ids

    known = registered_ids()
    if value not in known:
        raise argparse.ArgumentTypeError(f"unknown task {value!r}; known: {', '.join(known)}")
    return value


def _non_negative(name: str, unit: str = ""):
    """An argparse type: a finite number >= 0, or an error naming ``name`` and the value."""

    def parse(value: str) -> float:
        try:
            number = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number{unit}; got {value!r}") from None
        try:
            return finite_number(name, number, positive=False)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be finite and >= 0{unit}; got {value!r}") from None

    return parse


def _positive_steps(value: str) -> int:
    try:
        steps = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--max-episode-steps must be an integer; got {value!r}") from None
    if steps < 1:
        raise argparse.ArgumentTypeError(f"--max-episode-steps must be >= 1; got {value!r}")
    return steps


_lux = _non_negative("lux")
_threshold = _non_negative("threshold", " (points)")


def _add_rerun_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--rerun", metavar="DIR", default=None, help="save one Rerun .rrd per episode in DIR (open with evla-view)"
    )
    parser.add_argument(
        "--rerun-failed-only", action="store_true", help="with --rerun: keep recordings of unsuccessful episodes only"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="evla-bench", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sensors = sub.add_parser("sensors", help="calibration, event rates and speed of the DAVIS346 model")
    sensors.add_argument("--json", metavar="FILE", help="also write the full result as JSON")
    sensors.add_argument("--quick", action="store_true", help="shorter streams, fewer repeats")
    sensors.add_argument("--no-progress", action="store_true", help="no progress bar")
    sensors.set_defaults(func=run_sensors)

    table1 = sub.add_parser(
        "table1",
        help="the main job: the sim's Tab. 1 (Pick-Place, low light) from the committed policies",
        description="Score the committed image_only, overlay and adapter policies and the scripted expert on "
        "the fixed Pick-Place configurations in low light (the sim's Tab. 1), print the partial-credit and "
        "success tables beside the paper's, and keep the results in --out.",
    )
    table1.add_argument(
        "--lux", type=_lux, nargs="+", default=[75.0, 40.0, 30.0, 20.0], help="levels of Tab. 1 (75 40 35 30 25 20)"
    )
    table1.add_argument("--configs", default="all", help="fixed configurations: 'all' or e.g. 0,3,7")
    table1.add_argument("--seeds", type=int, nargs="+", default=[0], help="reset seeds per configuration")
    table1.add_argument(
        "--max-episode-steps",
        type=_positive_steps,
        default=600,
        metavar="N",
        help="cut each episode at N control steps (30 Hz; default 600, as in the full study)",
    )
    table1.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    table1.add_argument(
        "--out",
        default=None,
        help="the run folder (default evla-runs/table1; an existing run needs --resume or another --out)",
    )
    table1.add_argument("--resume", action="store_true", help="finish the run recorded in --out")
    table1.add_argument("--no-progress", action="store_true")
    table1.set_defaults(func=run_table1)

    expert = sub.add_parser("expert", help="scripted expert through the full env: partial-credit table")
    expert.add_argument("--task", type=_check_task, nargs="+", default=list(TASK_IDS))
    expert.add_argument("--lux", type=_lux, nargs="+", default=[200.0, 75.0, 40.0, 20.0])
    expert.add_argument("--configs", default="all", help="fixed configurations: 'all' or e.g. 0,3,7")
    expert.add_argument("--seeds", type=int, default=0, help="run N random spawns (seeds 0..N-1) instead")
    expert.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    expert.add_argument("--json", metavar="FILE", help="also write the full results.json here")
    expert.add_argument(
        "--out",
        default=None,
        help="the run folder: results.jsonl, tables, heatmap "
        "(default evla-runs/expert; an existing run needs --resume or another --out)",
    )
    expert.add_argument("--resume", action="store_true", help="finish the run recorded in --out")
    expert.add_argument("--no-progress", action="store_true")
    _add_rerun_arguments(expert)
    expert.set_defaults(func=run_expert)

    from evla_sim.bench.paper.evaluations import PRESETS

    run = sub.add_parser("run", help="a sweep of the paper's conditions: tables, heatmap, JSON/CSV results")
    run.add_argument("--preset", default="main", help=f"one of: {', '.join(PRESETS)}")
    run.add_argument(
        "--policy",
        nargs="+",
        default=["scripted_expert"],
        help="policy recipes: names in policies/, paths of recipe .json files, or LeRobot checkpoint folders",
    )
    run.add_argument("--task", type=_check_task, nargs="+", default=None, help="default: the preset's tasks")
    run.add_argument(
        "--configs", default=None, help="fixed configurations: 'all' (the default) or e.g. 0,3,7; not with --random"
    )
    run.add_argument(
        "--lux", type=_lux, nargs="+", default=None, help="run only the preset's conditions at these lux levels"
    )
    run.add_argument("--seeds", type=int, nargs="+", default=[0], help="reset seeds per configuration")
    run.add_argument("--random", type=int, default=0, metavar="N", help="N random spawns per cell instead")
    run.add_argument("--executor", choices=["inprocess", "pool", "ray"], default="pool")
    run.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    run.add_argument("--address", default=None, help="Ray cluster: auto or HOST:PORT (default: start a local one)")
    run.add_argument("--retries", type=int, default=1, help="retries of a failed episode before it is reported failed")
    run.add_argument("--out", default=None, help="output folder (default evla-runs/PRESET)")
    run.add_argument("--resume", action="store_true", help="finish the run recorded in --out")
    run.add_argument("--width", type=int, default=None, help="render/sensor width (default 346)")
    run.add_argument("--height", type=int, default=None, help="render/sensor height (default 260)")
    run.add_argument(
        "--env-kwarg",
        action="append",
        default=None,
        metavar="NAME=VALUE",
        help="another env argument, VALUE as JSON, e.g. dvs_noise=false (repeatable; recorded in results.json)",
    )
    run.add_argument(
        "--max-episode-steps",
        type=_positive_steps,
        default=None,
        metavar="N",
        help="cut each episode at N control steps (30 Hz; default: the task's limit, 1800 for Pick-Place)",
    )
    run.add_argument("--no-progress", action="store_true")
    _add_rerun_arguments(run)
    run.set_defaults(func=run_sweep_command, check=check_run_args, parser=run)

    compare = sub.add_parser(
        "compare",
        help="regression gate: per-cell partial credit of a run against a baseline run (exit 1 if a cell regressed)",
        description="Compare two evla-bench run results cell by cell (task x policy x variant x condition): "
        "mean partial credit in points (0-100, failed episodes count as 0), a paired sign-flip permutation "
        "test on episodes matched by (configuration, seed), or an unpaired permutation test when none match. "
        "A cell regressed when new - baseline <= -threshold points and p < alpha. "
        "Exit 0: no cell regressed; 1: a cell regressed (or is missing, with --fail-on-missing); 2: bad input.",
    )
    compare.add_argument("new", metavar="NEW", help="the run to check: a run folder, results.json or results.jsonl")
    compare.add_argument("baseline", metavar="BASELINE", help="the reference run (e.g. benchmarks/results/main)")
    compare.add_argument(
        "--threshold",
        type=_threshold,
        default=10.0,
        metavar="POINTS",
        help="smallest drop (percentage points of partial credit) that counts as a regression (default 10)",
    )
    compare.add_argument(
        "--alpha", type=_alpha, default=0.05, help="significance level of the per-cell test (default 0.05)"
    )
    compare.add_argument(
        "--fail-on-missing", action="store_true", help="a baseline cell missing from NEW fails the gate"
    )
    compare.add_argument(
        "--markdown", metavar="FILE", help="also write the table as Markdown (e.g. $GITHUB_STEP_SUMMARY)"
    )
    compare.add_argument("--json", metavar="FILE", help="also write the comparison as JSON")
    compare.set_defaults(func=run_compare)

    from evla_sim.bench.paper.pipeline import STAGES

    pipeline = sub.add_parser(
        "pipeline",
        help="the paper study, resumable: record -> train -> evaluate -> tables (in a source checkout)",
        description="Record the demonstrations, train and export the study's policies, run its sweeps into "
        "benchmarks/results/ and write the sim-vs-paper tables. Each stage skips what is done for the same "
        "inputs and resumes what a kill interrupted; see evla_sim.bench.paper.pipeline.",
    )
    pipeline.add_argument("--stage", nargs="+", choices=STAGES, default=list(STAGES), help="default: all, in order")
    pipeline.add_argument(
        "--only", nargs="+", metavar="NAME", default=None, help="only these datasets/policies/evaluations"
    )
    pipeline.add_argument("--jobs", type=int, default=2, help="recordings or trainings at once (default 2)")
    pipeline.add_argument("--workers", type=int, default=None, help="sweep processes (default: one per core)")
    pipeline.add_argument("--root", default=".", help="the source checkout (default: the current folder)")
    pipeline.add_argument("--status", action="store_true", help="print each stage's status and exit")
    pipeline.add_argument("--no-progress", action="store_true")
    pipeline.set_defaults(func=run_pipeline)

    speed = sub.add_parser("speed", help="one table of speed figures, each as a ratio to its reference")
    speed.add_argument("--steps", type=int, default=300, help="env steps to time")
    speed.add_argument("--json", metavar="FILE")
    speed.add_argument("--no-progress", action="store_true")
    speed.set_defaults(func=run_speed)

    env = sub.add_parser("env", help="env speed (full pipeline vs rendering alone) and memory")
    env.add_argument("--lux", type=_lux, default=20.0)
    env.add_argument("--steps", type=int, default=1000)
    env.add_argument("--json", metavar="FILE")
    env.add_argument("--no-progress", action="store_true")
    env.set_defaults(func=run_env)
    return parser


def main(argv: list[str] | None = None) -> int:
    # headless rendering on the CPU unless the user chose a backend; set before mujoco loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    args = build_parser().parse_args(argv)
    check = getattr(args, "check", None)  # a command's checks of its arguments, before any work
    if check is not None:
        try:
            check(args)
        except UsageError as err:
            args.parser.error(str(err))  # "evla-bench run: error: ...", exit status 2
        except KeyboardInterrupt:
            print("\nevla-bench: interrupted while checking the arguments; nothing ran", file=sys.stderr)
            return 130
    if getattr(args, "json", None):
        target = Path(args.json)
        if target.is_dir():
            print(f"evla-bench: error: --json {args.json!r} is a directory; give a file path", file=sys.stderr)
            return 2
    try:
        return args.func(args)
    except BrokenPipeError:  # the reader went away (``evla-bench pipeline --status | head``)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python's own flush at exit would raise again
        return 141  # 128 + SIGPIPE, as a shell reports a command a closed pipe stopped


if __name__ == "__main__":
    sys.exit(main())
