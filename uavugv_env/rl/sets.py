"""The masked pooling of a detection set, in torch only (no stable-baselines3).

One definition shared by :class:`uavugv_env.rl.extractors.SetExtractor` (the SB3
features extractor) and the set networks of ``baselines/train_fast.py``
(``--network set``). With ``h_j`` the per-slot embedding of slot j (shared weights) and
``m_j ∈ {0, 1}`` its mask:

    pool = [ Σ_j m_j h_j / max(Σ_j m_j, 1),     masked mean
             max_{j: m_j = 1} h_j,              masked max (0 when no slot is filled)
             Σ_j m_j / M ]                      fill fraction

Symmetric in j (sum, max, count), so any permutation of the slots gives the same pool,
and an empty slot's embedding (m_j = 0) never reaches it.
"""

from __future__ import annotations

import torch

__all__ = ["masked_pool"]


def masked_pool(h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``(B, 2H + 1)`` masked mean, masked max and fill fraction (module docstring).

    Args:
        h: ``(B, M, H)`` slot embeddings (finite).
        mask: ``(B, M)`` with 1 for a filled slot and 0 for an empty one (a float mask of
            the embeddings' dtype).
    """
    count = mask.sum(dim=1, keepdim=True)  # (B, 1)
    mean = (h * mask.unsqueeze(-1)).sum(dim=1) / count.clamp(min=1.0)
    filled = mask.unsqueeze(-1) > 0
    mx = torch.where(filled, h, torch.full_like(h, torch.finfo(h.dtype).min)).max(dim=1).values
    mx = torch.where(count > 0, mx, torch.zeros_like(mx))
    return torch.cat([mean, mx, count / mask.shape[1]], dim=1)
