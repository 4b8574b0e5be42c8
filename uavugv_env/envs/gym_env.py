"""Gymnasium single-agent (centralized) view of the team: ``gym.make("UavUgv-v0")``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .config import EnvConfig
from .parallel import RENDER_MODES, UavUgvParallelEnv, validate_action

__all__ = ["UavUgvEnv"]


class UavUgvEnv(gym.Env):
    """The whole team as one agent: ``gym.make("UavUgv-v0", **config)``.

    ## Description

    The same world, reward, start and episode end as
    :class:`~uavugv_env.envs.parallel.UavUgvParallelEnv` (its docstring is the
    specification); one centralized controller acts for every robot.

    ## Action Space

    ``Box(-1, 1, (3 + 2N,), float32)``: the parallel actions concatenated in
    ``possible_agents`` order, i.e. the UAV's (vx, vy, vz) then (ux, uy) for ``ugv_0`` …
    ``ugv_{N-1}``. Same scaling, clipping and NaN/inf errors as the parallel env (a refused
    action, e.g. a dict or complex numbers, raises ``TypeError``/``ValueError`` and changes
    nothing).

    ## Observation Space

    ``Box`` float32: the agents' observation vectors concatenated in ``possible_agents``
    order (``env.unwrapped.obs_slices[agent]`` gives each agent's slice, and the parallel
    env's layouts unpack it). In ``"image"`` mode a ``Dict`` with ``"image"`` (H, W, 1)
    uint8 and ``"vector"`` (the UAV's ``state`` then the UGVs' vectors).

    ## Rewards, Starting State, Episode End, Info

    As in the parallel env; ``terminated`` and ``truncated`` are the team's. ``info`` is
    ``{"reward_terms": ..., "metrics": ...}``.

    ## Example

    >>> import gymnasium as gym
    >>> import uavugv_env  # registers UavUgv-v0
    >>> env = gym.make("UavUgv-v0", num_ugvs=2)
    >>> obs, info = env.reset(seed=0)
    >>> env.action_space.shape, obs.shape
    ((7,), (63,))
    >>> sorted(info["metrics"])[:3]
    ['centroid_error_px', 'collisions', 'formation_error_m2']

    ## Version History

    - v0: initial release.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 30}

    def __init__(
        self, render_mode: str | None = None, config: EnvConfig | None = None, **kwargs: Any
    ):
        self.par = UavUgvParallelEnv(render_mode=render_mode, config=config, **kwargs)
        self.render_mode = render_mode
        self.config = self.par.config
        n = self.config.num_ugvs
        self.num_ugvs = n
        self.agents = list(self.par.possible_agents)
        self.action_space = spaces.Box(-1.0, 1.0, (3 + 2 * n,), dtype=np.float32)
        du, dg = self.par.uav_layout.size, self.par.ugv_layout.size
        self.obs_slices: dict[str, slice] = {"uav": slice(0, du)}
        for k in range(n):
            self.obs_slices[f"ugv_{k}"] = slice(du + k * dg, du + (k + 1) * dg)
        self.observation_space = self.par.core.mode.team_space()
        i = du + n * dg
        self._vec = np.empty(i, np.float32)

    @property
    def core(self):
        return self.par.core

    def _flatten(self, obs: dict):
        vec = self._vec.copy()
        uav = obs["uav"]
        image = isinstance(uav, dict)
        vec[self.obs_slices["uav"]] = uav["state"] if image else uav
        for a in self.agents[1:]:
            vec[self.obs_slices[a]] = obs[a]["state"] if image else obs[a]
        if image:
            return {"image": uav["image"], "vector": vec}
        return vec

    def split_action(self, action) -> dict:
        """The parallel-env action dict of a flat action (validated; see the class doc)."""
        n = self.num_ugvs
        a = validate_action("team", action, (3 + 2 * n,))
        out = {"uav": a[:3]}
        for k in range(n):
            out[f"ugv_{k}"] = a[3 + 2 * k : 5 + 2 * k]
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = self.par.reset(seed=seed, options=options)  # validates first
        super().reset(seed=seed)  # only once the reset is accepted
        return self._flatten(obs), infos["uav"]

    def step(self, action):
        # The parallel env's step of the whole team's action, without the action dict:
        # the same checks (the team's action first), results and observation.
        par = self.par
        a = validate_action("team", action, self.action_space.shape)
        if not par.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        _, reward, terminated, truncated, info = par._advance(a)
        vec = par.core.team_observation()
        if self.config.observation_mode == "image":
            obs = {"image": par.core.camera_image(), "vector": vec}
        else:
            obs = vec
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self):
        return self.par.render()

    def close(self) -> None:
        self.par.close()
