"""Random, non-overlapping placement of UGVs inside a convex polygon (e.g. the camera
footprint), clear of obstacles."""

from __future__ import annotations

import numpy as np

from ..sim.config import PolygonObstacle

__all__ = ["sample_poses_in_polygon"]


def sample_poses_in_polygon(
    rng: np.random.Generator,
    n: int,
    polygon,
    radius_m: float,
    margin_m: float = 0.0,
    obstacles: tuple = (),
    clearance_m: float = 0.05,
    max_tries: int = 10_000,
) -> np.ndarray:
    """Draw N poses (x, y, θ) uniformly inside a convex polygon, non-overlapping.

    Discs of ``radius_m`` (plus ``clearance_m``) do not overlap each other or the obstacles,
    and their centres keep ``margin_m`` from the polygon's border. Raises ``ValueError`` if
    no placement is found in ``max_tries`` draws (the region is too small for N robots).
    """
    poly = np.asarray(polygon, dtype=float)
    region = PolygonObstacle(tuple(map(tuple, poly)))  # built (and validated) once
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    out = np.empty((n, 3))
    placed = 0
    tries = 0
    while placed < n:
        if tries >= max_tries:
            raise ValueError(
                f"could not place {n} UGVs of radius {radius_m} m without overlap in the "
                f"region {poly.tolist()} (placed {placed}); enlarge it or use fewer robots"
            )
        tries += 1
        p = lo + rng.random(2) * (hi - lo)
        theta = rng.uniform(-np.pi, np.pi)
        if not region.signed_distance(p[None])[0] <= -margin_m:
            continue
        if (
            placed
            and np.min(np.linalg.norm(out[:placed, :2] - p, axis=1)) < 2 * radius_m + clearance_m
        ):
            continue
        if any(ob.signed_distance(p[None])[0] < radius_m + clearance_m for ob in obstacles):
            continue
        out[placed] = (p[0], p[1], theta)
        placed += 1
    return out
