"""Fixed-seed evaluation of team policies on the parallel env, with 95 % intervals.

A *team policy* has ``reset(seed)`` (called at every episode start) and
``act(obs_dict) -> actions_dict`` over the parallel env's observations. Adapters:

- :func:`library_policy` — ``"analytic1"``, ``"analytic2"``, ``"random"`` (the package's
  :class:`~uavugv_env.policies.AnalyticPolicy` / ``RandomPolicy``; random is reseeded
  from the episode seed, so every policy is reproducible per seed) and ``"zero"``
  (:class:`ZeroPolicy`, every action zero: the do-nothing reference);
- :class:`SB3TeamPolicy` — an SB3 model trained on ``UavUgv-v0``, or the SB3 policy
  :mod:`uavugv_env.rl.checkpoints` rebuilds from a safe checkpoint (it flattens the
  parallel observations exactly as the gym env does);
- :class:`SharedTeamPolicy` — a shared UGV model plus a UAV controller.

:func:`run_episodes` plays one episode per seed and returns per-episode values of
:data:`METRICS`; :func:`summarize` gives mean and 95 % Student-t interval over episodes;
:class:`PeriodicEvaluator` is what the training scripts call every ``eval_every`` steps
(CSV + TensorBoard + best checkpoint bookkeeping).
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from ..envs import UavUgvParallelEnv
from ..policies import AnalyticPolicy, RandomPolicy
from .shared import make_uav_controller, ugv_matrix

__all__ = [
    "METRICS",
    "EpisodeStats",
    "PeriodicEvaluator",
    "SB3TeamPolicy",
    "SharedTeamPolicy",
    "ZeroPolicy",
    "library_policy",
    "mean_ci",
    "run_episodes",
    "summarize",
]

#: Per-episode values reported by :func:`run_episodes` (name → meaning).
METRICS = {
    "centroid_error_px": "mean |σ − σ_d| over the episode (px)",
    "variance_error_px2": "mean |γ − γ_d| (px²)",
    "formation_error_m2": "mean RMS formation error (m²)",
    "all_in_view_frac": "fraction of steps with every UGV in the image",
    "collisions": "contacts begun during the episode",
    "control_effort": "mean over steps of the mean squared action (all agents)",
    "episode_return": "team return",
    "decision_time_ms": "mean wall time of one act() call (ms)",
}

#: Per-step traces kept when ``traces=True``.
TRACE_KEYS = ("centroid_error_px", "variance_error_px2", "formation_error_m2", "ugvs_in_fov")


@dataclass
class EpisodeStats:
    """One evaluation episode: its seed, length, per-episode values and optional traces."""

    seed: int
    length: int
    terminated: bool
    values: dict[str, float]
    traces: dict[str, np.ndarray] = field(default_factory=dict)


def run_episodes(env: UavUgvParallelEnv, policy, seeds, traces: bool = False) -> list[EpisodeStats]:
    """Play one episode of ``policy`` per seed (``env.reset(seed=s)``, ``policy.reset(s)``)."""
    out = []
    n_entries = 3 + 2 * env.num_ugvs
    for seed in seeds:
        seed = int(seed)
        obs, _ = env.reset(seed=seed)
        policy.reset(seed)
        ret = effort = decide = 0.0
        length, terminated = 0, False
        in_view = collisions = 0
        sums = dict.fromkeys(TRACE_KEYS, 0.0)
        trace: dict[str, list] = {k: [] for k in TRACE_KEYS}
        while env.agents:
            t0 = time.perf_counter()
            actions = policy.act(obs)
            decide += time.perf_counter() - t0
            effort += sum(float(np.sum(np.clip(a, -1, 1) ** 2)) for a in actions.values())
            obs, rewards, terms, _, infos = env.step(actions)
            m = infos["uav"]["metrics"]
            ret += float(rewards["uav"])
            terminated = terminated or bool(terms["uav"])
            length += 1
            in_view += int(m["ugvs_in_fov"] == m["num_ugvs"])
            collisions += int(m["collisions"])
            for k in TRACE_KEYS:
                sums[k] += float(m[k])
                if traces:
                    trace[k].append(float(m[k]))
        values = {
            "centroid_error_px": sums["centroid_error_px"] / length,
            "variance_error_px2": sums["variance_error_px2"] / length,
            "formation_error_m2": sums["formation_error_m2"] / length,
            "all_in_view_frac": in_view / length,
            "collisions": float(collisions),
            "control_effort": effort / (length * n_entries),
            "episode_return": ret,
            "decision_time_ms": 1e3 * decide / length,
        }
        tr = {k: np.asarray(v) for k, v in trace.items()} if traces else {}
        out.append(EpisodeStats(seed, length, terminated, values, tr))
    return out


def mean_ci(values, confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): Student-t interval of the mean (low = high = mean for one value)."""
    x = np.asarray(values, dtype=float)
    mean = float(np.mean(x))
    if x.size < 2:
        return mean, mean, mean
    half = float(stats.t.ppf(0.5 + confidence / 2, x.size - 1) * stats.sem(x))
    if not math.isfinite(half):
        half = 0.0
    return mean, mean - half, mean + half


