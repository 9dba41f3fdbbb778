"""``evla-bench run``: a sweep of a preset over recipes and checkpoints, with every argument
checked before any work starts (:func:`check_run_args`): a bad value, recipe or checkpoint is
one ``evla-bench run: error: ...`` naming the flag, exit status 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def config_list(text: str) -> list[int]:
    """``--configs`` 0,3,7 as integers; ValueError naming the flag and ``text`` otherwise."""
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--configs must be 'all' or comma-separated integers; got {text!r}") from None


def interrupted(out: Path) -> int:
    """Ctrl-C during a sweep: say where its finished episodes are; exit status 130 (SIGINT)."""
    print(
        f"\nevla-bench: interrupted; the finished episodes are saved in {out}/results.jsonl "
        "(rerun with --resume to go on)",
        file=sys.stderr,
    )
    return 130


def print_failures(result: dict) -> None:
    """Each failed episode's reason on the console (stderr), not only in results.json."""
    from evla_sim.bench.sweeps.report import format_failures

    failures = format_failures(result["records"])
    if failures:
        print(failures, file=sys.stderr)


class UsageError(ValueError):
    """A bad command-line value; :func:`evla_sim.bench.cli.main` prints it argparse-style
    (``evla-bench run: error: ...``, with the usage) and exits with status 2."""


def check_run_args(args: argparse.Namespace) -> None:
    """Check every argument of ``evla-bench run`` before any work starts, in one place:
    the numbers (:func:`_check_run_numbers`), ``--preset`` and ``--lux``, ``--width``,
    ``--height`` and ``--configs`` on one env of each task (:func:`_check_run_envs`), and every
    ``--policy`` (:func:`_check_run_policies`: recipe, entry point, checkpoint config, variants'
    event frames, the policy built once).

    Raises:
        UsageError: naming the flag, the bad value and what is allowed.
    """
    _check_run_numbers(args)
    parse_env_kwargs(args.env_kwarg)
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
    :data:`_RUN_MINIMUMS`, and ``--rerun-failed-only`` only with ``--rerun``; UsageError otherwise."""
    try:
        configs = [] if args.configs in (None, "all") else config_list(args.configs)
    except ValueError as err:
        raise UsageError(str(err)) from None
    if args.random and args.configs is not None:
        raise UsageError(
            f"--random {args.random} draws random spawns in place of the fixed configurations; "
            f"--configs {args.configs} picks fixed ones: give one of the two"
        )
    for flag, values, shown in (
        ("--configs", configs, args.configs),
        ("--seeds", args.seeds, " ".join(map(str, args.seeds))),
    ):
        twice = [v for i, v in enumerate(values) if v in values[:i]]
        if twice:
            raise UsageError(f"{flag} {shown}: {twice[0]} is given twice; give each once")
    for flag, attribute, minimum, allowed in _RUN_MINIMUMS:
        value = getattr(args, attribute)
        for v in value if isinstance(value, list) else [value]:
            if v is not None and v < minimum:
                raise UsageError(f"{flag} {v}: {allowed}")
    if args.rerun_failed_only and args.rerun is None:
        raise UsageError("--rerun-failed-only keeps only some of --rerun's recordings: give --rerun DIR too")


def _run_preset(args: argparse.Namespace):
    """The preset of ``--preset``, cut to ``--lux``; UsageError naming the flag otherwise."""
    from evla_sim.bench.paper.evaluations import get_preset

    try:
        preset = get_preset(args.preset)
    except ValueError as err:
        raise UsageError(f"--preset {args.preset}: {err}") from None
    if args.lux is None:
        return preset
    try:
        return preset.with_lux(args.lux)
    except ValueError as err:
        raise UsageError(f"--lux {' '.join(f'{x:g}' for x in args.lux)}: {err}") from None


_ENV_KWARG_FLAGS = {
    "lux": "--preset/--lux (each condition sets it)",
    "exposure_s": "--preset (each condition sets it)",
    "width": "--width",
    "height": "--height",
    "max_episode_steps": "--max-episode-steps",
}
"""Env arguments that ``--env-kwarg`` refuses, with the flag that sets each."""


def parse_env_kwargs(items: list[str] | None) -> dict:
    """``--env-kwarg NAME=VALUE`` items as a dict: VALUE is read as JSON (``false``, ``0.5``,
    ``{"dvs": {"threshold_on": 0.3}}``), or kept as the plain string if it is not JSON.

    Raises:
        UsageError: an item without ``=``, a name given twice, or a name another flag sets.
    """
    import json

    kwargs: dict = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name.isidentifier():
            raise UsageError(f"--env-kwarg {item!r}: give NAME=VALUE, e.g. dvs_noise=false")
        if name in _ENV_KWARG_FLAGS:
            raise UsageError(f"--env-kwarg {item!r}: {name} is set by {_ENV_KWARG_FLAGS[name]}, not here")
        if name in kwargs:
            raise UsageError(f"--env-kwarg {item!r}: {name} is given twice; give it once")
        try:
            kwargs[name] = json.loads(text)
        except json.JSONDecodeError:
            kwargs[name] = text
    return kwargs


def _run_env_kwargs(args: argparse.Namespace) -> dict:
    """The env arguments ``evla-bench run`` was given (``--env-kwarg``, ``--width``,
    ``--height``, ``--max-episode-steps``)."""
    return {
        **parse_env_kwargs(getattr(args, "env_kwarg", None)),
        **{
            k: v
            for k, v in (("width", args.width), ("height", args.height), ("max_episode_steps", args.max_episode_steps))
            if v is not None
        },
    }


def _make_run_env(args: argparse.Namespace, task: str):
    """``task``'s env with the command's env arguments; the env's own checks judge them
    (e.g. width and height must fit its offscreen framebuffer): UsageError naming the flags."""
    import gymnasium as gym

    import evla_sim  # noqa: F401  (registers the ids)

    try:
        return gym.make(task, **_run_env_kwargs(args))
    except (ValueError, TypeError) as err:  # TypeError: an argument the env does not take
        given = [f"--{k} {v}" for k, v in (("width", args.width), ("height", args.height)) if v is not None]
        given += [f"--env-kwarg {item}" for item in getattr(args, "env_kwarg", None) or []]
        flags = " ".join(given) or "the env arguments"
        raise UsageError(f"{flags}: {task} refuses {'them' if len(given) > 1 else 'it'}: {err}") from None


def _check_run_envs(args: argparse.Namespace, preset) -> None:
    """Make one env of each task (:func:`_make_run_env`: the env's own checks judge ``--width``
    and ``--height``) and check ``--configs`` against the task's fixed configurations."""
    configs = [] if args.configs in (None, "all") else config_list(args.configs)
    for task in args.task or preset.tasks:
        env = _make_run_env(args, task)
        spec = getattr(env.unwrapped, "task_spec", None)  # another EVLA/ env may have none: it checks at reset
        env.close()
        n = None if spec is None else len(spec.fixed_configurations)
        bad = [c for c in configs if n is not None and not 0 <= c < n]
        if bad:
            raise UsageError(
                f"--configs {args.configs}: {task} has {n} fixed configurations, 0-{n - 1} (or 'all'); "
                f"got {', '.join(map(str, bad))}"
            )


