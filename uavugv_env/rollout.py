"""Run policies in the parallel env and summarize the metrics (used by ``uavugv rollout``).

:func:`rollout` plays K episodes of one policy and returns per-step metric traces;
:func:`summarize` turns them into a table of means; :func:`write_video` saves frames with
imageio (``render`` extra) as MP4 or GIF, chosen by the file suffix.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._optional import import_optional
from .envs import UavUgvParallelEnv
from .policies import AnalyticPolicy, RandomPolicy

__all__ = ["EpisodeResult", "make_policy", "rollout", "summarize", "write_video"]

POLICIES = ("analytic", "analytic1", "analytic2", "random")


@dataclass
class EpisodeResult:
    """One episode: the team return, its length and the per-step metric traces."""

    seed: int
    episode_return: float = 0.0
    length: int = 0
    terminated: bool = False
    metrics: dict[str, list] = field(default_factory=dict)

    def mean(self, key: str) -> float:
        return float(np.mean(self.metrics[key])) if self.metrics.get(key) else float("nan")


def make_policy(name: str, env: UavUgvParallelEnv, seed: int | None = None, **gains):
    """``"analytic"`` (Scheme 1 in anonymous mode, Scheme 2 with identities), ``"analytic1"``,
    ``"analytic2"`` or ``"random"``."""
    if name == "random":
        return RandomPolicy(env, seed=seed)
    if name in ("analytic", "analytic1", "analytic2"):
        scheme = {"analytic1": 1, "analytic2": 2}.get(name)
        if scheme is None:
            scheme = 2 if env.config.observation_mode in ("known_ids", "estimated") else 1
        return AnalyticPolicy(env, scheme=scheme, **gains)
    raise ValueError(f"policy={name!r} is not one of {POLICIES}")


def rollout(
    env: UavUgvParallelEnv,
    policy,
    seeds: Iterable[int],
    frames: list | None = None,
    on_step: Callable[[], None] | None = None,
) -> list[EpisodeResult]:
    """Play one episode per seed; append rendered frames to ``frames`` if given."""
    results = []
    for seed in seeds:
        obs, infos = env.reset(seed=int(seed))
        if hasattr(policy, "reset"):
            policy.reset()
        res = EpisodeResult(seed=int(seed))
        if frames is not None:
            frames.append(env.render())
        while env.agents:
            actions = policy.act(obs)
            obs, rewards, terms, truncs, infos = env.step(actions)
            info = next(iter(infos.values()))
            res.episode_return += float(next(iter(rewards.values())))
            res.length += 1
            res.terminated = res.terminated or any(terms.values())
            for key, value in info["metrics"].items():
                res.metrics.setdefault(key, []).append(value)
            if frames is not None:
                frames.append(env.render())
            if on_step is not None:
                on_step()
        results.append(res)
    return results


def summarize(results: list[EpisodeResult]) -> dict[str, float]:
    """Means over episodes of the per-episode means, and the fractions that matter.

    Raises ``ValueError`` for no episodes, or an episode of no steps (nothing to average).
    """
    if not results:
        raise ValueError("summarize() needs at least one episode; got none")
    for r in results:
        if r.length == 0:
            raise ValueError(f"episode with seed {r.seed} has no steps")
    out = {
        "episodes": len(results),
        "return": float(np.mean([r.episode_return for r in results])),
        "length": float(np.mean([r.length for r in results])),
        "terminated_frac": float(np.mean([r.terminated for r in results])),
    }
    for key in ("centroid_error_px", "variance_error_px2", "formation_error_m2", "ugvs_in_fov"):
        out[key] = float(np.mean([r.mean(key) for r in results]))
    out["all_in_view_frac"] = float(
        np.mean(
            [
                np.mean(np.array(r.metrics["ugvs_in_fov"]) == r.metrics["num_ugvs"][0])
                for r in results
            ]
        )
    )
    out["collisions"] = float(np.mean([np.sum(r.metrics["collisions"]) for r in results]))
    return out


def write_video(path, frames: list, fps: int = 30) -> Path:
    """Write RGB frames to ``path`` (``.mp4`` via imageio-ffmpeg, ``.gif`` otherwise)."""
    iio = import_optional("imageio.v2", "render")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix.lower() == ".gif":
        iio.mimsave(p, [f[::2, ::2] for f in frames], duration=1000.0 / fps, loop=0)
    else:
        import_optional("imageio_ffmpeg", "render")
        iio.mimsave(p, frames, fps=fps, macro_block_size=1)
    return p
