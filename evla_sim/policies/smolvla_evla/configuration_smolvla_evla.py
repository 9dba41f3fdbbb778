"""E-VLA on SmolVLA: :class:`SmolVLAEvlaConfig`, LeRobot's ``SmolVLAConfig`` with the paper's
event fusion, registered as LeRobot policy type ``"smolvla_evla"``.

Paper: "E-VLA: Event-Augmented Vision-Language-Action Model for Dark and Blurred Scenes",
Sec. 3.4 and the supplement ("Implementation details"); SmolVLA: Shukor et al., "SmolVLA: A
Vision-Language-Action Model for Affordable and Efficient Robotics" (2025), LeRobot's
``lerobot/policies/smolvla``.

Fusion modes (``fusion``):

* ``"image"``: plain SmolVLA on the APS frame (the image-only baseline);
* ``"overlay"``: plain SmolVLA on the overlay image (Eqs. 4-5), no extra parameter;
* ``"adapter"``: the hierarchical event adapter (Eq. 6) inside SmolVLM's SigLIP vision tower,
  fused after the encoder layers ``adapter_layers`` (1-based; the paper's 3, 6, 9, 12).

Training (the paper's recipe): the VLM is always frozen (``train_expert_only=True``,
``freeze_vision_encoder=True``); ``train_stage="events"`` trains only the adapter (the paper's
Event stage: 10k steps, lr 5e-4, batch 128), ``"joint"`` the adapter with the action expert and
the projections (Joint stage: 10k steps, lr 1e-4, batch 128; the image and overlay variants train
only the latter, the paper's Action stage). ``optimizer_lr`` defaults to the stage's rate
(:data:`STAGE_LR`); the step counts and batch size are ``lerobot-train``'s ``--steps`` and
``--batch_size`` (:data:`STAGE_STEPS`, :data:`STAGE_BATCH_SIZE`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.smolvla.configuration_smolvla import SmolVLAConfig

from evla_sim.events.spec import EventFrameSpec
from evla_sim.features import ACTION_KEY, EVENT_FRAME_KEY, STATE_KEY
from evla_sim.policies.inputs import ACTION_DIM, STATE_DIM, image_keys_for

FUSIONS = ("image", "overlay", "adapter")
TRAIN_STAGES = ("events", "joint")
STAGE_LR = {"events": 5e-4, "joint": 1e-4}
"""The paper's learning rate per training stage (supplement, "Event adapter")."""
STAGE_STEPS = {"events": 10_000, "joint": 10_000}
STAGE_BATCH_SIZE = 128
PAPER_ADAPTER_LAYERS = [3, 6, 9, 12]
"""SigLIP encoder layers after which the event tokens are fused (1-based; indices 2, 5, 8, 11)."""


