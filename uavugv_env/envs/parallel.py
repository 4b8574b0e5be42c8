"""PettingZoo ``ParallelEnv`` of one camera UAV and N untagged UGVs."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from ..sim.kernels import clip_unit_finite
from .config import EnvConfig, make_env_config
from .core import UavUgvCore

__all__ = ["UavUgvAECEnv", "UavUgvParallelEnv", "check_seed", "validate_action"]

RENDER_MODES = ("human", "rgb_array")
#: Action dtypes :meth:`UavUgvParallelEnv._actions` copies without a per-agent check.
_FAST_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def validate_action(agent: str, action, shape: tuple[int, ...]) -> np.ndarray:
    """Check one agent's action; return it clipped to [-1, 1] as float64.

    Raises ``TypeError`` naming the agent when the action is not an array of real
    numbers (a dict, strings, complex numbers), ``ValueError`` naming the agent and the
    entry for NaN/inf, and for a wrong shape.
    """
    if isinstance(action, (dict, str, bytes)):
        raise TypeError(
            f"action for {agent!r} must be an array of real numbers of shape {shape}, "
            f"not a {type(action).__name__}"
        )
    try:
        raw = np.asarray(action)
    except (TypeError, ValueError) as exc:  # ragged sequences
        raise ValueError(f"action for {agent!r} must be an array of shape {shape}") from exc
    if raw.dtype.kind not in "biuf":
        raise TypeError(
            f"action for {agent!r} must be an array of real numbers of shape {shape} "
            f"(got dtype {raw.dtype})"
        )
    a = raw.astype(np.float64, order="C")
    if a.shape != shape:
        raise ValueError(f"action for {agent!r} has shape {a.shape}; expected {shape}")
    if not clip_unit_finite(a):
        i = int(np.flatnonzero(~np.isfinite(a).ravel())[0])
        raise ValueError(
            f"action for {agent!r} has a non-finite entry [{i}] = {a.ravel()[i]!r}; "
            "actions must be finite numbers in [-1, 1]"
        )
    return a


def check_seed(seed) -> int | None:
    """``seed`` as an int (or ``None``); ``ValueError`` for anything else."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed={seed!r} must be None or an int >= 0")
    if seed < 0:
        raise ValueError(f"seed={seed!r} must be None or an int >= 0")
    return int(seed)


