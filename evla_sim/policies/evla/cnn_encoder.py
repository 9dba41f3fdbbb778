"""The convolutional encoder of the E-VLA policy family (``EvlaConfig.encoder="cnn"``): a compact
ResNet with GroupNorm and a spatial readout, alone or with the event adapter in CNN form.

Backbone: a stride-2 3x3 stem, then one stage per entry of ``cnn_channels``, each of
``cnn_blocks`` basic residual blocks (He et al., "Deep Residual Learning for Image Recognition",
CVPR 2016: two 3x3 convolutions and an identity or 1x1-projection shortcut). Every stage but the
last halves the resolution, so with the default four stages the 128x96 input becomes an 8x6
feature map (total stride 2 ** len(cnn_channels) = 16, the grid of the ViT's 16-pixel patches).
GroupNorm instead of BatchNorm, as in Diffusion Policy's ResNet (Chi et al., RSS 2023): the
statistics do not depend on the batch, and the adapter's APS and event frames, whose statistics
differ, pass through the same stem.

Readout (``config.pooling``): ``"flatten"``: a 1x1 convolution to ``token_dim`` channels, then
the map flattened in grid order (the head keeps where in the frame each feature is);
``"spatial_softmax"``: one expected (x, y) image coordinate per channel of a 1x1 convolution to
``token_dim`` keypoint maps (Levine et al., "End-to-End Training of Deep Visuomotor Policies",
JMLR 2016; Diffusion Policy's readout), in [-1, 1]; ``"mean"``: global average pooling.

The event adapter (``fusion="adapter"``), the paper's Eq. 6 in CNN form: the event frame E goes
through the image encoder's own stem (shared weights, E^(0) = P(E), F^(0) = P(I)) and then an
event branch with its own stages G_k of the same widths. After image stage k::

    E^(k) = G_k(E^(k-1)),   F <- F + Fuse_k(Concat(F, E^(k)))   (per pixel, along channels)

``Fuse_k`` (``config.cnn_fuse``): ``"mlp"``, the paper's Fuse = MLP(Concat(.)) (its Eq. 6 and
its supplementary implementation details: channel concatenation, then an MLP whose hidden width
is the concatenation's, 1536 for 768 + 768) as two 1x1 convolutions with a GELU between, hidden width 2 C_k; or ``"linear"``, one
1x1 convolution (the first CNN adapters). A linear fusion adds the same event term whatever the
image shows; the MLP's nonlinearity lets the image features gate it. The last convolution of
each ``Fuse_k`` is zero-initialised, so at initialisation the fused encoder is exactly the image
encoder (the paper's "pretrained-compatible" fusion).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from evla_sim.policies.evla.config_checks import CNN_FUSES

GROUPS = 8
"""GroupNorm groups (channels must be a multiple)."""


def group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(GROUPS, channels), channels)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with GroupNorm and ReLU and a residual shortcut (a 1x1 convolution
    with GroupNorm where the stride or the width changes): (B, c_in, H, W) -> (B, c_out, H/s, W/s)."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.norm1 = group_norm(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.norm2 = group_norm(c_out)
        self.act = nn.ReLU(inplace=True)
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False), group_norm(c_out))
        else:
            self.shortcut = nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        y = self.act(self.norm1(self.conv1(x)))
        y = self.norm2(self.conv2(y))
        return self.act(y + self.shortcut(x))


def make_stages(stem_channels: int, channels: list[int], blocks: int) -> nn.ModuleList:
    """One ``nn.Sequential`` of ``blocks`` :class:`BasicBlock` per width in ``channels``; the first
    block of every stage but the last has stride 2."""
    stages = nn.ModuleList()
    c_in = stem_channels
    for k, c_out in enumerate(channels):
        stride = 2 if k < len(channels) - 1 else 1
        layers = [BasicBlock(c_in, c_out, stride)] + [BasicBlock(c_out, c_out, 1) for _ in range(blocks - 1)]
        stages.append(nn.Sequential(*layers))
        c_in = c_out
    return stages


def make_fuse(channels: int, kind: str) -> nn.Module:
    """``Fuse_k`` for a stage of ``channels`` (module docstring): (B, 2C, H, W) -> (B, C, H, W),
    its last convolution zero-initialised."""
    if kind not in CNN_FUSES:
        raise ValueError(f"cnn_fuse must be one of {CNN_FUSES}; got {kind!r}")
    last = nn.Conv2d(2 * channels, channels, 1)
    nn.init.zeros_(last.weight)
    nn.init.zeros_(last.bias)
    if kind == "linear":
        return last
    return nn.Sequential(nn.Conv2d(2 * channels, 2 * channels, 1), nn.GELU(), last)


class SpatialSoftmax(nn.Module):
    """(B, C, H, W) -> (B, 2C): per channel, the softmax-weighted mean of the pixel coordinates
    (x, y), each in [-1, 1] from the left/top pixel centre to the right/bottom one."""

    def __init__(self, height: int, width: int):
        super().__init__()
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("grid", torch.stack([xs.flatten(), ys.flatten()], dim=-1), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        attention = torch.softmax(x.flatten(2), dim=-1)  # (B, C, H*W)
        return (attention @ self.grid.to(attention.dtype)).flatten(1)


class CnnEncoder(nn.Module):
    """Image(s) -> one feature vector (B, ``feature_dim``), with the event branch and the fusion
    convolutions when ``adapter`` (module docstring). The image-only parameters are named as in
    the encoder without the adapter (``stem.*``, ``stages.*``, ``readout.*``), so one's state
    dict loads into the other.

    Args:
        config: an :class:`~evla_sim.policies.evla.EvlaConfig` (``cnn_channels``, ``cnn_blocks``,
            ``cnn_fuse``, ``pooling``, ``token_dim``, ``image_height``, ``image_width``).
        adapter: build the event branch (``fusion="adapter"``).
    """

    def __init__(self, config, adapter: bool):
        super().__init__()
        channels = list(config.cnn_channels)
        stem = channels[0]
        self.stem = nn.Sequential(nn.Conv2d(3, stem, 3, stride=2, padding=1, bias=False), group_norm(stem), nn.ReLU())
        self.stages = make_stages(stem, channels, config.cnn_blocks)
        stride = 2 ** len(channels)
        h, w = config.image_height // stride, config.image_width // stride
        last = channels[-1]
        if config.pooling == "mean":
            self.readout = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(1))
            self.feature_dim = last
        elif config.pooling == "spatial_softmax":
            self.readout = nn.Sequential(nn.Conv2d(last, config.token_dim, 1), SpatialSoftmax(h, w))
            self.feature_dim = 2 * config.token_dim
        else:
            self.readout = nn.Sequential(nn.Conv2d(last, config.token_dim, 1), nn.Flatten(1))
            self.feature_dim = config.token_dim * h * w
        self.adapter = adapter
        if adapter:
            self.event_stages = make_stages(stem, channels, config.cnn_blocks)
            self.fuse = nn.ModuleList(make_fuse(c, config.cnn_fuse) for c in channels)

    def forward(
        self, image: Tensor, events: Tensor | None = None, fusion_energy: bool = False
    ) -> Tensor | tuple[Tensor, Tensor]:
        """(B, feature_dim) features; with ``fusion_energy`` (adapter only) also (B,): per
        sample, the mean over the fusion stages of mean(Fuse_k(.)^2) / mean(F^2), the energy of
        the event term each stage adds relative to the image features it is added to (0 while
        the fusion adds nothing)."""
        f = self.stem(image)
        if not self.adapter:
            if fusion_energy:
                raise ValueError("fusion_energy needs the event adapter")
            for stage in self.stages:
                f = stage(f)
            return self.readout(f)
        if events is None:
            raise ValueError("the event adapter needs the event frame")
        e = self.stem(events)
        energy = []
        for stage, event_stage, fuse in zip(self.stages, self.event_stages, self.fuse, strict=True):
            f, e = stage(f), event_stage(e)
            term = fuse(torch.cat([f, e], dim=1))
            if fusion_energy:
                energy.append(term.pow(2).mean(dim=(1, 2, 3)) / f.pow(2).mean(dim=(1, 2, 3)).clamp_min(1e-6))
            f = f + term
        features = self.readout(f)
        return (features, torch.stack(energy).mean(dim=0)) if fusion_energy else features

    def adapter_named_parameters(self):
        """(name, parameter) of the adapter's own modules, the event branch and the fusion
        modules (the only ones that train in the adapter's ``"events"`` stage); none
        without the adapter."""
        if self.adapter:
            yield from self.event_stages.named_parameters(prefix="event_stages")
            yield from self.fuse.named_parameters(prefix="fuse")
