"""Environments: PettingZoo ``ParallelEnv`` (and AEC), Gymnasium ``UavUgv-v0`` and its
batched vector env (``gym.make_vec``)."""

from .config import OBSERVATION_MODES, EnvConfig, RewardWeights, make_env_config
from .gym_env import UavUgvEnv
from .parallel import UavUgvParallelEnv
from .vector import UavUgvVectorEnv

__all__ = [
    "OBSERVATION_MODES",
    "EnvConfig",
    "RewardWeights",
    "UavUgvEnv",
    "UavUgvParallelEnv",
    "UavUgvVectorEnv",
    "make_env_config",
]
