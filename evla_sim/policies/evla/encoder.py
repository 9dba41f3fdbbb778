"""The vision encoders of the E-VLA policy family: a timm ViT, alone or with the event adapter.

Paper: "E-VLA: Event-Augmented Vision-Language-Action Model for Dark and Blurred Scenes", Sec. 3.4 ("Hierarchical event adapter", Eq. 6).
The image encoder is ``timm.models.vision_transformer.VisionTransformer`` (timm 1.0.31; no class
token; by default a convolutional stem as its patch embedding and a flattened token readout,
see :func:`conv_stem` and :class:`EvlaEncoder`), built from the config and never downloaded
(``pretrained_vision_weights`` loads a local state dict).

The event adapter (``fusion="adapter"``): the event frame E goes through the image encoder's own
patch embedding and position embedding (shared weights, E^(0) = P(E), F^(0) = P(I)), then through
an event branch of K timm transformer blocks G_1..G_K, one per fusion depth d_1 < ... < d_K.
After the image encoder's block d_k the image tokens are fused with the event branch's k-th
output::

    E^(k) = G_k(E^(k-1)),   F <- F + MLP_k(Concat(F, E^(k)))   (token-wise, along channels)

and the fused tokens go on into block d_k + 1 (or the final norm after the last block). This is
Eq. 6 with its Fuse(.) = MLP(Concat(.)) as a residual whose last layer is zero-initialised, so
at initialisation Fuse(F, E) = F and the image path is exactly the image-only encoder's: the
"pretrained-compatible" property the paper asks for. The paper's text ("four stacked
Transformer blocks ... fusion layers 3, 6, 9, 12"; the block outputs "fused with the
corresponding intermediate features") fixes the indexing used here: block k's output meets the
output of image block d_k; Eq. 6 written literally from E^(0) would fuse the raw patch
embeddings and leave the last event block unused.
"""

from __future__ import annotations

from pathlib import Path

import torch
from timm.layers import resample_abs_pos_embed
from timm.models.vision_transformer import VisionTransformer
from torch import Tensor, nn

from evla_sim.policies.event_adapter import event_adapter_modules


def conv_stem(patch_size: int, dim: int, in_chans: int = 3) -> nn.Sequential:
    """The convolutional stem of Xiao et al., "Early Convolutions Help Transformers See Better"
    (NeurIPS 2021): log2(patch_size) stride-2 3x3 convolutions, each followed by GroupNorm
    and GELU, doubling the channels up to ``dim`` (starting at ``dim / 2**(n-1)``, at least 16),
    then a 1x1 convolution to ``dim``. (B, in_chans, H, W) -> (B, dim, H / patch_size,
    W / patch_size), as timm's linear patch projection. GroupNorm rather than BatchNorm: the
    adapter sends APS and event frames, whose statistics differ, through the same stem."""
    n = patch_size.bit_length() - 1
    layers: list[nn.Module] = []
    channels = in_chans
    for k in range(n):
        out = max(16, dim >> (n - 1 - k))
        layers += [nn.Conv2d(channels, out, 3, stride=2, padding=1, bias=False), nn.GroupNorm(8, out), nn.GELU()]
        channels = out
    layers.append(nn.Conv2d(channels, dim, 1))
    return nn.Sequential(*layers)


def build_vit(config) -> VisionTransformer:
    """The configured ViT: ``(image_height, image_width)`` input, ``patch_size`` patches,
    ``vit_dim`` x ``vit_depth`` blocks of ``vit_heads`` heads, no class token, no classifier
    (``num_classes=0``); with ``patch_embed="conv_stem"`` the patch projection is
    :func:`conv_stem`."""
    vit = VisionTransformer(
        img_size=(config.image_height, config.image_width),
        patch_size=config.patch_size,
        embed_dim=config.vit_dim,
        depth=config.vit_depth,
        num_heads=config.vit_heads,
        mlp_ratio=config.mlp_ratio,
        class_token=False,
        global_pool="avg",
        num_classes=0,
    )
    if config.patch_embed == "conv_stem":
        vit.patch_embed.proj = conv_stem(config.patch_size, config.vit_dim)
    return vit


