"""The transformer form of the hierarchical event adapter (E-VLA, Sec. 3.4, Eq. 6): its event
branch of timm transformer blocks and its Fuse modules, shared by the policy families whose
image encoder is a transformer (the small family's ViT, SmolVLA's SigLIP tower). How a family
wires them into its encoder is its own (:mod:`evla_sim.policies.evla.encoder`,
:mod:`evla_sim.policies.smolvla_evla.modeling_smolvla_evla`).
"""

from __future__ import annotations

import torch
from timm.models.vision_transformer import Block
from torch import Tensor, nn


class Fuse(nn.Module):
    """Fuse(F, E) = F + MLP(Concat(F, E)) over the channel axis (Eq. 6), zero-initialised output
    layer so that Fuse(F, E) = F at initialisation.

    Args:
        dim: channels of the image tokens F (and of the output).
        hidden: hidden width of the MLP; None: the MLP is one linear layer from the
            concatenation to ``dim``.
        event_dim: channels of the event tokens E; when it differs from ``dim``, E is first
            projected to ``dim`` by a linear layer (``project``), as the paper's supplement does
            for SigLIP (384-d event features projected to 768 before the concatenation).
    """

    def __init__(self, dim: int, hidden: int | None, event_dim: int | None = None):
        super().__init__()
        event_dim = dim if event_dim is None else event_dim
        self.project = None if event_dim == dim else nn.Linear(event_dim, dim)
        if hidden is None:
            self.mlp = nn.Sequential(nn.Linear(2 * dim, dim))
        else:
            self.mlp = nn.Sequential(nn.Linear(2 * dim, hidden), nn.GELU(), nn.Linear(hidden, dim))
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, image_tokens: Tensor, event_tokens: Tensor) -> Tensor:
        if self.project is not None:
            event_tokens = self.project(event_tokens)
        return image_tokens + self.mlp(torch.cat([image_tokens, event_tokens], dim=-1))


def event_adapter_modules(
    image_dim: int,
    event_dim: int,
    heads: int,
    mlp_ratio: float,
    fusion_hidden: int | None,
    count: int,
) -> tuple[nn.ModuleList, nn.ModuleList]:
    """The hierarchical event adapter's trainable parts (Eq. 6), shared by the small family's
    ViT encoder (:class:`~evla_sim.policies.evla.encoder.EvlaEncoder`) and the SmolVLA variant
    (:mod:`evla_sim.policies.smolvla_evla`): the
    event branch, ``count`` timm transformer blocks G_1..G_K of width ``event_dim``, and one
    :class:`Fuse` per fusion depth (image tokens of width ``image_dim``). Built in that order
    (blocks, then fuse modules), so a seeded construction is reproducible."""
    blocks = nn.ModuleList(Block(event_dim, heads, mlp_ratio=mlp_ratio, qkv_bias=True) for _ in range(count))
    fuse = nn.ModuleList(Fuse(image_dim, fusion_hidden, event_dim) for _ in range(count))
    return blocks, fuse
