"""Environments: PettingZoo ``ParallelEnv`` (and AEC), Gymnasium ``UavUgv-v0``."""

from .config import OBSERVATION_MODES, EnvConfig, RewardWeights, make_env_config
from .gym_env import UavUgvEnv
from .parallel import UavUgvParallelEnv

__all__ = [
    "OBSERVATION_MODES",
    "EnvConfig",
    "RewardWeights",
    "UavUgvEnv",
    "UavUgvParallelEnv",
    "make_env_config",
]
