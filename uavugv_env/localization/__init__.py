"""Relative localization of identical UGVs from one UAV's anonymous detections.

The camera sees N identical robots; only their odometry tells them apart.
:class:`RelativeLocalizer` reconstructs, per UGV identity k, the pose of its point B and
its heading in the UAV's yaw-aligned frame Y (:mod:`.geometry`), with a covariance and a
confidence, from the anonymous detections (misses and clutter included), the sonar, the
IMU, the UGVs' odometry and the UAV's own velocity. :class:`KnownIdentityEstimator` does
the same for tagged robots (the paper's Fig. 4 comparison). :mod:`.metrics` scores the
results; :mod:`.experiment` runs seeded experiments on the simulator.

Modules:
    filter      the identity-reconstructing filter, one world (the readable reference)
    batch       the same filter for B worlds, compiled (numba); the env runs it
    params      its frozen, validated parameters (units, ranges)
    geometry    frame Y, back-projection, the UAV's attitude/height filter
    ekf         the vectorized pose EKF shared by both estimators
    tagged      the known-identity estimator
    metrics     identity accuracy, time to lock, switches, RMSE, OSPA
    experiment  seeded random-motion runs on the simulator and their summary

Each frame, after ``sim.step(...)`` and ``frame = sim.sense()``::

    >>> import numpy as np
    >>> from uavugv_env.sim import SimConfig, Simulator
    >>> from uavugv_env.localization import RelativeLocalizer
    >>> cfg = SimConfig(num_ugvs=2)
    >>> sim = Simulator(cfg)
    >>> sim.reset(np.random.default_rng(0), [0, 0, 4.0], 0.0, [[0.5, 0, 0], [-0.5, 0.3, 1]])
    >>> loc = RelativeLocalizer.from_sim_config(cfg, np.random.default_rng(1))
    >>> for _ in range(3):
    ...     sim.step(np.zeros(3), 0.0, np.full((2, 2), 0.1))
    ...     frame = sim.sense()
    ...     est = loc.step(frame, sim.uav.velocity)  # or loc.update(...) with the arrays
    >>> est.position_m.shape, est.heading_rad.shape, est.covariance.shape
    ((2, 2), (2,), (2, 3, 3))

``est.position_m[k]`` is UGV k's point B in frame Y (m), ``est.heading_rad[k]`` its heading
in Y; :func:`.geometry.from_yaw_frame` with the UAV's position and ``est.uav_yaw_rad`` turns
them into world coordinates.
"""

from .batch import BatchRelativeLocalizer
from .filter import LocalizationEstimate, RelativeLocalizer
from .geometry import from_yaw_frame, to_yaw_frame
from .params import LocalizerParams
from .tagged import KnownIdentityEstimator, tagged_detections

__all__ = [
    "BatchRelativeLocalizer",
    "KnownIdentityEstimator",
    "LocalizationEstimate",
    "LocalizerParams",
    "RelativeLocalizer",
    "from_yaw_frame",
    "tagged_detections",
    "to_yaw_frame",
]
