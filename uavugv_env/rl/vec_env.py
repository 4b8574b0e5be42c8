"""An SB3 ``VecEnv`` over the batched vector env, so that SB3 trains on B worlds at once.

:class:`BatchedVecEnv` wraps a :class:`~uavugv_env.envs.vector.UavUgvVectorEnv` (built from
the same keywords as ``gym.make("UavUgv-v0", ...)``) in SB3's ``VecEnv`` interface::

    from stable_baselines3 import PPO
    from uavugv_env.rl.vec_env import BatchedVecEnv

    venv = BatchedVecEnv(64, observation_mode="anonymous", ground_backend="kinematic")
    model = PPO("MlpPolicy", venv).learn(100_000)

SB3's conventions hold: the vector env runs in ``"SameStep"`` autoreset mode, a finished
world's last observation is ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` says whether it was cut by ``max_cycles``; seeds set
with :meth:`seed` and options with :meth:`set_options` apply at the next :meth:`reset`.
Per-step infos are kept small (B dicts a step): the env's ``metrics`` and
``reward_terms`` appear in a world's info only at the step its episode ends (the final
values), unless ``step_infos=True`` asks for them every step. Wrap with SB3's
``VecMonitor`` for episode returns and lengths.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from ..envs.vector import UavUgvVectorEnv

__all__ = ["BatchedVecEnv"]


class BatchedVecEnv(VecEnv):
    """SB3 ``VecEnv`` over B batched worlds (module docstring).

    Args:
        num_envs: B.
        step_infos: put every world's metrics and reward terms in its info every step.
        noise: the vector env's noise mode (``None``: its default for the backend).
        **kwargs: the env's keywords (``num_ugvs``, ``observation_mode``,
            ``ground_backend``, ... or ``config``).
    """

    def __init__(
        self, num_envs: int, *, step_infos: bool = False, noise: str | None = None, **kwargs: Any
    ) -> None:
        self.venv = UavUgvVectorEnv(num_envs, autoreset_mode="SameStep", noise=noise, **kwargs)
        self.step_infos = bool(step_infos)
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self._actions: np.ndarray | None = None

    # --- VecEnv API ---------------------------------------------------------------
    def reset(self):
        seeds = self._seeds
        seed = None if all(s is None for s in seeds) else seeds
        options = self._options[0] if self._options and self._options[0] else None
        if any(o != self._options[0] for o in self._options):
            raise ValueError("BatchedVecEnv.set_options: every world must get the same options")
        obs, infos = self.venv.reset(seed=seed, options=options)
        self.reset_infos = self._per_world(infos, np.ones(self.num_envs, dtype=bool))
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        obs, rewards, terms, truncs, infos = self.venv.step(self._actions)
        self._actions = None
        dones = terms | truncs
        out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if self.step_infos:
            out = self._per_world(infos, np.ones(self.num_envs, dtype=bool))
        ended = np.flatnonzero(dones)
        if ended.shape[0]:
            final_obs = infos["final_obs"]
            finals = self._per_world(infos["final_info"], dones)
            starts = self._per_world(infos, dones)  # the autoreset's first-frame infos
            for i in ended:
                out[i].update(finals[i])
                out[i]["terminal_observation"] = final_obs[i]
                out[i]["TimeLimit.truncated"] = bool(truncs[i] and not terms[i])
                self.reset_infos[i] = starts[i]
        return obs, rewards.astype(np.float32), dones, out

    def _per_world(self, infos: dict, mask) -> list[dict]:
        """The vector env's info arrays as one dict per world (where ``mask``)."""
        groups = [g for g in ("metrics", "reward_terms") if g in infos]
        lists = {
            g: {k: v.tolist() for k, v in infos[g].items() if not k.startswith("_")} for g in groups
        }
        out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(mask):
            out[i] = {g: {k: v[i] for k, v in lists[g].items()} for g in groups}
        return out

    def close(self) -> None:
        self.venv.close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        return super().seed(seed)

    # Attributes are those of the one batched env, the same for every world.
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if list(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError("BatchedVecEnv.set_attr sets an attribute of all worlds at once")
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
