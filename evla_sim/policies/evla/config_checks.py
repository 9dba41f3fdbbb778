"""The checks of :class:`~evla_sim.policies.evla.configuration_evla.EvlaConfig`'s fields, run by
its ``__post_init__``: each raises ValueError naming the field and the value (``EvlaConfig.name
must be ...; got ...``), and some normalise a value in place (lists of floats, the event-frame
spec's canonical form, the default fusion depths). The allowed values of the choice fields live
here too.
"""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np

from evla_sim.events.spec import EventFrameSpec
from evla_sim.policies.inputs import FUSIONS
from evla_sim.values import is_finite_real, is_integer

PATCH_EMBEDS = ("conv_stem", "linear")
POOLINGS = ("flatten", "mean", "spatial_softmax")
ENCODERS = ("vit", "cnn")
CNN_FUSES = ("linear", "mlp")
ENHANCEMENTS = (None, "gamma", "clahe", "retinex")
TRAIN_STAGES = ("joint", "events", "joint_frozen_image")


def plain_python_numbers(config) -> None:
    """Numpy scalars in the config's fields (and in its list fields) become Python numbers:
    the checks accept them as numbers (:func:`evla_sim.values.is_integer`), and ``config.json``
    must be plain JSON."""
    for name, value in vars(config).items():
        if isinstance(value, np.generic):
            setattr(config, name, value.item())
        elif isinstance(value, list) and any(isinstance(v, np.generic) for v in value):
            setattr(config, name, [v.item() if isinstance(v, np.generic) else v for v in value])


def evenly_spaced_depths(depth: int, count: int) -> list[int]:
    """``count`` fusion depths (1-based block indices) spread evenly over ``depth`` blocks, the
    last one at the top: depth 6, count 3 -> [2, 4, 6] (the paper's 3/6/9/12 of SigLIP's 12)."""
    return [round(depth * (k + 1) / count) for k in range(count)]


def check_ints(config) -> None:
    """The integer and number fields, the chunking, the ViT geometry and the encoder."""
    positive = (
        "chunk_size", "n_action_steps", "image_height", "image_width", "vit_dim", "vit_depth",
        "vit_heads", "patch_size", "head_hidden_dim", "clahe_tile", "token_dim",
    )  # fmt: skip
    for name in positive:
        value = getattr(config, name)
        if not is_integer(value) or value <= 0:
            raise ValueError(f"EvlaConfig.{name} must be a positive integer; got {value!r}")
    if not is_integer(config.seed):
        raise ValueError(f"EvlaConfig.seed must be an integer; got {config.seed!r}")
    if config.n_obs_steps != 1:
        raise ValueError(f"EvlaConfig.n_obs_steps must be 1 (one observation per chunk); got {config.n_obs_steps!r}")
    if not is_integer(config.motion_steps) or config.motion_steps < 0:
        raise ValueError(
            f"EvlaConfig.motion_steps must be 0 (off) or a positive integer (control steps); got {config.motion_steps!r}"
        )
    if config.n_action_steps > config.chunk_size:
        raise ValueError(
            f"EvlaConfig.n_action_steps ({config.n_action_steps}) must be <= chunk_size ({config.chunk_size})"
        )
    coeff = config.temporal_ensemble_coeff
    if coeff is not None:
        if not is_finite_real(coeff):
            raise ValueError(f"EvlaConfig.temporal_ensemble_coeff must be None or a finite number; got {coeff!r}")
        if config.n_action_steps != 1:
            raise ValueError(
                f"EvlaConfig.temporal_ensemble_coeff={coeff!r} needs n_action_steps=1 (a chunk every step); "
                f"got n_action_steps={config.n_action_steps!r}"
            )
    if config.patch_embed not in PATCH_EMBEDS:
        raise ValueError(f"EvlaConfig.patch_embed must be one of {PATCH_EMBEDS}; got {config.patch_embed!r}")
    if config.patch_embed == "conv_stem" and config.patch_size & (config.patch_size - 1):
        raise ValueError(
            f"EvlaConfig.patch_size must be a power of two for patch_embed='conv_stem'; got {config.patch_size!r}"
        )
    if config.pooling not in POOLINGS:
        raise ValueError(f"EvlaConfig.pooling must be one of {POOLINGS}; got {config.pooling!r}")
    if config.vit_dim % config.vit_heads:
        raise ValueError(f"EvlaConfig.vit_dim ({config.vit_dim}) must be divisible by vit_heads ({config.vit_heads})")
    check_encoder(config)
    for name in ("mlp_ratio", "adapter_mlp_ratio", "optimizer_lr", "clahe_clip_limit", "enhance_gamma"):
        value = getattr(config, name)
        if not is_finite_real(value) or value <= 0:
            raise ValueError(f"EvlaConfig.{name} must be a positive number; got {value!r}")
    if not is_finite_real(config.optimizer_weight_decay) or config.optimizer_weight_decay < 0:
        raise ValueError(f"EvlaConfig.optimizer_weight_decay must be >= 0; got {config.optimizer_weight_decay!r}")
    if config.fusion_hidden_dim is not None and (
        not is_integer(config.fusion_hidden_dim) or config.fusion_hidden_dim <= 0
    ):
        raise ValueError(
            f"EvlaConfig.fusion_hidden_dim must be None or a positive integer; got {config.fusion_hidden_dim!r}"
        )
    if config.pretrained_vision_weights is not None and (
        not isinstance(config.pretrained_vision_weights, str) or "://" in config.pretrained_vision_weights
    ):
        raise ValueError(
            f"EvlaConfig.pretrained_vision_weights must be None or a local file path; got "
            f"{config.pretrained_vision_weights!r}"
        )


