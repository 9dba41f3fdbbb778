"""``evla-train``: train an :class:`~evla_sim.policies.evla.EvlaPolicy` on an ``evla-record``
dataset.

    evla-train --dataset data/demos --out runs/adapter --fusion adapter --steps 3000
    evla-train --dataset data/bright data/dark --out runs/mix   # two datasets as one

Builds (or reuses) the training cache (:mod:`evla_sim.train.cache`, by default under
``OUT/cache``), then runs the loop of :mod:`evla_sim.train.loop`. ``--resume`` continues the
run in ``OUT`` from its newest checkpoint (the checkpoint's config is used); without it, an
``OUT`` that already holds checkpoints is refused before any work. Bad input exits with code 2
and one message naming the value; a run whose loss goes non-finite (NaN, inf: e.g. too high an
``--lr``) stops before saving a checkpoint of it and exits with code 1 and a message naming the
step, the loss and the learning rate.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from evla_sim.policies.inputs import FUSIONS
from evla_sim.train.lr_schedule import LR_SCHEDULES
from evla_sim.train.precision import PRECISIONS

if TYPE_CHECKING:  # torch and LeRobot load in seconds: only once the arguments are known good
    from evla_sim.policies.evla.configuration_evla import EvlaConfig


class UsageError(ValueError):
    """Bad command-line input (exit code 2)."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer > 0; got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be an integer > 0; got {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0; got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0; got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="evla-train", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--dataset",
        required=True,
        type=Path,
        nargs="+",
        help="one or more evla-record dataset folders (several are trained on as one, in the order given)",
    )
    p.add_argument("--out", required=True, type=Path, help="output folder (checkpoints, loss.csv, loss.png)")
    p.add_argument("--fusion", choices=FUSIONS, default=None, help="default: the --config-json's, else image")
    p.add_argument("--steps", type=_positive_int, default=2000, help="total training steps")
    p.add_argument("--batch-size", type=_positive_int, default=None, help="default: 32; on --resume, the run's")
    p.add_argument("--lr", type=_positive_float, default=None, help="AdamW learning rate (default: the config's)")
    p.add_argument("--checkpoint-every", type=_positive_int, default=500, help="steps between checkpoints")
    p.add_argument("--seed", type=int, default=None, help="default: the --config-json's, else 0")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="DIR",
        help="start from a trained policy's weights (an exported policy folder or a run's pretrained_model): "
        "the event adapter from the image-only policy, the paper's progressive schedule",
    )
    p.add_argument("--image-size", type=_positive_int, nargs=2, metavar=("W", "H"), default=None)
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cpu")
    p.add_argument("--threads", type=_positive_int, default=None, help="torch threads (default: all cores)")
    p.add_argument("--cache-dir", type=Path, default=None, help="default: OUT/cache")
    p.add_argument(
        "--cache-workers",
        type=_positive_int,
        default=None,
        help="processes that build a new cache (the same cache for any number; default: one per core, "
        "in-process below 2,000 frames per core)",
    )
    p.add_argument("--config-json", type=Path, default=None, help="a JSON object of EvlaConfig fields to override")
    p.add_argument(
        "--condition-on-task",
        action="store_true",
        help="one policy of several tasks: EvlaConfig.tasks = every instruction of the datasets, in the order "
        "they first appear (their meta/tasks.parquet)",
    )
    p.add_argument(
        "--lr-schedule",
        choices=LR_SCHEDULES,
        default=None,
        help="learning rate over the run: warm-up then cosine decay to 10 %%, or constant (default: cosine; "
        "on --resume, the run's)",
    )
    p.add_argument(
        "--precision",
        choices=PRECISIONS,
        default=None,
        help="the forward's precision: float32, or bfloat16 autocast (faster only on CPUs with bfloat16 "
        "instructions, e.g. AVX-512 BF16, and on GPUs; default: float32; on --resume, the run's)",
    )
    p.add_argument(
        "--export",
        type=Path,
        default=None,
        metavar="DIR",
        help="after training, write the newest checkpoint here in half precision with training.json "
        "(config, dataset, steps, final loss, time): the folder a policy recipe names",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def dataset_instructions(datasets: list[Path]) -> list[str]:
    """Every instruction of ``datasets`` (LeRobot's ``meta/tasks.parquet``, by task index), each
    once, in the order they first appear."""
    from lerobot.datasets.io_utils import load_tasks

    out: list[str] = []
    for root in datasets:
        tasks = load_tasks(Path(root))
        for name in tasks.sort_values("task_index").index:
            if str(name) not in out:
                out.append(str(name))
    return out


def make_config(args: argparse.Namespace, recordings: list[dict]) -> EvlaConfig:
    """The EvlaConfig of the command line: defaults < --config-json < explicit options. The
    event input defaults to the datasets' stored event-frame spec (UsageError if they differ)."""
    import torch

    from evla_sim.policies.evla.configuration_evla import EvlaConfig

    fields: dict = {}
    if args.config_json is not None:
        if not args.config_json.is_file():
            raise UsageError(f"--config-json {str(args.config_json)!r} does not exist")
        try:
            fields = json.loads(args.config_json.read_text())
        except json.JSONDecodeError as err:
            raise UsageError(f"--config-json {str(args.config_json)!r} is not JSON: {err}") from None
        if not isinstance(fields, dict):
            raise UsageError(f"--config-json {str(args.config_json)!r} must hold a JSON object of EvlaConfig fields")
    if args.fusion is not None:
        fields["fusion"] = args.fusion
    if args.seed is not None:
        fields["seed"] = args.seed
    if fields.setdefault("fusion", "image") != "image" and "event_frame" not in fields:
        stored = [r.get("event_frame") for r in recordings]
        if any(spec != stored[0] for spec in stored):
            names = ", ".join(f"{str(d)!r}: {spec}" for d, spec in zip(args.dataset, stored))
            raise UsageError(
                f"the datasets record different event frames ({names}); choose one with "
                '--config-json {"event_frame": {...}}'
            )
        fields["event_frame"] = stored[0]
    if args.condition_on_task:
        if fields.get("tasks"):
            raise UsageError(
                "--condition-on-task lists the datasets' instructions; --config-json already gives 'tasks'"
            )
        fields["tasks"] = dataset_instructions(args.dataset)
    if args.lr is not None:
        fields["optimizer_lr"] = args.lr
    if args.image_size is not None:
        fields["image_width"], fields["image_height"] = args.image_size
    fields["device"] = args.device or fields.get("device") or "cpu"
    if fields["device"] == "cuda" and not torch.cuda.is_available():
        raise UsageError("--device cuda: no CUDA device is available here")
    try:
        return EvlaConfig(**fields)
    except TypeError as err:
        raise UsageError(f"--config-json: {err}") from None
    except ValueError as err:
        raise UsageError(str(err)) from None


def run(args: argparse.Namespace) -> int:
    import torch

    from evla_sim.policies.evla.configuration_evla import EvlaConfig
    from evla_sim.train.cache import DatasetError, build_cache, dataset_roots, read_recording
    from evla_sim.train.loop import DivergedError, check_new_run, checkpoint_dirs, train

    for flag, path in (("--out", args.out), ("--export", args.export), ("--cache-dir", args.cache_dir)):
        if path is not None and path.exists() and not path.is_dir():
            raise UsageError(f"{flag} {str(path)!r} is a file; it must name a folder (new, or one of its own)")
    if not args.resume:
        try:
            check_new_run(args.out)
        except ValueError as err:
            raise UsageError(str(err)) from None
    if args.resume and args.init_from is not None:
        raise UsageError("--init-from starts a fresh run; --resume continues from the run's own checkpoint")
    if args.init_from is not None:  # before the cache is built: that takes minutes
        from evla_sim.train.warm_start import WarmStartError, weights_file

        try:
            weights_file(args.init_from)
        except WarmStartError as err:
            raise UsageError(str(err)) from None
    if args.resume:
        given = [
            flag
            for flag, value in (
                ("--fusion", args.fusion),
                ("--lr", args.lr),
                ("--image-size", args.image_size),
                ("--seed", args.seed),
                ("--config-json", args.config_json),
                ("--condition-on-task", args.condition_on_task or None),
            )
            if value is not None
        ]
        if given:
            raise UsageError(
                f"--resume continues with the checkpoint's configuration; drop {', '.join(given)} "
                "(or train into a new --out)"
            )
        found = checkpoint_dirs(args.out)
        if not found:
            raise UsageError(f"--resume: no checkpoint in {str(args.out / 'checkpoints')!r}")
    torch.set_num_threads(args.threads or os.cpu_count() or 1)
    try:
        recordings = [read_recording(root) for root in dataset_roots(args.dataset)]
    except DatasetError as err:
        raise UsageError(f"--dataset: {err}") from None
    if args.resume:
        config = EvlaConfig.from_pretrained(found[-1] / "pretrained_model", local_files_only=True)
        config.device = args.device or "cpu"
    else:
        config = make_config(args, recordings)
    try:
        cache = build_cache(
            args.dataset,
            config,
            args.cache_dir or args.out / "cache",
            progress=not args.no_progress,
            recordings=recordings,  # checked above: the file checks read every episode's metadata
            workers=args.cache_workers,
        )
    except DatasetError as err:
        raise UsageError(f"--dataset: {err}") from None
    try:
        result = train(
            cache,
            config,
            args.out,
            steps=args.steps,
            batch_size=args.batch_size,
            checkpoint_every=args.checkpoint_every,
            resume=args.resume,
            progress=not args.no_progress,
            lr_schedule=args.lr_schedule,
            init_from=args.init_from,
            precision=args.precision,
        )
    except ValueError as err:  # train()'s own checks: the run's schedule, the cache's inputs, the warm start
        raise UsageError(str(err)) from None
    except DivergedError as err:  # not bad input as such: the run ran, and went to NaN or inf
        print(f"evla-train: error: {err}", file=sys.stderr)
        return 1
    if args.export is not None:
        from evla_sim.train.export import export_policy, training_summary

        summary = training_summary(args.out, cache, result.batch_size, result.lr_schedule, result.precision)
        export_policy(result.checkpoint, args.export, summary, run=args.out)
        print(f"evla-train: exported {result.checkpoint} to {args.export}", file=sys.stderr)
    print(
        f"evla-train: step {result.step}, checkpoint {result.checkpoint}, "
        f"{result.data_s:.3f} s data + {result.model_s:.3f} s model per step",
        file=sys.stderr,
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # argparse's own errors exit 2 with a message
    try:
        return run(args)
    except UsageError as err:
        print(f"evla-train: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
