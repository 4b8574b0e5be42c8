"""Frozen, validated configs (uavugv_env.sim.config; design.md §4)."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from uavugv_env.sim.config import (
    CameraConfig,
    CircleObstacle,
    PolygonObstacle,
    SensorConfig,
    SimConfig,
    UAVConfig,
    UGVConfig,
    WorldConfig,
)

NAN, INF = float("nan"), float("inf")


def _msg(field: str, value) -> str:
    """Regex: the message names the field and shows the offending value."""
    return re.escape(f"{field}={value!r}")


def _cases(cls, table):
    return [
        pytest.param(cls, f, v, id=f"{cls.__name__}.{f}={v!r}") for f, vals in table for v in vals
    ]


# Common non-numbers and non-finite values; every numeric field must reject them.
NOT_NUMBERS = [NAN, INF, -INF, True, "1.0", None]

CAMERA_BAD = [
    ("width_px", [0, -320, 7, 320.0, 100_001, *NOT_NUMBERS]),
    ("height_px", [0, -1, 7, 240.5, False, "240", NAN]),
    ("focal_px", [0.0, -272.94, *NOT_NUMBERS]),
    ("cu_px", [-1.0, 320.5, 1e9, NAN, INF, True, "160"]),
    ("cv_px", [-0.1, 240.5, NAN, -INF, False]),
    ("rate_hz", [0.0, -30.0, 10_001.0, *NOT_NUMBERS]),
    ("pixel_noise_var_px2", [-1e-9, -10.0, *NOT_NUMBERS]),
    ("detection_prob", [-0.01, 1.01, 2, *NOT_NUMBERS]),
    ("clutter_rate", [-0.5, 1000.5, *NOT_NUMBERS]),
]
UAV_BAD = [
    ("max_speed_xy_mps", [0.0, -1.0, 101.0, *NOT_NUMBERS]),
    ("max_speed_z_mps", [0.0, -0.1, *NOT_NUMBERS]),
    ("max_yaw_rate_radps", [-0.1, 100.5, *NOT_NUMBERS]),
    ("min_height_m", [0.0, -0.5, 1001.0, *NOT_NUMBERS]),
    ("max_height_m", [0.0, -20.0, 1001.0, *NOT_NUMBERS]),
    ("drift_tilt_std_rad", [-0.01, 0.6, *NOT_NUMBERS]),
    ("drift_time_constant_s", [0.0, -0.5, *NOT_NUMBERS]),
    ("model", ["quadrotor_typo", "", 3, None]),
]
UGV_BAD = [
    (name, [0.0, -1.0, *NOT_NUMBERS])
    for name in (
        "radius_m",
        "mass_kg",
        "wheel_base_m",
        "wheel_radius_m",
        "max_wheel_speed_radps",
        "offset_b_m",
        "max_traction_n",
        "max_traction_torque_nm",
    )
] + [("radius_m", [10.5]), ("offset_b_m", [11.0]), ("mass_kg", [1e5])]
WORLD_BAD = [
    ("arena_half_size_m", [0.0, -10.0, 1e5, *NOT_NUMBERS]),
    ("physics_rate_hz", [0.0, -240.0, 1e6, *NOT_NUMBERS]),
    ("solver_iterations", [0, -5, 1001, 20.0, True, NAN, "20"]),
    ("collision_slop_m", [-0.001, 0.2, *NOT_NUMBERS]),
]
SENSOR_BAD = [
    ("sonar_quantum_m", [-0.01, 1.5, *NOT_NUMBERS]),
    ("sonar_noise_std_m", [-0.01, 11.0, *NOT_NUMBERS]),
    ("sonar_min_range_m", [-0.2, 1001.0, *NOT_NUMBERS]),
    ("sonar_max_range_m", [0.0, -30.0, 1e5, *NOT_NUMBERS]),
    ("imu_attitude_noise_var_deg2", [-5.0, 1e5, *NOT_NUMBERS]),
    ("gyro_noise_std_radps", [-0.005, 101.0, *NOT_NUMBERS]),
    ("encoder_noise_std_rad", [-0.005, 101.0, *NOT_NUMBERS]),
]
SIM_BAD = [("num_ugvs", [0, -1, 10_001, 4.0, True, NAN, "4"])]

BAD = (
    _cases(CameraConfig, CAMERA_BAD)
    + _cases(UAVConfig, UAV_BAD)
    + _cases(UGVConfig, UGV_BAD)
    + _cases(WorldConfig, WORLD_BAD)
    + _cases(SensorConfig, SENSOR_BAD)
    + _cases(SimConfig, SIM_BAD)
)


@pytest.mark.parametrize(("cls", "field", "value"), BAD)
def test_bad_value_raises_value_error_naming_field_and_value(cls, field, value):
    with pytest.raises(ValueError, match=_msg(field, value)):
        cls(**{field: value})


@pytest.mark.parametrize(
    "cls", [CameraConfig, UAVConfig, UGVConfig, WorldConfig, SensorConfig, SimConfig]
)
def test_defaults_are_valid_and_equal(cls):
    assert cls() == cls()


def test_range_message_states_allowed_interval():
    with pytest.raises(
        ValueError, match=re.escape("detection_prob=1.5 is outside the allowed range [0.0, 1.0]")
    ):
        CameraConfig(detection_prob=1.5)
    with pytest.raises(
        ValueError, match=re.escape("focal_px=0.0 is outside the allowed range (0.0, inf)")
    ):
        CameraConfig(focal_px=0.0)


@pytest.mark.parametrize(
    ("cls", "kwargs"),
    [
        (CameraConfig, dict(detection_prob=0.0, clutter_rate=0.0, pixel_noise_var_px2=0.0)),
        (CameraConfig, dict(detection_prob=1.0, cu_px=0.0, cv_px=240.0)),
        (CameraConfig, dict(width_px=np.int64(640), focal_px=np.float32(500.0))),
        (CameraConfig, dict(width_px=8, height_px=8, cu_px=8.0)),
        (UAVConfig, dict(max_yaw_rate_radps=0.0, drift_tilt_std_rad=0.5)),
        (UGVConfig, dict(radius_m=10.0)),
        (WorldConfig, dict(solver_iterations=1, collision_slop_m=0.0)),
        (SensorConfig, dict(sonar_quantum_m=0.0, sonar_noise_std_m=0.0, sonar_min_range_m=0.0)),
        (SimConfig, dict(num_ugvs=1)),
    ],
)
def test_boundary_values_are_accepted(cls, kwargs):
    cfg = cls(**kwargs)
    for k, v in kwargs.items():
        assert getattr(cfg, k) == v


def test_uav_height_order():
    with pytest.raises(ValueError, match=r"max_height_m=2\.0.*min_height_m=3\.0"):
        UAVConfig(min_height_m=3.0, max_height_m=2.0)
    with pytest.raises(ValueError, match="max_height_m=3.0"):
        UAVConfig(min_height_m=3.0, max_height_m=3.0)
    assert UAVConfig(min_height_m=3.0, max_height_m=3.5).max_height_m == 3.5


def test_sonar_range_order():
    with pytest.raises(ValueError, match=r"sonar_max_range_m=1\.0.*sonar_min_range_m=2\.0"):
        SensorConfig(sonar_min_range_m=2.0, sonar_max_range_m=1.0)
    with pytest.raises(ValueError, match="sonar_max_range_m=2.0"):
        SensorConfig(sonar_min_range_m=2.0, sonar_max_range_m=2.0)


def test_principal_point_must_lie_in_image_of_its_size():
    with pytest.raises(ValueError, match=_msg("cu_px", 300.0)):
        CameraConfig(width_px=200, cu_px=300.0)
    assert CameraConfig(width_px=640, cu_px=300.0).principal_point_px == (300.0, 120.0)


# --- SimConfig: components and rates ------------------------------------------------


@pytest.mark.parametrize("name", ["camera", "uav", "ugv", "world", "sensors"])
@pytest.mark.parametrize("bad", [None, {}, "x"])
def test_sim_config_rejects_wrong_component_type(name, bad):
    with pytest.raises(ValueError, match=re.escape(f"{name}={bad!r}")):
        SimConfig(**{name: bad})


def test_sim_config_rejects_swapped_components():
    with pytest.raises(ValueError, match="camera="):
        SimConfig(camera=UAVConfig())


@pytest.mark.parametrize(
    ("physics", "camera"), [(100.0, 30.0), (250.0, 30.0), (15.0, 30.0), (240.0, 7.0), (45.0, 30.0)]
)
def test_sim_config_rejects_non_multiple_physics_rate(physics, camera):
    with pytest.raises(ValueError, match=re.escape(f"world.physics_rate_hz={physics!r}")) as e:
        SimConfig(world=WorldConfig(physics_rate_hz=physics), camera=CameraConfig(rate_hz=camera))
    assert f"camera.rate_hz={camera!r}" in str(e.value)


@pytest.mark.parametrize(
    ("physics", "camera", "substeps"),
    [(240.0, 30.0, 8), (30.0, 30.0, 1), (1000.0, 50.0, 20), (600.0, 60.0, 10), (100.0, 100 / 3, 3)],
)
def test_sim_config_accepts_whole_multiples(physics, camera, substeps):
    cfg = SimConfig(world=WorldConfig(physics_rate_hz=physics), camera=CameraConfig(rate_hz=camera))
    assert cfg.substeps == substeps
    assert isinstance(cfg.substeps, int)
    assert cfg.control_dt_s == pytest.approx(1.0 / camera, rel=1e-15)
    assert cfg.physics_dt_s == pytest.approx(1.0 / physics, rel=1e-12)
    assert cfg.physics_dt_s * cfg.substeps == pytest.approx(cfg.control_dt_s, rel=1e-15)


def test_default_sim_config_derived_values():
    cfg = SimConfig()
    assert cfg.num_ugvs == 4
    assert cfg.world.physics_rate_hz == 240.0 and cfg.camera.rate_hz == 30.0
    assert cfg.substeps == 8
    assert cfg.control_dt_s == pytest.approx(1 / 30)
    assert cfg.physics_dt_s == pytest.approx(1 / 240)
    assert cfg.camera.dt_s == pytest.approx(1 / 30)


# --- derived properties -------------------------------------------------------------


def test_camera_derived_properties():
    cam = CameraConfig()
    assert (cam.width_px, cam.height_px, cam.focal_px) == (320, 240, 272.94)
    assert cam.principal_point_px == (160.0, 120.0)
    assert cam.pixel_noise_var_px2 == 10.0
    assert cam.pixel_noise_std_px == pytest.approx(math.sqrt(10.0), rel=1e-15)
    assert CameraConfig(pixel_noise_var_px2=4.0).pixel_noise_std_px == 2.0
    assert CameraConfig(width_px=101, height_px=51).principal_point_px == (50.5, 25.5)
    assert CameraConfig(cu_px=10.0).principal_point_px == (10.0, 120.0)
    assert CameraConfig(rate_hz=20.0).dt_s == pytest.approx(0.05)
    hx, hy = cam.half_fov_rad
    assert hx == pytest.approx(math.atan(160 / 272.94)) and hy == pytest.approx(
        math.atan(120 / 272.94)
    )
    # off-centre principal point: the worse side
    hx, _ = CameraConfig(cu_px=100.0).half_fov_rad
    assert hx == pytest.approx(math.atan(220 / 272.94))


def test_sensor_derived_properties():
    s = SensorConfig()
    assert s.sonar_quantum_m == 0.0256 and s.imu_attitude_noise_var_deg2 == 5.0
    assert s.imu_attitude_noise_std_rad == pytest.approx(math.sqrt(5.0) * math.pi / 180, rel=1e-15)
    assert SensorConfig(imu_attitude_noise_var_deg2=0.0).imu_attitude_noise_std_rad == 0.0
    assert SensorConfig(
        imu_attitude_noise_var_deg2=4.0
    ).imu_attitude_noise_std_rad == pytest.approx(math.radians(2.0))


def test_ugv_derived_properties():
    u = UGVConfig(wheel_radius_m=0.05, max_wheel_speed_radps=20.0, wheel_base_m=0.3, offset_b_m=0.1)
    assert u.max_speed_mps == pytest.approx(1.0)
    assert u.max_point_speed_mps == pytest.approx(1.0 / math.sqrt(1 + 1.5**2))
    # check the bound: at any heading and direction, |u| = bound never exceeds a wheel limit
    # (v = cos th u1 + sin th u2, w = (-sin th u1 + cos th u2)/b, wheels (v ± w L/2)/r)
    ang = np.linspace(-math.pi, math.pi, 721)
    th, phi = np.meshgrid(ang, ang)
    speed = u.max_point_speed_mps
    u1, u2 = speed * np.cos(phi), speed * np.sin(phi)
    v = np.cos(th) * u1 + np.sin(th) * u2
    w = (-np.sin(th) * u1 + np.cos(th) * u2) / u.offset_b_m
    wheel = np.maximum(np.abs(v + w * u.wheel_base_m / 2), np.abs(v - w * u.wheel_base_m / 2))
    wheel /= u.wheel_radius_m
    assert wheel.max() <= u.max_wheel_speed_radps * (1 + 1e-12)
    assert wheel.max() > u.max_wheel_speed_radps * (1 - 1e-4)  # and the bound is tight


# --- frozen, replace, unknown kwargs -----------------------------------------------


FROZEN = [
    (CameraConfig(), "focal_px", 100.0),
    (UAVConfig(), "max_height_m", 5.0),
    (UGVConfig(), "radius_m", 0.2),
    (WorldConfig(), "physics_rate_hz", 120.0),
    (SensorConfig(), "sonar_quantum_m", 0.01),
    (SimConfig(), "num_ugvs", 3),
    (CircleObstacle((0.0, 0.0), 1.0), "radius", 2.0),
    (PolygonObstacle(((0, 0), (1, 0), (0, 1))), "vertices", ()),
]


@pytest.mark.parametrize(("cfg", "field", "value"), FROZEN, ids=lambda x: type(x).__name__)
def test_configs_are_frozen(cfg, field, value):
    before = getattr(cfg, field)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(cfg, field, value)
    assert getattr(cfg, field) == before


@pytest.mark.parametrize(
    "cls", [CameraConfig, UAVConfig, UGVConfig, WorldConfig, SensorConfig, SimConfig]
)
def test_unknown_keyword_raises_type_error(cls):
    with pytest.raises(TypeError, match="focal_lenght"):
        cls(focal_lenght=3.0)


def test_obstacle_unknown_keyword_raises_type_error():
    with pytest.raises(TypeError):
        CircleObstacle(center=(0, 0), radius=1.0, colour="red")
    with pytest.raises(TypeError):
        PolygonObstacle(vertices=((0, 0), (1, 0), (0, 1)), height=2.0)


def test_replace_revalidates():
    cam = CameraConfig()
    assert dataclasses.replace(cam, detection_prob=0.9).detection_prob == 0.9
    with pytest.raises(ValueError, match=_msg("detection_prob", 1.5)):
        dataclasses.replace(cam, detection_prob=1.5)
    with pytest.raises(ValueError, match="world.physics_rate_hz"):
        dataclasses.replace(SimConfig(), world=WorldConfig(physics_rate_hz=100.0))


# --- obstacles ----------------------------------------------------------------------


def test_circle_obstacle_normalizes_center():
    ob = CircleObstacle(np.array([1, 2]), 0.5)
    assert ob.center == (1.0, 2.0) and isinstance(ob.center, tuple)
    assert all(type(c) is float for c in ob.center)
    assert CircleObstacle([1.0, 2.0], 0.5) == ob  # lists become tuples, configs compare equal


@pytest.mark.parametrize(
    ("kwargs", "field", "value"),
    [
        (dict(center=(0, 0), radius=0.0), "radius", 0.0),
        (dict(center=(0, 0), radius=-1.0), "radius", -1.0),
        (dict(center=(0, 0), radius=NAN), "radius", NAN),
        (dict(center=(0, 0), radius=INF), "radius", INF),
        (dict(center=(0, 0), radius=True), "radius", True),
        (dict(center=(0, 0), radius=2e4), "radius", 2e4),
        (dict(center=(NAN, 0), radius=1.0), "center[0]", NAN),
        (dict(center=(0, INF), radius=1.0), "center[1]", INF),
        (dict(center=(0, 0, 0), radius=1.0), "center", (0, 0, 0)),
        (dict(center=(1.0,), radius=1.0), "center", (1.0,)),
    ],
)
def test_circle_obstacle_rejects_bad_values(kwargs, field, value):
    with pytest.raises(ValueError, match=_msg(field, value)):
        CircleObstacle(**kwargs)


@pytest.mark.parametrize("center", [("a", 0.0), None, 5])
def test_circle_obstacle_rejects_non_numeric_center(center):
    with pytest.raises(ValueError, match="center"):
        CircleObstacle(center, 1.0)


SQUARE = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))


@pytest.mark.parametrize(
    "verts",
    [
        SQUARE,
        SQUARE[::-1],  # clockwise
        ((0, 0), (2, 0), (1, 3)),
        tuple((math.cos(a), math.sin(a)) for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)),
        np.array([[0, 0], [4, 0], [4, 1], [0, 1]]),
    ],
)
def test_polygon_obstacle_accepts_convex(verts):
    ob = PolygonObstacle(verts)
    assert isinstance(ob.vertices, tuple) and len(ob.vertices) == len(verts)
    assert all(isinstance(v, tuple) and len(v) == 2 and type(v[0]) is float for v in ob.vertices)


@pytest.mark.parametrize(
    ("verts", "fragment"),
    [
        (((0, 0), (2, 0), (1, 0.5), (2, 2), (0, 2)), "convex"),  # dented (non-convex)
        (((0, 0), (2, 0), (2, 2), (1, 1), (0, 2)), "convex"),  # arrow head
        (((0, 0), (1, 0), (2, 0)), "no area"),  # collinear
        (((0, 0), (1, 1), (1, 1), (0, 0)), "no area"),
        (((0, 0), (1, 1), (1, 0), (0, 1)), "no area"),  # symmetric bow-tie
        (((0, 0), (1, 0)), "at least 3"),
        ((), "at least 3"),
        (((0, 0), (1, NAN), (0, 1)), "vertices[1][1]"),
        (((INF, 0), (1, 0), (0, 1)), "vertices[0][0]"),
        (((0, 0, 0), (1, 0, 0), (0, 1, 0)), "sequence of"),
        (((0, 0), ("a", 0), (0, 1)), "sequence of"),
        ((1, 2, 3), "sequence of"),
    ],
)
def test_polygon_obstacle_rejects_bad_polygons(verts, fragment):
    with pytest.raises(ValueError, match=re.escape(fragment)) as e:
        PolygonObstacle(verts)
    assert "vertices" in str(e.value)


def test_polygon_obstacle_rejects_pentagram():
    pent = [(math.cos(2 * math.pi * k / 5), math.sin(2 * math.pi * k / 5)) for k in range(5)]
    with pytest.raises(ValueError, match="convex"):
        PolygonObstacle(tuple(pent[i] for i in (0, 2, 4, 1, 3)))


def test_world_config_obstacles():
    obs = [CircleObstacle((1.0, 1.0), 0.5), PolygonObstacle(SQUARE)]
    w = WorldConfig(obstacles=obs)
    assert w.obstacles == tuple(obs) and isinstance(w.obstacles, tuple)
    with pytest.raises(ValueError, match=re.escape("obstacles[1]=")):
        WorldConfig(obstacles=[obs[0], (1.0, 2.0)])
    with pytest.raises(ValueError, match=re.escape("obstacles[0]=")):
        WorldConfig(obstacles=[{"center": (0, 0), "radius": 1.0}])
