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

The UAV's action is a world-frame velocity while the image turns with the UAV's yaw, so
:class:`WorldTask` (``world_task=`` here, :class:`FlatWorldExtractor` for plain MLPs,
``SmallImageExtractor(world_task=...)`` in image mode) adds the centroid error rotated
into world axes by the IMU yaw, two features computed from the observation.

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

from .sets import masked_pool

__all__ = [
    "FlatWorldExtractor",
    "SetExtractor",
    "SmallImageExtractor",
    "WorldTask",
    "set_extractor_kwargs",
    "set_group",
    "world_task_kwargs",
]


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


def world_task_kwargs(env) -> dict:
    """The ``world_task`` spec of ``UavUgv-v0``'s flat vector (or image mode's ``vector``).

    ``{"task": i, "cos": j, "sin": k, "scale": [W/2 / m, H/2 / m]}``: the index of e_σ's
    first entry in the UAV's ``task`` part, of cos ψ and sin ψ in its ``uav_state``, and
    the factors that bring the two image-normalized entries to a common unit (pixels /
    max(W/2, H/2)).
    """
    base = getattr(env, "unwrapped", env)
    layout = base.par.uav_layout
    offset = base.obs_slices["uav"].start
    cam = base.par.config.sim.camera
    half = np.array([cam.width_px / 2.0, cam.height_px / 2.0])
    state = layout.slices["uav_state"].start
    return {
        "task": offset + layout.slices["task"].start,
        "cos": offset + state + 3,
        "sin": offset + state + 4,
        "scale": (half / half.max()).tolist(),
    }


class WorldTask(nn.Module):
    """The centroid error e_σ rotated from image axes into world axes by the IMU yaw.

    The UAV's action is a world-frame velocity while the image turns with the yaw ψ
    (random at reset), so the map from e_σ to the action is bilinear in (e_σ, cos ψ,
    sin ψ), which an MLP learns slowly. With (a, b) = e_σ in common units, the image's
    x axis pointing along (cos ψ, sin ψ) and its (downward) y axis along (sin ψ, −cos ψ)
    on the ground (``R_c = Rz(ψ) diag(1, −1, −1)``):

        e_W = (a cos ψ + b sin ψ,  a sin ψ − b cos ψ)

    Everything comes from the observation (``task`` and ``uav_state``); see
    :func:`world_task_kwargs`.
    """

    def __init__(self, task: int, cos: int, sin: int, scale) -> None:
        super().__init__()
        self.task, self.cos, self.sin = int(task), int(cos), int(sin)
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))

    def forward(self, vec: torch.Tensor) -> torch.Tensor:
        e = vec[:, self.task : self.task + 2] * self.scale.to(vec.dtype)
        c, s = vec[:, self.cos], vec[:, self.sin]
        a, b = e[:, 0], e[:, 1]
        return torch.stack([a * c + b * s, a * s - b * c], dim=1)


class FlatWorldExtractor(BaseFeaturesExtractor):
    """The flat observation with :class:`WorldTask`'s two features appended (for MLPs)."""

    def __init__(self, observation_space: gym.spaces.Box, world_task: dict) -> None:
        super().__init__(observation_space, int(np.prod(observation_space.shape)) + 2)
        self.world = WorldTask(**world_task)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        flat = observations.flatten(start_dim=1)
        return torch.cat([flat, self.world(flat)], dim=1)


