"""Reinforcement-learning support: feature extractors, multi-agent wrappers, evaluation.

This subpackage imports torch and stable-baselines3 (the ``rl`` extra) at module level;
nothing else in :mod:`uavugv_env` imports it, so the core package works without torch.

- :mod:`uavugv_env.rl.extractors` — :class:`SetExtractor`, a permutation-invariant
  (DeepSets) SB3 features extractor for the anonymous detection set, and
  :class:`SmallImageExtractor`, a small CNN for ``image`` mode (small checkpoints);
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

from .extractors import SetExtractor, SmallImageExtractor, set_extractor_kwargs

__all__ = ["SetExtractor", "SmallImageExtractor", "set_extractor_kwargs"]
