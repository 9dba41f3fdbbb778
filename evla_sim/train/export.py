"""Export a trained run's newest checkpoint as a small, self-describing policy folder.

    evla-train --dataset data/demos --out runs/image --steps 4000 --export policies/checkpoints/image_only

The export is :func:`~evla_sim.policies.evla.processor_evla.save_evla_checkpoint`'s folder
(it loads with ``load_evla_checkpoint``, ``EvlaPolicy.from_pretrained`` and the recipe factory
``make_evla_policy``) with the weights stored in half precision (``model.safetensors``,
float16: half the size; they load back into the float32 model, and the actions of the loaded
policy differ from the float32 run's by float16 rounding of the weights), plus
``training.json``: what was trained on what, for how long, and to which loss, and the run's
loss curve (``loss.csv``, ``loss.png``). The
optimizer state and RNG states of the run's checkpoint are left out (they serve ``--resume``,
not scoring).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from safetensors.torch import load_file, save_file

from evla_sim.policies.evla.processor_evla import load_evla_checkpoint
from evla_sim.provenance import git_commit
from evla_sim.train.atomic import atomic_folder
from evla_sim.train.cache import TrainingCache
from evla_sim.train.loop import read_losses
from evla_sim.train.warm_start import read_record

WEIGHTS_FILE = "model.safetensors"
TRAINING_FILE = "training.json"
LOSS_FILES = ("loss.csv", "loss.png")
FINAL_LOSS_STEPS = 100
"""The reported final loss is the mean over this many last steps (the per-step loss is noisy)."""


def _journal_sha256(dataset: Path) -> str | None:
    """SHA-256 of the dataset's episode journal (``meta/evla_sim/episodes.jsonl``: every
    attempt's slot, seed, settings and outcome), which identifies a deterministic recording."""
    path = dataset / "meta" / "evla_sim" / "episodes.jsonl"
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def training_summary(
    run: Path, cache: TrainingCache, batch_size: int, lr_schedule: str, precision: str = "float32"
) -> dict:
    """The facts of a run: the datasets' and the cache's identity (``dataset`` names the
    datasets joined by " + "; ``datasets`` lists each one's journal hash, episodes and frames), steps, the final loss (mean
    of the last :data:`FINAL_LOSS_STEPS` steps, normalised action units), the summed seconds per
    step (data + model, from ``loss.csv``), the parameter count, and the warm start
    (``init_from``: :mod:`evla_sim.train.warm_start`'s record; None from random weights)."""
    rows = [(int(r[0]), float(r[1]), float(r[2])) for r in read_losses(Path(run) / "loss.csv")]
    tail = [loss for _, loss, _ in rows[-FINAL_LOSS_STEPS:]]
    datasets = [
        {
            "name": Path(d["dataset"]).name,
            "journal_sha256": _journal_sha256(Path(d["dataset"])),
            "episodes": d["episodes"],
            "frames": d["frames"],
        }
        for d in cache.manifest["datasets"]
    ]
    return {
        "dataset": " + ".join(d["name"] for d in datasets),
        "dataset_journal_sha256": datasets[0]["journal_sha256"] if len(datasets) == 1 else None,
        "datasets": datasets,
        "dataset_episodes": cache.manifest.get("episodes"),
        "dataset_frames": len(cache),
        "cache_hash": cache.manifest.get("hash"),
        "steps": rows[-1][0] if rows else 0,
        "batch_size": batch_size,
        "lr_schedule": lr_schedule,
        "precision": precision,
        "final_loss": sum(tail) / len(tail) if tail else None,
        "train_seconds": round(sum(s for _, _, s in rows), 1),
        "seconds_per_step": round(sum(s for _, _, s in rows) / len(rows), 4) if rows else None,
        "init_from": read_record(run),
        "commit": git_commit(),
    }


def export_policy(checkpoint: str | Path, dst: str | Path, summary: dict, run: str | Path | None = None) -> Path:
    """Write ``checkpoint`` (a run's ``pretrained_model`` folder) to ``dst`` with float16 weights
    and ``training.json`` (``summary`` plus the policy config, the parameter count and the
    weights' SHA-256, which loading checks: :func:`~evla_sim.policies.lerobot_checkpoint.verify_weights`), and the
    run's ``loss.csv`` and ``loss.png`` when ``run`` is given; written into a temporary folder
    and renamed, replacing an older export. Returns ``dst``."""
    checkpoint, dst = Path(checkpoint), Path(dst)
    policy, _, _ = load_evla_checkpoint(checkpoint, device="cpu")  # proves the checkpoint loads
    with atomic_folder(dst) as tmp:
        for item in checkpoint.iterdir():
            if item.is_file():
                shutil.copy2(item, tmp / item.name)
        for name in LOSS_FILES if run is not None else ():
            if (Path(run) / name).is_file():
                shutil.copy2(Path(run) / name, tmp / name)
        weights = load_file(str(checkpoint / WEIGHTS_FILE))
        half = {k: (v.half() if v.is_floating_point() else v).contiguous() for k, v in weights.items()}
        save_file(half, str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
        config = json.loads((checkpoint / "config.json").read_text())
        info = {
            **summary,
            "config": config,
            "parameters": sum(p.numel() for p in policy.parameters()),
            "weights_dtype": "float16",
            "weights_sha256": hashlib.sha256((tmp / WEIGHTS_FILE).read_bytes()).hexdigest(),
        }
        (tmp / TRAINING_FILE).write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
    return dst
