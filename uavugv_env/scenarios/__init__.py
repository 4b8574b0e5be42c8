"""Named scenarios: initial conditions and scripted motions built on :mod:`uavugv_env.sim`."""

from .placement import sample_poses_in_polygon
from .random_motion import SmoothRandomVelocities, SumOfSinesVelocities

__all__ = ["SmoothRandomVelocities", "SumOfSinesVelocities", "sample_poses_in_polygon"]