def summarize(episodes: list[EpisodeStats]) -> dict[str, tuple[float, float, float]]:
    """Metric → (mean, low, high) over episodes (95 % interval), plus ``length``."""
    out = {k: mean_ci([e.values[k] for e in episodes]) for k in METRICS}
    out["length"] = mean_ci([e.length for e in episodes])
    return out


# --- team-policy adapters ---------------------------------------------------------------
class _Library:
    """A package policy; a random one is rebuilt from each episode's seed."""

    def __init__(self, make, reseed: bool) -> None:
        self._make = make
        self._reseed = reseed
        self.policy = make(None)

    def reset(self, seed: int | None = None) -> None:
        if self._reseed:
            self.policy = self._make(seed)
        elif hasattr(self.policy, "reset"):
            self.policy.reset()

    def act(self, obs: dict) -> dict:
        return self.policy.act(obs)


class ZeroPolicy:
    """Every action zero: the UAV hovers where it starts and the UGVs stand still.

    The do-nothing reference: every UGV starts in view, so it keeps them all in view and
    its errors are those of the starting configuration.
    """

    def __init__(self, env: UavUgvParallelEnv) -> None:
        self.env = env

    def act(self, obs: dict) -> dict:
        return {a: np.zeros(self.env.action_space(a).shape, np.float32) for a in self.env.agents}


LIBRARY_POLICIES = ("analytic1", "analytic2", "random", "zero")


def library_policy(name: str, env: UavUgvParallelEnv):
    """``"analytic1"``, ``"analytic2"`` (Scheme 1/2, :class:`AnalyticPolicy`), ``"random"``
    or ``"zero"`` (:class:`ZeroPolicy`)."""
    if name == "random":
        return _Library(lambda seed: RandomPolicy(env, seed=seed), reseed=True)
    if name in ("analytic1", "analytic2"):
        scheme = int(name[-1])
        return _Library(lambda seed: AnalyticPolicy(env, scheme=scheme), reseed=False)
    if name == "zero":
        return _Library(lambda seed: ZeroPolicy(env), reseed=False)
    raise ValueError(f"policy {name!r} is not one of {LIBRARY_POLICIES}")


class SB3TeamPolicy:
    """An SB3 model (or policy) of ``UavUgv-v0`` acting on the parallel env's observations.

    ``model`` is anything with SB3's ``predict(obs, deterministic=...)``: a PPO/SAC
    model, or the ``BasePolicy`` that :func:`~uavugv_env.rl.checkpoints.load_checkpoint`
    rebuilds from tensors and JSON (the same actions).

    The flat vector is the agents' vectors in ``possible_agents`` order (the UAV's
    ``state`` in image mode, with the image under ``"image"``), as ``UavUgvEnv`` builds it.
    """

    def __init__(self, model, env: UavUgvParallelEnv, deterministic: bool = True) -> None:
        self.model = model
        self.agents = list(env.possible_agents)
        self.image = env.config.observation_mode == "image"
        self.deterministic = deterministic

    def reset(self, seed: int | None = None) -> None:
        pass

    def flatten(self, obs: dict):
        vecs = [obs[a]["state"] if self.image else obs[a] for a in self.agents]
        vec = np.concatenate(vecs).astype(np.float32)
        if self.image:
            return {"image": obs["uav"]["image"], "vector": vec}
        return vec

    def act(self, obs: dict) -> dict:
        action, _ = self.model.predict(self.flatten(obs), deterministic=self.deterministic)
        a = np.asarray(action, np.float32)
        out = {"uav": a[:3]}
        for k in range(len(self.agents) - 1):
            out[f"ugv_{k}"] = a[3 + 2 * k : 5 + 2 * k]
        return out


