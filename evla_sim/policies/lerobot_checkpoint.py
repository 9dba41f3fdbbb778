"""Loading a LeRobot ``PreTrainedPolicy`` checkpoint folder, any policy type.

A checkpoint folder is what ``save_pretrained`` writes (``lerobot-train``'s
``checkpoints/<step>/pretrained_model``, ``evla-train --export``): ``config.json`` with the
policy ``type``, the weights and, when saved with them, the pre/post-processor pipelines
(``policy_preprocessor.json``, ``policy_postprocessor.json``). The types evla-sim defines are
registered with LeRobot on the way (:mod:`evla_sim.policies.families`); running a loaded policy
in an env is :mod:`evla_sim.policies.checkpoint_policy`'s job.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from pathlib import Path

from evla_sim.events.spec import EventFrameSpec
from evla_sim.features import EVENT_FRAME_KEY
from evla_sim.policies.families import register


def load_pretrained_policy(policy_class, directory: str | Path, **kwargs):
    """``policy_class.from_pretrained(directory, local_files_only=True, **kwargs)`` without the line
    "Loading weights from local directory" that LeRobot 0.6.1's ``PreTrainedPolicy.from_pretrained``
    prints to stdout on every load (``lerobot/policies/pretrained.py``): a sweep loads its policy
    once per episode, and the line would fill its log. Everything else (warnings, errors) passes."""
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        policy = policy_class.from_pretrained(directory, local_files_only=True, **kwargs)
    rest = printed.getvalue().replace("Loading weights from local directory\n", "")
    if rest:
        print(rest, end="")
    return policy


def checkpoint_config(directory: str | Path) -> dict | None:
    """The parsed ``config.json`` of a LeRobot policy checkpoint folder, or None when
    ``directory`` is not one (no folder, no ``config.json``, or no ``type`` in it)."""
    path = Path(directory).expanduser() / "config.json"
    if not path.is_file():
        return None
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return raw if isinstance(raw, dict) and isinstance(raw.get("type"), str) else None


def verify_weights(directory: str | Path) -> None:
    """Check a checkpoint folder's ``model.safetensors`` against the SHA-256 its ``training.json``
    records (``evla-train --export`` writes it); folders without one (``lerobot-train``'s, older
    exports) pass unchecked.

    Raises:
        ValueError: naming the weights file and both hashes when they differ (a damaged or
            replaced file).
    """
    directory = Path(directory).expanduser()
    try:
        want = json.loads((directory / "training.json").read_text()).get("weights_sha256")
    except (OSError, json.JSONDecodeError, AttributeError):
        return
    weights = directory / "model.safetensors"
    if want is None or not weights.is_file():
        return
    have = hashlib.sha256(weights.read_bytes()).hexdigest()
    if have != want:
        raise ValueError(
            f"{weights} is not the file its training.json names (SHA-256 {have[:16]}..., recorded "
            f"{want[:16]}...): the weights are damaged or were replaced; export the policy again"
        )


def checkpoint_event_frame(raw: dict) -> EventFrameSpec | None:
    """The event-frame spec a checkpoint reads: its config's ``event_frame`` (the E-VLA types),
    else the default spec when it has an event-frame input, else None."""
    if raw.get("event_frame") is not None:
        return EventFrameSpec.from_dict(raw["event_frame"])
    if EVENT_FRAME_KEY in (raw.get("input_features") or {}):
        return EventFrameSpec()
    return None


def load_lerobot_checkpoint(directory: str | Path, device: str | None = None):
    """(policy, preprocessor, postprocessor) from a checkpoint folder, local files only.
    ``device``: where to run (None: the saved config's device, or LeRobot's fallback)."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from lerobot.utils.constants import POLICY_PREPROCESSOR_DEFAULT_NAME

    directory = Path(directory).expanduser()
    raw = checkpoint_config(directory)
    if raw is None:
        raise ValueError(f"{str(directory)!r} is not a LeRobot policy checkpoint folder (no config.json with a type)")
    register(raw["type"])
    verify_weights(directory)
    config = PreTrainedConfig.from_pretrained(directory, local_files_only=True)
    if device is not None:
        config.device = device
    policy = load_pretrained_policy(get_policy_class(raw["type"]), directory, config=config)
    policy.to(policy.config.device)
    pre_file = directory / f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json"
    if not pre_file.is_file():
        raise ValueError(f"{str(directory)!r} has no {pre_file.name}: save the processors with the policy")
    return (policy, *load_processors(directory, policy.config.device))


def load_processors(directory: Path, device: str):
    """(preprocessor, postprocessor) saved in a checkpoint folder, the preprocessor moving
    inputs to ``device`` (where the policy now runs, not where it was trained)."""
    from lerobot.processor import PolicyProcessorPipeline
    from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
    from lerobot.utils.constants import POLICY_POSTPROCESSOR_DEFAULT_NAME, POLICY_PREPROCESSOR_DEFAULT_NAME

    pre = PolicyProcessorPipeline.from_pretrained(
        directory,
        config_filename=f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json",
        overrides={"device_processor": {"device": device}},
    )
    post = PolicyProcessorPipeline.from_pretrained(
        directory,
        config_filename=f"{POLICY_POSTPROCESSOR_DEFAULT_NAME}.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return pre, post