def check_encoder(config) -> None:
    """The encoder family and what it needs of the image size (ViT patches, CNN strides)."""
    if config.encoder not in ENCODERS:
        raise ValueError(f"EvlaConfig.encoder must be one of {ENCODERS}; got {config.encoder!r}")
    if config.encoder == "vit":
        if config.pooling == "spatial_softmax":
            raise ValueError("EvlaConfig.pooling='spatial_softmax' needs encoder='cnn'; encoder is 'vit'")
        for name in ("image_height", "image_width"):
            if getattr(config, name) % config.patch_size:
                raise ValueError(
                    f"EvlaConfig.{name} ({getattr(config, name)}) must be a multiple of patch_size ({config.patch_size})"
                )
        return
    channels = config.cnn_channels
    if (
        not isinstance(channels, (list, tuple))
        or not channels
        or not all(is_integer(v) and v > 0 and v % 8 == 0 for v in channels)
    ):
        raise ValueError(
            f"EvlaConfig.cnn_channels must be a non-empty list of positive multiples of 8; got {channels!r}"
        )
    config.cnn_channels = [int(v) for v in channels]
    if not is_integer(config.cnn_blocks) or config.cnn_blocks <= 0:
        raise ValueError(f"EvlaConfig.cnn_blocks must be a positive integer; got {config.cnn_blocks!r}")
    if config.cnn_fuse not in CNN_FUSES:
        raise ValueError(f"EvlaConfig.cnn_fuse must be one of {CNN_FUSES}; got {config.cnn_fuse!r}")
    stride = 2 ** len(config.cnn_channels)
    for name in ("image_height", "image_width"):
        if getattr(config, name) % stride:
            raise ValueError(
                f"EvlaConfig.{name} ({getattr(config, name)}) must be a multiple of 2 ** len(cnn_channels) ({stride})"
            )
    if config.pretrained_vision_weights is not None:
        raise ValueError(
            f"EvlaConfig.pretrained_vision_weights loads a timm ViT state dict; it needs encoder='vit', "
            f"got encoder='cnn' with {config.pretrained_vision_weights!r}"
        )


