"""Fusion of the modality codes into the representation z.

* :class:`PoEFusion` - Product of Experts: each modality encoder's (B, 2 z_dim) output is split into a
  mean and a variance parameter (variance = softplus + 1e-8); the experts present in the model plus a
  fixed N(0, I) prior expert are combined by precision weighting. z is a reparameterized sample in
  training mode and the combined mean in eval mode (or as forced by ``sample``).
* :class:`ConcatFusion` - the deterministic variant: concatenate the modality codes, MLP to z_dim.
  Unlike the released code it works for any z_dim and any batch size, including 1 (no ``squeeze``).

Only the experts of the modalities the model was built with take part: a modality that is switched
off has no expert at all (the released code kept a zeroed input's expert in the product).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

VAR_EPS = 1e-8


def gaussian_parameters(h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Split (..., 2 z) into mean (..., z) and variance softplus(.) + 1e-8 (..., z)."""
    mu, raw = torch.chunk(h, 2, dim=-1)
    return mu, F.softplus(raw) + VAR_EPS


def product_of_experts(mus: torch.Tensor, variances: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Combine Gaussian experts stacked on dim 1: (B, K, z) each -> mean, variance (B, z).

    var = 1 / sum_k (1 / var_k);  mu = var * sum_k (mu_k / var_k).
    """
    precision = 1.0 / variances
    var = 1.0 / precision.sum(dim=1)
    mu = var * (mus * precision).sum(dim=1)
    return mu, var


def sample_gaussian(mu: torch.Tensor, var: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
    """Reparameterized sample mu + sqrt(var) * eps; eps is ``noise`` if given (same shape as mu), else drawn."""
    if noise is None:
        noise = torch.randn_like(mu)
    elif noise.shape != mu.shape:
        raise ValueError(f"noise must have the shape of mu {tuple(mu.shape)}, got {tuple(noise.shape)}")
    return mu + var.sqrt() * noise.to(mu)


def kl_to_standard_normal(mu: torch.Tensor, var: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, var) || N(0, I)) summed over z, per row: (B,)."""
    return 0.5 * (var + mu.pow(2) - 1.0 - var.log()).sum(dim=-1)


class PoEFusion(nn.Module):
    """Product of Experts over the given modality experts plus a fixed N(0, I) prior expert.

    ``forward(codes, sample=None, noise=None)``: ``codes`` is a list of (B, 2 z_dim) expert outputs;
    ``noise`` (B, z_dim) is the standard-normal draw of a sample (drawn here if None; the trainer passes
    rows of one draw for the global batch so data-parallel ranks sample as one process would). Returns a
    dict with ``z``, ``mu``, ``var`` (each (B, z_dim)). The prior is a buffer, not a parameter.
    """

    def __init__(self, z_dim: int):
        super().__init__()
        self.z_dim = z_dim
        self.register_buffer("prior_mu", torch.zeros(z_dim))
        self.register_buffer("prior_var", torch.ones(z_dim))

    def forward(self, codes: list[torch.Tensor], sample: bool | None = None,
                noise: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        if not codes:
            raise ValueError("PoEFusion needs at least one modality expert")
        batch = codes[0].shape[0]
        mus, variances = zip(*(gaussian_parameters(c) for c in codes))
        prior_mu = self.prior_mu.expand(batch, self.z_dim)
        prior_var = self.prior_var.expand(batch, self.z_dim)
        mu, var = product_of_experts(
            torch.stack([*mus, prior_mu], dim=1), torch.stack([*variances, prior_var], dim=1)
        )
        if sample is None:
            sample = self.training
        z = sample_gaussian(mu, var, noise) if sample else mu
        return {"z": z, "mu": mu, "var": var}


class ConcatFusion(nn.Module):
    """Deterministic fusion: concat of n_modalities x (B, 2 z_dim) -> Linear -> LeakyReLU -> Linear -> z.

    The hidden width is z_dim (128 for the default, as in the released 1024-128-128 for four
    modalities); the output layer is linear so z is unbounded like the PoE mean.
    """

    def __init__(self, n_modalities: int, z_dim: int, hidden: int | None = None):
        super().__init__()
        if n_modalities < 1:
            raise ValueError("ConcatFusion needs at least one modality")
        hidden = hidden or z_dim
        self.n_modalities = n_modalities
        self.z_dim = z_dim
        self.net = nn.Sequential(
            nn.Linear(n_modalities * 2 * z_dim, hidden),
            nn.LeakyReLU(0.1),
            nn.Linear(hidden, z_dim),
        )

    def forward(self, codes: list[torch.Tensor], sample: bool | None = None,
                noise: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        if len(codes) != self.n_modalities:
            raise ValueError(f"ConcatFusion built for {self.n_modalities} modalities, got {len(codes)}")
        return {"z": self.net(torch.cat(codes, dim=-1))}
