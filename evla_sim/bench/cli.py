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
``run`` checks all its arguments before any work starts (:func:`_check_run_args`): a bad value,
recipe or checkpoint is one ``evla-bench run: error: ...`` naming the flag, exit status 2.
``sensors`` needs no rendering and finishes in well under a minute on two cores; ``expert``
with the defaults (120 episodes) takes about 10-15 minutes on two cores, ``table1`` (160
episodes) about half an hour.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def _write_json_atomic(path: Path, payload: dict) -> None:
    """Write JSON so that a kill never leaves a torn file (see ``evla_sim.records.write_atomic``)."""
    from evla_sim.records import write_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(payload, indent=2) + "\n").encode())


def _sensors(args: argparse.Namespace) -> int:
    from evla_sim.bench.sensor_bench import SensorBenchConfig, format_table, run

    cfg = SensorBenchConfig(duration_s=0.3, speed_repeats=20) if args.quick else SensorBenchConfig()
    result = run(cfg, progress=not args.no_progress)
    print(format_table(result))
    if args.json:
        _write_json_atomic(Path(args.json), result)
        print(f"\nwrote {args.json}")
    return 0


def _expert(args: argparse.Namespace) -> int:
    """The scripted expert through the full env: ``run`` with one lux column per --lux value."""
    from evla_sim.bench.presets import Condition, Preset
    from evla_sim.bench.report import format_tables
    from evla_sim.bench.run_sweep import run_sweep

    preset = Preset(
        "expert", "scripted expert", tuple(Condition(f"{lx:g} lux", lx) for lx in args.lux), tasks=tuple(args.task)
    )
    configs = None if args.seeds else _parse_configs(args.configs)
    out = Path(args.out or "evla-runs/expert")
    try:
        result = run_sweep(
            preset,
            ["scripted_expert"],
            out,
            configs=configs,
            random_spawns=args.seeds,
            executor="pool",
            workers=args.workers,
            resume=args.resume,
            progress=not args.no_progress,
            rerun_dir=args.rerun,
            rerun_failed_only=args.rerun_failed_only,
        )
    except (ValueError, ImportError) as err:  # ImportError: names the extra to install
        print(f"evla-bench: error: {err}", file=sys.stderr)
        return 2
    what = f"{args.seeds} random spawns" if args.seeds else f"{len(configs)} fixed configurations"
    print(f"scripted expert, {what}\n")
    print(format_tables(result["tables"]))
    print(
        f"\n{result['episodes']} episodes, {result['failed']} failed; "
        + (
            f"{result['episodes_per_hour']:.0f} episodes/hour on {result['workers'] or os.cpu_count()} worker(s)"
            if result["episodes_per_hour"]
            else "nothing left to run"
        )
    )
    print(f"wrote {out}/results.json, results.jsonl, results.csv, table.txt, heatmap.png")
    if args.json:
        _write_json_atomic(Path(args.json), result)
        print(f"wrote {args.json}")
    return 0 if result["failed"] == 0 else 1


