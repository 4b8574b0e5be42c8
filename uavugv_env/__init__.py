"""uavugv_env: simulation, reference control and benchmarks for one camera-carrying UAV
supervising N identical, untagged ground robots.

Subpackages: :mod:`uavugv_env.sim` (physics and sensors), :mod:`uavugv_env.control`
(the paper's controller), :mod:`uavugv_env.scenarios` (initial conditions and scripted
motions).
"""

__version__ = "0.1.0.dev0"
