"""Policy recipes: one JSON file per policy variant in ``policies/`` (architecture, training
recipe, input spec), and the code that builds a runnable :class:`~evla_sim.rollout.Policy`
from one for a given env.

A recipe is a JSON object::

    {
      "name": "scripted_expert",            # the file's stem
      "kind": "scripted",                   # one of KINDS
      "description": "...",
      "event_frame": null,                  # the EventFrameSpec the policy reads, or null
      "checkpoint": null,                   # a file or folder, hashed into the recipe's identity
      "entry_point": "pkg.module:factory",  # kind "entry_point" only
      "options": {}                         # factory keyword arguments; "scripted": {"expert": KIND}
    }

Kinds (``"checkpoint"``: below): ``"scripted"`` is the task's privileged-state expert
(:func:`evla_sim.experts.for_env`, option ``"expert"``: ``"timed"``, the default, or
``"markovian"``), which reads no camera. ``"entry_point"`` imports ``factory`` and calls
``factory(env=env, event_frame=spec, **options)`` (plus ``checkpoint=PATH`` when the recipe
names one, resolved against the recipe file's folder), which must return a Policy: the way to
score your own policy with ``evla-bench`` without changing evla-sim. The module must be
importable where the episodes run (installed, or on ``PYTHONPATH`` for the sweep's workers). A benchmark variant
(:class:`~evla_sim.bench.sweeps.presets.Variant`) changes fields of the recipe's event-frame spec.

Recipes are found by name in the folders of the ``EVLA_POLICY_PATH`` environment variable
(``os.pathsep``-separated, searched first, in order) and then in evla-sim's own ``policies/``;
the sweep's worker processes inherit it.

A LeRobot ``PreTrainedPolicy`` checkpoint folder (``config.json`` with a policy ``type``, the
weights and the processor files, as ``save_pretrained`` and ``lerobot-train`` write them) given
instead of a recipe name is a recipe of kind ``"checkpoint"``: its event frame is the one its
config names (:mod:`evla_sim.policies.checkpoint_policy`), its identity the hash of the folder.

The learned families' factories (:data:`~evla_sim.policies.families.LEARNED_FACTORIES`) build an untrained policy, with random
weights, when given no checkpoint; a recipe of theirs with ``"checkpoint": null`` must ask for that
with the option ``"random_weights": true`` (a smoke test, a diagnostic), or :func:`load_recipe`
refuses it: a forgotten checkpoint is never scored as if it were a trained policy.

:func:`load_recipe` checks the recipe file; :func:`check_recipe` checks, before a sweep runs any
episode, what only importing and building can tell (the entry point, a checkpoint's
``config.json``, the variants' event frames, the policy itself).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from evla_sim.events.spec import EventFrameSpec
from evla_sim.paths import data_dir
from evla_sim.policies.families import LEARNED_FACTORIES, register
from evla_sim.policies.families import load_factory as factory_of

KINDS = ("scripted", "entry_point", "checkpoint")
CHECKPOINT_FACTORY = "evla_sim.policies.checkpoint_policy:make_lerobot_policy"
FIELDS = ("name", "kind", "description", "event_frame", "checkpoint", "entry_point", "options")


class RecipeError(ValueError):
    """A recipe that cannot be used; the message names its file (or checkpoint folder)."""


@dataclass(frozen=True)
class PolicyRecipe:
    """A parsed recipe; ``sha256`` identifies the recipe file plus its checkpoint (if any)."""

    name: str
    kind: str
    description: str
    event_frame: EventFrameSpec | None
    checkpoint: str | None
    path: str
    sha256: str
    entry_point: str | None = None
    options: dict = field(default_factory=dict)

    def event_frame_for(self, overrides: dict | None = None) -> EventFrameSpec | None:
        """The recipe's event-frame spec with a variant's ``overrides`` applied; a policy that
        reads no event frame (``event_frame`` null) reads none under any variant."""
        if self.event_frame is None:
            return None
        return self.event_frame.replace(**overrides) if overrides else self.event_frame


POLICY_PATH_ENV = "EVLA_POLICY_PATH"
"""Environment variable: extra recipe folders, searched before evla-sim's ``policies/``."""


def recipe_dirs() -> list[Path]:
    """The folders searched for recipes by name, in order: ``EVLA_POLICY_PATH``'s, then
    evla-sim's ``policies/``."""
    extra = [Path(p).expanduser() for p in os.environ.get(POLICY_PATH_ENV, "").split(os.pathsep) if p]
    return [*extra, data_dir("policies")]


