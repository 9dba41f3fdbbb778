"""SmolVLAEvlaPolicy: LeRobot's SmolVLA with the E-VLA event fusion (policy type ``"smolvla_evla"``).

The hierarchical event adapter (paper Sec. 3.4, Eq. 6, and its supplement) inside SmolVLM's
SigLIP vision tower, ``model.vlm_with_expert.vlm.model.vision_model``:

* the event frame E goes through SigLIP's own (frozen) patch + position embedding, the
  weight-sharing P(.) of the paper, and is projected from SigLIP's width (768) to the adapter's
  (``adapter_dim``, 384): E^(0);
* after SigLIP encoder layer d_k (``adapter_layers``, 1-based; the paper's 3, 6, 9, 12 are
  indices 2, 5, 8, 11 of ``vision_model.encoder.layers``) the k-th event block runs,
  E^(k) = G_k(E^(k-1)), and the image tokens become F + MLP_k(Concat(F, proj_k(E^(k)))), with the
  MLP's last layer zero-initialised (at initialisation the tower is exactly SmolVLA's);
* forward hooks on those layers do the fusion, so SigLIP's code and weights are untouched, its
  parameters stay frozen, and the adapter still gets gradients through the frozen layers.

The adapter's blocks and Fuse modules are the small family's
(:func:`evla_sim.policies.event_adapter.event_adapter_modules`). The event frame fuses into the
first camera image only (the APS frame; ``config.image_features`` never lists the event frame,
so it is no VLM token stream of its own). While training, each sample's APS frame is replaced by
a black frame with probability ``image_dropout`` (before SigLIP; the event frame is kept).

Trainable: ``train_stage="events"``: the adapter only; ``"joint"``: the adapter, the action
expert and the projections (SmolVLA's ``train_expert_only``); the VLM is frozen in both.
"""

from __future__ import annotations

import torch
from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy, resize_with_pad
from torch import Tensor, nn

from evla_sim.features import EVENT_FRAME_KEY, IMAGE_KEY
from evla_sim.policies.event_adapter import event_adapter_modules
from evla_sim.policies.smolvla_evla.configuration_smolvla_evla import SmolVLAEvlaConfig


class SiglipEventAdapter(nn.Module):
    """The event branch and Fuse modules for a SigLIP tower of width ``image_dim`` (module
    docstring). Stateless between calls except for the tokens of the one image being encoded:
    :meth:`arm` sets E^(0) for the next vision forward, the hook at the last fusion layer clears it."""

    def __init__(self, config: SmolVLAEvlaConfig, image_dim: int):
        super().__init__()
        self.layers = list(config.adapter_layers)
        self.embed_in = nn.Linear(image_dim, config.adapter_dim)
        self.event_blocks, self.fuse = event_adapter_modules(
            image_dim,
            config.adapter_dim,
            config.adapter_heads,
            config.adapter_mlp_ratio,
            config.adapter_fusion_hidden,
            len(self.layers),
        )
        self._tokens: Tensor | None = None
        self._k = 0

    def arm(self, embedded_events: Tensor) -> None:
        """E^(0) from SigLIP's patch + position embedding of the event frame (B, N, image_dim)."""
        self._tokens = self.embed_in(embedded_events.to(self.embed_in.weight.dtype))
        self._k = 0

    def disarm(self) -> None:
        self._tokens, self._k = None, 0

    def hook(self, k: int):
        def fuse_after_layer(_module, _inputs, output):
            if self._tokens is None or self._k != k:
                return output
            f = output[0] if isinstance(output, tuple) else output
            if f.shape[:2] != self._tokens.shape[:2]:
                raise ValueError(f"event tokens {tuple(self._tokens.shape)} do not match image tokens {tuple(f.shape)}")
            self._tokens = self.event_blocks[k](self._tokens)
            fused = self.fuse[k](f.to(self._tokens.dtype), self._tokens).to(f.dtype)
            self._k += 1
            if self._k == len(self.layers):
                self.disarm()
            return (fused, *output[1:]) if isinstance(output, tuple) else fused

        return fuse_after_layer