class SetExtractor(BaseFeaturesExtractor):
    """DeepSets over masked detection slots plus an MLP over the rest (module docstring).

    Args:
        observation_space: a flat ``Box``.
        set_groups: one ``{"detections": [start, stop], "mask": [start, stop]}`` per set;
            the detections' slice holds M slots of equal size, the mask's M entries.
        drop: ``[start, stop]`` ranges of the vector to ignore.
        hidden: width H of φ, ρ and the rest-MLP.
        features_dim: output size.
        world_task: if given (:func:`world_task_kwargs`), :class:`WorldTask`'s two
            features join the rest-MLP's input (they use no slot, so the invariance holds).
    """

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        set_groups: list[dict],
        drop: list | tuple = (),
        hidden: int = 64,
        features_dim: int = 128,
        world_task: dict | None = None,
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
        self.world = WorldTask(**world_task) if world_task else None
        n_rest = len(rest) + (2 if self.world is not None else 0)
        self.rest_mlp = nn.Sequential(nn.Linear(n_rest, hidden), nn.ReLU()) if n_rest else None
        n_cat = hidden * (len(self._groups) + (1 if n_rest else 0))
        self.head = nn.Sequential(nn.Linear(n_cat, features_dim), nn.ReLU())
        self.slot_dim = slot_dim

    def _pool(self, k: int, obs: torch.Tensor) -> torch.Tensor:
        d, m, n_slots, slot_dim = self._groups[k]
        slots = obs[:, d].reshape(-1, n_slots, slot_dim)
        mask = (obs[:, m] > 0.5).to(obs.dtype)  # (B, M)
        return self.rho[k](masked_pool(self.phi[k](slots), mask))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        parts = [self._pool(k, observations) for k in range(len(self._groups))]
        if self.rest_mlp is not None:
            rest = observations.index_select(1, self.rest_index)
            if self.world is not None:
                rest = torch.cat([rest, self.world(observations)], dim=1)
            parts.append(self.rest_mlp(rest))
        return self.head(torch.cat(parts, dim=1))


class SmallImageExtractor(BaseFeaturesExtractor):
    """A small CNN on the camera image next to the flat vector, for ``image`` mode.

    SB3's ``CombinedExtractor`` runs NatureCNN, whose 3136 → ``cnn_output_dim`` linear
    layer dominates the checkpoint (several MB with its Adam state). This one keeps the
    three strided convolutions but with fewer channels and pools the last map to 4 × 4
    before the linear layer:

        z_img = ReLU(W · flatten(pool₄ₓ₄(conv₃(conv₂(conv₁(image / 255))))))   (→ cnn_features)
        out   = [z_img, vector]

    with conv₁ = 16 × 8×8 stride 4, conv₂ = 32 × 4×4 stride 2, conv₃ = 32 × 3×3 stride 1
    (ReLU after each) and pool₄ₓ₄ an adaptive average pool. SB3 transposes the image to
    channels-first and scales it to [0, 1] before the extractor (``normalize_images``).

    Args:
        observation_space: ``Dict`` with ``"image"`` (channels-first after SB3's transpose)
            and ``"vector"`` (flat ``Box``).
        cnn_features: output size of the image branch.
        world_task: if given (:func:`world_task_kwargs` of the image env: indices into
            ``"vector"``), :class:`WorldTask`'s two features are appended.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        cnn_features: int = 64,
        world_task: dict | None = None,
    ) -> None:
        image_space = observation_space["image"]
        vector_dim = int(np.prod(observation_space["vector"].shape))
        extra = 2 if world_task else 0
        super().__init__(observation_space, cnn_features + vector_dim + extra)
        self.world = WorldTask(**world_task) if world_task else None
        channels = image_space.shape[0]
        self.cnn = nn.Sequential(
            nn.Conv2d(channels, 16, kernel_size=8, stride=4),
            nn.ReLU(),
            nn.Conv2d(16, 32, kernel_size=4, stride=2),
            nn.ReLU(),
            nn.Conv2d(32, 32, kernel_size=3, stride=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(4),
            nn.Flatten(),
            nn.Linear(32 * 16, cnn_features),
            nn.ReLU(),
        )

    def forward(self, observations: dict) -> torch.Tensor:
        image = self.cnn(observations["image"].float())
        vector = observations["vector"].flatten(start_dim=1)
        if self.world is not None:
            return torch.cat([image, vector, self.world(vector)], dim=1)
        return torch.cat([image, vector], dim=1)
