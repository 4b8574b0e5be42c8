"""uavugv_env: simulation, reference control and benchmarks for one camera-carrying UAV
supervising N identical, untagged ground robots.

- :func:`parallel_env` — the PettingZoo ``ParallelEnv``; :func:`env` — its AEC version;
- ``gymnasium.make("UavUgv-v0")`` — the centralized single-agent env (registered on import),
  and ``gymnasium.make_vec("UavUgv-v0", num_envs=B)`` — B worlds in one batched vector env;
- subpackages :mod:`uavugv_env.sim` (physics and sensors), :mod:`uavugv_env.control`
  (the paper's controller), :mod:`uavugv_env.envs`, :mod:`uavugv_env.scenarios`.
"""

from __future__ import annotations

import gymnasium as _gym

from .envs import EnvConfig, UavUgvEnv, UavUgvParallelEnv

__version__ = "0.1.0.dev0"

__all__ = ["EnvConfig", "UavUgvEnv", "UavUgvParallelEnv", "env", "parallel_env", "raw_env"]


def parallel_env(**kwargs) -> UavUgvParallelEnv:
    """The PettingZoo ParallelEnv (see :class:`UavUgvParallelEnv` for the arguments)."""
    return UavUgvParallelEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC env without PettingZoo's order-enforcing wrapper
    (:class:`~uavugv_env.envs.parallel.UavUgvAECEnv`)."""
    from .envs.parallel import UavUgvAECEnv

    return UavUgvAECEnv(parallel_env(**kwargs))


def env(**kwargs):
    """The AEC version of the parallel env (``pettingzoo.utils.parallel_to_aec``, with
    each action checked at its own agent's turn), order-enforced."""
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    return OrderEnforcingWrapper(raw_env(**kwargs))


if "UavUgv-v0" not in _gym.registry:
    _gym.register(
        id="UavUgv-v0",
        entry_point="uavugv_env.envs.gym_env:UavUgvEnv",
        vector_entry_point="uavugv_env.envs.vector:UavUgvVectorEnv",
        max_episode_steps=None,
    )
