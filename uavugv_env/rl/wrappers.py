"""Optional training-time reward shaping for ``UavUgv-v0``.

An episode *terminates* when a UGV has been out of view for ``lost_timeout_s`` (or the
UAV leaves its altitude range). With a reward made only of costs, ending early would
stop the stream of negative rewards and pay (we measured −173 over 242 steps against
−425 over 900 steps for early PPO policies). The env's own reward now carries an alive
bonus (``RewardWeights.alive``, 2.75 by default: the most the four capped cost terms can
cost together), so every step the episode runs is worth >= 0 apart from collisions and
effort, and ending early costs reward by itself. :class:`TerminationPenalty` is the
alternative for an env built with ``alive=0`` (or to make termination costlier still):
at termination it charges a fixed cost per step the episode would still have run,

    r_T ← r_T − c · (max_cycles − t_T)

with t_T the steps taken and c the cost per remaining step. Truncation (the time limit)
is not penalized. The training scripts leave it off by default
(``--termination-penalty 0``); evaluation always reports the env's own return.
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
