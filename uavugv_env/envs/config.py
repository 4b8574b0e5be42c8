"""Configuration of the environments: :class:`EnvConfig` and :class:`RewardWeights`.

``EnvConfig`` gathers everything an environment needs: the simulator config (camera, UAV,
UGVs, world, sensors), the observation mode, the action scaling, the task targets, the
starting-state distribution, the episode limits and the reward weights. It is frozen and
validated; :func:`make_env_config` builds one from the keyword arguments the environment
constructors accept (a misspelled keyword raises ``TypeError``, a bad value ``ValueError``).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..localization import LocalizerParams
from ..sim.config import (
    SimConfig,
    _check_int,
    _check_range,
)

__all__ = ["OBSERVATION_MODES", "RewardWeights", "EnvConfig", "make_env_config"]

#: Observation modes (see the environment docstring for the layouts).
OBSERVATION_MODES = ("known_ids", "anonymous", "image", "estimated")


def _pair(name: str, value: Any, form: str, scalar_ok: bool = False) -> tuple:
    """``value`` as a 2-tuple (a number ``x`` gives ``(x, x)`` when ``scalar_ok``).

    Raises ``TypeError`` naming ``name`` for something that is not a pair, ``ValueError``
    for a sequence of another length; the entries are checked by the caller.
    """
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    ):
        if scalar_ok:
            return (value, value)
        raise TypeError(f"{name}={value!r} must be a pair {form}, not a single number")
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
        raise TypeError(f"{name}={value!r} must be a pair {form}")
    out = tuple(value)
    if len(out) != 2:
        raise ValueError(f"{name}={value!r} must be a pair {form}; it has {len(out)} entries")
    return out


#: Clearance (m) a random start keeps from the walls, the obstacles and the other UGVs.
START_CLEARANCE_M = 0.05


def _check_room(sim: SimConfig) -> None:
    """Raise ``ValueError`` when the arena cannot hold N UGVs side by side.

    The room counted is a square grid of discs of radius r with the start clearance,
    centres within ``arena_half_size_m - r`` of the centre (a sufficient placement,
    close to the densest one).
    """
    a, r, n = sim.world.arena_half_size_m, sim.ugv.radius_m, sim.num_ugvs
    per_side = int(math.floor(2.0 * (a - r) / (2.0 * r + START_CLEARANCE_M))) + 1
    if per_side * per_side < n:
        raise ValueError(
            f"num_ugvs={n} UGVs of radius {r!r} m do not fit in the arena "
            f"(arena_half_size_m={a!r}): at most {per_side * per_side} fit; enlarge the "
            "arena or use fewer robots"
        )


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the team reward's terms (all >= 0; see the env docstring's formula).

    Attributes:
        centroid: weight of the centroid error, normalized by the image half-diagonal.
        variance: weight of the relative variance error ``|γ - γ_d| / γ_d`` (capped at 1).
        formation: weight of the RMS formation error normalized by the env's
            ``formation_cap_m2`` (capped at 1).
        in_view: weight of the fraction of UGVs outside the image.
        collision: weight per contact that began during the step.
        effort: weight of the mean squared action.
        alive: constant bonus paid every step the episode runs. Its default, 2.75, is the
            most the four capped terms (centroid + variance + formation + in_view) can
            cost together, so a step's reward is >= 0 apart from collisions and effort and
            ending the episode early (losing a UGV) never pays; keep it >= that sum if
            you change those weights.
    """

    centroid: float = 1.0
    variance: float = 0.5
    formation: float = 0.25
    in_view: float = 1.0
    collision: float = 0.5
    effort: float = 0.01
    alive: float = 2.75

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_range(f"reward_weights.{f.name}", getattr(self, f.name), 0.0, 1e6)


