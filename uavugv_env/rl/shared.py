"""Parameter sharing without SuperSuit: the UGVs as slots of one SB3 VecEnv.

Scheme (used by ``baselines/train_shared.py``):

- :class:`SharedUGVVecEnv` runs ``n_envs`` parallel envs and exposes every UGV of every
  env as one VecEnv slot: slot ``i`` is ``ugv_{i % N}`` of env ``i // N`` (N UGVs, so
  ``num_envs = n_envs · N``). One SB3 model acting on this VecEnv *is* the shared UGV
  policy: all UGVs use the same weights, each on its own observation (optionally with a
  one-hot agent id appended). Every slot gets the team reward; an env's N slots end and
  reset together; the terminal observation is in ``info["terminal_observation"]`` and a
  time-limit end sets ``info["TimeLimit.truncated"]`` (SB3 bootstraps those), as SB3's
  own VecEnvs do. The UAV is not a slot: it is driven by ``uav_policy``, a fixed
  controller (the analytic Scheme 1 by default, or hover) or a frozen learned policy.
- :class:`UAVControlEnv` is the mirror image: a Gymnasium env whose agent is the UAV
  alone while the UGVs are driven by a frozen shared UGV policy. Alternating the two
  (train the UGVs with the UAV frozen, then the UAV with the UGVs frozen, repeat) trains
  both policies; each phase is ordinary single-agent RL against a stationary partner.

The episode statistics SB3 logs (``info["episode"]``) are reported once per team
episode, on the env's first slot, so ``rollout/ep_rew_mean`` is the team return.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ..envs import UavUgvParallelEnv
from ..policies import AnalyticPolicy
from .wrappers import termination_penalty

__all__ = [
    "SharedUGVVecEnv",
    "UAVControlEnv",
    "make_uav_controller",
    "ugv_matrix",
    "ugv_space",
]

UAV_CONTROLLERS = ("analytic1", "hover")


def _vector(obs):
    """The vector of one agent's observation (the ``state`` of a ``Dict``)."""
    return obs["state"] if isinstance(obs, dict) else obs


def ugv_space(env: UavUgvParallelEnv, agent_id: bool) -> spaces.Box:
    """The shared UGV policy's observation space (the UGV vector [+ one-hot id])."""
    vec = env.ugv_layout.space()
    if not agent_id:
        return vec
    n = env.num_ugvs
    low = np.concatenate([vec.low, np.zeros(n, np.float32)])
    high = np.concatenate([vec.high, np.ones(n, np.float32)])
    return spaces.Box(low, high, dtype=np.float32)


def ugv_matrix(obs: dict, num_ugvs: int, agent_id: bool) -> np.ndarray:
    """(N, d) float32: row k is ``ugv_k``'s vector [+ one-hot k]."""
    rows = np.stack([_vector(obs[f"ugv_{k}"]) for k in range(num_ugvs)]).astype(np.float32)
    if agent_id:
        rows = np.concatenate([rows, np.eye(num_ugvs, dtype=np.float32)], axis=1)
    return rows


class _Hover:
    """The UAV holds still (zero velocity)."""

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: dict) -> np.ndarray:
        return np.zeros(3, np.float32)


class _AnalyticUAV:
    """The UAV part of the analytic Scheme 1 (no formation term, design.md §2).

    Scheme 1 puts the whole primary task on the UAV, so it servos the detections
    whatever the UGVs do; without identities it runs on the anonymous detection set.
    """

    def __init__(self, env: UavUgvParallelEnv) -> None:
        formation = False if env.config.observation_mode == "known_ids" else None
        self.policy = AnalyticPolicy(env, scheme=1, formation=formation)

    def reset(self, seed: int | None = None) -> None:
        self.policy.reset()

    def __call__(self, obs: dict) -> np.ndarray:
        return self.policy.act(obs)["uav"]


