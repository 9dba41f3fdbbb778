"""The handlers of ``evla-bench``'s commands other than ``run`` (:mod:`evla_sim.bench.run_command`):
``sensors``, ``expert``, ``table1``, ``env``, ``pipeline``, ``compare`` and ``speed``; the
parser and its argument types are :mod:`evla_sim.bench.cli`'s. Each takes the parsed arguments
and returns the exit status."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from evla_sim.bench.run_command import config_list, interrupted, print_failures


def _write_json_atomic(path: Path, payload: dict) -> None:
    """Write JSON so that a kill never leaves a torn file (see ``evla_sim.records.write_atomic``)."""
    from evla_sim.records import write_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(payload, indent=2) + "\n").encode())


def run_sensors(args: argparse.Namespace) -> int:
    from evla_sim.bench.perf.sensor_bench import SensorBenchConfig, format_table, run

    cfg = SensorBenchConfig(duration_s=0.3, speed_repeats=20) if args.quick else SensorBenchConfig()
    result = run(cfg, progress=not args.no_progress)
    print(format_table(result))
    if args.json:
        _write_json_atomic(Path(args.json), result)
        print(f"\nwrote {args.json}")
    return 0


def run_expert(args: argparse.Namespace) -> int:
    """The scripted expert through the full env: ``run`` with one lux column per --lux value."""
    from evla_sim.bench.sweeps.presets import Condition, Preset
    from evla_sim.bench.sweeps.report import format_tables
    from evla_sim.bench.sweeps.run_sweep import Sweep

    preset = Preset(
        "expert", "scripted expert", tuple(Condition(f"{lx:g} lux", lx) for lx in args.lux), tasks=tuple(args.task)
    )
    configs = None if args.seeds else _parse_configs(args.configs)
    out = Path(args.out or "evla-runs/expert")
    try:
        result = Sweep(preset, ("scripted_expert",), configs=configs, random_spawns=args.seeds).run(
            out,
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
    print_failures(result)
    return 0 if result["failed"] == 0 else 1


def run_table1(args: argparse.Namespace) -> int:
    """The sim's Tab. 1 from the committed policies: tables, the paper beside it, the files."""
    from evla_sim.bench.paper import table1
    from evla_sim.bench.sweeps.report import format_tables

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
        return interrupted(out)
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
    print_failures(result)
    return 0 if result["failed"] == 0 else 1


def _parse_configs(text: str) -> list[int]:
    if text == "all":
        return list(range(10))
    try:
        return config_list(text)
    except ValueError as err:
        raise SystemExit(f"evla-bench: error: {err}") from None


def run_env(args: argparse.Namespace) -> int:
    from evla_sim.bench.perf import env_bench

    result = env_bench.run(env_bench.EnvBenchConfig(lux=args.lux, steps=args.steps), progress=not args.no_progress)
    print(env_bench.format_table(result))
    if args.json:
        _write_json_atomic(Path(args.json), result)
        print(f"wrote {args.json}")
    return 0


def run_pipeline(args: argparse.Namespace) -> int:
    import signal

    from evla_sim.bench.paper.pipeline import Pipeline, PipelineError

    pipeline = Pipeline(args.root, progress=not args.no_progress)
    try:
        if args.status:
            rows = pipeline.status()
            width = max([len("name"), *(len(r["name"]) for r in rows)]) + 2  # the longest name keeps its gap
            print(f"{'stage':<10}{'name':<{width}}{'status':<12}{'progress':<22}{'seconds':>9}")
            for r in rows:
                secs = "" if r["seconds"] is None else f"{r['seconds']:.0f}"
                print(f"{r['stage']:<10}{r['name']:<{width}}{r['status']:<12}{r['progress']:<22}{secs:>9}")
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


def run_compare(args: argparse.Namespace) -> int:
    from evla_sim.bench.sweeps import compare, compare_report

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


def run_speed(args: argparse.Namespace) -> int:
    from evla_sim.bench.perf import env_bench, policy_bench, sensor_bench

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
