"""Test-suite defaults: headless rendering and plotting, a hypothesis profile for CI."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

try:
    from hypothesis import HealthCheck, settings

    settings.register_profile(
        "ci", derandomize=True, suppress_health_check=[HealthCheck.too_slow], deadline=None
    )
    # No deadline outside CI either: a compiled kernel's first call in a process loads it
    # from numba's cache (about a second), which is not the test's own time.
    settings.register_profile("dev", deadline=None)
    settings.load_profile("ci" if os.environ.get("CI") else "dev")
except ImportError:  # pragma: no cover
    pass
