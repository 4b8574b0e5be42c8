"""Root pytest configuration: optional parts of the package are not collected for
doctests when their extra is missing (the ``rl`` subpackage needs torch and SB3)."""

import importlib.util

collect_ignore_glob = (
    []
    if all(importlib.util.find_spec(m) for m in ("torch", "stable_baselines3"))
    else ["uavugv_env/rl/*.py"]
)