@dataclass(frozen=True)
class EnvConfig:
    """Everything an environment needs (see the env docstring for how each is used).

    Attributes:
        sim: simulator config; its ``num_ugvs`` is N.
        observation_mode: one of :data:`OBSERVATION_MODES`.
        max_cycles: steps before truncation (900 = 30 s at 30 Hz).
        max_detections: number M of detection slots in ``"anonymous"`` and
            ``"estimated"`` mode (``None``: N + 4). Extra detections in a frame are dropped.
        image_shape: (height, width) of the ``"image"`` observation, >= 36 each.
        uav_speed_mps: scale of the UAV action (horizontal and vertical).
        ugv_speed_mps: scale of the UGV action (point velocity);
            ``None`` means ``sim.ugv.max_point_speed_mps``.
        centroid_target_px: desired centroid σ_d as a pixel offset from the principal
            point.
        variance_target_px2: desired variance γ_d in px².
        formation_radius_m: radius R of the formation circle.
        formation_cap_m2: the RMS formation error (m²) at which the reward's formation
            term saturates (``None``: R²/2, 0.32 m² at the default R, the error of a team
            collapsed to a point). About half of the random starts are above R²/2
            (median 0.33 m²), where the term is flat: a policy gains nothing there by
            improving the formation nor loses by spoiling it. ``2 * R**2`` is above
            every random start.
        init_height_m: (low, high) range of the UAV's starting height, or one number
            for a fixed height; strictly above ``sim.uav.min_height_m``.
        init_spread: UGVs start inside the camera footprint shrunk by this factor.
        random_yaw: start the UAV at a yaw uniform in [-π, π); ``False`` (the default)
            starts it at yaw 0, so image axes and world axes stay aligned (the yaw is not
            actuated) and the world-frame velocity that centres the image is a fixed
            linear function of the observation. With a random yaw that map turns with
            the yaw, which plain PPO does not learn in a first 150k-step run
            (``benchmarks/first_try.py``).
        num_random_obstacles: circular obstacles drawn at each reset, outside the
            starting footprint, in addition to ``sim.world.obstacles``.
        obstacle_radius_m: (low, high) radius of those obstacles.
        obstacle_sensing_m: range of the UGVs' local obstacle sensor.
        lost_timeout_s: the episode terminates when a UGV has been out of the image
            this long.
        reward_weights: the reward's weights.
        localizer_params: parameters of the relative localization filter in
            ``"estimated"`` mode (``None``: derived from ``sim``, see
            :meth:`LocalizerParams.from_sim_config`).
    """

    sim: SimConfig = field(default_factory=SimConfig)
    observation_mode: str = "known_ids"
    max_cycles: int = 900
    max_detections: int | None = None
    image_shape: tuple[int, int] = (84, 84)
    uav_speed_mps: float = 1.0
    ugv_speed_mps: float | None = None
    centroid_target_px: tuple[float, float] = (0.0, 0.0)
    variance_target_px2: float = 1800.0
    formation_radius_m: float = 0.8
    formation_cap_m2: float | None = None
    init_height_m: tuple[float, float] = (3.5, 5.0)
    init_spread: float = 0.6
    random_yaw: bool = False
    num_random_obstacles: int = 0
    obstacle_radius_m: tuple[float, float] = (0.2, 0.5)
    obstacle_sensing_m: float = 1.0
    lost_timeout_s: float = 2.0
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    localizer_params: LocalizerParams | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.sim, SimConfig):
            raise ValueError(f"sim={self.sim!r} must be a SimConfig")
        if self.observation_mode not in OBSERVATION_MODES:
            raise ValueError(
                f"observation_mode={self.observation_mode!r} is not one of {OBSERVATION_MODES}"
            )
        _check_int("max_cycles", self.max_cycles, 1, 10**9)
        if self.max_detections is not None:
            _check_int("max_detections", self.max_detections, 1, 100_000)
        shape = _pair("image_shape", self.image_shape, "(height, width)")
        _check_int("image_shape[0]", shape[0], 36, 4096)
        _check_int("image_shape[1]", shape[1], 36, 4096)
        object.__setattr__(self, "image_shape", shape)
        _check_range("uav_speed_mps", self.uav_speed_mps, 0.0, 100.0, low_open=True)
        if self.ugv_speed_mps is not None:
            _check_range("ugv_speed_mps", self.ugv_speed_mps, 0.0, 100.0, low_open=True)
        cam = self.sim.camera
        ct = _pair("centroid_target_px", self.centroid_target_px, "(du, dv)")
        _check_range("centroid_target_px[0]", ct[0], -cam.width_px / 2, cam.width_px / 2)
        _check_range("centroid_target_px[1]", ct[1], -cam.height_px / 2, cam.height_px / 2)
        object.__setattr__(self, "centroid_target_px", tuple(float(v) for v in ct))
        _check_range("variance_target_px2", self.variance_target_px2, 0.0, 1e8, low_open=True)
        _check_range("formation_radius_m", self.formation_radius_m, 0.0, 1e3, low_open=True)
        if self.formation_cap_m2 is not None:
            _check_range("formation_cap_m2", self.formation_cap_m2, 0.0, 1e6, low_open=True)
        lo, hi = _pair("init_height_m", self.init_height_m, "(low, high)", scalar_ok=True)
        uav = self.sim.uav
        _check_range("init_height_m[0]", lo, uav.min_height_m, uav.max_height_m, low_open=True)
        _check_range("init_height_m[1]", hi, lo, uav.max_height_m, high_open=True)
        object.__setattr__(self, "init_height_m", (float(lo), float(hi)))
        _check_range("init_spread", self.init_spread, 0.0, 1.0, low_open=True)
        if not isinstance(self.random_yaw, (bool, np.bool_)):
            raise TypeError(f"random_yaw={self.random_yaw!r} must be a bool")
        object.__setattr__(self, "random_yaw", bool(self.random_yaw))
        _check_int("num_random_obstacles", self.num_random_obstacles, 0, 1000)
        rlo, rhi = _pair("obstacle_radius_m", self.obstacle_radius_m, "(low, high)")
        _check_range("obstacle_radius_m[0]", rlo, 0.0, 100.0, low_open=True)
        _check_range("obstacle_radius_m[1]", rhi, rlo, 100.0)
        object.__setattr__(self, "obstacle_radius_m", (float(rlo), float(rhi)))
        a = self.sim.world.arena_half_size_m
        if self.num_random_obstacles and rhi >= a:
            raise ValueError(
                f"obstacle_radius_m[1]={float(rhi)!r} must be below arena_half_size_m={a!r} "
                "when num_random_obstacles > 0 (a random obstacle must fit in the arena)"
            )
        _check_range("obstacle_sensing_m", self.obstacle_sensing_m, 0.0, 100.0, low_open=True)
        _check_range("lost_timeout_s", self.lost_timeout_s, 0.0, 1e6)
        _check_room(self.sim)
        if not isinstance(self.reward_weights, RewardWeights):
            raise ValueError(f"reward_weights={self.reward_weights!r} must be a RewardWeights")
        if self.localizer_params is not None and not isinstance(
            self.localizer_params, LocalizerParams
        ):
            raise ValueError(
                f"localizer_params={self.localizer_params!r} must be a LocalizerParams"
            )

    # --- derived ------------------------------------------------------------------
    @property
    def num_ugvs(self) -> int:
        return self.sim.num_ugvs

    @property
    def formation_cap(self) -> float:
        """The formation error (m²) at which the formation reward term saturates."""
        if self.formation_cap_m2 is None:
            return 0.5 * self.formation_radius_m**2
        return float(self.formation_cap_m2)

    @property
    def num_slots(self) -> int:
        """M, the detection slots of the anonymous observation."""
        return self.num_ugvs + 4 if self.max_detections is None else self.max_detections

    @property
    def ugv_speed(self) -> float:
        return (
            self.sim.ugv.max_point_speed_mps if self.ugv_speed_mps is None else self.ugv_speed_mps
        )

    @property
    def gamma_d(self) -> float:
        """γ_d in normalized image units (px² / f²)."""
        return self.variance_target_px2 / self.sim.camera.focal_px**2

    @property
    def sigma_d(self) -> tuple[float, float]:
        """σ_d in normalized image units."""
        f = self.sim.camera.focal_px
        return (self.centroid_target_px[0] / f, self.centroid_target_px[1] / f)

    @property
    def lost_timeout_steps(self) -> int:
        return int(math.ceil(self.lost_timeout_s * self.sim.camera.rate_hz))


