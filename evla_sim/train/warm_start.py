"""Warm start: a new :class:`~evla_sim.policies.evla.EvlaPolicy` initialised from a trained one.

This is the paper's progressive schedule for the event adapter (E-VLA, the ablation of training
recipes, Tab. 5, Pick-Place at 30 lux: "Action -> Event -> Joint" reaches 80-90 % where
"Event -> Joint" reaches 50 %): the image-only
policy is trained first, the adapter starts from its weights, with only the new event branch
and fusion training (``train_stage="events"``), and then everything is fine-tuned
(``"joint"``). Because the adapter's fusion layers start at zero, the warm-started adapter is,
at step 0, exactly the image-only policy it came from.

Rule: every tensor of the source must exist in the new policy with the same shape (so the
encoder family, widths, input size, readout and chunk size must agree), and every tensor of the
new policy that the source lacks must belong to the adapter's own modules (the event branch and
the fusion), to the motion input (``EvlaConfig.motion_steps``) or to the instruction input
(``EvlaConfig.tasks``), all zero-initialised where they join the image path: a source that would
leave part of the image path at random initialisation is refused, naming the tensors. A source
conditioned on instructions must list the same ones, in the same order, as the new policy (its
vectors are looked up by position).

The run records where it started in ``<out>/warm_start.json`` (the source folder, relative to
the working directory when inside it, the SHA-256
of its weights file, what was loaded and what is new), which ``--export`` copies into
``training.json``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from safetensors.torch import load_file

from evla_sim.policies.evla.modeling_evla import EvlaPolicy
from evla_sim.policies.lerobot_checkpoint import verify_weights

WEIGHTS_FILE = "model.safetensors"
TASK_TENSOR = "model.task_embedding.weight"
RECORD_FILE = "warm_start.json"


class WarmStartError(ValueError):
    """The source checkpoint cannot initialise the new policy (the message says which tensors)."""


def weights_file(source: str | Path) -> Path:
    """The weights file of a checkpoint folder (WarmStartError naming the folder if it has none)."""
    source = Path(source)
    for candidate in (source / WEIGHTS_FILE, source / "pretrained_model" / WEIGHTS_FILE):
        if candidate.is_file():
            return candidate
    raise WarmStartError(
        f"--init-from {str(source)!r} holds no {WEIGHTS_FILE} (an exported policy folder, or a run's "
        "checkpoints/<step>/pretrained_model)"
    )


def warm_start(policy: EvlaPolicy, source: str | Path) -> dict:
    """Copy the weights of the checkpoint folder ``source`` into ``policy`` (module docstring);
    returns the record written to ``warm_start.json``. Raises :class:`WarmStartError`."""
    source = Path(source)
    path = weights_file(source)
    try:
        verify_weights(path.parent)
    except ValueError as err:
        raise WarmStartError(f"--init-from {str(source)!r}: {err}") from None
    weights = load_file(str(path))
    target = policy.state_dict()
    unknown = sorted(k for k in weights if k not in target)
    if unknown:
        raise WarmStartError(
            f"--init-from {str(source)!r} has {len(unknown)} tensors the new policy lacks "
            f"(another architecture?): {', '.join(unknown[:5])}"
        )
    shapes = [
        f"{k} {tuple(v.shape)} vs {tuple(target[k].shape)}" for k, v in weights.items() if v.shape != target[k].shape
    ]
    if shapes:
        raise WarmStartError(
            f"--init-from {str(source)!r}: tensor shapes differ from the new policy's (encoder widths, "
            f"input size, readout or chunk size): {'; '.join(shapes[:5])}"
        )
    if TASK_TENSOR in weights:
        tasks = _source_tasks(path)
        if tasks != list(policy.config.tasks):
            raise WarmStartError(
                f"--init-from {str(source)!r} is conditioned on the instructions {tasks}, the new policy on "
                f"{list(policy.config.tasks)} (EvlaConfig.tasks): they must be the same, in the same order"
            )
    adapter_names = {f"model.encoder.{name}" for name, _ in policy.model.encoder.adapter_named_parameters()}
    for module in ("motion", "task_embedding"):
        if getattr(policy.model, module) is not None:
            adapter_names |= {f"model.{module}.{name}" for name, _ in getattr(policy.model, module).named_parameters()}
    new = sorted(k for k in target if k not in weights)
    outside = [k for k in new if k not in adapter_names]
    if outside:
        raise WarmStartError(
            f"--init-from {str(source)!r} lacks {len(outside)} tensors of the new policy outside the event "
            f"adapter, the motion input and the instruction input, which would stay random: {', '.join(outside[:5])}"
        )
    policy.load_state_dict(weights, strict=False)  # copies, converting float16 exports to the policy's dtype
    return {
        "source": _shown(source),
        "weights_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "loaded_tensors": len(weights),
        "new_tensors": len(new),
        "new_parameters": sum(target[k].numel() for k in new),
    }


def _source_tasks(weights: Path) -> list[str] | None:
    """The ``tasks`` of the config beside a weights file (None where it has no readable one)."""
    try:
        return list(json.loads((weights.parent / "config.json").read_text()).get("tasks", []))
    except (OSError, ValueError, TypeError):
        return None


def _shown(path: Path) -> str:
    """``path`` relative to the working directory when inside it (a checkout's
    ``policies/checkpoints/...``), so that a committed record names no machine's folders."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def write_record(out: str | Path, record: dict) -> None:
    Path(out, RECORD_FILE).write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")


def read_record(out: str | Path) -> dict | None:
    """The run's warm-start record, or None for a run that started from random weights."""
    path = Path(out, RECORD_FILE)
    return json.loads(path.read_text()) if path.is_file() else None
