"""The training loop of ``evla-train``: AdamW on ``EvlaPolicy.forward``'s L1 loss over a
:class:`~evla_sim.train.cache.TrainingCache`, with periodic, resumable checkpoints.

Determinism: the batch of step ``s`` depends only on ``(seed, s)`` (epoch ``e``'s order is
``torch.randperm`` under a ``torch.Generator`` seeded with ``seed + e``), and a checkpoint
holds the optimizer state, the step and every RNG state (torch's CPU generator, CUDA's, and the
policy's own generator for image dropout and augmentation), so a run resumed from a checkpoint
continues exactly as the uninterrupted run would.

Output folder:

* ``checkpoints/<step:06d>/pretrained_model/``: :func:`save_evla_checkpoint`'s folder (loads
  with :func:`load_evla_checkpoint` and :func:`make_evla_policy`), and
  ``checkpoints/<step:06d>/training_state.pt`` (optimizer, step, RNG states, learning-rate
  schedule); each checkpoint
  is written into a temporary folder and renamed, so a kill leaves the previous one intact;
  the newest ``keep`` are kept;
* ``loss.csv`` (step, loss in normalised action units, seconds per step) and ``loss.png``;
  ``loss.csv`` is rewritten (atomically) just before each checkpoint, so a checkpoint never
  exists without its loss rows; a resumed run drops the rows past its checkpoint's step.

A fresh run (no ``resume``) refuses a folder that already holds checkpoints (:func:`check_new_run`):
it would replace that run's ``loss.csv`` and, its own checkpoints having lower steps than the old
ones, delete them. A non-finite loss, or non-finite weights at a checkpoint, stops the run with a
:class:`DivergedError` before anything of it is saved as a checkpoint.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from evla_sim.policies.evla.configuration_evla import EvlaConfig
from evla_sim.policies.evla.modeling_evla import EvlaPolicy
from evla_sim.policies.evla.processor_evla import (
    load_evla_checkpoint,
    make_evla_pre_post_processors,
    save_evla_checkpoint,
)
from evla_sim.train.atomic import atomic_folder
from evla_sim.train.cache import TrainingCache
from evla_sim.train.lr_schedule import LR_SCHEDULES, learning_rate
from evla_sim.train.precision import PRECISIONS
from evla_sim.train.warm_start import warm_start, write_record

DEFAULT_BATCH_SIZE = 32
CHECKPOINTS = "checkpoints"
MODEL_DIR = "pretrained_model"
STATE_FILE = "training_state.pt"


@dataclass
class TrainResult:
    """What a run did: its last step, the newest checkpoint's model folder, the losses of this
    process's steps, seconds per step spent in data and in the model, the learning-rate
    schedule and the batch size."""

    step: int
    checkpoint: Path | None
    losses: list[float]
    data_s: float
    model_s: float
    lr_schedule: str = "cosine"
    batch_size: int = DEFAULT_BATCH_SIZE
    precision: str = "float32"


class DivergedError(RuntimeError):
    """Training went non-finite (a NaN or infinite loss, or weights at a checkpoint step) at the
    1-based step ``step``; no checkpoint of it was saved."""

    def __init__(self, message: str, step: int):
        super().__init__(message)
        self.step = step


def batch_indices(step: int, n: int, batch_size: int, seed: int) -> np.ndarray:
    """The frames of training step ``step`` (0-based): epochs of ``max(1, n // batch_size)``
    batches (the last partial batch dropped), each epoch a fresh seeded permutation."""
    b = min(batch_size, n)
    per_epoch = max(1, n // b)
    epoch, k = divmod(step, per_epoch)
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed + epoch))
    return perm[k * b : (k + 1) * b].numpy()


def checkpoint_dirs(out: Path) -> list[Path]:
    """Complete checkpoints under ``out``, oldest first."""
    root = Path(out) / CHECKPOINTS
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.name.isdigit() and (p / STATE_FILE).is_file())


def check_new_run(out: str | Path) -> None:
    """ValueError where ``out`` already holds a run's checkpoints: a fresh run there would replace
    that run's ``loss.csv`` and delete its own checkpoints (the old ones have higher steps, and
    only the newest are kept)."""
    found = checkpoint_dirs(out)
    if found:
        raise ValueError(
            f"the output folder {str(out)!r} already holds a run's checkpoints (newest: "
            f"{str(found[-1])!r}); pass --resume to continue that run, or choose another --out"
        )


def _rng_state(policy: EvlaPolicy) -> dict:
    state = {"torch": torch.get_rng_state(), "policy": policy._generator.get_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(policy: EvlaPolicy, state: dict) -> None:
    torch.set_rng_state(state["torch"])
    policy._generator.set_state(state["policy"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(
    out: Path,
    step: int,
    policy,
    pre,
    post,
    optimizer,
    keep: int = 2,
    lr_schedule: str = "cosine",
    batch_size: int = DEFAULT_BATCH_SIZE,
    precision: str = "float32",
) -> Path:
    """Write the step's checkpoint atomically (temporary folder, then rename); returns its model folder."""
    final = Path(out) / CHECKPOINTS / f"{step:06d}"
    with atomic_folder(final) as tmp:
        save_evla_checkpoint(tmp / MODEL_DIR, policy, pre, post)
        torch.save(
            {
                "step": step,
                "optimizer": optimizer.state_dict(),
                "rng": _rng_state(policy),
                "lr_schedule": lr_schedule,
                "batch_size": batch_size,
                "precision": precision,
            },
            tmp / STATE_FILE,
        )
    for old in checkpoint_dirs(out)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final / MODEL_DIR