def available_recipes() -> list[str]:
    """Names of the recipes in the recipe folders (:func:`recipe_dirs`)."""
    return sorted({p.stem for d in recipe_dirs() for p in d.glob("*.json")})


def _recipe_path(name: str) -> Path:
    if name.endswith(".json"):
        path = Path(name).expanduser()
        if not path.is_file():
            raise ValueError(f"policy recipe file {name!r} does not exist")
        return path.resolve()
    for folder in recipe_dirs():
        if (folder / f"{name}.json").is_file():
            return (folder / f"{name}.json").resolve()
    known = available_recipes()
    raise ValueError(
        f"unknown policy recipe {name!r}; available: {', '.join(known) or 'none'} "
        f"(or give the path of a recipe .json file)"
    )


def _hash_checkpoint(digest, checkpoint: Path) -> None:
    if not checkpoint.exists():
        raise ValueError(f"the recipe's checkpoint {str(checkpoint)!r} does not exist")
    files = sorted(p for p in checkpoint.rglob("*") if p.is_file()) if checkpoint.is_dir() else [checkpoint]
    for p in files:
        digest.update(str(p.relative_to(checkpoint) if checkpoint.is_dir() else p.name).encode())
        digest.update(p.read_bytes())


def load_recipe(name: str) -> PolicyRecipe:
    """Load ``policies/<name>.json``, or a recipe file when ``name`` ends in ``.json``.

    Raises:
        ValueError: naming the recipe file and the problem (unknown name, malformed JSON, a
            missing or unknown field, a bad event-frame spec, a missing checkpoint, a learned
            family without a checkpoint that does not ask for ``"random_weights": true``).
    """
    folder = Path(name).expanduser()
    if folder.is_dir():
        return checkpoint_recipe(folder)
    path = _recipe_path(name)
    text = path.read_bytes()
    try:
        raw = json.loads(text)
        recipe_name, kind = raw["name"], raw["kind"]
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"malformed policy recipe {path}: {err!r}") from err
    if recipe_name != path.stem:
        raise ValueError(f"policy recipe {path} is named {recipe_name!r}; its file name says {path.stem!r}")
    if kind not in KINDS:
        raise ValueError(f"policy recipe {path} has kind {kind!r}; supported kinds: {KINDS}")
    unknown = sorted(set(raw) - set(FIELDS))
    if unknown:
        raise ValueError(f"policy recipe {path} has unknown field(s) {unknown}; known: {list(FIELDS)}")
    try:
        spec = None if raw.get("event_frame") is None else EventFrameSpec.from_dict(raw["event_frame"])
    except (ValueError, TypeError) as err:
        raise ValueError(f"policy recipe {path}: bad event_frame: {err}") from None
    entry_point, options = raw.get("entry_point"), raw.get("options") or {}
    if kind == "entry_point" and (not isinstance(entry_point, str) or ":" not in entry_point):
        raise ValueError(
            f"policy recipe {path} of kind 'entry_point' needs \"entry_point\": "
            f'"package.module:factory"; got {entry_point!r}'
        )
    if kind == "checkpoint":
        if not raw.get("checkpoint") or entry_point is not None:
            raise ValueError(
                f"policy recipe {path} of kind 'checkpoint' names a LeRobot checkpoint folder in "
                f'"checkpoint" and no entry_point; got checkpoint={raw.get("checkpoint")!r}, entry_point={entry_point!r}'
            )
        entry_point = CHECKPOINT_FACTORY
    if not isinstance(options, dict):
        raise ValueError(f"policy recipe {path}: options must be a JSON object; got {options!r}")
    if kind == "scripted":
        _check_scripted_options(path, options)
    _check_random_weights(path, entry_point, raw.get("checkpoint"), options)
    digest = hashlib.sha256(text)
    checkpoint = raw.get("checkpoint")
    if checkpoint:
        ckpt = Path(checkpoint) if Path(checkpoint).is_absolute() else path.parent / checkpoint
        try:
            _hash_checkpoint(digest, ckpt)
        except ValueError as err:
            raise ValueError(f"policy recipe {path}: {err}") from None
        checkpoint = str(ckpt)
    return PolicyRecipe(
        name=recipe_name,
        kind=kind,
        description=raw.get("description", ""),
        event_frame=spec,
        checkpoint=checkpoint,
        path=str(path),
        sha256=digest.hexdigest(),
        entry_point=entry_point,
        options=dict(options),
    )