def check_fusion(config) -> None:
    """The fusion mode, its event frame, the adapter's image dropout, stage and fusion depths."""
    if config.fusion not in FUSIONS:
        raise ValueError(f"EvlaConfig.fusion must be one of {FUSIONS}; got {config.fusion!r}")
    if config.fusion == "image":
        if config.event_frame is not None:
            raise ValueError(f"EvlaConfig.event_frame must be None for fusion='image'; got {config.event_frame!r}")
    else:
        raw = EventFrameSpec().to_dict() if config.event_frame is None else config.event_frame
        try:
            config.event_frame = EventFrameSpec.from_dict(raw).to_dict()
        except (ValueError, TypeError) as err:
            raise ValueError(f"EvlaConfig.event_frame {raw!r}: {err}") from None
    if not is_finite_real(config.image_dropout) or not 0.0 <= config.image_dropout <= 1.0:
        raise ValueError(f"EvlaConfig.image_dropout must be in [0, 1]; got {config.image_dropout!r}")
    lux = config.dark_dropout_lux
    if (
        not isinstance(lux, (list, tuple))
        or len(lux) != 2
        or not all(is_finite_real(v) and v > 0 for v in lux)
        or lux[0] > lux[1]
    ):
        raise ValueError(f"EvlaConfig.dark_dropout_lux must be [low, high] lux with 0 < low <= high; got {lux!r}")
    config.dark_dropout_lux = [float(v) for v in lux]
    dropout = config.overlay_image_dropout
    if not is_finite_real(dropout) or not 0.0 <= dropout <= 1.0:
        raise ValueError(f"EvlaConfig.overlay_image_dropout must be in [0, 1]; got {dropout!r}")
    if dropout > 0 and config.fusion != "overlay":
        raise ValueError(
            f"EvlaConfig.overlay_image_dropout={dropout!r} applies to fusion='overlay' only (the adapter's is "
            f"image_dropout); fusion is {config.fusion!r}"
        )
    if not is_finite_real(config.event_dropout) or not 0.0 <= config.event_dropout <= 1.0:
        raise ValueError(f"EvlaConfig.event_dropout must be in [0, 1]; got {config.event_dropout!r}")
    if config.event_dropout > 0 and config.fusion != "adapter":
        raise ValueError(
            f"EvlaConfig.event_dropout={config.event_dropout!r} applies to fusion='adapter' only; fusion is {config.fusion!r}"
        )
    penalty = config.lit_fusion_penalty
    if not is_finite_real(penalty) or penalty < 0:
        raise ValueError(f"EvlaConfig.lit_fusion_penalty must be a finite number >= 0; got {penalty!r}")
    if penalty > 0 and (config.fusion != "adapter" or config.encoder != "cnn"):
        raise ValueError(
            f"EvlaConfig.lit_fusion_penalty={penalty!r} applies to fusion='adapter' with encoder='cnn' only; "
            f"got fusion={config.fusion!r}, encoder={config.encoder!r}"
        )
    if not isinstance(config.dark_events, bool):
        raise ValueError(f"EvlaConfig.dark_events must be True or False; got {config.dark_events!r}")
    if config.dark_events and (config.fusion != "adapter" or config.image_dropout <= 0):
        raise ValueError(
            "EvlaConfig.dark_events=True needs fusion='adapter' with image_dropout > 0 (the dark "
            f"events go with the dropped APS frames); got fusion={config.fusion!r}, image_dropout={config.image_dropout!r}"
        )
    if config.dark_events and config.event_frame["window"] == "fixed_count":
        raise ValueError(
            "EvlaConfig.dark_events=True needs a 'recent_count' or 'fixed_duration' event window "
            f"(a 'fixed_count' slice cannot take extra events); got event_frame {config.event_frame!r}"
        )
    if config.train_stage not in TRAIN_STAGES:
        raise ValueError(f"EvlaConfig.train_stage must be one of {TRAIN_STAGES}; got {config.train_stage!r}")
    if config.train_stage != "joint" and config.fusion != "adapter":
        raise ValueError(
            f"EvlaConfig.train_stage={config.train_stage!r} applies to fusion='adapter' only; fusion is {config.fusion!r}"
        )
    if config.fusion_depths is None:
        config.fusion_depths = evenly_spaced_depths(config.vit_depth, min(3, config.vit_depth))
    depths = config.fusion_depths
    if (
        not isinstance(depths, (list, tuple))
        or not depths
        or not all(is_integer(d) and 1 <= d <= config.vit_depth for d in depths)
        or any(a >= b for a, b in itertools.pairwise(depths))
    ):
        raise ValueError(
            f"EvlaConfig.fusion_depths must be strictly increasing block indices in 1..{config.vit_depth}; got {depths!r}"
        )
    config.fusion_depths = [int(d) for d in depths]