def read_losses(path: Path, up_to: int = 2**62) -> list[list[str]]:
    """The rows (step, loss, seconds, as text) of a ``loss.csv`` up to step ``up_to``; [] if absent."""
    if not path.is_file():
        return []
    with path.open() as f:
        rows = list(csv.reader(f))[1:]
    return [r for r in rows if r and int(r[0]) <= up_to]


def _write_losses(path: Path, rows: list[list]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "loss", "seconds"])
        w.writerows(rows)
    os.replace(tmp, path)


def _non_finite_parameter(policy: EvlaPolicy) -> str | None:
    """The name of the first parameter holding a NaN or an infinity; None where all are finite."""
    for name, param in policy.named_parameters():
        if not bool(torch.isfinite(param).all()):
            return name
    return None


def _diverged(step: int, what: str, lr: float, config: EvlaConfig, schedule: str, out: Path) -> DivergedError:
    found = checkpoint_dirs(out)
    newest = f"the newest stays {str(found[-1])!r}" if found else "there is none"
    return DivergedError(
        f"training diverged at step {step}: {what} at learning rate {lr:.3g} (base --lr "
        f"{config.optimizer_lr:.3g}, {schedule} schedule); no checkpoint of it was saved ({newest}); "
        f"the losses are in {str(out / 'loss.csv')!r}; try a lower --lr",
        step,
    )


def plot_losses(csv_path: Path, png_path: Path) -> None:
    """The loss curve of ``loss.csv`` as a PNG (matplotlib, Agg backend; skipped with a warning
    where matplotlib is not installed: ``loss.csv`` holds the same numbers)."""
    try:
        import matplotlib
    except ImportError:
        warnings.warn(f"matplotlib is not installed: no {png_path.name} (pip install 'evla-sim[plot]')", stacklevel=2)
        return

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_losses(csv_path)
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    if rows:
        ax.plot([int(r[0]) for r in rows], [float(r[1]) for r in rows], lw=1)
    ax.set_xlabel("step")
    ax.set_ylabel("L1 loss (normalised actions)")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(png_path)
    plt.close(fig)