class SmolVLAEvlaPolicy(SmolVLAPolicy):
    """SmolVLA with E-VLA's event fusion (module docstring); ``config``: a :class:`SmolVLAEvlaConfig`."""

    config_class = SmolVLAEvlaConfig
    name = "smolvla_evla"

    def __init__(self, config: SmolVLAEvlaConfig, **kwargs):
        super().__init__(config, **kwargs)
        self.event_adapter = None
        vision = self.vision_model
        if config.fusion == "adapter":
            layers = vision.encoder.layers
            if config.adapter_layers[-1] > len(layers):
                raise ValueError(
                    f"SmolVLAEvlaConfig.adapter_layers {config.adapter_layers} reach past the vision tower's "
                    f"{len(layers)} layers ({config.vlm_model_name})"
                )
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(config.seed)
                self.event_adapter = SiglipEventAdapter(config, vision.config.hidden_size)
            for k, depth in enumerate(config.adapter_layers):
                layers[depth - 1].register_forward_hook(self.event_adapter.hook(k))
        self._generator = torch.Generator().manual_seed(config.seed)
        self.set_train_stage(config.train_stage)

    @property
    def vision_model(self) -> nn.Module:
        """SmolVLM's SigLIP tower (``model.vlm_with_expert.vlm.model.vision_model``)."""
        return self.model.vlm_with_expert.get_vlm_model().vision_model

    def set_train_stage(self, stage: str) -> None:
        """``"events"``: only the adapter trains; ``"joint"``: the adapter, the action expert and
        the projections (SmolVLA's own ``requires_grad`` choice with the VLM frozen)."""
        self.model.vlm_with_expert.set_requires_grad()
        self.model.set_requires_grad()
        if stage == "events":
            for p in self.model.parameters():
                p.requires_grad_(False)
        elif stage != "joint":
            raise ValueError(f"train_stage must be 'events' or 'joint'; got {stage!r}")
        if self.event_adapter is not None:
            for p in self.event_adapter.parameters():
                p.requires_grad_(True)
        self.config.train_stage = stage

    def get_optim_params(self):
        return [p for p in self.parameters() if p.requires_grad]

    @property
    def queued_actions(self) -> int:
        """Actions left in the queue (0: the next ``select_action`` predicts a new chunk)."""
        return len(self._queues["action"])

    def seed(self, seed: int) -> None:
        self._generator.manual_seed(int(seed))

    def _event_pixels(self, batch: dict[str, Tensor]) -> Tensor:
        img = batch[EVENT_FRAME_KEY]
        img = img[:, -1] if img.ndim == 5 else img
        if self.config.resize_imgs_with_padding is not None:
            w, h = self.config.resize_imgs_with_padding
            img = resize_with_pad(img, h, w, pad_value=0)
        return img * 2.0 - 1.0

    def prepare_images(self, batch):
        """SmolVLA's images (the APS frame first), with image dropout while training; for the
        adapter also arms it with the event frame's SigLIP patch embedding."""
        if self.event_adapter is None:
            return super().prepare_images(batch)
        if EVENT_FRAME_KEY not in batch:
            raise ValueError(f"the event adapter needs {EVENT_FRAME_KEY!r} in the batch (keys: {sorted(batch)})")
        if self.training and self.config.image_dropout > 0 and IMAGE_KEY in batch:
            first = batch[IMAGE_KEY]
            drop = torch.rand(first.shape[0], generator=self._generator) < self.config.image_dropout
            if bool(drop.any()):
                batch = dict(batch)
                shape = (-1,) + (1,) * (first.ndim - 1)
                batch[IMAGE_KEY] = torch.where(drop.to(first.device).view(shape), torch.zeros_like(first), first)
        images, masks = super().prepare_images(batch)
        events = self._event_pixels(batch)
        vision = self.vision_model
        patch = vision.config.patch_size
        mask = torch.ones(
            (events.shape[0], events.shape[2] // patch, events.shape[3] // patch),
            dtype=torch.bool,
            device=events.device,
        )
        embedded = vision.embeddings(
            pixel_values=events.to(vision.embeddings.patch_embedding.weight.dtype), patch_attention_mask=mask
        )
        self.event_adapter.arm(embedded)
        return images, masks