def _table1(args: argparse.Namespace) -> int:
    """The sim's Tab. 1 from the committed policies: tables, the paper beside it, the files."""
    from evla_sim.bench import table1
    from evla_sim.bench.report import format_tables

    out = Path(args.out or "evla-runs/table1")
    try:
        result = table1.run(
            out,
            lux=tuple(args.lux),
            configs=_parse_configs(args.configs),
            seeds=tuple(args.seeds),
            max_episode_steps=args.max_episode_steps,
            workers=args.workers,
            resume=args.resume,
            progress=not args.no_progress,
        )
    except (ValueError, ImportError) as err:  # ImportError: names the extra to install
        print(f"evla-bench: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted(out)
    print(format_tables(result["tables"]))
    print()
    print(table1.paper_table(result, out))
    rate = result["episodes_per_hour"]
    print(
        f"{result['episodes']} episodes ({result['episodes_this_invocation']} run now"
        + (f", {rate:.0f} episodes/hour" if rate else "")
        + f"); {result['failed']} failed"
    )
    print(f"heatmap: {out / 'heatmap.png'}")
    print(f"results: {out}/ (results.json, results.jsonl, results.csv, table.txt)")
    return 0 if result["failed"] == 0 else 1


def _interrupted(out: Path) -> int:
    """Ctrl-C during a sweep: say where its finished episodes are; exit status 130 (SIGINT)."""
    print(
        f"\nevla-bench: interrupted; the finished episodes are saved in {out}/results.jsonl "
        "(rerun with --resume to go on)",
        file=sys.stderr,
    )
    return 130


def _parse_configs(text: str) -> list[int]:
    if text == "all":
        return list(range(10))
    try:
        return _config_list(text)
    except ValueError as err:
        raise SystemExit(f"evla-bench: error: {err}") from None


def _config_list(text: str) -> list[int]:
    """``--configs`` 0,3,7 as integers; ValueError naming the flag and ``text`` otherwise."""
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--configs must be 'all' or comma-separated integers; got {text!r}") from None


def _env(args: argparse.Namespace) -> int:
    from evla_sim.bench import env_bench

    result = env_bench.run(env_bench.EnvBenchConfig(lux=args.lux, steps=args.steps), progress=not args.no_progress)
    print(env_bench.format_table(result))
    if args.json:
        _write_json_atomic(Path(args.json), result)
        print(f"wrote {args.json}")
    return 0


class _UsageError(ValueError):
    """A bad command-line value; :func:`main` prints it argparse-style
    (``evla-bench run: error: ...``, with the usage) and exits with status 2."""


def _check_run_args(args: argparse.Namespace) -> None:
    """Check every argument of ``evla-bench run`` before any work starts, in one place:
    the numbers (:func:`_check_run_numbers`), ``--preset`` and ``--lux``, ``--width``,
    ``--height`` and ``--configs`` on one env of each task (:func:`_check_run_envs`), and every
    ``--policy`` (:func:`_check_run_policies`: recipe, entry point, checkpoint config, variants'
    event frames, the policy built once).

    Raises:
        _UsageError: naming the flag, the bad value and what is allowed.
    """
    _check_run_numbers(args)
    preset = _run_preset(args)
    _check_run_envs(args, preset)
    _check_run_policies(args, preset)


_RUN_MINIMUMS = (
    ("--seeds", "seeds", 0, "reset seeds must be integers >= 0"),
    ("--random", "random", 0, "the number of random spawns per cell must be >= 0 (0: the fixed configurations)"),
    ("--workers", "workers", 1, "the number of worker processes must be >= 1 (leave it out for one per core)"),
    ("--retries", "retries", 0, "the number of retries of a failed episode must be >= 0"),
)
"""``evla-bench run``'s integer flags: (flag, attribute, smallest allowed value, what is allowed)."""


def _check_run_numbers(args: argparse.Namespace) -> None:
    """``--configs`` syntax, no configuration or seed given twice, the integer flags of
    :data:`_RUN_MINIMUMS`, and ``--rerun-failed-only`` only with ``--rerun``; _UsageError otherwise."""
    try:
        configs = [] if args.configs == "all" else _config_list(args.configs)
    except ValueError as err:
        raise _UsageError(str(err)) from None
    for flag, values, shown in (
        ("--configs", configs, args.configs),
        ("--seeds", args.seeds, " ".join(map(str, args.seeds))),
    ):
        twice = [v for i, v in enumerate(values) if v in values[:i]]
        if twice:
            raise _UsageError(f"{flag} {shown}: {twice[0]} is given twice; give each once")
    for flag, attribute, minimum, allowed in _RUN_MINIMUMS:
        value = getattr(args, attribute)
        for v in value if isinstance(value, list) else [value]:
            if v is not None and v < minimum:
                raise _UsageError(f"{flag} {v}: {allowed}")
    if args.rerun_failed_only and args.rerun is None:
        raise _UsageError("--rerun-failed-only keeps only some of --rerun's recordings: give --rerun DIR too")


def _run_preset(args: argparse.Namespace):
    """The preset of ``--preset``, cut to ``--lux``; _UsageError naming the flag otherwise."""
    from evla_sim.bench.presets import get_preset

    try:
        preset = get_preset(args.preset)
    except ValueError as err:
        raise _UsageError(f"--preset {args.preset}: {err}") from None
    if args.lux is None:
        return preset
    try:
        return preset.with_lux(args.lux)
    except ValueError as err:
        raise _UsageError(f"--lux {' '.join(f'{x:g}' for x in args.lux)}: {err}") from None


def _run_env_kwargs(args: argparse.Namespace) -> dict:
    """The env arguments ``evla-bench run`` was given (``--width``, ``--height``, ``--max-episode-steps``)."""
    return {
        k: v
        for k, v in (("width", args.width), ("height", args.height), ("max_episode_steps", args.max_episode_steps))
        if v is not None
    }


def _make_run_env(args: argparse.Namespace, task: str):
    """``task``'s env with the command's env arguments; the env's own checks judge them
    (e.g. width and height must fit its offscreen framebuffer): _UsageError naming the flags."""
    import gymnasium as gym

    import evla_sim  # noqa: F401  (registers the ids)

    try:
        return gym.make(task, **_run_env_kwargs(args))
    except ValueError as err:
        given = [f"--{k} {v}" for k, v in (("width", args.width), ("height", args.height)) if v is not None]
        flags = " ".join(given) or "the env arguments"
        raise _UsageError(f"{flags}: {task} refuses {'them' if len(given) > 1 else 'it'}: {err}") from None


def _check_run_envs(args: argparse.Namespace, preset) -> None:
    """Make one env of each task (:func:`_make_run_env`: the env's own checks judge ``--width``
    and ``--height``) and check ``--configs`` against the task's fixed configurations."""
    configs = [] if args.configs == "all" else _config_list(args.configs)
    for task in args.task or preset.tasks:
        env = _make_run_env(args, task)
        spec = getattr(env.unwrapped, "task_spec", None)  # another EVLA/ env may have none: it checks at reset
        env.close()
        n = None if spec is None else len(spec.fixed_configurations)
        bad = [c for c in configs if n is not None and not 0 <= c < n]
        if bad:
            raise _UsageError(
                f"--configs {args.configs}: {task} has {n} fixed configurations, 0-{n - 1} (or 'all'); "
                f"got {', '.join(map(str, bad))}"
            )


def _check_run_policies(args: argparse.Namespace, preset) -> None:
    """Load and check every ``--policy`` (:func:`evla_sim.policies.recipes.check_recipe`),
    building each once on an env of the sweep's first task; _UsageError naming the policy and
    its file otherwise."""
    from evla_sim.policies.recipes import check_recipe, load_recipe

    env = _make_run_env(args, (args.task or preset.tasks)[0])
    try:
        for name in args.policy:
            try:
                check_recipe(load_recipe(name), env, [v.event_frame for v in preset.variants])
            except ValueError as err:  # the message names the file; the policy's name when that is other
                raise _UsageError(f"--policy{'' if name in str(err) else ' ' + name}: {err}") from None
    finally:
        env.close()


def _run(args: argparse.Namespace) -> int:
    """``evla-bench run``, its arguments checked (:func:`_check_run_args`, called by :func:`main`)."""
    from evla_sim.bench.report import format_tables
    from evla_sim.bench.run_sweep import run_sweep

    out = Path(args.out or f"evla-runs/{args.preset}")
    try:
        preset = _run_preset(args)
        configs = None if args.configs == "all" else _config_list(args.configs)
        env_kwargs = _run_env_kwargs(args)
        result = run_sweep(
            preset,
            args.policy,
            out,
            tasks=args.task,
            configs=configs,
            seeds=args.seeds,
            random_spawns=args.random,
            env_kwargs=env_kwargs,
            executor=args.executor,
            workers=args.workers,
            address=args.address,
            retries=args.retries,
            resume=args.resume,
            progress=not args.no_progress,
            rerun_dir=args.rerun,
            rerun_failed_only=args.rerun_failed_only,
        )
    except (ValueError, ImportError) as err:  # ImportError: names the extra to install
        print(f"evla-bench: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted(out)
    print(format_tables(result["tables"]))
    for note in result["notes"]:
        print(f"note: {note}")
    rate = result["episodes_per_hour"]
    print(
        f"\n{result['episodes']} episodes ({result['episodes_this_invocation']} run now"
        + (f", {rate:.0f} episodes/hour on {args.executor}" if rate else "")
        + f"); {result['failed']} failed"
    )
    print(f"wrote {out}/results.json, results.csv, table.txt, heatmap.png")
    return 0 if result["failed"] == 0 else 1


def _pipeline(args: argparse.Namespace) -> int:
    import signal

    from evla_sim.bench.pipeline import Pipeline, PipelineError

    pipeline = Pipeline(args.root, progress=not args.no_progress)
    try:
        if args.status:
            rows = pipeline.status()
            print(f"{'stage':<10}{'name':<22}{'status':<10}{'progress':<22}{'seconds':>9}")
            for r in rows:
                secs = "" if r["seconds"] is None else f"{r['seconds']:.0f}"
                print(f"{r['stage']:<10}{r['name']:<22}{r['status']:<10}{r['progress']:<22}{secs:>9}")
            return 0
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # stop the children on a kill too
        pipeline.run(tuple(args.stage), args.only, jobs=args.jobs, workers=args.workers)
    except (ValueError, ImportError, PipelineError) as err:
        print(f"evla-bench: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "\nevla-bench pipeline: interrupted; finished episodes, checkpoints and stage times are saved "
            "(the same command resumes)",
            file=sys.stderr,
        )
        return 130
    return 0


def _compare(args: argparse.Namespace) -> int:
    from evla_sim.bench import compare, compare_report

    for option, target in (("--markdown", args.markdown), ("--json", args.json)):
        if target and Path(target).is_dir():
            print(f"evla-bench: error: {option} {target!r} is a directory; give a file path", file=sys.stderr)
            return 2
    try:
        result = compare.compare_paths(args.new, args.baseline, args.threshold, args.alpha)
    except ValueError as err:  # CompareInputError: names the path and the problem
        print(f"evla-bench: error: {err}", file=sys.stderr)
        return 2
    code = compare.exit_code(result, args.fail_on_missing)
    result["fail_on_missing"] = args.fail_on_missing
    result["exit_code"] = code
    print(compare_report.format_text(result, args.fail_on_missing))
    if args.markdown:
        Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown).write_text(compare_report.format_markdown(result, args.fail_on_missing))
        print(f"wrote {args.markdown}")
    if args.json:
        _write_json_atomic(Path(args.json), result)
        print(f"wrote {args.json}")
    return code


def _alpha(value: str) -> float:
    try:
        alpha = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"alpha must be a number; got {value!r}") from None
    if not 0 < alpha < 1:
        raise argparse.ArgumentTypeError(f"alpha must be in (0, 1); got {value!r}")
    return alpha