def _check_scripted_options(path: Path, options: dict) -> None:
    """A scripted recipe's only option is ``"expert"``, the kind of scripted expert."""
    from evla_sim.experts.build import EXPERT_KINDS

    unknown = sorted(set(options) - {"expert"})
    if unknown:
        raise ValueError(f"policy recipe {path} of kind 'scripted' takes only the option 'expert'; got {unknown}")
    if "expert" in options and options["expert"] not in EXPERT_KINDS:
        raise ValueError(
            f"policy recipe {path}: option expert must be one of {list(EXPERT_KINDS)}; got {options['expert']!r}"
        )


def _check_random_weights(path: Path, entry_point: str | None, checkpoint, options: dict) -> None:
    """ValueError naming ``path`` when a learned family's recipe (:data:`LEARNED_FACTORIES`) has no
    checkpoint and does not ask for ``"random_weights": true``, or mixes the option with one."""
    if entry_point not in LEARNED_FACTORIES:
        return
    wanted = options.get("random_weights")
    if "random_weights" in options and not isinstance(wanted, bool):
        raise ValueError(f'policy recipe {path}: option "random_weights" must be true or false; got {wanted!r}')
    if checkpoint and "random_weights" in options:
        raise ValueError(
            f'policy recipe {path}: option "random_weights" applies only without a "checkpoint"; '
            f"this recipe names {checkpoint!r}"
        )
    if not checkpoint and wanted is not True:
        raise ValueError(
            f'policy recipe {path} runs {entry_point} with "checkpoint": null, which is an untrained policy '
            'with random weights: name its checkpoint, or set the option "random_weights": true to score '
            "an untrained policy on purpose"
        )


def read_checkpoint_config(folder: Path) -> dict | None:
    """The parsed ``config.json`` of a checkpoint folder, None when it has none.

    Raises:
        RecipeError: ``folder`` is not a folder, or its ``config.json`` is not a JSON object
            (naming the file and the parse error).
    """
    if not folder.is_dir():
        raise RecipeError(f"checkpoint {str(folder)!r} is not a folder (a LeRobot checkpoint is one, with config.json)")
    path = folder / "config.json"
    if not path.is_file():
        return None
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RecipeError(f"checkpoint config {path} is not readable JSON: {err}") from None
    if not isinstance(raw, dict):
        raise RecipeError(f"checkpoint config {path} must be a JSON object; got {type(raw).__name__}")
    return raw


def check_checkpoint_config(folder: Path) -> None:
    """Parse a LeRobot checkpoint folder's ``config.json`` into the policy config of its ``type``,
    as loading the checkpoint will (LeRobot's ``PreTrainedConfig.from_pretrained``).

    Raises:
        RecipeError: naming ``folder/config.json`` and the problem (missing, not JSON, no policy
            ``type``, an unknown type, a field the config refuses, with the config's reason).
    """
    from lerobot.configs.policies import PreTrainedConfig

    raw = read_checkpoint_config(folder)
    path = folder / "config.json"
    if raw is None:
        raise RecipeError(f"checkpoint folder {str(folder)!r} has no config.json")
    kind = raw.get("type")
    if not isinstance(kind, str):
        raise RecipeError(f'checkpoint config {path} names no policy "type"; got {kind!r}')
    try:
        register(kind)
        PreTrainedConfig.from_pretrained(folder, local_files_only=True)
    except Exception as err:  # noqa: BLE001  (draccus and LeRobot raise many kinds)
        raise RecipeError(f"checkpoint config {path} is not a valid {kind!r} policy config: {_reason(err)}") from None


def _reason(err: BaseException) -> str:
    """``err``'s message followed by its causes': draccus's "Couldn't instantiate class
    EvlaConfig" says why only in its cause."""
    parts: list[str] = []
    while err is not None and len(parts) < 4:
        text = str(err).strip().rstrip(".") or type(err).__name__
        if text not in parts:
            parts.append(text)
        err = err.__cause__ if err.__cause__ is not None else (None if err.__suppress_context__ else err.__context__)
    return ": ".join(parts)