class _ModelUAV:
    """A frozen SB3 model acting on the UAV's own observation."""

    def __init__(self, model, deterministic: bool = True) -> None:
        self.model = model
        self.deterministic = deterministic

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: dict) -> np.ndarray:
        action, _ = self.model.predict(obs["uav"], deterministic=self.deterministic)
        return np.asarray(action, np.float32)


def make_uav_controller(kind, env: UavUgvParallelEnv):
    """A UAV controller: ``"analytic1"``, ``"hover"``, or an SB3 model (frozen)."""
    if kind == "analytic1":
        return _AnalyticUAV(env)
    if kind == "hover":
        return _Hover()
    if isinstance(kind, str):
        raise ValueError(f"uav controller {kind!r} is not one of {UAV_CONTROLLERS} or a model")
    return _ModelUAV(kind)


class SharedUGVVecEnv(VecEnv):
    """Every UGV of ``n_envs`` parallel envs as one slot of an SB3 VecEnv (module doc).

    Args:
        env_kwargs: keyword arguments of :class:`~uavugv_env.envs.UavUgvParallelEnv`.
        n_envs: number of parallel envs.
        uav: ``"analytic1"``, ``"hover"``, an SB3 model for the UAV's observation, or a
            callable ``env -> controller`` (``controller.reset(seed)``,
            ``controller(obs_dict) -> (3,) action``); one controller per env.
        agent_id: append a one-hot UGV index to each slot's observation.
        termination_penalty: training reward only: cost per remaining step charged to
            every slot when an episode terminates early
            (:class:`~uavugv_env.rl.wrappers.TerminationPenalty`); ``info["episode"]``
            keeps the env's return.
    """

    def __init__(
        self,
        env_kwargs: dict,
        n_envs: int = 1,
        uav="analytic1",
        agent_id: bool = False,
        termination_penalty: float = 0.0,
    ) -> None:
        if n_envs < 1:
            raise ValueError(f"n_envs={n_envs!r} must be >= 1")
        self.envs = [UavUgvParallelEnv(**env_kwargs) for _ in range(n_envs)]
        self.num_ugvs = self.envs[0].num_ugvs
        self.agent_id = agent_id
        self.termination_penalty = float(termination_penalty)
        self.max_cycles = self.envs[0].max_cycles
        self.uav_controllers = [
            uav(e) if callable(uav) and not hasattr(uav, "predict") else make_uav_controller(uav, e)
            for e in self.envs
        ]
        super().__init__(
            n_envs * self.num_ugvs,
            ugv_space(self.envs[0], agent_id),
            self.envs[0].action_space("ugv_0"),
        )
        self._obs = [None] * n_envs
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(n_envs)
        self._lengths = np.zeros(n_envs, dtype=int)
        self._t0 = time.time()

    def set_uav(self, uav) -> None:
        """Replace the UAV controller of every env (e.g. a newly trained UAV model)."""
        self.uav_controllers = [make_uav_controller(uav, e) for e in self.envs]

    # --- VecEnv API -----------------------------------------------------------------
    def _reset_env(self, i: int, seed: int | None) -> np.ndarray:
        obs, _ = self.envs[i].reset(seed=seed, options=self._options[i * self.num_ugvs] or None)
        self.uav_controllers[i].reset(seed)
        self._obs[i] = obs
        self._returns[i] = 0.0
        self._lengths[i] = 0
        return ugv_matrix(obs, self.num_ugvs, self.agent_id)

    def reset(self):
        n = self.num_ugvs
        rows = [self._reset_env(i, self._seeds[i * n]) for i in range(len(self.envs))]
        self._reset_seeds()
        self._reset_options()
        return np.concatenate(rows)

    def seed(self, seed: int | None = None):
        """Env ``i`` is seeded with ``seed + i`` at the next ``reset`` (all its slots)."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        n = self.num_ugvs
        self._seeds = [seed + i // n for i in range(self.num_envs)]
        return self._seeds

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, 2)

    def step_wait(self):
        n = self.num_ugvs
        obs_out = np.empty((self.num_envs, *self.observation_space.shape), np.float32)
        rewards = np.zeros(self.num_envs, np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        for i, env in enumerate(self.envs):
            acts = {"uav": self.uav_controllers[i](self._obs[i])}
            for k in range(n):
                acts[f"ugv_{k}"] = self._actions[i * n + k]
            obs, rew, term, trunc, info = env.step(acts)
            reward = float(rew["uav"])
            terminated, truncated = bool(term["uav"]), bool(trunc["uav"])
            self._returns[i] += reward
            self._lengths[i] += 1
            sl = slice(i * n, (i + 1) * n)
            rows = ugv_matrix(obs, n, self.agent_id)
            rewards[sl] = reward
            if terminated and self.termination_penalty:
                rewards[sl] -= termination_penalty(
                    self.termination_penalty, self._lengths[i], self.max_cycles
                )
            done = terminated or truncated
            dones[sl] = done
            for k in range(n):
                infos[i * n + k] = {
                    "metrics": info["uav"]["metrics"],
                    "TimeLimit.truncated": truncated and not terminated,
                }
            if done:
                infos[i * n]["episode"] = {
                    "r": float(self._returns[i]),
                    "l": int(self._lengths[i]),
                    "t": round(time.time() - self._t0, 6),
                }
                for k in range(n):
                    infos[i * n + k]["terminal_observation"] = rows[k]
                rows = self._reset_env(i, None)
            else:
                self._obs[i] = obs
            obs_out[sl] = rows
        return obs_out, rewards, dones, infos

    def close(self) -> None:
        for e in self.envs:
            e.close()

    def _env_of(self, indices) -> list:
        return [self.envs[i // self.num_ugvs] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(e, attr_name) for e in self._env_of(indices)]

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        for e in self._env_of(indices):
            setattr(e, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        return [
            getattr(e, method_name)(*method_args, **method_kwargs) for e in self._env_of(indices)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


class UAVControlEnv(gym.Env):
    """The UAV as a single Gymnasium agent; the UGVs follow a frozen shared policy.

    Args:
        env_kwargs: keyword arguments of :class:`~uavugv_env.envs.UavUgvParallelEnv`.
        ugv_policy: ``(N, d) observations -> (N, 2) actions`` (e.g. an SB3 model's
            ``predict`` with ``deterministic=True``); ``None`` keeps the UGVs still.
        agent_id: the shared policy's observations carry a one-hot id.

    Observation and action spaces are the UAV's (``Box`` (3,) actions; a ``Dict`` with
    ``image`` and ``state`` in image mode); reward, termination and info are the team's.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        env_kwargs: dict,
        ugv_policy: Callable[[np.ndarray], np.ndarray] | None = None,
        agent_id: bool = False,
    ) -> None:
        self.par = UavUgvParallelEnv(**env_kwargs)
        self.ugv_policy = ugv_policy
        self.agent_id = agent_id
        self.num_ugvs = self.par.num_ugvs
        self.config = self.par.config
        self.observation_space = self.par.observation_space("uav")
        self.action_space = self.par.action_space("uav")
        self._obs: dict | None = None

    def _ugv_actions(self) -> np.ndarray:
        if self.ugv_policy is None:
            return np.zeros((self.num_ugvs, 2), np.float32)
        rows = ugv_matrix(self._obs, self.num_ugvs, self.agent_id)
        return np.asarray(self.ugv_policy(rows), np.float32).reshape(self.num_ugvs, 2)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._obs, infos = self.par.reset(seed=seed, options=options)
        return self._obs["uav"], infos["uav"]

    def step(self, action):
        ugv = self._ugv_actions()
        acts = {"uav": np.asarray(action, np.float32)}
        for k in range(self.num_ugvs):
            acts[f"ugv_{k}"] = ugv[k]
        obs, rew, term, trunc, info = self.par.step(acts)
        self._obs = obs
        return obs["uav"], float(rew["uav"]), bool(term["uav"]), bool(trunc["uav"]), info["uav"]

    def close(self) -> None:
        self.par.close()
