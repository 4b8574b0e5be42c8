"""A permutation-invariant features extractor for the anonymous detection set.

In ``observation_mode="anonymous"`` the UAV sees M detection slots in random order
(``detections`` (M, 2) and ``mask`` (M) in the layout); a plain MLP must learn the
symmetry from data. :class:`SetExtractor` builds it in (DeepSets, Zaheer et al. 2017):

    h_j   = φ(d_j)                               per slot j, shared weights (2 → H → H)
    pool  = [ Σ_j m_j h_j / max(Σ_j m_j, 1),     masked mean
              max_{j: m_j = 1} h_j,              masked max (0 when no slot is filled)
              Σ_j m_j / M ]                      fill fraction
    z_set = ρ(pool)                              (2H + 1 → H)
    z_rest = MLP(x_rest)                         every other entry of the vector (→ H)
    out   = ReLU(W [z_set…, z_rest] + b)         (→ features_dim)

with m_j the mask. The output is invariant to any permutation of the slots (sum, max and
count are symmetric) and independent of what an empty slot (m_j = 0) contains. Several
sets can be given (e.g. one per agent); entries listed in ``drop`` are ignored (the
centralized ``UavUgv-v0`` vector repeats the UAV's detections in every UGV's part).

Build the keyword arguments from an env with :func:`set_extractor_kwargs`::

    policy_kwargs = {"features_extractor_class": SetExtractor,
                     "features_extractor_kwargs": set_extractor_kwargs(env)}
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["SetExtractor", "set_extractor_kwargs", "set_group"]


def set_group(layout, offset: int = 0) -> dict:
    """The ``{"detections": [start, stop], "mask": [start, stop]}`` of a layout's set.

    Raises ``ValueError`` if the layout has no ``detections`` and ``mask`` parts.
    """
    if "detections" not in layout or "mask" not in layout:
        names = [p.name for p in layout.parts]
        raise ValueError(
            "the set extractor needs 'detections' and 'mask' parts in the observation "
            f"(observation_mode='anonymous'); this layout has {names}"
        )
    d, m = layout.slices["detections"], layout.slices["mask"]
    return {
        "detections": [offset + d.start, offset + d.stop],
        "mask": [offset + m.start, offset + m.stop],
    }


def set_extractor_kwargs(env, layout=None, hidden: int = 64, features_dim: int = 128) -> dict:
    """``features_extractor_kwargs`` for :class:`SetExtractor` on ``env``'s observation.

    - ``UavUgv-v0`` (any wrapper): the UAV's detection set; the UGVs' copies are dropped.
    - ``layout`` given (e.g. ``par_env.ugv_layout`` for the shared UGV policy): that
      layout's set at offset 0, nothing dropped (extra entries appended after the
      layout, such as a one-hot agent id, go to the MLP branch).
    """
    if layout is not None:
        return {
            "set_groups": [set_group(layout)],
            "drop": [],
            "hidden": hidden,
            "features_dim": features_dim,
        }
    base = getattr(env, "unwrapped", env)
    par = base.par
    slices = base.obs_slices
    groups = [set_group(par.uav_layout, slices["uav"].start)]
    drop = []
    for agent in par.possible_agents[1:]:
        g = set_group(par.ugv_layout, slices[agent].start)
        drop += [g["detections"], g["mask"]]
    return {"set_groups": groups, "drop": drop, "hidden": hidden, "features_dim": features_dim}


class SetExtractor(BaseFeaturesExtractor):
    """DeepSets over masked detection slots plus an MLP over the rest (module docstring).

    Args:
        observation_space: a flat ``Box``.
        set_groups: one ``{"detections": [start, stop], "mask": [start, stop]}`` per set;
            the detections' slice holds M slots of equal size, the mask's M entries.
        drop: ``[start, stop]`` ranges of the vector to ignore.
        hidden: width H of φ, ρ and the rest-MLP.
        features_dim: output size.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        set_groups: list[dict],
        drop: list | tuple = (),
        hidden: int = 64,
        features_dim: int = 128,
    ) -> None:
        super().__init__(observation_space, features_dim)
        if len(observation_space.shape) != 1:
            raise ValueError(f"SetExtractor needs a flat Box; got {observation_space}")
        if not set_groups:
            raise ValueError("set_groups is empty: give at least one detection set")
        size = observation_space.shape[0]
        used = np.zeros(size, dtype=bool)
        self._groups: list[tuple[slice, slice, int, int]] = []
        for g in set_groups:
            d = slice(*g["detections"])
            m = slice(*g["mask"])
            n_slots = m.stop - m.start
            width = d.stop - d.start
            if n_slots <= 0 or width % n_slots:
                raise ValueError(f"detections {g['detections']} do not split into {n_slots} slots")
            self._groups.append((d, m, n_slots, width // n_slots))
            used[d] = True
            used[m] = True
        for start, stop in drop:
            used[start:stop] = True
        rest = np.flatnonzero(~used)
        self.register_buffer("rest_index", torch.as_tensor(rest, dtype=torch.long))
        slot_dim = self._groups[0][3]
        self.phi = nn.ModuleList(
            nn.Sequential(nn.Linear(g[3], hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
            for g in self._groups
        )
        self.rho = nn.ModuleList(
            nn.Sequential(nn.Linear(2 * hidden + 1, hidden), nn.ReLU()) for _ in self._groups
        )
        self.rest_mlp = (
            nn.Sequential(nn.Linear(len(rest), hidden), nn.ReLU()) if len(rest) else None
        )
        n_cat = hidden * (len(self._groups) + (1 if len(rest) else 0))
        self.head = nn.Sequential(nn.Linear(n_cat, features_dim), nn.ReLU())
        self.slot_dim = slot_dim

    def _pool(self, k: int, obs: torch.Tensor) -> torch.Tensor:
        d, m, n_slots, slot_dim = self._groups[k]
        slots = obs[:, d].reshape(-1, n_slots, slot_dim)
        mask = (obs[:, m] > 0.5).to(obs.dtype)  # (B, M)
        h = self.phi[k](slots)  # (B, M, H)
        count = mask.sum(dim=1, keepdim=True)  # (B, 1)
        mean = (h * mask.unsqueeze(-1)).sum(dim=1) / count.clamp(min=1.0)
        filled = mask.unsqueeze(-1) > 0
        neg = torch.finfo(h.dtype).min
        mx = torch.where(filled, h, torch.full_like(h, neg)).max(dim=1).values
        mx = torch.where(count > 0, mx, torch.zeros_like(mx))
        return self.rho[k](torch.cat([mean, mx, count / n_slots], dim=1))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        parts = [self._pool(k, observations) for k in range(len(self._groups))]
        if self.rest_mlp is not None:
            parts.append(self.rest_mlp(observations.index_select(1, self.rest_index)))
        return self.head(torch.cat(parts, dim=1))
