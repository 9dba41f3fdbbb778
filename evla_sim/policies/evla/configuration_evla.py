"""The E-VLA policy family's configuration: :class:`EvlaConfig`, a LeRobot ``PreTrainedConfig``.

Registered as policy type ``"evla"`` (LeRobot's ``PreTrainedConfig.register_subclass``, as
``ACTConfig`` is ``"act"``), so a checkpoint's ``config.json`` loads back through
``PreTrainedConfig.from_pretrained`` and ``EvlaPolicy.from_pretrained``.

The four fusion modes ("E-VLA: Event-Augmented Vision-Language-Action Model for Dark and Blurred Scenes", Sec. 3.4):

* ``"image"``: the APS frame only (the image-only baseline);
* ``"overlay"``: the APS frame with the window's events painted over it (Eqs. 4-5), parameter-free;
* ``"adapter"``: the hierarchical event adapter (Eq. 6);
* ``"events"``: the event frame alone through the same encoder (a diagnostic the paper lacks).

Every field is validated in ``__post_init__``; a bad value is a ValueError naming the field and
the value (also when a checkpoint's ``config.json`` is loaded).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.optim.optimizers import AdamWConfig

from evla_sim.events.spec import EventFrameSpec

# The model's input keys: evla-sim's one vocabulary. The overlay image is built from the raw
# events (EventFrameBuilder.overlay) by the env adapter and, at training time, from the
# dataset's raw-event side files.
from evla_sim.features import (  # noqa: F401  (re-exported for the family's modules)
    ACTION_KEY,
    DARK_EVENTS_KEY,
    DARK_IMAGE_KEY,
    EVENT_FRAME_KEY,
    IMAGE_KEY,
    OVERLAY_KEY,
    STATE_KEY,
)
from evla_sim.policies.evla import config_checks as checks
from evla_sim.policies.evla.config_checks import (  # noqa: F401  (the choices, re-exported)
    ENCODERS,
    ENHANCEMENTS,
    PATCH_EMBEDS,
    POOLINGS,
    TRAIN_STAGES,
    evenly_spaced_depths,
)
from evla_sim.policies.inputs import ACTION_DIM, STATE_DIM, image_keys_for


@PreTrainedConfig.register_subclass("evla")
@dataclass
class EvlaConfig(PreTrainedConfig):
    """Configuration of :class:`~evla_sim.policies.evla.EvlaPolicy`.

    Input / output:
        n_obs_steps: 1 (one observation per chunk; the arm's motion comes in by ``motion_steps``).
        motion_steps: 0 (off) or k >= 1: the policy also reads the arm's motion, the normalised
            joint state now minus k control steps ago (at 30 Hz, k = 3 spans 0.1 s; the state
            of the episode's first step where the episode is younger), through a zero-initialised
            linear input to the action head, so a policy warm-started from one without it acts
            exactly as that one at step 0. The model's state input is then the pair (B, 2, 6)
            [t - k, t] (``observation_delta_indices`` [-k, 0], as LeRobot's dataset gives it,
            padding with the episode's first frame); when acting, the policy keeps the last k + 1
            states itself (``select_action`` reads the state at every step).
        chunk_size: actions per predicted chunk (40 at 30 Hz: 1.33 s).
        n_action_steps: actions executed from each chunk before re-planning; equal to
            ``chunk_size`` by default: synchronous chunks, a new one only when the queue is empty
            (the paper's synchronous inference, Sec. 3.2).
        temporal_ensemble_coeff: None (default) or ACT's temporal ensembling (Zhao et al.,
            "Learning Fine-Grained Bimanual Manipulation with Low-Cost Hardware", RSS 2023,
            Algorithm 2; LeRobot's ``ACTTemporalEnsembler``): a chunk is predicted at every
            step and the executed action is the average of every chunk's prediction for this
            step, weighted exp(-coeff * i) with i = 0 the oldest (ACT's 0.01 favours older
            predictions). Needs ``n_action_steps=1``.
        image_height, image_width: the model's input size in pixels; frames (346x260 from the
            DAVIS346) are resized to it by :func:`~evla_sim.policies.evla.processor_evla.observation_to_model_input`.
        normalization_mapping: images IDENTITY (already in [0, 1]), state and action MEAN_STD from
            the dataset statistics (LeRobot's ``NormalizerProcessorStep``).

    Encoder family:
        encoder: ``"vit"`` (a ``timm.models.vision_transformer.VisionTransformer``, the fields
            ``vit_*``, ``patch_size``, ``patch_embed`` below) or ``"cnn"`` (a compact ResNet with
            GroupNorm, :mod:`~evla_sim.policies.evla.cnn_encoder`).
        cnn_channels: CNN only: the width of each stage (the stem has the first's); every stage
            but the last halves the resolution, so image height and width must be multiples of
            2 ** len(cnn_channels). Widths must be multiples of 8 (GroupNorm's groups).
        cnn_blocks: CNN only: residual blocks per stage.
        cnn_fuse: CNN adapter only: the form of each stage's fusion, ``"mlp"`` (the paper's
            Fuse = MLP(Concat), two 1x1 convolutions with a GELU) or ``"linear"`` (one 1x1
            convolution, the default, which the first CNN adapter checkpoints were trained with
            and whose configs do not name it); :mod:`~evla_sim.policies.evla.cnn_encoder`.

    ViT encoder (no class token):
        vit_dim, vit_depth, vit_heads, patch_size, mlp_ratio: the default 128/4/4/16/4 (0.91 M
            encoder parameters with the convolutional stem) on 128x96 input (8x6 = 48 tokens)
            trains at ~0.21 s per batch-32 step on two CPU cores; ViT-tiny's 192/6/3 costs ~2.5x
            that (0.53 s).
        patch_embed: ``"conv_stem"`` (default): the patch embedding is a stack of log2(patch_size)
            stride-2 3x3 convolutions (GroupNorm, GELU) and a 1x1 projection, the convolutional
            stem of Xiao et al., "Early Convolutions Help Transformers See Better" (NeurIPS
            2021), which trains a from-scratch ViT far better on little data; ``"linear"``:
            timm's stride-``patch_size`` linear patch projection (the plain ViT). Either way it
            is the one patch embedding P(.) the adapter shares between image and events.
        pooling: how the encoder's tokens reach the action head: ``"flatten"`` (default): each
            token is projected to ``token_dim`` channels and the tokens are concatenated in
            grid order, so the head sees where things are; ``"mean"``: timm's mean pooling;
            ``"spatial_softmax"`` (CNN only): ``token_dim`` keypoints, each an expected (x, y).
        token_dim: channels per token in the flattened readout.
        pretrained_vision_weights: a local timm ViT state dict (``.safetensors``, ``.pth`` or
            ``.bin``) loaded into the encoder at construction (absolute position embeddings
            resampled to this grid); None: random initialisation. Never a hub name.

    Fusion:
        fusion: one of :data:`FUSIONS` (module docstring).
        event_frame: the :class:`~evla_sim.events.EventFrameSpec` of the event input, as its
            ``to_dict()``; None for ``fusion="image"`` (which reads no events); other modes
            default to ``EventFrameSpec()`` (the paper's count of the newest 2000 events).
        fusion_depths: adapter only: 1-based image-encoder block indices after which the event
            tokens are fused in (strictly increasing, <= vit_depth); None: three evenly spaced
            depths (:func:`evenly_spaced_depths`). The event branch has one transformer block per
            fusion depth.
        adapter_mlp_ratio: the event branch's block MLP ratio (smaller than the encoder's, as in
            the paper's "smaller hidden dimensions").
        fusion_hidden_dim: hidden width of each Fuse MLP (Eq. 6); None: vit_dim.
        image_dropout: adapter only: the probability, per sample and training step, that the APS
            frame is replaced by a dark frame (0.5 as in the paper's event-adapter training): the
            training cache's relit frame of the same scene (``dark_dropout_lux``) where the batch
            carries one (:data:`DARK_IMAGE_KEY`), else an all-zero (black) frame.
        dark_dropout_lux: adapter with ``image_dropout > 0`` (or overlay with ``overlay_image_dropout
            > 0``) only: [low, high] scene illuminance
            (lux, 0 < low <= high) of the dark frames: the training cache re-simulates each APS
            frame at a lux drawn uniformly from this range
            (:func:`evla_sim.sensors.relight.relight_aps_frame`); the default 2-25 lux is the
            paper's dark range, where the APS frame is mostly black-clipped.
        dark_events: adapter with ``image_dropout > 0`` only: a dropped sample's event frame is
            also the one of the dark frame's lux (the training cache adds the shot noise the
            DVS would give there, :mod:`evla_sim.sensors.relight_events`; :data:`DARK_EVENTS_KEY`),
            so that it looks like the dark in both inputs; False: the recorded event frame.
        overlay_image_dropout: overlay only: the probability, per sample and training step, that
            the overlay image is replaced by the same window's events painted over the frame's dark
            twin (the APS frame re-simulated at a lux of ``dark_dropout_lux``, as the adapter's
            dropped frames; the training cache's :data:`DARK_IMAGE_KEY`), so that the encoder also
            learns events over a dark frame; 0 (default): off, the paper's overlay, which only its
            pretrained SigLIP carries into the dark. It needs ``evla-train``'s cache (LeRobot's
            own trainer has no dark frames: a ValueError).
        event_dropout: adapter only: the probability, per sample and training step, that the event
            frame of a sample whose APS frame is kept is replaced by an all-zero frame (no events:
            a still scene's frame), so that the fused policy also learns to act from the lit
            frame alone (modality dropout, the image dropout's converse); 0: off.
        lit_fusion_penalty: adapter with ``encoder="cnn"`` only: the weight of a penalty on the
            fusion's event term in the samples whose APS frame is kept (not dropped): the mean
            over the fusion stages of the event term's mean square relative to the image
            features' (:meth:`CnnEncoder.forward`), averaged over those samples and added to the
            L1 loss. It asks the fusion to add events only where the frame is dark; the MLP
            fusion (``cnn_fuse="mlp"``), which sees the image features, can learn that gate, a
            linear one cannot. 0: off.
        train_stage: adapter only: ``"joint"`` (everything trains), ``"events"`` (the paper's
            Event stage: only the adapter's own modules train, the event branch and the fusion;
            the image encoder, its readout and the action head stay as they are, which is
            useful only from a warm start, ``evla-train --init-from`` a trained image-only
            policy: :mod:`evla_sim.train.warm_start`) or ``"joint_frozen_image"`` (the paper's
            Joint stage, whose VLM stays frozen: the adapter, the encoder's readout and the
            action head train; the image encoder's stem and stages, which the event branch
            shares at the stem, stay as they are).

    Augmentation and enhancement (the paper's image baselines, Tab. 1):
        random_shift_px: while training, every image input of a sample is shifted by the same
            random integer offset of up to this many pixels per axis (pad with edge pixels,
            crop back; DrQ's random shift, Kostrikov et al., ICLR 2021); 0: off.
        augment: random gamma and directional motion blur on the APS frame while training.
        augment_prob: fraction of samples augmented (0.8).
        augment_gamma: [low, high] gamma range (1.1-2.8; >1 darkens).
        augment_blur_px: [low, high] motion-blur kernel length in pixels (3-15, odd sizes).
        enhance: None or a classical low-light enhancement applied to the APS frame at training
            and test alike: ``"gamma"`` (``enhance_gamma``), ``"clahe"`` (on LAB lightness) or
            ``"retinex"`` (multi-scale Retinex, ``retinex_sigmas`` in model pixels).

    Task conditioning:
        tasks: the instructions the policy is conditioned on (``env.unwrapped.task``, a LeRobot
            dataset's ``task`` column), e.g. Sorting's and Stacking's for one policy of both: each
            has a learned vector, zero-initialised, added to the action head's first layer (the
            small family has no language encoder, so an instruction is a symbol; the paper
            conditions SmolVLA on the text). Training on a frame whose instruction is not listed,
            or acting on one, is a ValueError naming it. Empty (default): no conditioning, one
            policy per task.

    Head and training:
        head_hidden_dim: hidden width of the action head.
        optimizer_lr, optimizer_weight_decay: AdamW preset (``get_optimizer_preset``).
        seed: seeds the policy's own ``torch.Generator`` (image dropout, augmentation).
    """

    n_obs_steps: int = 1
    motion_steps: int = 0
    chunk_size: int = 40
    n_action_steps: int = 40
    temporal_ensemble_coeff: float | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    image_height: int = 96
    image_width: int = 128

    encoder: str = "vit"
    cnn_channels: list[int] = field(default_factory=lambda: [16, 32, 64, 128])
    cnn_blocks: int = 1
    cnn_fuse: str = "linear"

    vit_dim: int = 128
    vit_depth: int = 4
    vit_heads: int = 4
    patch_size: int = 16
    mlp_ratio: float = 4.0
    patch_embed: str = "conv_stem"
    pooling: str = "flatten"
    token_dim: int = 32
    pretrained_vision_weights: str | None = None

    fusion: str = "image"
    event_frame: dict[str, Any] | None = None
    fusion_depths: list[int] | None = None
    adapter_mlp_ratio: float = 2.0
    fusion_hidden_dim: int | None = None
    image_dropout: float = 0.5
    dark_dropout_lux: list[float] = field(default_factory=lambda: [2.0, 25.0])
    dark_events: bool = False
    overlay_image_dropout: float = 0.0
    event_dropout: float = 0.0
    lit_fusion_penalty: float = 0.0
    train_stage: str = "joint"

    random_shift_px: int = 0
    augment: bool = False
    augment_prob: float = 0.8
    augment_gamma: list[float] = field(default_factory=lambda: [1.1, 2.8])
    augment_blur_px: list[int] = field(default_factory=lambda: [3, 15])
    enhance: str | None = None
    enhance_gamma: float = 0.5
    clahe_clip_limit: float = 2.0
    clahe_tile: int = 8
    retinex_sigmas: list[float] = field(default_factory=lambda: [2.0, 8.0, 30.0])

    tasks: list[str] = field(default_factory=list)

    head_hidden_dim: int = 256
    optimizer_lr: float = 3e-4
    optimizer_weight_decay: float = 1e-4
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        checks.plain_python_numbers(self)
        checks.check_ints(self)
        checks.check_fusion(self)
        checks.check_images(self)
        checks.check_tasks(self)
        self._fill_features()

    # --- features ----------------------------------------------------------------------------
    def _fill_features(self) -> None:
        """The input and output features follow from the fusion mode and the image size; a loaded
        config's features must agree with them."""
        visual = (3, self.image_height, self.image_width)
        expected_in = {key: PolicyFeature(type=FeatureType.VISUAL, shape=visual) for key in image_keys_for(self.fusion)}
        expected_in[STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))
        expected_out = {ACTION_KEY: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}
        for name, expected in (("input_features", expected_in), ("output_features", expected_out)):
            given = getattr(self, name)
            if not given:
                setattr(self, name, expected)
                continue
            got = {k: (v.type, tuple(v.shape)) for k, v in given.items()}
            want = {k: (v.type, tuple(v.shape)) for k, v in expected.items()}
            if got != want:
                raise ValueError(
                    f"EvlaConfig.{name} {got} does not match fusion={self.fusion!r} and the image size: {want}"
                )
            setattr(self, name, expected)

    # --- derived -------------------------------------------------------------------------------
    @property
    def event_frame_spec(self) -> EventFrameSpec | None:
        """The event input's :class:`~evla_sim.events.EventFrameSpec` (None for ``fusion="image"``)."""
        return None if self.event_frame is None else EventFrameSpec.from_dict(self.event_frame)

    @property
    def image_keys(self) -> tuple[str, ...]:
        return image_keys_for(self.fusion)

    # --- LeRobot PreTrainedConfig API ----------------------------------------------------------
    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        missing = [k for k in (*self.image_keys, STATE_KEY) if k not in self.input_features]
        if missing:
            raise ValueError(f"EvlaConfig.input_features lacks {missing} for fusion={self.fusion!r}")

    @property
    def observation_delta_indices(self) -> list[int] | None:
        """[-motion_steps, 0] with the motion input (LeRobot then gives every observation key
        its frame k steps earlier too; the policy reads the images' current frame), else None."""
        return [-self.motion_steps, 0] if self.motion_steps else None

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None
