"""The team reward's terms, for one world or a batch (the formula is in the env docstring).

The readable definition of the reward's terms, for scalars or (B,) arrays. The env core
computes them in its compiled kernels (:func:`uavugv_env.sim.kernels.evaluate_frame` and
the fused frame kernel), whose tests check them against this function.
"""

from __future__ import annotations

import numpy as np

from .config import EnvConfig

__all__ = ["REWARD_TERMS", "reward_terms"]

#: The reward's named terms, in the order they are summed.
REWARD_TERMS = ("centroid", "variance", "formation", "in_view", "collision", "effort", "alive")


def reward_terms(config: EnvConfig, metrics: dict, action_sq) -> dict:
    """The named terms (scalars or arrays, like the metrics) of the team reward.

    Args:
        config: the env config (weights and targets).
        metrics: ``centroid_error_px``, ``variance_error_px2``, ``formation_error_m2``,
            ``ugvs_in_fov`` and ``collisions`` (scalars or (B,) arrays).
        action_sq: the mean squared action (scalar or (B,)).
    """
    cfg = config
    w = cfg.reward_weights
    cam = cfg.sim.camera
    diag = float(np.hypot(cam.width_px / 2.0, cam.height_px / 2.0))
    n = cfg.num_ugvs
    return {
        "centroid": -w.centroid * np.minimum(metrics["centroid_error_px"] / diag, 1.0),
        "variance": -w.variance
        * np.minimum(metrics["variance_error_px2"] / cfg.variance_target_px2, 1.0),
        "formation": -w.formation
        * np.minimum(metrics["formation_error_m2"] / cfg.formation_cap, 1.0),
        "in_view": -w.in_view * (1.0 - metrics["ugvs_in_fov"] / n),
        "collision": -w.collision * metrics["collisions"],
        "effort": -w.effort * action_sq,
        "alive": w.alive + 0.0 * action_sq,
    }
