"""The batched vector env: ``gym.make_vec("UavUgv-v0", num_envs=B, vectorization_mode="vector_entry_point")``.

:class:`UavUgvVectorEnv` runs B worlds of :class:`~uavugv_env.envs.gym_env.UavUgvEnv` on
the one env core (:class:`~uavugv_env.envs.core.Core` at B; the single envs are the same
core at B = 1): one call computes the UAVs' motion, sensing (camera detections, sonar,
IMU, encoders and odometry), observations, rewards, metrics and the episodes' ends for all
B worlds. This module adds only the vector API: seeds, reset masks, autoreset and the
vector form of the infos.

Spaces, reward, start and episode end are those of ``UavUgv-v0`` (its docstring and the
parallel env's are the specification); ``single_observation_space`` and
``single_action_space`` are the single env's.

Noise and seeding:

- ``noise="per_env"`` (the default with the pymunk backend): every world has its own
  generator, seeded like a single env (``reset(seed=s)`` seeds world i with ``s + i``, a
  list gives one seed per world) and drawn in the single env's order. World i is then the
  same run as ``gym.make("UavUgv-v0")`` reset with that seed and given the same actions;
- ``noise="batched"`` (the default with the kinematic backend): starts are still drawn
  from each world's generator, but the per-frame sensor noise comes from the batch's
  counter-based stream (:class:`~uavugv_env.sim.batch.BatchNoise`: world i's t-th frame
  of noise is a function of the stream's key, i and t, drawn by compiled kernels over
  numba's threads; the key comes from all the worlds' seeds at a fully seeded reset and
  is kept otherwise): the fast choice at large B.

Autoreset: ``autoreset_mode`` is ``"NextStep"`` (Gymnasium's default; the step after an
episode ends resets that world and returns its first observation with reward 0),
``"SameStep"`` (the ending step resets it at once; the last observation and info are in
``infos["final_obs"]`` / ``infos["final_info"]`` under the masks ``"_final_obs"`` /
``"_final_info"``), or ``"Disabled"`` (reset ended worlds yourself with
``reset(options={"reset_mask": mask})``). ``metadata["autoreset_mode"]`` says which.

Infos are in Gymnasium's vector form: ``infos["metrics"][name]`` and
``infos["reward_terms"][name]`` are (B,) arrays (new ones every step), with the masks
``infos["_metrics"]``, ``infos["_reward_terms"]`` and ``infos[group]["_" + name]``. The
masks of ``step()`` and of a full ``reset()`` are all True and read-only (one array shared
by every key, also in a copy of the env: build a new array to combine them); those of a
``reset()`` with a ``reset_mask`` are new arrays.

Every configuration runs batched: the four observation modes (in ``"image"`` mode the
observation is the single env's ``Dict`` with a batch axis), both UAV models, attitude
drift and both grounds.

>>> import gymnasium as gym
>>> import numpy as np
>>> import uavugv_env
>>> envs = gym.make_vec("UavUgv-v0", num_envs=3, vectorization_mode="vector_entry_point", num_ugvs=2)
>>> obs, infos = envs.reset(seed=0)
>>> obs.shape, infos["metrics"]["ugvs_in_fov"].tolist()
((3, 63), [2, 2, 2])
>>> obs, rew, term, trunc, infos = envs.step(np.zeros((3, 7), np.float32))
>>> rew.shape, envs.metadata["autoreset_mode"].value
((3,), 'NextStep')
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..sim.kernels import clip_unit_finite
from .config import EnvConfig, make_env_config
from .core import Core
from .parallel import check_seed
from .start import draw_starts

__all__ = ["UavUgvVectorEnv"]

NOISE_MODES = ("per_env", "batched")


class UavUgvVectorEnv(VectorEnv):
    """B worlds of ``UavUgv-v0`` in one batched env (module docstring).

    Args:
        num_envs: B, the number of worlds.
        autoreset_mode: ``"NextStep"``, ``"SameStep"`` or ``"Disabled"`` (or the enum).
        noise: ``"per_env"`` or ``"batched"``; ``None`` picks ``"per_env"`` for the
            pymunk backend and ``"batched"`` for the kinematic one.
        render_mode: only ``None`` (render a single env instead).
        config: an :class:`EnvConfig`; keywords as for ``gym.make("UavUgv-v0", ...)``.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        noise: str | None = None,
        render_mode: str | None = None,
        config: EnvConfig | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs={num_envs!r} must be an int >= 1")
        if num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be >= 1")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            allowed = [m.value for m in AutoresetMode]
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is not one of {allowed}") from None
        if render_mode is not None:
            raise ValueError(
                f"render_mode={render_mode!r}: the vector env does not render; render a "
                "single env (gym.make('UavUgv-v0', render_mode=...))"
            )
        cfg = make_env_config(config, **kwargs)
        self.config = cfg
        backend = cfg.sim.world.ground_backend
        if noise is None:
            noise = "per_env" if backend == "pymunk" else "batched"
        if noise not in NOISE_MODES:
            raise ValueError(f"noise={noise!r} is not one of {NOISE_MODES}")
        self.noise = noise
        self.backend = backend
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        b, n = self.num_envs, cfg.num_ugvs
        self.n = n
        self.core = Core(cfg, b, "per_world" if noise == "per_env" else "batched")
        core = self.core
        self.camera = core.camera
        # Spaces: those of the single gym env.
        self.uav_layout = core.uav_layout
        self.ugv_layout = core.ugv_layout
        self._du, self._dg = core.du, core.dg
        # the vector infos' masks of step() and of a full reset(): all True, so one
        # read-only array serves every key (no step's infos can change another's)
        self._all_true = np.ones(b, dtype=bool)
        self._all_true.flags.writeable = False
        self._info_templates = tuple(
            {**dict.fromkeys(arrays), **{"_" + k: self._all_true for k in arrays}}
            for _, arrays in core.info_copies()
        )  # (the values, then their masks)
        self.single_observation_space = core.mode.team_space()
        self.single_action_space = spaces.Box(-1.0, 1.0, (3 + 2 * n,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, b)
        self.action_space = batch_space(self.single_action_space, b)
        self.gens: list[np.random.Generator | None] = [None] * b
        self.terminations = np.zeros(b, dtype=bool)
        self.truncations = np.zeros(b, dtype=bool)
        self._autoreset = np.zeros(b, dtype=bool)
        self._started = False

    def __setstate__(self, state: dict) -> None:
        # a copy or an unpickling makes arrays writeable: the shared masks stay read-only
        self.__dict__.update(state)
        self._all_true.setflags(write=False)

    # --- the core's arrays ----------------------------------------------------------
    @property
    def rewards(self) -> np.ndarray:
        return self.core.rewards

    @property
    def metrics(self) -> dict:
        return self.core.metrics

    @property
    def reward_terms(self) -> dict:
        return self.core.reward_terms

    def _obs(self, index=None):
        """The observations of every world (copies), or of the worlds ``index``."""
        core = self.core
        sel = slice(None) if index is None else index
        if core.images is None:
            return core.obs[sel].copy()
        return {"image": core.images[sel].copy(), "vector": core.obs[sel].copy()}

    # --- reset --------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset every world (or those of ``options["reset_mask"]``); see the module doc."""
        b = self.num_envs
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options={options!r} must be a dict or None")
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        if mask is None:
            index = np.arange(b)
        else:
            mask = np.asarray(mask)
            if mask.shape != (b,) or mask.dtype != np.bool_:
                raise ValueError(
                    f"options['reset_mask'] must be a bool array of shape ({b},); got "
                    f"dtype {mask.dtype} and shape {mask.shape}"
                )
            if not self._started and not mask.all():
                raise ValueError("the first reset() must reset every world (no reset_mask)")
            index = np.flatnonzero(mask)
        # Validate everything (seeds, options, every world's start) before changing any
        # state: the starts are drawn on copies of the generators, which replace them
        # only when every world's start is valid.
        seeds = self._seeds(seed, index)
        gens = []
        for j, i in enumerate(index):
            if seeds[j] is not None or self.gens[i] is None:
                gens.append(seeding.np_random(seeds[j])[0])
            else:
                gens.append(copy.deepcopy(self.gens[i]))
        starts = draw_starts(self.config, self.camera, gens, opts)
        if starts:
            self.core.world.check_reset(
                np.stack([s.uav_position for s in starts]), np.array([s.uav_yaw for s in starts])
            )
        for j, i in enumerate(index):
            self.gens[i] = gens[j]
        every = mask is None or index.shape[0] == self.num_envs
        if every and self.noise == "batched" and all(s is not None for s in seeds):
            # A fully seeded reset reseeds the batch's noise stream; otherwise it goes on.
            self.core.world.seed_batch_noise(seeds)
        self.core.reset_worlds(index, gens, starts)
        self._started = True
        self._autoreset[index] = False
        self.rewards[index] = 0.0
        self.terminations[index] = False
        self.truncations[index] = False
        return self._obs(), self._infos(index if mask is not None else None)

    def _seeds(self, seed, index) -> list:
        k = index.shape[0]
        if seed is None:
            return [None] * k
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            if seed < 0:
                raise ValueError(f"seed={seed!r} must be >= 0")
            return [int(seed) + int(i) for i in index]
        if isinstance(seed, (str, bytes, dict)) or not hasattr(seed, "__iter__"):
            raise ValueError(f"seed={seed!r} must be None, an int >= 0 or one seed per world")
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(
                f"seed has {len(seeds)} entries; expected one per world ({self.num_envs})"
            )
        for i, s in enumerate(seeds):
            try:
                seeds[i] = check_seed(s)
            except ValueError as exc:
                raise ValueError(f"seed[{i}]: {exc}") from None
        return [seeds[int(i)] for i in index]

    def _reset_worlds(self, index) -> None:
        """Reset the worlds ``index`` to starts drawn from their own generators."""
        if index.shape[0] == 0:
            return
        gens = [self.gens[i] for i in index]
        self.core.reset_worlds(index, gens, draw_starts(self.config, self.camera, gens))

    # --- step ---------------------------------------------------------------------
    def step(self, actions):
        """Step every world (module docstring for autoreset); returns batched arrays."""
        if not self._started:
            raise RuntimeError("step() called before reset()")
        a = self._check_actions(actions)
        b = self.num_envs
        resetting = self._autoreset  # (replaced, not written, below)
        any_reset = np.count_nonzero(resetting) > 0
        if any_reset and self.autoreset_mode == AutoresetMode.DISABLED:
            raise RuntimeError(
                f"worlds {np.flatnonzero(resetting).tolist()} have ended; with "
                "autoreset_mode='Disabled' reset them with reset(options={'reset_mask': mask})"
            )
        core = self.core
        # With batched noise the worlds about to be reset step too, one full pass instead
        # of a partial one: the reset overwrites all of their state (their starts come
        # from their own generators, which the step does not touch). The step does take
        # their frame of the batch's streams: the sensor noise's frame counter and, with
        # attitude drift or the quadrotor, the UAVs' draws of the batch's generator, so
        # the other worlds' UAV noise depends on when worlds end (as it depends on the
        # batch anyway; the rollout stays a function of the seeds and actions). Per-env
        # noise keeps them still: their generators must not advance, so that world i
        # stays the single env's run.
        if any_reset and self.noise == "per_env":
            step_index = np.flatnonzero(~resetting)
            core.step(a, step_index)
            term, trunc = core.terminal()
            self.terminations[step_index] = term[step_index]
            self.truncations[step_index] = trunc[step_index]
        else:  # every world steps
            core.step(a, None)
            core.terminal(out=(self.terminations, self.truncations))
        final = None
        same_step = self.autoreset_mode is AutoresetMode.SAME_STEP
        if same_step:
            ended = np.flatnonzero(self.terminations | self.truncations)
            if ended.shape[0]:
                final = (ended, self._obs(ended), self._info_arrays(ended))
                rewards = self.rewards.copy()
                self._reset_worlds(ended)
                self.rewards[:] = rewards
        elif any_reset:
            index = np.flatnonzero(resetting)
            self._reset_worlds(index)
            self.rewards[index] = 0.0
            self.terminations[index] = False
            self.truncations[index] = False
        if not same_step:
            self._autoreset = self.terminations | self.truncations
        infos = self._infos(None)
        if final is not None:
            ended, last_obs, last_info = final
            fo = np.full(b, None, dtype=object)
            for j, i in enumerate(ended):
                fo[i] = (
                    last_obs[j]
                    if not isinstance(last_obs, dict)
                    else {k: v[j] for k, v in last_obs.items()}
                )
            m = np.zeros(b, dtype=bool)
            m[ended] = True
            infos["final_obs"], infos["_final_obs"] = fo, m
            infos["final_info"], infos["_final_info"] = self._spread(last_info, ended), m.copy()
        return (
            self._obs(),
            self.rewards.copy(),
            self.terminations.copy(),
            self.truncations.copy(),
            infos,
        )

    def _check_actions(self, actions) -> np.ndarray:
        shape = (self.num_envs, 3 + 2 * self.n)
        if isinstance(actions, (dict, str, bytes)):
            raise TypeError(
                f"actions must be an array of real numbers of shape {shape}, "
                f"not a {type(actions).__name__}"
            )
        try:
            raw = np.asarray(actions)
        except (TypeError, ValueError) as exc:  # ragged sequences
            raise ValueError(f"actions must be an array of shape {shape}") from exc
        if raw.dtype.kind not in "biuf":
            raise TypeError(
                f"actions must be an array of real numbers of shape {shape} (got dtype {raw.dtype})"
            )
        a = raw.astype(np.float64, order="C")
        if a.shape != shape:
            raise ValueError(f"actions has shape {a.shape}; expected {shape}")
        if not clip_unit_finite(a):
            i, j = (int(v) for v in np.argwhere(~np.isfinite(a))[0])
            raise ValueError(
                f"actions[{i}, {j}] = {a[i, j]!r} is not finite; actions must be finite "
                "numbers in [-1, 1] (no world was stepped)"
            )
        return a  # (a new array)

    # --- infos --------------------------------------------------------------------
    def _info_arrays(self, index) -> dict:
        """The metrics and reward terms of the worlds ``index`` (copies)."""
        return {
            "reward_terms": {k: v[index] for k, v in self.reward_terms.items()},
            "metrics": {k: v[index] for k, v in self.metrics.items()},
        }

    def _spread(self, values: dict, index) -> dict:
        """Vector-info form of per-world values given for the worlds ``index``."""
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[index] = True
        out: dict = {}
        for group, arrays in values.items():
            sub = {}
            for key, v in arrays.items():
                full = np.zeros(self.num_envs, dtype=v.dtype)
                full[index] = v
                sub[key] = full
                sub["_" + key] = mask.copy()
            out[group] = sub
            out["_" + group] = mask.copy()
        return out

    def _infos(self, index) -> dict:
        """Vector-form infos of the worlds ``index`` (``None``: every world)."""
        if index is None:  # every world: new arrays of the values, the read-only masks
            (g0, terms), (g1, metrics) = self.core.info_copies(self._info_templates)
            mask = self._all_true
            return {g0: terms, "_" + g0: mask, g1: metrics, "_" + g1: mask}
        return self._spread(self._info_arrays(index), index)

    # --- multi-agent views ----------------------------------------------------------
    def split_observations(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The agents' observations in a (B, ·) batch of observations (views, no copy).

        Returns ``(uav, ugv)``: ``uav`` (B, d_uav) is the parallel env's ``"uav"``
        observation of each world, ``ugv`` (B, N, d_ugv) its ``"ugv_k"`` observations
        (the flat vector is the agents' vectors in ``possible_agents`` order).
        """
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.single_observation_space.shape[0]:
            raise ValueError(
                f"obs has shape {obs.shape}; expected (B, {self.single_observation_space.shape[0]})"
            )
        return obs[:, : self._du], obs[:, self._du :].reshape(obs.shape[0], self.n, self._dg)

    def state(self) -> np.ndarray:
        """(B, 4 + 3N) float32 global states, the parallel env's ``state()`` of each world:
        UAV position (3), yaw, then each UGV's (x, y, θ). After a step that ended a world
        (autoreset ``"NextStep"``) it is that world's final state until the next step."""
        return self.core.state()

    def render(self):
        """The vector env does not render (``render_mode`` is None): warns, returns None."""
        import gymnasium

        gymnasium.logger.warn(
            "UavUgvVectorEnv does not render; render a single env (gym.make('UavUgv-v0', "
            "render_mode='rgb_array'))"
        )
        return None

    def close_extras(self, **kwargs: Any) -> None:
        self.core = None