#: Keywords that adjust the simulator config, and where they go.
_SIM_SHORTCUTS = {
    "num_ugvs": ("num_ugvs",),
    "detection_prob": ("camera", "detection_prob"),
    "clutter_rate": ("camera", "clutter_rate"),
    "pixel_noise_var_px2": ("camera", "pixel_noise_var_px2"),
}
_COMPONENTS = ("camera", "uav", "ugv", "world", "sensors")
_WORLD_SHORTCUTS = ("obstacles", "arena_half_size_m", "ground_backend")


def _reward_weights_from(base: RewardWeights, changes: Mapping) -> RewardWeights:
    """``base`` with the weights named in ``changes`` replaced (names checked, values
    checked by :class:`RewardWeights`)."""
    names = [f.name for f in dataclasses.fields(RewardWeights)]
    for key, value in changes.items():
        if key not in names:
            raise ValueError(
                f"reward_weights: unknown weight {key!r}; the weights are {', '.join(names)}"
            )
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            raise ValueError(f"reward_weights.{key}={value!r} must be a number")
    return dataclasses.replace(base, **{k: float(v) for k, v in changes.items()})


def make_env_config(config: EnvConfig | None = None, **kwargs: Any) -> EnvConfig:
    """Build an :class:`EnvConfig` from keywords.

    Accepted keywords: every :class:`EnvConfig` field; the shortcuts ``num_ugvs``,
    ``detection_prob``, ``clutter_rate``, ``pixel_noise_var_px2`` (camera),
    ``obstacles``, ``arena_half_size_m`` and ``ground_backend`` (world); and the component
    configs ``camera``, ``uav``, ``ugv``, ``world``, ``sensors`` (objects that replace
    those of ``sim``). ``reward_weights`` may be a :class:`RewardWeights` or a mapping
    of some of its field names to numbers (the others keep the base config's weights), so
    that weights can travel in JSON. ``render_mode`` is not part of the config (the env
    takes it). Unknown keywords raise ``TypeError``.

    >>> make_env_config(num_ugvs=6, clutter_rate=1.0).sim.camera.clutter_rate
    1.0
    >>> make_env_config(ground_backend="kinematic").sim.world.ground_backend
    'kinematic'
    >>> make_env_config(reward_weights={"collision": 5.0}).reward_weights.collision
    5.0
    >>> make_env_config(num_ugv=6)
    Traceback (most recent call last):
    ...
    TypeError: unknown keyword argument 'num_ugv' (did you mean 'num_ugvs'?)
    """
    base = config if config is not None else EnvConfig()
    if not isinstance(base, EnvConfig):
        raise ValueError(f"config={config!r} must be an EnvConfig")
    env_fields = {f.name for f in dataclasses.fields(EnvConfig)}
    allowed = env_fields | set(_SIM_SHORTCUTS) | set(_COMPONENTS) | set(_WORLD_SHORTCUTS)
    for key in kwargs:
        if key not in allowed:
            import difflib

            close = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise TypeError(f"unknown keyword argument {key!r}{hint}")
    env_kwargs = {k: v for k, v in kwargs.items() if k in env_fields}
    if isinstance(env_kwargs.get("reward_weights"), Mapping):
        env_kwargs["reward_weights"] = _reward_weights_from(
            base.reward_weights, env_kwargs["reward_weights"]
        )
    sim = env_kwargs.pop("sim", base.sim)
    comps = {c: kwargs[c] for c in _COMPONENTS if c in kwargs}
    cam_changes = {}
    for key, path in _SIM_SHORTCUTS.items():
        if key in kwargs and len(path) == 2:
            cam_changes[path[1]] = kwargs[key]
    if cam_changes:
        comps["camera"] = dataclasses.replace(comps.get("camera", sim.camera), **cam_changes)
    world_changes = {k: kwargs[k] for k in _WORLD_SHORTCUTS if k in kwargs}
    if world_changes:
        comps["world"] = dataclasses.replace(comps.get("world", sim.world), **world_changes)
    if "num_ugvs" in kwargs:
        comps["num_ugvs"] = kwargs["num_ugvs"]
    if comps:
        sim = dataclasses.replace(sim, **comps)
    return dataclasses.replace(base, sim=sim, **env_kwargs)