class UavUgvParallelEnv(ParallelEnv):
    """One camera UAV supervising N identical, untagged UGVs (PettingZoo Parallel API).

    ## Description

    A UAV hovers over a pymunk ground world of N differential-drive UGVs. Its down-looking
    camera (320×240 px, f = 272.94 px, 30 Hz) detects the UGVs without identities. The team
    must keep every UGV in view, place the image centroid σ of the detections at σ_d and
    their variance γ at γ_d, and hold a circular formation of radius R on the ground, as
    in Cognetti et al., IROS 2014. Each step is one camera frame (1/30 s); the ground
    physics runs 8 substeps per frame by default.

    ## Agents

    ``"uav"`` then ``"ugv_0"`` … ``"ugv_{N-1}"`` (``num_ugvs`` = N, default 4).

    ## Action Space

    ``Box(-1, 1)`` float32 per agent, scaled inside; values outside [-1, 1] are clipped,
    NaN or inf raise ``ValueError`` naming the agent and the entry (the state is left
    untouched), a wrong shape raises ``ValueError``. A live agent missing from the
    action dict gets the zero action (stand still).

    | agent | shape | entry | meaning | scale |
    |---|---|---|---|---|
    | uav | (3,) | 0, 1, 2 | world-frame velocity vx, vy, vz | × ``uav_speed_mps`` (1 m/s) |
    | ugv_k | (2,) | 0, 1 | world-frame velocity of the point B | × ``ugv_speed_mps`` (0.62 m/s) |

    The UAV's horizontal speed is further limited by ``UAVConfig.max_speed_xy_mps`` and
    the UGVs' wheel speeds by ``UGVConfig.max_wheel_speed_radps`` (feedback
    linearization, design.md §2). The UAV's yaw is not actuated.

    ## Observation Space

    Flat ``Box`` float32 vectors made of named parts (``env.uav_layout`` and
    ``env.ugv_layout`` give slices and ``unpack``); values are clipped to each part's
    bounds. All parts come from sensors: detections, sonar, IMU, wheel odometry and
    each UGV's local obstacle sensor. Shared parts:

    - ``uav_state`` (8): height from sonar and IMU (m), roll, pitch (rad), cos and sin of
      yaw, gyro rates x, y, z (rad/s, camera frame).
    - ``task`` (3): e_σ = σ_d − σ image-normalized (px / (W/2), px / (H/2)) and
      (γ_d − γ)/γ_d, from the detections (zeros when nothing is detected).
    - ``odometry`` (4, UGVs): forward speed (m/s), yaw rate (rad/s), cos and sin of the
      odometry heading.
    - ``obstacle`` (3, UGVs): vector (m, world axes) to the nearest obstacle point within
      ``obstacle_sensing_m`` and the proximity 1 − d / range (zeros if none in range).

    Per ``observation_mode``:

    | mode | uav | ugv_k |
    |---|---|---|
    | ``known_ids`` | ``features`` (N, 2) in identity order, ``visible`` (N), ``uav_state``, ``task`` | ``own_feature`` (2), ``own_visible`` (1), ``rel_position`` (2, m, to the detected team's ground centroid), ``odometry``, ``obstacle``, ``uav_state``, ``task`` |
    | ``anonymous`` | ``detections`` (M, 2) in random order with clutter, ``mask`` (M), ``uav_state``, ``task`` | ``odometry``, ``obstacle``, ``detections``, ``mask``, ``uav_state``, ``task`` |
    | ``image`` | ``Dict(image=Box(0, 255, (H, W, 1), uint8), state=uav_state)`` | ``Dict(state=[odometry, obstacle, uav_state])`` |
    | ``estimated`` | as ``known_ids`` in the *reconstructed* identity order, plus ``confidence`` (N), ``detections`` (M, 2) and ``mask`` (M) as in ``anonymous`` | as ``known_ids`` (``rel_position`` from the filter's poses) plus ``est_heading`` (2) and ``confidence`` (1) |

    Features are image-normalized: ((u − cu)/(W/2), (v − cv)/(H/2)), in [-1, 1] inside
    the image. M = ``max_detections`` (default N + 4); in anonymous mode the slot order
    is random each frame and relabelling the UGVs at reset leaves the UAV's observation
    unchanged. In ``known_ids`` mode the robots are tagged: clutter is discarded and a
    missed robot's slot is zero with ``visible`` 0. In ``estimated`` mode the robots are
    untagged and the relative localization filter (:mod:`uavugv_env.localization`)
    reconstructs the identities from odometry and anonymous detections: ``features`` holds
    each identity's assigned detection, and ``detections``/``mask`` the raw ones (clutter
    included) for identity-free use. In ``image`` mode every agent's
    observation is a ``Dict`` (the UGVs' has the single key ``"state"``), so all agents
    share one observation class.

    ## Rewards

    One team reward, the same for every agent, computed once per step from ground truth:

        r = w_a − w_c · min(|σ − σ_d|_px / D, 1) − w_v · min(|γ − γ_d|_px² / γ_d, 1)
            − w_f · min(e_φ / E_φ, 1) − w_i · (1 − n_in_view / N)
            − w_col · n_contacts − w_e · mean(a²)

    with D the image half-diagonal (200 px), e_φ the RMS formation error
    sqrt(mean_k (R²/2 − |p_k − p̄|²/2)²) (m²), E_φ its saturation point
    ``formation_cap_m2`` (default R²/2; about half of the random starts are above it),
    n_contacts the contacts (UGV–UGV,
    UGV–obstacle, UGV–wall) that began during the step, mean(a²) the mean squared
    action over all agents and w_a an alive bonus paid every step. Default weights
    (``RewardWeights``): w_c = 1, w_v = 0.5, w_f = 0.25, w_i = 1, w_col = 0.5,
    w_e = 0.01, w_a = 2.75 = w_c + w_v + w_f + w_i, so a step with every error zero
    earns 2.75, the four capped terms can never make a step negative, and ending the
    episode early (a UGV lost, see *Episode End*) never raises the return — only
    collisions and effort can push a step below 0. ``info[agent]["reward_terms"]``
    holds the seven terms (they sum to the reward).

    ## Starting State

    UAV at (0, 0) at a height uniform in ``init_height_m`` (3.5–5 m), level, yaw 0
    (image x along world x; uniform in [-π, π) with ``random_yaw=True``). UGVs at
    uniform, non-overlapping positions inside the camera footprint shrunk by
    ``init_spread`` (0.6) about its centre, clear of obstacles, with uniform headings; the
    footprint is clipped to the arena, so every
    UGV starts inside the walls (a config whose arena cannot hold N UGVs is refused).
    ``num_random_obstacles`` circles are drawn outside the footprint.
    ``reset(options=...)`` may fix ``uav_position`` (above the arena, its height strictly
    inside the altitude envelope), ``uav_yaw``, ``ugv_poses`` (N, 3; each UGV's disc
    inside the walls and out of the obstacles) and ``obstacles``. Everything is checked
    before anything changes: a refused ``reset`` (``ValueError``/``TypeError`` naming
    the option) leaves the episode and the generator (its seed included) as they were.

    ## Episode End

    Terminated (every agent) when the UAV reaches its altitude floor or ceiling
    (``UAVConfig.min_height_m``/``max_height_m``) or a UGV has been out of the image for
    more than ``lost_timeout_s`` (2 s). Truncated at ``max_cycles`` steps (900 = 30 s).
    Agents are removed from ``agents`` when the episode ends.

    ## Info

    ``info[agent]`` = ``{"reward_terms": {...}, "metrics": {...}}`` with the metrics
    ``centroid_error_px``, ``variance_error_px2``, ``formation_error_m2``, ``ugvs_in_fov``,
    ``num_ugvs``, ``collisions`` (contacts begun this step), ``ugv_contacts`` (UGV–UGV
    contacts begun this step), ``min_ugv_distance_m`` (the smallest centre distance
    between two UGVs; ``inf`` with one UGV) and ``uav_height_m``, all from ground truth;
    in ``estimated`` mode also ``id_accuracy`` (fraction of identities whose estimate is
    nearest to the right UGV) and ``localization_rmse_m``. The same dict object is shared
    by all agents: treat it as read-only.

    ## Arguments

    ``uavugv_env.parallel_env(**kwargs)``: ``num_ugvs``, ``observation_mode``
    (``"known_ids"``, ``"anonymous"``, ``"image"``, ``"estimated"``), ``detection_prob``,
    ``clutter_rate``, ``pixel_noise_var_px2``, ``max_cycles``, ``render_mode``
    (``"human"``, ``"rgb_array"``), the component configs ``camera``, ``uav``, ``ugv``,
    ``world``, ``sensors``, a whole ``sim`` (``SimConfig``) or ``config``
    (``EnvConfig``), and every other ``EnvConfig`` field. A misspelled keyword raises
    ``TypeError``; a bad value ``ValueError``.

    ## Example

    >>> import uavugv_env
    >>> env = uavugv_env.parallel_env(num_ugvs=3)
    >>> obs, infos = env.reset(seed=1)
    >>> env.agents
    ['uav', 'ugv_0', 'ugv_1', 'ugv_2']
    >>> obs["uav"].shape, obs["ugv_0"].shape
    ((20,), (23,))
    >>> actions = {a: env.action_space(a).sample() * 0 for a in env.agents}
    >>> obs, rewards, terms, truncs, infos = env.step(actions)
    >>> infos["uav"]["metrics"]["ugvs_in_fov"]
    3

    ## Version History

    - v0: initial release (observation modes known_ids, anonymous, image, estimated).
      Before release the default ``random_yaw`` became ``False`` (was ``True``): a first
      PPO run with SB3's defaults then beats the zero action (``benchmarks/first_try.py``);
      pass ``random_yaw=True`` for the earlier start.
    """

    metadata = {
        "render_modes": list(RENDER_MODES),
        "name": "uavugv_v0",
        "render_fps": 30,
        "is_parallelizable": True,
    }

    def __init__(
        self, render_mode: str | None = None, config: EnvConfig | None = None, **kwargs: Any
    ):
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode={render_mode!r} is not one of {(None, *RENDER_MODES)}")
        self.config = make_env_config(config, **kwargs)
        self.render_mode = render_mode
        self.core = UavUgvCore(self.config)
        cfg = self.config
        self.max_cycles = cfg.max_cycles
        self.num_ugvs = cfg.num_ugvs
        self.possible_agents = ["uav"] + [f"ugv_{k}" for k in range(self.num_ugvs)]
        self.agents: list[str] = []
        self.uav_layout = self.core.uav_layout
        self.ugv_layout = self.core.ugv_layout
        self._observation_spaces = dict(self.core.mode.agent_spaces())
        self._action_spaces = {"uav": spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)}
        for k in range(self.num_ugvs):
            self._action_spaces[f"ugv_{k}"] = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_spaces = self._observation_spaces
        self.action_spaces = self._action_spaces
        # agent -> (first entry in the team's flat action, action shape)
        self._slots = {"uav": (0, (3,))}
        for k in range(self.num_ugvs):
            self._slots[f"ugv_{k}"] = (3 + 2 * k, (2,))
        self._slot_order = list(self._slots)  # the agents in the flat action's order
        self._slot_shapes = [shape for _, shape in self._slots.values()]
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._renderer = None
        self._infos: dict = {}

    # --- spaces -------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    # --- API ------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        # Validate before changing anything: a refused reset (bad seed or options) leaves
        # the episode, the generator and its seed as they were.
        seed = check_seed(seed)
        if seed is not None or self._np_random is None:
            rng, rng_seed = seeding.np_random(seed)
        else:
            rng, rng_seed = self._np_random, self._np_random_seed
        self.core.initial(rng, options)  # draws on a copy of rng; advances it on success
        self._np_random, self._np_random_seed = rng, rng_seed
        self.agents = list(self.possible_agents)
        obs = self._observations()
        infos = self._make_infos(*self.core.reward())
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        agents, reward, terminated, truncated, info = self._advance(self._actions(actions))
        obs = self._observations()
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        return obs, rewards, terminations, truncations, dict.fromkeys(agents, info)

    def _advance(self, flat: np.ndarray):
        """One step of the team's checked, clipped flat action (3 + 2N,) on a live
        episode: ``(agents that acted, reward, terminated, truncated, info)`` (truncated
        only when not terminated); the agents are removed when the episode ends."""
        core = self.core
        core.transition(flat)
        reward, terms = core.reward()
        terminated, truncated = core.terminal()
        info = {"reward_terms": terms, "metrics": core.metrics}
        self._infos = info
        agents = self.agents
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return agents, reward, terminated, truncated and not terminated, info

    def _actions(self, actions: dict) -> np.ndarray:
        """The team's flat action (3 + 2N,): every action validated first (state untouched
        on error) and clipped; a live agent missing from the dict stands still.

        The common case (every action a finite float32/float64 array of its shape) takes
        one pass; anything else goes through :meth:`_actions_checked`, whose errors (the
        first bad agent in the dict's order) are the ones raised."""
        if type(actions) is dict:
            live = self.agents
            vals = list(actions.values())
            if len(live) == len(vals) == len(self._slot_order) and list(actions) == live:
                # every agent, in the flat action's order: one concatenation
                for act, shape in zip(vals, self._slot_shapes, strict=True):
                    if (
                        type(act) is not np.ndarray
                        or act.dtype not in _FAST_DTYPES
                        or act.shape != shape
                    ):
                        break
                else:
                    flat = np.concatenate(vals, dtype=np.float64)
                    if clip_unit_finite(flat):
                        return flat
            flat = np.zeros(3 + 2 * self.num_ugvs)
            slots = self._slots
            for agent, act in actions.items():
                slot = slots.get(agent)
                if (
                    slot is None
                    or type(act) is not np.ndarray
                    or act.dtype not in _FAST_DTYPES
                    or act.shape != slot[1]
                ):
                    break
                if agent in live:
                    lo = slot[0]
                    flat[lo : lo + act.shape[0]] = act
            else:
                if clip_unit_finite(flat):
                    return flat
        return self._actions_checked(actions)

    def _actions_checked(self, actions: dict) -> np.ndarray:
        """:meth:`_actions` one agent at a time with :func:`validate_action` (the
        reference, and every error message)."""
        if not isinstance(actions, dict):
            raise ValueError(
                f"actions must be a dict agent -> action, got {type(actions).__name__}"
            )
        for agent in actions:
            if agent not in self._action_spaces:
                raise ValueError(
                    f"actions has an unknown agent {agent!r}; agents are {self.possible_agents}"
                )
        flat = np.zeros(3 + 2 * self.num_ugvs)
        for agent, act in actions.items():
            if agent not in self.agents:
                continue
            if agent == "uav":
                flat[:3] = validate_action(agent, act, (3,))
            else:
                k = int(agent[4:])
                flat[3 + 2 * k : 5 + 2 * k] = validate_action(agent, act, (2,))
        return flat

    def _observations(self) -> dict:
        """Every agent's observation: views of one copy of the team's flat vector."""
        core = self.core
        vec = core.team_observation()
        du = core.batch.du
        uav_vec, ugv_rows = vec[:du], vec[du:].reshape(self.num_ugvs, core.batch.dg)
        if self.config.observation_mode != "image":
            return dict(zip(self.possible_agents, (uav_vec, *ugv_rows), strict=True))
        obs = {"uav": {"image": core.camera_image(), "state": uav_vec}}
        for agent, ugv in zip(self.possible_agents[1:], ugv_rows, strict=True):
            obs[agent] = {"state": ugv}
        return obs

    def _make_infos(self, reward: float, terms: dict) -> dict:
        info = {"reward_terms": terms, "metrics": self.core.metrics}
        self._infos = info
        return dict.fromkeys(self.possible_agents if not self.agents else self.agents, info)

    def state(self) -> np.ndarray:
        """Global ground-truth state: UAV position (3), yaw, then each UGV (x, y, θ)."""
        sim = self.core.sim
        yaw = float(sim.uav.attitude[2])
        return np.concatenate([sim.uav.position, [yaw], sim.ground.poses.ravel()]).astype(
            np.float32
        )

    @property
    def state_space(self) -> spaces.Box:
        if not hasattr(self, "_state_space"):
            n = 4 + 3 * self.num_ugvs
            self._state_space = spaces.Box(-np.inf, np.inf, (n,), dtype=np.float32)
        return self._state_space

    # --- rendering ----------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        if self.core.rng is None:
            raise RuntimeError("render() called before reset(); call reset() first")
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.config, human=self.render_mode == "human")
        frame = self._renderer.draw(self.core)
        if self.render_mode == "rgb_array":
            return frame
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- copying --------------------------------------------------------------------
    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None  # a pygame window cannot be pickled
        return state

    def __deepcopy__(self, memo):
        cls = self.__class__
        new = cls.__new__(cls)
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            setattr(new, k, None if k == "_renderer" else copy.deepcopy(v, memo))
        return new


class UavUgvAECEnv(parallel_to_aec_wrapper):
    """The AEC view of :class:`UavUgvParallelEnv` (PettingZoo's ``parallel_to_aec``),
    checking each action at its own agent's turn.

    PettingZoo's wrapper stores the actions and steps the parallel env when the last
    agent has acted, so a bad action would be refused only then, under another agent's
    turn, and again on every retry. Here ``step(action)`` validates ``action`` for
    ``agent_selection`` first (:func:`validate_action`: ``ValueError``/``TypeError``
    naming the agent); a refused step changes nothing and the same agent acts again.
    """

    def step(self, action):
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            action = validate_action(agent, action, self.action_space(agent).shape)
        super().step(action)
