"""Training-time reward shaping for ``UavUgv-v0``.

The env's reward is a sum of non-positive terms, and an episode *terminates* when a UGV
has been out of view for ``lost_timeout_s`` (or the UAV leaves its altitude range).
Ending early therefore stops the stream of negative rewards: a policy that loses a UGV
quickly can score a better return than one that keeps every UGV in view at a moderate
error (we measured −173 over 242 steps against −425 over 900 steps for early PPO
policies). :class:`TerminationPenalty` removes that incentive by charging, at
termination, a fixed cost per step the episode would still have run:

    r_T ← r_T − c · (max_cycles − t_T)

with t_T the steps taken and c (≥ the worst per-step in-view cost, 1 by default) the
cost per remaining step. Truncation (the time limit) is not penalized. Evaluation always
reports the env's own return.
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["TerminationPenalty", "termination_penalty"]


def termination_penalty(per_step: float, steps: int, max_cycles: int) -> float:
    """The penalty ``per_step · (max_cycles − steps)`` (0 when nothing remains)."""
    return float(per_step) * max(int(max_cycles) - int(steps), 0)


class TerminationPenalty(gym.Wrapper):
    """Subtract ``per_step · (remaining steps)`` from the reward at termination.

    ``info["termination_penalty"]`` holds the amount charged (only on that step).
    """

    def __init__(self, env: gym.Env, per_step: float = 1.0) -> None:
        super().__init__(env)
        if per_step < 0:
            raise ValueError(f"per_step={per_step!r} must be >= 0")
        self.per_step = float(per_step)
        self.max_cycles = int(env.unwrapped.config.max_cycles)
        self._steps = 0

    def reset(self, **kwargs):
        self._steps = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        if terminated and self.per_step:
            penalty = termination_penalty(self.per_step, self._steps, self.max_cycles)
            reward = float(reward) - penalty
            info = {**info, "termination_penalty": penalty}
        return obs, reward, terminated, truncated, info