class SharedTeamPolicy:
    """One shared UGV model for every UGV plus a UAV controller (see ``rl.shared``).

    Args:
        ugv_model: SB3 model over the (N, d) UGV rows (:func:`~uavugv_env.rl.shared.ugv_matrix`).
        uav: ``"analytic1"``, ``"hover"`` or an SB3 model of the UAV's observation.
        env: the parallel env evaluated on.
        agent_id: the UGV rows carry a one-hot id.
    """

    def __init__(self, ugv_model, uav, env: UavUgvParallelEnv, agent_id: bool = False) -> None:
        self.ugv_model = ugv_model
        self.uav = make_uav_controller(uav, env)
        self.n = env.num_ugvs
        self.agent_id = agent_id

    def reset(self, seed: int | None = None) -> None:
        self.uav.reset(seed)

    def act(self, obs: dict) -> dict:
        rows = ugv_matrix(obs, self.n, self.agent_id)
        ugv, _ = self.ugv_model.predict(rows, deterministic=True)
        out = {"uav": self.uav(obs)}
        for k in range(self.n):
            out[f"ugv_{k}"] = np.asarray(ugv[k], np.float32)
        return out


# --- periodic evaluation during training ------------------------------------------------
class PeriodicEvaluator:
    """Evaluate on fixed seeds, append a CSV row, log to TensorBoard, track the best.

    ``eval.csv`` in ``out_dir`` gets one row per evaluation: ``timesteps`` (environment
    steps), ``wall_s``, the mean of every metric in :data:`METRICS`, ``length`` and
    ``score`` (this is the file ``benchmarks/learned_vs_analytic.py`` plots training
    curves from). The score is the training objective, the episode return minus the
    termination penalty (:mod:`uavugv_env.rl.wrappers`):
    ``return − c · (max_cycles − length)`` for an episode that terminated early, the
    return otherwise; the best evaluation is the highest mean score. (Ranking by the
    env's return alone would favour policies that lose the team early.)

    Args:
        env_kwargs: the parallel env's keyword arguments (one env is built here).
        seeds: the evaluation seeds.
        out_dir: where ``eval.csv`` is written.
        termination_penalty: c, the cost per remaining step of an early termination.
        best_score: best mean score so far (default: the best in an existing
            ``eval.csv``, so a resumed run keeps its best checkpoint).
    """

    def __init__(
        self,
        env_kwargs: dict,
        seeds,
        out_dir,
        termination_penalty: float = 0.0,
        best_score: float = -math.inf,
    ) -> None:
        self.env = UavUgvParallelEnv(**env_kwargs)
        self.seeds = [int(s) for s in seeds]
        self.path = Path(out_dir) / "eval.csv"
        self.penalty = float(termination_penalty)
        self.t0 = time.time()
        self.fields = ["timesteps", "wall_s", *METRICS, "length", "score"]
        old = []
        if self.path.exists():  # resuming: keep the file's columns and the best so far
            with self.path.open() as f:
                reader = csv.DictReader(f)
                old = list(reader)
                self.fields = list(reader.fieldnames or self.fields)
        if best_score == -math.inf:
            key = "score" if old and "score" in old[0] else "episode_return"
            best_score = max((float(r[key]) for r in old), default=-math.inf)
        self.best_score = best_score

    def score(self, episode: EpisodeStats) -> float:
        """The episode's return minus the termination penalty (class docstring)."""
        ret = episode.values["episode_return"]
        if not episode.terminated:
            return ret
        return ret - self.penalty * max(self.env.max_cycles - episode.length, 0)

    def __call__(self, policy, timesteps: int, log=None) -> tuple[dict, bool]:
        """Evaluate ``policy``; return (metric → mean, whether it is the best so far).

        ``log(name, value)`` is called for each metric (e.g. an SB3 logger's ``record``).
        """
        episodes = run_episodes(self.env, policy, self.seeds)
        summary = summarize(episodes)
        means = {k: summary[k][0] for k in METRICS}
        means["length"] = summary["length"][0]
        means["score"] = float(np.mean([self.score(e) for e in episodes]))
        row = {"timesteps": int(timesteps), "wall_s": round(time.time() - self.t0, 3), **means}
        new = not self.path.exists()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)
        if log is not None:
            for k, v in means.items():
                log(f"eval/{k}", v)
        is_best = means["score"] > self.best_score
        if is_best:
            self.best_score = means["score"]
        return means, is_best