@PreTrainedConfig.register_subclass("smolvla_evla")
@dataclass
class SmolVLAEvlaConfig(SmolVLAConfig):
    """LeRobot's SmolVLA configuration plus the E-VLA fields (module docstring).

    E-VLA fields:
        fusion: one of :data:`FUSIONS`.
        event_frame: the :class:`~evla_sim.events.EventFrameSpec` of the event input as its
            ``to_dict()``; None for ``fusion="image"``, ``EventFrameSpec()`` (the paper's count
            of the newest 2000 events) by default otherwise.
        adapter_layers: 1-based SigLIP encoder layers after which the adapter fuses (strictly
            increasing, within the vision tower's depth); one event block per layer.
        adapter_dim, adapter_heads, adapter_mlp_ratio: the event branch's width (384, half of
            SigLIP's 768), heads and block MLP ratio (the supplement's "reduced from 768 to 384").
        adapter_fusion_hidden: hidden width of each Fuse MLP over Concat(F, proj(E)); None: one
            linear layer from the concatenation (2 x 768) to 768. With None the adapter of a
            768-d, 12-layer SigLIP has 13.28 M parameters, the paper's 13.3 M (Tab. S3); the
            supplement's "MLP with a hidden dimension of 1536" read as two layers gives 22.7 M.
        image_dropout: adapter only: per-sample probability, while training, that the APS frame
            is replaced by a black frame (the paper's 50 %).
        train_stage: :data:`TRAIN_STAGES` (module docstring).
        optimizer_lr: None: the stage's rate (:data:`STAGE_LR`).

    SmolVLA defaults kept: chunk_size 50, 512x512 padded input, SmolVLM2-500M as
    ``vlm_model_name`` (a hub name; offline, a local folder: :mod:`.tiny_vlm`).
    """

    fusion: str = "adapter"
    event_frame: dict[str, Any] | None = None
    adapter_layers: list[int] = field(default_factory=lambda: list(PAPER_ADAPTER_LAYERS))
    adapter_dim: int = 384
    adapter_heads: int = 6
    adapter_mlp_ratio: float = 4.0
    adapter_fusion_hidden: int | None = None
    image_dropout: float = 0.5
    train_stage: str = "joint"
    optimizer_lr: float | None = None
    seed: int = 0

    def __post_init__(self):
        if self.train_stage not in TRAIN_STAGES:
            raise ValueError(f"SmolVLAEvlaConfig.train_stage must be one of {TRAIN_STAGES}; got {self.train_stage!r}")
        if self.optimizer_lr is None:
            self.optimizer_lr = STAGE_LR[self.train_stage]
        super().__post_init__()
        self._check()

    def _check(self) -> None:
        if self.fusion not in FUSIONS:
            raise ValueError(f"SmolVLAEvlaConfig.fusion must be one of {FUSIONS}; got {self.fusion!r}")
        if self.fusion == "image":
            if self.event_frame is not None:
                raise ValueError(
                    f"SmolVLAEvlaConfig.event_frame must be None for fusion='image'; got {self.event_frame!r}"
                )
        else:
            raw = EventFrameSpec().to_dict() if self.event_frame is None else self.event_frame
            try:
                self.event_frame = EventFrameSpec.from_dict(raw).to_dict()
            except (ValueError, TypeError) as err:
                raise ValueError(f"SmolVLAEvlaConfig.event_frame {raw!r}: {err}") from None
        if self.train_stage == "events" and self.fusion != "adapter":
            raise ValueError(
                f"SmolVLAEvlaConfig.train_stage='events' trains the adapter only; fusion is {self.fusion!r}"
            )
        layers = self.adapter_layers
        if (
            not isinstance(layers, (list, tuple))
            or not layers
            or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 1 for d in layers)
            or any(a >= b for a, b in itertools.pairwise(layers))
        ):
            raise ValueError(
                f"SmolVLAEvlaConfig.adapter_layers must be strictly increasing 1-based layer indices; got {layers!r}"
            )
        self.adapter_layers = [int(d) for d in layers]
        for name in ("adapter_dim", "adapter_heads"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise ValueError(f"SmolVLAEvlaConfig.{name} must be a positive integer; got {v!r}")
        if self.adapter_dim % self.adapter_heads:
            raise ValueError(
                f"SmolVLAEvlaConfig.adapter_dim ({self.adapter_dim}) must be divisible by adapter_heads ({self.adapter_heads})"
            )
        h = self.adapter_fusion_hidden
        if h is not None and (not isinstance(h, int) or isinstance(h, bool) or h <= 0):
            raise ValueError(f"SmolVLAEvlaConfig.adapter_fusion_hidden must be None or a positive integer; got {h!r}")
        if not isinstance(self.image_dropout, (int, float)) or not 0.0 <= self.image_dropout <= 1.0:
            raise ValueError(f"SmolVLAEvlaConfig.image_dropout must be in [0, 1]; got {self.image_dropout!r}")
        if not self.train_expert_only or not self.freeze_vision_encoder:
            raise ValueError(
                "SmolVLAEvlaConfig keeps the VLM frozen (the paper's recipe): train_expert_only and "
                f"freeze_vision_encoder must be True; got {self.train_expert_only!r}, {self.freeze_vision_encoder!r}"
            )

    def _fill_features(self) -> None:
        """Empty features (a config built in code) follow from the fusion mode, at the
        DAVIS346's 346x260 (SmolVLA pads and resizes any size); ``lerobot-train`` fills them from
        the dataset before the policy is built."""
        if not self.input_features:
            self.input_features = {
                key: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 260, 346)) for key in self.model_image_keys
            }
            self.input_features[STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))
        if not self.output_features:
            self.output_features = {ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}

    # --- derived -------------------------------------------------------------------------------
    @property
    def model_image_keys(self) -> tuple[str, ...]:
        """The image inputs (the APS frame or overlay first; the event frame last, adapter only)."""
        return image_keys_for(self.fusion)

    @property
    def event_frame_spec(self) -> EventFrameSpec | None:
        return None if self.event_frame is None else EventFrameSpec.from_dict(self.event_frame)

    @property
    def image_features(self) -> dict[str, PolicyFeature]:
        """The camera images SmolVLA turns into VLM tokens: the APS frame (or the overlay), never
        the event frame, which enters only through the adapter."""
        return {
            key: ft
            for key, ft in self.input_features.items()
            if ft.type is FeatureType.VISUAL and key in self.model_image_keys and key != EVENT_FRAME_KEY
        }

    def validate_features(self) -> None:
        """Called when the policy is built: fills empty features (:meth:`_fill_features`) and
        keeps only the model's inputs, the images it reads and ``observation.state``; others,
        such as a format 2 evla-sim dataset's ``observation.events_index``, are dropped (no input of
        this policy, and missing in the env)."""
        self._fill_features()
        keep = {*self.model_image_keys, STATE_KEY}
        dropped = [k for k in self.input_features if k not in keep]
        for k in dropped:
            del self.input_features[k]
        missing = [k for k in keep if k not in self.input_features]
        if missing:
            raise ValueError(
                f"SmolVLAEvlaConfig.input_features lacks {missing} for fusion={self.fusion!r} "
                f"(has {sorted(self.input_features)})"
            )
        super().validate_features()