def checkpoint_recipe(folder: Path) -> PolicyRecipe:
    """The recipe of a LeRobot checkpoint folder (module docstring).

    Raises:
        ValueError: the folder is not a checkpoint (no ``config.json`` with a policy ``type``),
            or its ``config.json`` is damaged (naming the file).
    """
    from evla_sim.policies.lerobot_checkpoint import checkpoint_event_frame

    folder = folder.resolve()
    raw = read_checkpoint_config(folder)
    if raw is None or not isinstance(raw.get("type"), str):
        raise ValueError(
            f"{str(folder)!r} is a folder but no LeRobot policy checkpoint (no config.json with a policy type)"
        )
    try:
        spec = checkpoint_event_frame(raw)
    except (ValueError, TypeError) as err:
        raise ValueError(f"checkpoint {str(folder)!r}: bad event_frame in config.json: {err}") from None
    digest = hashlib.sha256(b"lerobot-checkpoint")
    _hash_checkpoint(digest, folder)
    return PolicyRecipe(
        name=str(folder),
        kind="checkpoint",
        description=f"LeRobot {raw['type']} checkpoint {folder}",
        event_frame=spec,
        checkpoint=str(folder),
        path=str(folder),
        sha256=digest.hexdigest(),
        entry_point=CHECKPOINT_FACTORY,
    )


def check_recipe(recipe: PolicyRecipe, env=None, event_frame_overrides: Sequence[dict] = ()) -> None:
    """Check a loaded recipe before a sweep runs any episode of it: its entry point imports
    (:func:`load_factory`), the ``config.json`` of the LeRobot checkpoint it reads parses into its
    policy config (:func:`check_checkpoint_config`), each variant's ``event_frame_overrides``
    applies to its event frame, and, given an ``env``, its policy builds for that env under the
    first variant (:func:`make_policy`, once: a bad option, or an event frame its checkpoint
    does not read, fails here and not in every episode).

    Raises:
        RecipeError: naming the recipe file (or the checkpoint's config.json) and the problem.
    """
    if recipe.kind != "scripted":
        load_factory(recipe)
    if recipe.checkpoint is not None and recipe.entry_point in (CHECKPOINT_FACTORY, *LEARNED_FACTORIES):
        check_checkpoint_config(Path(recipe.checkpoint))
    for overrides in event_frame_overrides:
        try:
            recipe.event_frame_for(overrides)
        except (ValueError, TypeError) as err:
            raise RecipeError(
                f"policy recipe {recipe.path}: the variant's event-frame change {overrides} does not apply: {err}"
            ) from None
    if env is not None:
        try:
            make_policy(recipe, env, event_frame_overrides[0] if event_frame_overrides else None)
        except RecipeError:
            raise
        except Exception as err:  # noqa: BLE001  (a factory may raise anything)
            raise RecipeError(f"policy recipe {recipe.path}: its policy does not build: {_reason(err)}") from None


def load_factory(recipe: PolicyRecipe):
    """The imported entry point of a recipe of kind ``"entry_point"`` or ``"checkpoint"``.

    Raises:
        RecipeError: naming the recipe file, when the module does not import or lacks the name.
    """
    try:
        found = factory_of(recipe.entry_point)
    except Exception as err:  # noqa: BLE001  (importing a module runs its code)
        raise RecipeError(
            f"policy recipe {recipe.path}: cannot load entry point {recipe.entry_point!r}: {_reason(err)}"
        ) from None
    if not callable(found):
        raise RecipeError(f"policy recipe {recipe.path}: entry point {recipe.entry_point!r} is not callable")
    return found


def make_policy(recipe: PolicyRecipe, env, event_frame_overrides: dict | None = None):
    """A runnable :class:`~evla_sim.rollout.Policy` for ``env``, reading the recipe's event
    frame with a variant's ``event_frame_overrides`` applied (see
    :meth:`PolicyRecipe.event_frame_for`)."""
    from evla_sim.rollout import check_policy

    spec = recipe.event_frame_for(event_frame_overrides)
    if recipe.kind == "scripted":
        from evla_sim.experts import for_env

        policy = for_env(env, kind=recipe.options.get("expert", "timed"))
    else:
        options = dict(recipe.options)
        if recipe.checkpoint is not None:
            options["checkpoint"] = recipe.checkpoint
        policy = load_factory(recipe)(env=env, event_frame=spec, **options)
    check_policy(policy)
    if policy.event_frame != spec:
        raise RecipeError(
            f"policy recipe {recipe.path} asks for the event frame {spec}, but its policy reads {policy.event_frame}"
        )
    return policy
