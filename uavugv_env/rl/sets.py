"""The masked pooling of a detection set, in torch only (no stable-baselines3).

One definition shared by :class:`uavugv_env.rl.extractors.SetExtractor` (the SB3
features extractor) and the set networks of ``baselines/train_fast.py``
(``--network set``). With ``h_j`` the per-slot embedding of slot j (shared weights) and
``m_j ∈ {0, 1}`` its mask:

    pool = [ Σ_j m_j h_j / max(Σ_j m_j, 1),     masked mean
             max_{j: m_j = 1} h_j,              masked max (0 when no slot is filled)
             Σ_j m_j / M ]                      fill fraction

For h ≥ 0 (both callers' φ end with a ReLU) the masked max is ``max_j m_j h_j``, one
product shared with the mean. Symmetric in j (sum, max, count), so any permutation of the slots gives the same pool,
and an empty slot's embedding (m_j = 0) never reaches it.
"""

from __future__ import annotations

import torch

__all__ = ["masked_pool"]


def masked_pool(h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``(B, 2H + 1)`` masked mean, masked max and fill fraction (module docstring).

    Args:
        h: ``(B, M, H)`` slot embeddings, finite and ≥ 0 (ReLU outputs, as both callers'
            φ end with a ReLU): then the masked max is ``max_j m_j h_j``, one product
            shared with the mean, and 0 when no slot is filled.
        mask: ``(B, M)`` with 1 for a filled slot and 0 for an empty one (a float mask of
            the embeddings' dtype).
    """
    count = mask.sum(dim=1, keepdim=True)  # (B, 1)
    hm = h * mask.unsqueeze(-1)  # empty slots → 0, below or equal to every h_j ≥ 0
    return torch.cat(
        [hm.sum(dim=1) / count.clamp(min=1.0), hm.amax(dim=1), count / mask.shape[1]], dim=1
    )
