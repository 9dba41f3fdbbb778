"""Training-time image augmentation of the APS frame (the paper's augmentation baseline).

On a fraction ``augment_prob`` (0.8) of the samples of a batch: a random gamma in
``augment_gamma`` (1.1-2.8; I ** gamma darkens a [0, 1] image, a low-light proxy) and a
directional motion blur of random odd length in ``augment_blur_px`` (3-15 px), angle uniform in
[0, 180) degrees and direction (the kernel's asymmetry) uniform in [-1, 1]: a long-exposure
blur proxy. Built on kornia's functional ops (``kornia.enhance.adjust_gamma``,
``kornia.filters.get_motion_kernel2d`` and ``kornia.filters.filter2d``; kornia.readthedocs.io)
rather than ``kornia.augmentation``, so that every random draw comes from the caller's
``torch.Generator`` and none from the global RNG. kornia is imported when a batch is augmented,
so that a policy trained without the augmentation never needs it.
"""

from __future__ import annotations

import torch


def _uniform(n: int, low: float, high: float, generator: torch.Generator) -> torch.Tensor:
    return low + (high - low) * torch.rand(n, generator=generator)


def augment_images(
    images: torch.Tensor,
    generator: torch.Generator,
    prob: float = 0.8,
    gamma: tuple[float, float] = (1.1, 2.8),
    blur_px: tuple[int, int] = (3, 15),
) -> tuple[torch.Tensor, torch.Tensor]:
    """Augment a (B, 3, H, W) float batch in [0, 1]; returns (augmented batch, (B,) bool mask of
    the augmented samples). Random draws are made on the CPU from ``generator``."""
    try:
        from kornia.enhance import adjust_gamma
        from kornia.filters import filter2d, get_motion_kernel2d
    except ImportError as err:
        raise ImportError(f"image augmentation needs kornia: pip install 'evla-sim[train]' ({err})") from err

    b = images.shape[0]
    chosen = torch.rand(b, generator=generator) < prob
    idx = torch.nonzero(chosen).flatten()
    if idx.numel() == 0:
        return images, chosen
    n = idx.numel()
    gammas = _uniform(n, gamma[0], gamma[1], generator)
    sizes = blur_px[0] + 2 * torch.randint(0, (blur_px[1] - blur_px[0]) // 2 + 1, (n,), generator=generator)
    angles = _uniform(n, 0.0, 180.0, generator)
    directions = _uniform(n, -1.0, 1.0, generator)
    device = images.device
    sub = adjust_gamma(images[idx.to(device)].clamp(0.0, 1.0), gammas.to(device))
    out_sub = torch.empty_like(sub)
    for size in torch.unique(sizes).tolist():
        sel = torch.nonzero(sizes == size).flatten()
        kernel = get_motion_kernel2d(int(size), angles[sel].to(device), directions[sel].to(device))
        out_sub[sel.to(device)] = filter2d(sub[sel.to(device)], kernel.to(sub.dtype), border_type="replicate")
    out = images.clone()
    out[idx.to(device)] = out_sub
    return out, chosen


def random_shift(images: list[torch.Tensor], pad_px: int, generator: torch.Generator) -> list[torch.Tensor]:
    """The random-shift augmentation of Kostrikov et al., "Image Augmentation Is All You Need:
    Regularizing Deep Reinforcement Learning from Pixels" (DrQ, ICLR 2021), also Diffusion
    Policy's random crop: each (B, C, H, W) batch is padded by ``pad_px`` pixels on every side
    (edge pixels repeated) and cropped back to H x W at an integer offset drawn per sample,
    uniform in [0, 2 * pad_px] along each axis. Every tensor in ``images`` gets the same offsets,
    so the APS frame and the event frame of a sample stay aligned. Offsets are drawn on the CPU
    from ``generator``."""
    if pad_px <= 0 or not images:
        return images
    b, _, h, w = images[0].shape
    dy = torch.randint(0, 2 * pad_px + 1, (b,), generator=generator).tolist()
    dx = torch.randint(0, 2 * pad_px + 1, (b,), generator=generator).tolist()
    out = []
    for x in images:
        padded = torch.nn.functional.pad(x, (pad_px,) * 4, mode="replicate")
        out.append(torch.stack([padded[i, :, dy[i] : dy[i] + h, dx[i] : dx[i] + w] for i in range(b)]))
    return out
