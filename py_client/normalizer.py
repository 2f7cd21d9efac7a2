"""Running mean / standard deviation normalisation of observations and discriminator inputs."""

from __future__ import annotations

import torch
from torch import nn


class RunningNormalizer(nn.Module):
    """Normalises x to (x - mean) / sqrt(var + eps), clipped to [-clip, clip].

    The statistics are merged batch by batch (Chan et al.'s parallel variance update, in
    float64 so that millions of samples lose no precision) and frozen once `max_samples`
    samples have been seen. They are buffers, so they travel in ``state_dict()``.
    """

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-5, max_samples: int = 0):
        """`dim`: feature size; `clip`: bound in std units (0 = off); `max_samples`: freeze
        after this many samples (0 = never freeze)."""
        super().__init__()
        self.clip = float(clip)
        self.eps = float(eps)
        self.max_samples = int(max_samples)
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the samples of `x` (shape [..., dim]) into the statistics."""
        if self.max_samples and self.count >= self.max_samples:
            return
        x = x.reshape(-1, self.mean.numel()).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        b_mean = x.mean(0)
        b_var = x.var(0, unbiased=False)
        total = self.count + n
        delta = b_mean - self.mean
        m2 = self.var * self.count + b_var * n + delta.square() * self.count * n / total
        self.mean.add_(delta * n / total)
        self.var.copy_(m2 / total)
        self.count.fill_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The normalised (and clipped) `x`, in x's dtype; differentiable in x."""
        mean = self.mean.to(x.dtype)
        std = torch.sqrt(self.var + self.eps).to(x.dtype)
        y = (x - mean) / std
        return y.clamp(-self.clip, self.clip) if self.clip > 0 else y