def check_images(config) -> None:
    """The image augmentation and enhancement fields."""
    if (
        not is_integer(config.random_shift_px)
        or not 0 <= config.random_shift_px <= min(config.image_height, config.image_width) // 4
    ):
        raise ValueError(
            f"EvlaConfig.random_shift_px must be an integer in 0 ... {min(config.image_height, config.image_width) // 4} "
            f"(a quarter of the smaller image side); got {config.random_shift_px!r}"
        )
    if not isinstance(config.augment, bool):
        raise ValueError(f"EvlaConfig.augment must be True or False; got {config.augment!r}")
    if config.augment and config.fusion == "overlay":
        raise ValueError(
            "EvlaConfig.augment=True does not apply to fusion='overlay': the overlay image already carries the "
            "event colours, and darkening or blurring them is not the paper's image augmentation"
        )
    if not is_finite_real(config.augment_prob) or not 0.0 <= config.augment_prob <= 1.0:
        raise ValueError(f"EvlaConfig.augment_prob must be in [0, 1]; got {config.augment_prob!r}")
    g = config.augment_gamma
    if (
        not isinstance(g, (list, tuple))
        or len(g) != 2
        or not all(is_finite_real(v) and v > 0 for v in g)
        or g[0] > g[1]
    ):
        raise ValueError(f"EvlaConfig.augment_gamma must be [low, high] with 0 < low <= high; got {g!r}")
    b = config.augment_blur_px
    if (
        not isinstance(b, (list, tuple))
        or len(b) != 2
        or not all(is_integer(v) and v >= 3 and v % 2 for v in b)
        or b[0] > b[1]
    ):
        raise ValueError(f"EvlaConfig.augment_blur_px must be [low, high], odd integers >= 3, low <= high; got {b!r}")
    config.augment_gamma, config.augment_blur_px = [float(v) for v in g], [int(v) for v in b]
    if config.enhance not in ENHANCEMENTS:
        raise ValueError(f"EvlaConfig.enhance must be one of {ENHANCEMENTS}; got {config.enhance!r}")
    if config.enhance is not None and config.fusion in ("events", "overlay"):
        raise ValueError(
            f"EvlaConfig.enhance={config.enhance!r} applies to the APS frame input (fusion 'image' or 'adapter'); "
            f"fusion={config.fusion!r} reads none"
        )
    s = config.retinex_sigmas
    if not isinstance(s, (list, tuple)) or not s or not all(is_finite_real(v) and v > 0 for v in s):
        raise ValueError(f"EvlaConfig.retinex_sigmas must be a non-empty list of positive numbers; got {s!r}")
    config.retinex_sigmas = [float(v) for v in s]


def check_tasks(config) -> None:
    """``tasks``: a list of distinct, non-empty instruction strings (empty: unconditioned)."""
    tasks = config.tasks
    if not isinstance(tasks, (list, tuple)) or not all(isinstance(t, str) and t.strip() for t in tasks):
        raise ValueError(f"EvlaConfig.tasks must be a list of non-empty instruction strings; got {tasks!r}")
    repeated = sorted(t for t, n in Counter(tasks).items() if n > 1)
    if repeated:
        raise ValueError(f"EvlaConfig.tasks names an instruction more than once: {repeated}")
    config.tasks = list(tasks)


def task_indices(tasks: list[str], given, size: int) -> list[int]:
    """The index in ``tasks`` of each of a batch's ``size`` instructions ``given`` (one string
    for the whole batch, or a list or tuple of ``size``); ValueError naming an instruction the
    policy was not trained on, with the ones it was, or a wrong count."""
    if isinstance(given, str):
        given = [given] * size
    if not isinstance(given, (list, tuple)) or len(given) != size or not all(isinstance(t, str) for t in given):
        got = f"{len(given)} items" if isinstance(given, (list, tuple)) else type(given).__name__
        raise ValueError(f"batch 'task' must be an instruction string or a list of {size}; got {got}")
    lookup = {t: i for i, t in enumerate(tasks)}
    unknown = sorted({t for t in given if t not in lookup})
    if unknown:
        raise ValueError(
            f"the policy is conditioned on the instructions {tasks} (EvlaConfig.tasks); got the unknown {unknown}"
        )
    return [lookup[t] for t in given]