def _check_run_policies(args: argparse.Namespace, preset) -> None:
    """Load and check every ``--policy`` (:func:`evla_sim.policies.recipes.check_recipe`),
    building each once on an env of the sweep's first task; UsageError naming the policy and
    its file otherwise."""
    from evla_sim.policies.recipes import check_recipe, load_recipe

    env = _make_run_env(args, (args.task or preset.tasks)[0])
    try:
        for name in args.policy:
            try:
                check_recipe(load_recipe(name), env, [v.event_frame for v in preset.variants])
            except ValueError as err:  # the message names the file; the policy's name when that is other
                raise UsageError(f"--policy{'' if name in str(err) else ' ' + name}: {err}") from None
    finally:
        env.close()


def run_sweep_command(args: argparse.Namespace) -> int:
    """``evla-bench run``, its arguments checked (:func:`check_run_args`, called by
    :func:`evla_sim.bench.cli.main`)."""
    from evla_sim.bench.sweeps.report import format_tables
    from evla_sim.bench.sweeps.run_sweep import Sweep

    out = Path(args.out or f"evla-runs/{args.preset}")
    try:
        preset = _run_preset(args)
        configs = None if args.configs in (None, "all") else config_list(args.configs)
        env_kwargs = _run_env_kwargs(args)
        sweep = Sweep(preset, args.policy, args.task, configs, args.seeds, args.random, env_kwargs)
        result = sweep.run(
            out,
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
        return interrupted(out)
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
    print_failures(result)
    return 0 if result["failed"] == 0 else 1