def train(
    cache: TrainingCache,
    config: EvlaConfig,
    out: str | Path,
    steps: int,
    batch_size: int | None = None,
    checkpoint_every: int = 500,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
    lr_schedule: str | None = None,
    init_from: str | Path | None = None,
    precision: str | None = None,
) -> TrainResult:
    """Train for ``steps`` total steps (a resumed run counts the checkpoint's steps).

    Args:
        cache: the training inputs; their image keys must be the config's.
        config: the policy config (``device``, ``seed``, ``optimizer_lr``,
            ``optimizer_weight_decay`` included); ignored on resume, where the checkpoint's is used.
        out: the output folder (module docstring); without ``resume`` it may hold no checkpoints
            (ValueError, :func:`check_new_run`).
        batch_size: samples per step; None: the checkpoint's on resume, else
            :data:`DEFAULT_BATCH_SIZE`. A resumed run refuses another one (its batches would
            no longer follow the uninterrupted run's). It is stored in each checkpoint.
        resume: continue from the newest checkpoint in ``out`` (ValueError if there is none).
        stop_after: stop after this many steps of this process (tests: a simulated kill).
        lr_schedule: one of :data:`LR_SCHEDULES` (:func:`learning_rate`, over ``steps``); None:
            the checkpoint's on resume, else ``"cosine"``. It is stored in each checkpoint.
        init_from: a fresh run only: a trained policy's folder whose weights initialise the
            new policy (:func:`evla_sim.train.warm_start.warm_start`; recorded in
            ``warm_start.json``); None: random initialisation under ``config.seed``.
        precision: one of :data:`PRECISIONS`; None: the checkpoint's on resume, else
            ``"float32"``. It is stored in each checkpoint, and a resumed run refuses another.

    Raises:
        DivergedError: a step's loss, or the weights at a checkpoint step, are not finite; the
            losses up to that step are in ``loss.csv``, and no checkpoint of that step is saved.
    """
    if lr_schedule is not None and lr_schedule not in LR_SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}; got {lr_schedule!r}")
    if precision is not None and precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}; got {precision!r}")
    out = Path(out)
    if resume and init_from is not None:
        raise ValueError("init_from applies to a fresh run; a resumed run continues from its own checkpoint")
    if not resume:
        check_new_run(out)
    out.mkdir(parents=True, exist_ok=True)
    start = 0
    if resume:
        found = checkpoint_dirs(out)
        if not found:
            raise ValueError(f"--resume: no checkpoint in {str(out / CHECKPOINTS)!r}")
        policy, pre, post = load_evla_checkpoint(found[-1] / MODEL_DIR, device=config.device)
        config = policy.config
        state = torch.load(found[-1] / STATE_FILE, weights_only=True)
        start = int(state["step"])
        saved = state.get("lr_schedule", "constant")  # checkpoints before the schedule existed
        if lr_schedule is not None and lr_schedule != saved:
            raise ValueError(f"--resume: the run uses lr_schedule {saved!r}; got {lr_schedule!r}")
        lr_schedule = saved
        saved_batch = state.get("batch_size")  # None: a checkpoint from before it was stored
        if batch_size is not None and saved_batch is not None and batch_size != saved_batch:
            raise ValueError(f"--resume: the run uses batch size {saved_batch}; got {batch_size}")
        batch_size = batch_size or saved_batch
        saved_precision = state.get("precision", "float32")  # checkpoints before it was stored
        if precision is not None and precision != saved_precision:
            raise ValueError(f"--resume: the run trains in {saved_precision}; got {precision}")
        precision = saved_precision
    else:
        torch.manual_seed(config.seed)
        policy = EvlaPolicy(config)
        if init_from is not None:
            write_record(out, warm_start(policy, init_from))
        policy = policy.to(config.device)
        pre, post = make_evla_pre_post_processors(config, cache.stats)
    lr_schedule = lr_schedule or "cosine"
    precision = precision or "float32"
    batch_size = batch_size or DEFAULT_BATCH_SIZE
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1; got {batch_size!r}")
    missing = sorted(set(config.image_keys) - set(cache.images))
    if missing:
        raise ValueError(f"the cache at {str(cache.path)!r} lacks {missing} for fusion={config.fusion!r}")
    optimizer = torch.optim.AdamW(
        policy.get_optim_params(), lr=config.optimizer_lr, weight_decay=config.optimizer_weight_decay
    )
    if resume:
        optimizer.load_state_dict(state["optimizer"])
        _set_rng_state(policy, state["rng"])
    csv_path = out / "loss.csv"
    rows = read_losses(csv_path, start) if resume else []
    policy.train()
    device_type = torch.device(config.device).type
    n = len(cache)
    last = None
    losses: list[float] = []
    data_s = model_s = 0.0
    end = steps if stop_after is None else min(steps, start + stop_after)
    bar = tqdm(total=steps, initial=start, desc="evla-train", unit="step", disable=not progress, dynamic_ncols=True)
    try:
        for step in range(start, end):
            t0 = time.perf_counter()
            batch = pre(cache.batch(batch_indices(step, n, batch_size, config.seed), config.motion_steps))
            lr = learning_rate(step, steps, config.optimizer_lr, lr_schedule)
            for group in optimizer.param_groups:
                group["lr"] = lr
            t1 = time.perf_counter()
            with torch.autocast(device_type, dtype=torch.bfloat16, enabled=precision == "bfloat16"):
                loss, _info = policy.forward(batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            value = float(loss.detach())
            t2 = time.perf_counter()
            data_s, model_s = data_s + t1 - t0, model_s + t2 - t1
            losses.append(value)
            rows.append([step + 1, f"{value:.6g}", f"{t2 - t0:.4f}"])
            bar.set_postfix(loss=f"{value:.4f}")
            bar.update(1)
            if not math.isfinite(value):
                _write_losses(csv_path, rows)
                raise _diverged(step + 1, f"non-finite loss {value}", lr, config, lr_schedule, out)
            if (step + 1) % checkpoint_every == 0 or step + 1 == steps:
                _write_losses(csv_path, rows)  # first: a checkpoint never exists without its loss rows
                bad = _non_finite_parameter(policy)
                if bad is not None:
                    what = f"non-finite weights in {bad!r} (loss {value:.6g})"
                    raise _diverged(step + 1, what, lr, config, lr_schedule, out)
                last = save_checkpoint(
                    out,
                    step + 1,
                    policy,
                    pre,
                    post,
                    optimizer,
                    lr_schedule=lr_schedule,
                    batch_size=batch_size,
                    precision=precision,
                )
    finally:
        bar.close()
    _write_losses(csv_path, rows)
    plot_losses(csv_path, out / "loss.png")
    done = len(losses) or 1
    if last is None and checkpoint_dirs(out):  # nothing left to train: the newest checkpoint stands
        last = checkpoint_dirs(out)[-1] / MODEL_DIR
    return TrainResult(end, last, losses, data_s / done, model_s / done, lr_schedule, batch_size, precision)