def load_vision_weights(vit: VisionTransformer, path: str | Path) -> list[str]:
    """Load a local timm ViT state dict into ``vit`` (``.safetensors``; anything else through
    ``torch.load(weights_only=True)``). The class-token entry of ``pos_embed`` is dropped and the
    grid resampled to this encoder's (timm's ``resample_abs_pos_embed``); classifier and
    class-token weights are skipped. Returns the encoder keys the file did not provide.

    Raises:
        ValueError: the file does not exist, or a tensor's shape does not fit this encoder.
    """
    path = Path(path).expanduser()
    if not path.is_file():
        raise ValueError(f"pretrained_vision_weights {str(path)!r} does not exist (a local file is required)")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(path))
    else:
        state = torch.load(path, map_location="cpu", weights_only=True)
        state = state.get("state_dict", state.get("model", state))
    state = {k: v for k, v in state.items() if not k.startswith(("head.", "cls_token", "reg_token"))}
    if "pos_embed" in state:
        pos = state["pos_embed"]
        grid = vit.patch_embed.grid_size
        n_src = pos.shape[1]
        side = round((n_src - 1) ** 0.5)
        prefix = 1 if side * side == n_src - 1 else 0
        state["pos_embed"] = resample_abs_pos_embed(pos, new_size=list(grid), num_prefix_tokens=prefix)[:, prefix:]
    own = vit.state_dict()
    for k, v in state.items():
        if k in own and own[k].shape != v.shape:
            raise ValueError(
                f"pretrained_vision_weights {str(path)!r}: {k} has shape {tuple(v.shape)}, the encoder {tuple(own[k].shape)}"
            )
    missing, _unexpected = vit.load_state_dict({k: v for k, v in state.items() if k in own}, strict=False)
    return list(missing)


class EvlaEncoder(nn.Module):
    """Image(s) -> one feature vector (B, ``feature_dim``); with ``adapter=True`` also the
    event branch and the Fuse MLPs (module docstring). The image-only parameters are named as in
    the encoder without the adapter (``vit.*``, ``readout.*``), so one's state dict loads into
    the other.

    The readout (``config.pooling``): ``"mean"``: timm's mean pooling, ``feature_dim = vit_dim``;
    ``"flatten"``: the final-normed tokens, each projected to ``token_dim`` channels, concatenated
    in grid order, ``feature_dim = tokens * token_dim``: the head keeps where in the frame each
    token was (a mean over tokens keeps it only as far as the position embedding survives the
    average)."""

    def __init__(self, config, adapter: bool):
        super().__init__()
        self.vit = build_vit(config)
        if config.pretrained_vision_weights:
            load_vision_weights(self.vit, config.pretrained_vision_weights)
        tokens = self.vit.patch_embed.num_patches
        if config.pooling == "flatten":
            self.readout = nn.Linear(config.vit_dim, config.token_dim)
            self.feature_dim = tokens * config.token_dim
        else:
            self.readout = None
            self.feature_dim = config.vit_dim
        self.fusion_depths = list(config.fusion_depths) if adapter else []
        if adapter:
            dim = config.vit_dim
            self.event_blocks, self.fuse = event_adapter_modules(
                dim,
                dim,
                config.vit_heads,
                config.adapter_mlp_ratio,
                config.fusion_hidden_dim or dim,
                len(self.fusion_depths),
            )

    def embed(self, x: Tensor) -> Tensor:
        """The shared patch + position embedding P(.): (B, 3, H, W) -> (B, N, dim) tokens."""
        v = self.vit
        return v.norm_pre(v.patch_drop(v._pos_embed(v.patch_embed(x))))

    def pool(self, tokens: Tensor) -> Tensor:
        """Final norm and the readout (class docstring): (B, N, dim) -> (B, feature_dim)."""
        if self.readout is None:
            return self.vit.forward_head(self.vit.norm(tokens), pre_logits=True)
        return self.readout(self.vit.norm(tokens)).flatten(1)

    def forward(self, image: Tensor, events: Tensor | None = None) -> Tensor:
        f = self.embed(image)
        if not self.fusion_depths:
            return self.pool(self.vit.blocks(f))
        if events is None:
            raise ValueError("the event adapter needs the event frame")
        e = self.embed(events)
        k = 0
        for depth, block in enumerate(self.vit.blocks, start=1):
            f = block(f)
            if k < len(self.fusion_depths) and depth == self.fusion_depths[k]:
                e = self.event_blocks[k](e)
                f = self.fuse[k](f, e)
                k += 1
        return self.pool(f)

    def adapter_named_parameters(self):
        """(name, parameter) of the adapter's own modules, the event blocks and the Fuse MLPs
        (the only ones that train in the adapter's ``"events"`` stage); none without the adapter."""
        if self.fusion_depths:
            yield from self.event_blocks.named_parameters(prefix="event_blocks")
            yield from self.fuse.named_parameters(prefix="fuse")
