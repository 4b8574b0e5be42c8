"""Reinforcement-learning support: feature extractors, multi-agent wrappers, evaluation.

Its modules import torch and stable-baselines3 (the ``rl`` extra) at module level, except
:mod:`uavugv_env.rl.sets` (torch only); the package itself imports them only when one of
the names below is used. Nothing else in :mod:`uavugv_env` imports it, so the core
package works without torch.

- :mod:`uavugv_env.rl.extractors` — :class:`SetExtractor`, a permutation-invariant
  (DeepSets) SB3 features extractor for the anonymous detection set, and
  :class:`SmallImageExtractor`, a small CNN for ``image`` mode (small checkpoints);
- :mod:`uavugv_env.rl.sets` — :func:`masked_pool`, the set pooling (masked mean, max,
  fill fraction) shared by :class:`SetExtractor` and ``baselines/train_fast.py``'s set
  network;
- :mod:`uavugv_env.rl.shared` — :class:`SharedUGVVecEnv` (all UGVs share one policy,
  each UGV a VecEnv slot) and :class:`UAVControlEnv` (the UAV alone, UGVs frozen), the
  two halves of the parameter-sharing scheme of ``baselines/train_shared.py``;
- :mod:`uavugv_env.rl.evaluation` — fixed-seed evaluation over the env's metrics with
  95 % intervals, team-policy adapters and the periodic evaluator used while training;
- :mod:`uavugv_env.rl.wrappers` — :class:`TerminationPenalty`, an optional training-time
  charge for ending an episode early (off by default in the scripts: the env's alive
  bonus already makes ending early cost reward);
- :mod:`uavugv_env.rl.checkpoints` — load any checkpoint the baselines write.
"""

from __future__ import annotations

__all__ = ["SetExtractor", "SmallImageExtractor", "set_extractor_kwargs"]


def __getattr__(name: str):
    """The extractors, imported (with stable-baselines3) on first use."""
    if name in __all__:
        from . import extractors

        return getattr(extractors, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