def _speed(args: argparse.Namespace) -> int:
    from evla_sim.bench import env_bench, policy_bench, sensor_bench

    sensor = sensor_bench.speed_figures(sensor_bench.SensorBenchConfig(speed_repeats=30))
    env = env_bench.run(env_bench.EnvBenchConfig(steps=args.steps), progress=not args.no_progress)
    targets = sensor["targets_ms"]
    rows = [
        ("DVS, ms per frame pair", sensor["dvs_ms_per_pair"], sensor["naive"]["dvs_ms_per_pair"], "naive numpy DVS"),
        ("APS, ms per frame", sensor["aps_ms_per_frame"], sensor["naive"]["aps_ms_per_frame"], "naive numpy APS"),
        ("count window, ms", sensor["count_window_ms"], sensor["naive"]["count_window_ms"], "np.add.at count frame"),
        ("env step, ms", 1e3 / env["pipeline_steps_per_s"], 1e3 / env["render_only_steps_per_s"], "rendering alone"),
    ]
    target_of = {
        "DVS, ms per frame pair": f"<= {targets['dvs_ms_per_pair']:g} ms",
        "APS, ms per frame": f"<= {targets['aps_ms_per_frame']:g} ms",
        "count window, ms": f"<= {targets['count_window_ms']:g} ms",
        "env step, ms": f"ratio <= {env['target_ratio']:g}",
    }
    print(f"{'figure':<26}{'evla-sim':>10}{'reference':>11}{'ratio':>8}  {'target':<14}reference is")
    for label, ours, ref, what in rows:
        print(f"{label:<26}{ours:>10.3f}{ref:>11.3f}{ours / ref:>8.2f}  {target_of[label]:<14}{what}")
    print(f"renderer: {env['gl_renderer']} (LP_NUM_THREADS={env['lp_num_threads'] or 'unset'})")
    policies = policy_bench.run(cfg=policy_bench.PolicyBenchConfig(threads=1))
    if not policies:
        print("policy inference: no learned policy recipe in policies/ (none names a checkpoint)")
    for p in policies:
        print(
            f"policy inference, {p['recipe']} ({p['fusion']}, {p['parameters'] / 1e6:.2f} M parameters): "
            f"{p['median_ms']:.1f} ms per chunk (p90 {p['p90_ms']:.1f}) on {p['threads']} thread; "
            f"target <= {p['target_ms']:.0f} ms"
        )
    if args.json:
        _write_json_atomic(
            Path(args.json),
            {
                "benchmark": "speed",
                "sensor": sensor,
                "env": env,
                "policies": policies,
                "rows": [dict(zip(("figure", "ours", "reference", "reference_is"), r)) for r in rows],
            },
        )
        print(f"wrote {args.json}")
    return 0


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
        if not (number >= 0 and number < float("inf")):
            raise argparse.ArgumentTypeError(f"{name} must be finite and >= 0{unit}; got {value!r}")
        return number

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
    sensors.set_defaults(func=_sensors)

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
    table1.set_defaults(func=_table1)

    expert = sub.add_parser("expert", help="scripted expert through the full env: partial-credit table")
    expert.add_argument(
        "--task", type=_check_task, nargs="+", default=["EVLA/PickPlace-v0", "EVLA/Sorting-v0", "EVLA/Stacking-v0"]
    )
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
    expert.set_defaults(func=_expert)

    from evla_sim.bench.presets import PRESETS

    run = sub.add_parser("run", help="a sweep of the paper's conditions: tables, heatmap, JSON/CSV results")
    run.add_argument("--preset", default="main", help=f"one of: {', '.join(PRESETS)}")
    run.add_argument(
        "--policy",
        nargs="+",
        default=["scripted_expert"],
        help="policy recipes: names in policies/, paths of recipe .json files, or LeRobot checkpoint folders",
    )
    run.add_argument("--task", type=_check_task, nargs="+", default=None, help="default: the preset's tasks")
    run.add_argument("--configs", default="all", help="fixed configurations: 'all' or e.g. 0,3,7")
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
        "--max-episode-steps",
        type=_positive_steps,
        default=None,
        metavar="N",
        help="cut each episode at N control steps (30 Hz; default: the task's limit, 1800 for Pick-Place)",
    )
    run.add_argument("--no-progress", action="store_true")
    _add_rerun_arguments(run)
    run.set_defaults(func=_run, check=_check_run_args, parser=run)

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
    compare.set_defaults(func=_compare)

    from evla_sim.bench.pipeline import STAGES

    pipeline = sub.add_parser(
        "pipeline",
        help="the paper study, resumable: record -> train -> evaluate -> tables (in a source checkout)",
        description="Record the demonstrations, train and export the study's policies, run its sweeps into "
        "benchmarks/results/ and write the sim-vs-paper tables. Each stage skips what is done for the same "
        "inputs and resumes what a kill interrupted; see evla_sim.bench.pipeline.",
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
    pipeline.set_defaults(func=_pipeline)

    speed = sub.add_parser("speed", help="one table of speed figures, each as a ratio to its reference")
    speed.add_argument("--steps", type=int, default=300, help="env steps to time")
    speed.add_argument("--json", metavar="FILE")
    speed.add_argument("--no-progress", action="store_true")
    speed.set_defaults(func=_speed)

    env = sub.add_parser("env", help="env speed (full pipeline vs rendering alone) and memory")
    env.add_argument("--lux", type=_lux, default=20.0)
    env.add_argument("--steps", type=int, default=1000)
    env.add_argument("--json", metavar="FILE")
    env.add_argument("--no-progress", action="store_true")
    env.set_defaults(func=_env)
    return parser


def main(argv: list[str] | None = None) -> int:
    # headless rendering on the CPU unless the user chose a backend; set before mujoco loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    args = build_parser().parse_args(argv)
    check = getattr(args, "check", None)  # a command's checks of its arguments, before any work
    if check is not None:
        try:
            check(args)
        except _UsageError as err:
            args.parser.error(str(err))  # "evla-bench run: error: ...", exit status 2
        except KeyboardInterrupt:
            print("\nevla-bench: interrupted while checking the arguments; nothing ran", file=sys.stderr)
            return 130
    if getattr(args, "json", None):
        target = Path(args.json)
        if target.is_dir():
            print(f"evla-bench: error: --json {args.json!r} is a directory; give a file path", file=sys.stderr)
            return 2
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
