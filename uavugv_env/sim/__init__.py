"""Physics and sensors of the air–ground team (no rewards, no Gymnasium).

Frames (design.md §2): world W with x east, y north, z up and the ground at z = 0; camera
frame C with origin at the focus, z along the optical axis, x image-right, y image-down;
the camera and the UAV body frames coincide, and a level down-looking camera with yaw ψ
has ``R_c = Rz(ψ) · diag(1, -1, -1)``. Units are SI (m, s, rad, kg) throughout this
package; pixels appear only at the camera boundary (names ending in ``_px``).

Modules:
    geometry   rotations, skew matrices, frame helpers
    camera     calibrated pinhole, projection, footprint, image Jacobians, detector
    uav        kinematic UAV model (eq. 1) behind the :class:`UAVModel` interface
    quadrotor  quadrotor UAV (rotor lag, drag, gusts, thrust/attitude inner loops), same interface
    ground     pymunk world: diff-drive UGVs, feedback linearization, obstacles, walls
    kinematic_ground  kinematic ground backend over B worlds (numba kernels)
    threads    number of threads of the compiled kernels (``UAVUGV_NUM_THREADS``)
    sensors    sonar altimeter, IMU, wheel encoders and odometry
    world      the one simulator: B worlds stepped together at the camera rate
    simulator  its view of one world (B = 1)
    kernels    compiled (numba) sensing, observation and reward kernels
    config     frozen, validated configuration dataclasses

All noise is drawn from one ``np.random.Generator`` passed in explicitly.
"""

from .camera import Detections, PinholeCamera, image_jacobians
from .config import (
    CameraConfig,
    CircleObstacle,
    PolygonObstacle,
    QuadrotorConfig,
    SensorConfig,
    SimConfig,
    UAVConfig,
    UGVConfig,
    WorldConfig,
)
from .ground import GroundWorld, PymunkGrounds, feedback_linearization, limit_wheel_speeds
from .kinematic_ground import BatchKinematicGround, KinematicGroundWorld
from .quadrotor import BatchQuadrotorUAV, QuadrotorUAV
from .sensors import IMU, Odometry, Sonar, WheelEncoders
from .simulator import SensorFrame, Simulator
from .threads import get_num_threads, set_num_threads
from .uav import BatchKinematicUAV, KinematicUAV, UAVModel, saturate_uav_velocity
from .world import World

__all__ = [
    "BatchKinematicGround",
    "BatchKinematicUAV",
    "BatchQuadrotorUAV",
    "CameraConfig",
    "CircleObstacle",
    "Detections",
    "GroundWorld",
    "IMU",
    "KinematicGroundWorld",
    "KinematicUAV",
    "Odometry",
    "PinholeCamera",
    "PolygonObstacle",
    "PymunkGrounds",
    "QuadrotorConfig",
    "QuadrotorUAV",
    "SensorConfig",
    "SensorFrame",
    "SimConfig",
    "Simulator",
    "Sonar",
    "UAVConfig",
    "UAVModel",
    "UGVConfig",
    "WheelEncoders",
    "World",
    "WorldConfig",
    "feedback_linearization",
    "get_num_threads",
    "image_jacobians",
    "limit_wheel_speeds",
    "saturate_uav_velocity",
    "set_num_threads",
]
