"""Robots stay inside the walls and out of obstacles at every accepted setting (issue 15).

The stated tolerance: no robot's body overlaps a wall or an obstacle by more than
``PENETRATION_TOLERANCE_RADII · radius_m`` (3.75 cm with the default 15 cm radius), on
both ground backends; settings that could move a robot more than
``MAX_SUBSTEP_TRAVEL_RADII · radius_m`` in one physics substep are refused.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import uavugv_env
from uavugv_env.sim.config import (
    MAX_SUBSTEP_TRAVEL_RADII,
    CircleObstacle,
    PolygonObstacle,
    SimConfig,
    UGVConfig,
    WorldConfig,
)
from uavugv_env.sim.ground import PENETRATION_TOLERANCE_RADII, GroundWorld
from uavugv_env.sim.kinematic_ground import KinematicGroundWorld


def test_issue_settings_are_refused_naming_the_fields():
    """The issue's run (the robot ended at x = 19.9 behind a wall at 2.0) is now refused."""
    with pytest.raises(ValueError) as e:
        uavugv_env.parallel_env(
            num_ugvs=1,
            arena_half_size_m=2.0,
            ugv=UGVConfig(max_wheel_speed_radps=1e4, max_traction_n=1e7),
            ugv_speed_mps=2.0,
            lost_timeout_s=1e6,
        )
    msg = str(e.value)
    for field in ("ugv.max_wheel_speed_radps", "ugv.wheel_radius_m", "world.physics_rate_hz"):
        assert field in msg
    assert "ugv.radius_m=0.15" in msg


def test_the_travel_bound_is_the_limit():
    rate = 240.0
    top = MAX_SUBSTEP_TRAVEL_RADII * 0.15 * rate / 0.04  # rad/s at the bound
    SimConfig(ugv=UGVConfig(max_wheel_speed_radps=top * (1 - 1e-9)))
    with pytest.raises(ValueError, match="per physics substep"):
        SimConfig(ugv=UGVConfig(max_wheel_speed_radps=top * (1 + 1e-6)))


def _thin_box(cx, cy, length, width, angle):
    c, s = math.cos(angle), math.sin(angle)
    pts = [(-length / 2, -width / 2), (length / 2, -width / 2), (length / 2, width / 2)]
    pts.append((-length / 2, width / 2))
    return PolygonObstacle(tuple((cx + c * x - s * y, cy + s * x + c * y) for x, y in pts))


obstacle = st.one_of(
    st.builds(
        lambda y, r: CircleObstacle((0.0, y), r),
        st.floats(-0.6, 0.6),
        st.floats(0.01, 0.4),
    ),
    st.builds(
        lambda y, length, width, angle: _thin_box(0.0, y, length, width, angle),
        st.floats(-0.6, 0.6),
        st.floats(0.3, 1.2),
        st.floats(0.005, 0.1),
        st.floats(-0.6, 0.6),
    ),
)


def _drive(backend, n, speed_frac, traction, arena, obstacles, aim_y, steps):
    """Drive n robots back and forth across the arena at ``speed_frac`` of the largest
    accepted top speed; assert the containment tolerance after every step."""
    r, rate = 0.15, 240.0
    top = MAX_SUBSTEP_TRAVEL_RADII * r * rate  # m/s
    ugv = UGVConfig(
        max_wheel_speed_radps=speed_frac * top / 0.04,
        max_traction_n=traction,
        max_traction_torque_nm=traction,
    )
    world = WorldConfig(arena_half_size_m=arena, obstacles=tuple(obstacles), ground_backend=backend)
    cfg = SimConfig(num_ugvs=n, ugv=ugv, world=world)
    ys = np.linspace(-0.5, 0.5, n) if n > 1 else np.array([0.1])
    start = np.c_[np.full(n, -arena + 0.2), ys, np.zeros(n)]
    for ob in obstacles:
        if np.any(ob.signed_distance(start[:, :2]) < r):
            return  # a start inside an obstacle is not this test's case
    g = (GroundWorld if backend == "pymunk" else KinematicGroundWorld)(cfg)
    g.reset(start)
    tol = PENETRATION_TOLERANCE_RADII * r + 1e-9
    speed = 2.0 * ugv.max_speed_mps  # beyond the top speed: the wheels saturate
    half = steps // 3
    for t in range(steps):
        sign = 1.0 if (t // half) % 2 == 0 else -1.0
        g.step(np.tile([sign * speed, aim_y * speed], (n, 1)))
        p = g.poses[:, :2]
        assert np.all(np.isfinite(p))
        assert np.max(np.abs(p)) + r - arena <= tol, (t, p)
        for ob in obstacles:
            assert np.min(ob.signed_distance(p)) >= r - tol, (t, p, ob)


# A circle overlapping a thin tilted box: a notch that the robots are driven into.
NOTCH = (CircleObstacle((0.0, 0.2), 0.3), _thin_box(0.0, -0.4, 1.2, 0.01, 0.6))


@pytest.mark.parametrize(
    ("backend", "n", "aim_y"), [("pymunk", 3, 0.3), ("pymunk", 2, -0.1), ("kinematic", 1, 0.3)]
)
def test_extreme_settings_keep_robots_contained(backend, n, aim_y):
    """Top accepted speed and traction 1e7 N into a notch, a thin box and the walls (the
    pymunk robot went through the wall and 0.40 m into obstacles before the clamp)."""
    _drive(backend, n, 1.0, 1e7, 1.0, NOTCH, aim_y, steps=45)


@pytest.mark.slow
@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    backend=st.sampled_from(["pymunk", "kinematic"]),
    n=st.integers(1, 3),
    speed_frac=st.floats(0.3, 1.0),
    traction=st.sampled_from([60.0, 1e4, 1e7]),
    arena=st.floats(1.0, 2.0),
    obstacles=st.lists(obstacle, min_size=1, max_size=2),
    aim_y=st.floats(-0.3, 0.3),
)
def test_robots_stay_inside_walls_and_out_of_obstacles(
    backend, n, speed_frac, traction, arena, obstacles, aim_y
):
    """Robots driven back and forth at up to the largest accepted speed, with up to the
    largest accepted traction, across a wall-to-wall line through circles and thin
    polygons: no body overlaps a wall or an obstacle by more than the tolerance."""
    _drive(backend, n, speed_frac, traction, arena, obstacles, aim_y, steps=60)
