"""Soak test: a long run of random actions with autoresets in every mode; RSS, NaN, exceptions.

Runs ``--steps`` environment steps in total (1e6 by default), split across rows that
cover the observation modes (known_ids, anonymous, estimated, image), both ground
backends (pymunk, kinematic) and the batched vector env, each with uniformly random
actions in [-1, 1], random obstacles, misses and clutter, and short episodes (so the
run crosses many resets; the vector env autoresets). For a vector row one step is one
world-step (a call steps B worlds).

The budget is split by the weights in :data:`ROWS` (the share of ``--steps`` a row gets):
the fast rows (known ids and anonymous, the vector env) get most of it, the slow ones
(``estimated`` runs the particle filter, ``image`` renders every frame) 2.5 % each, so
that every row runs for a comparable time. A row gets at least one step.

Each row counts:

- non-finite values (NaN or ±inf) in observations, rewards and ``state()``: every step;
- exceptions raised by ``reset`` or ``step``: caught, counted (the first message is
  printed), and the env is reset;
- resident memory (RSS, from ``/proc/self/statm``) after each round, in one process.

The rows are interleaved: the run is ``--samples`` - 1 rounds, and in each round every row
advances by its share of the round (all envs stay alive), so the RSS columns are the
memory of the whole process over time, and a run stopped early still covers every mode
(each round prints a progress line).

Two tables are printed: one line per row (steps, episodes, NaN counts, exceptions, RSS at
the start and end of the run, time), and RSS over time (MB after each round).

    python benchmarks/soak.py                      # the full 1e6 steps (about 40 CPU-minutes)
    python benchmarks/soak.py --steps 2000         # a smoke run
    python benchmarks/soak.py --rows known_ids/pymunk vector/kinematic --steps 50000
"""

from __future__ import annotations

import os
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uavugv_env.cli import OneLineParser, UsageError, positive_int

#: name → (share of the budget, env kwargs). ``vector/...`` rows use the batched vector
#: env with :data:`VECTOR_WORLDS` worlds.
ROWS: dict[str, tuple[float, dict]] = {
    "known_ids/pymunk": (0.15, dict(observation_mode="known_ids", ground_backend="pymunk")),
    "known_ids/kinematic": (0.15, dict(observation_mode="known_ids", ground_backend="kinematic")),
    "anonymous/pymunk": (0.125, dict(observation_mode="anonymous", ground_backend="pymunk")),
    "anonymous/kinematic": (
        0.125,
        dict(observation_mode="anonymous", ground_backend="kinematic"),
    ),
    "estimated/pymunk": (0.025, dict(observation_mode="estimated", ground_backend="pymunk")),
    "image/kinematic": (0.025, dict(observation_mode="image", ground_backend="kinematic")),
    "vector/kinematic": (0.30, dict(observation_mode="anonymous", ground_backend="kinematic")),
    "vector/pymunk": (0.10, dict(observation_mode="known_ids", ground_backend="pymunk")),
}
VECTOR_WORLDS = 8
#: Settings common to every row: short episodes, obstacles, misses and clutter.
COMMON = dict(
    num_ugvs=4, max_cycles=150, num_random_obstacles=2, detection_prob=0.9, clutter_rate=1.0
)


def rss_mb() -> float:
    """Current resident set size (MB); the peak if ``/proc`` is not available."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@dataclass
class RowResult:
    name: str
    steps: int = 0
    episodes: int = 0
    nan_obs: int = 0
    nan_reward: int = 0
    nan_state: int = 0
    exceptions: int = 0
    first_exception: str = ""
    rss: list[float] = field(default_factory=list)
    seconds: float = 0.0


def _finite(x) -> bool:
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    return bool(np.all(np.isfinite(np.asarray(x, dtype=float))))


class ParallelRow:
    """One parallel-env row, advanced in chunks (:meth:`advance`)."""

    def __init__(self, name: str, kwargs: dict, seed: int) -> None:
        import uavugv_env

        self.res = RowResult(name)
        self.rng = np.random.default_rng(seed)
        self.env = uavugv_env.parallel_env(**COMMON, **kwargs)
        self.obs = None

    def advance(self, steps: int) -> None:
        res, rng, env = self.res, self.rng, self.env
        t0 = time.perf_counter()
        for _ in range(steps):
            try:
                if self.obs is None or not env.agents:
                    self.obs, _ = env.reset(seed=int(rng.integers(2**31)))
                    res.episodes += 1
                actions = {
                    a: rng.uniform(-1.0, 1.0, env.action_space(a).shape).astype(np.float32)
                    for a in env.agents
                }
                self.obs, rewards, _, _, _ = env.step(actions)
                res.nan_obs += not _finite(self.obs)
                res.nan_reward += not _finite(rewards)
                res.nan_state += not _finite(env.state())
            except Exception as exc:  # noqa: BLE001 - counted and reported, then reset
                res.exceptions += 1
                res.first_exception = res.first_exception or f"{type(exc).__name__}: {exc}"
                self.obs = None
            res.steps += 1
        res.seconds += time.perf_counter() - t0

    def close(self) -> None:
        self.env.close()


class VectorRow:
    """One batched-vector-env row of :data:`VECTOR_WORLDS` worlds (NextStep autoreset);
    :meth:`advance` counts world-steps (rounded up to whole calls)."""

    def __init__(self, name: str, kwargs: dict, seed: int) -> None:
        import gymnasium as gym

        import uavugv_env  # noqa: F401 - registers UavUgv-v0

        self.res = RowResult(name)
        self.rng = np.random.default_rng(seed)
        self.envs = gym.make_vec(
            "UavUgv-v0",
            num_envs=VECTOR_WORLDS,
            vectorization_mode="vector_entry_point",
            **COMMON,
            **kwargs,
        )
        self.envs.reset(seed=int(self.rng.integers(2**31)))
        self.res.episodes = VECTOR_WORLDS

    def advance(self, steps: int) -> None:
        res, rng, envs, b = self.res, self.rng, self.envs, VECTOR_WORLDS
        t0 = time.perf_counter()
        for _ in range(-(-steps // b)):
            try:
                action = rng.uniform(-1.0, 1.0, envs.action_space.shape).astype(np.float32)
                obs, rewards, term, trunc, _ = envs.step(action)
                res.episodes += int(np.sum(term | trunc))
                res.nan_obs += int(np.sum(~np.all(np.isfinite(obs), axis=1)))
                res.nan_reward += int(np.sum(~np.isfinite(rewards)))
            except Exception as exc:  # noqa: BLE001 - counted and reported, then reset
                res.exceptions += 1
                res.first_exception = res.first_exception or f"{type(exc).__name__}: {exc}"
                envs.reset(seed=int(rng.integers(2**31)))
            res.steps += b
        res.seconds += time.perf_counter() - t0

    def close(self) -> None:
        self.envs.close()


def split_budget(total: int, names: list[str]) -> dict[str, int]:
    """Steps per row: ``total`` shared by the rows' weights (renormalised over ``names``),
    at least one each."""
    weights = np.array([ROWS[n][0] for n in names])
    shares = weights / weights.sum()
    return {n: max(1, int(round(total * s))) for n, s in zip(names, shares, strict=True)}


def format_tables(results: list[RowResult]) -> str:
    lines = [
        "| row | steps | episodes | non-finite obs | non-finite rewards | non-finite state "
        "| exceptions | RSS start MB | RSS end MB | steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        rate = r.steps / r.seconds if r.seconds > 0 else float("nan")
        lines.append(
            f"| {r.name} | {r.steps} | {r.episodes} | {r.nan_obs} | {r.nan_reward} | "
            f"{r.nan_state} | {r.exceptions} | {r.rss[0]:.1f} | {r.rss[-1]:.1f} | {rate:.0f} |"
        )
    total = RowResult("total")
    for r in results:
        for key in ("steps", "episodes", "nan_obs", "nan_reward", "nan_state", "exceptions"):
            setattr(total, key, getattr(total, key) + getattr(r, key))
    lines.append(
        f"| **total** | {total.steps} | {total.episodes} | {total.nan_obs} | "
        f"{total.nan_reward} | {total.nan_state} | {total.exceptions} | "
        f"{results[0].rss[0]:.1f} | {results[-1].rss[-1]:.1f} | |"
    )
    samples = max(len(r.rss) for r in results)
    lines += ["", "RSS over time (MB, process, after each row's share of each round):", ""]
    head = " | ".join(f"{round(100 * i / max(samples - 1, 1))} %" for i in range(samples))
    lines += [f"| row | {head} |", "|---|" + "---|" * samples]
    for r in results:
        lines.append(f"| {r.name} | " + " | ".join(f"{v:.1f}" for v in r.rss) + " |")
    for r in results:
        if r.first_exception:
            lines.append(f"first exception in {r.name}: {r.first_exception}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[RowResult]:
    parser = OneLineParser(prog=Path(__file__).name, description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=positive_int, default=1_000_000, help="total steps across the rows"
    )
    parser.add_argument(
        "--rows", nargs="+", default=list(ROWS), help=f"rows to run (default: all of {list(ROWS)})"
    )
    parser.add_argument(
        "--samples", type=positive_int, default=11, help="RSS sample points (rounds + 1)"
    )
    parser.add_argument("--seed", type=positive_int, default=1, help="seed of the actions")
    args = parser.parse_args(argv)
    unknown = [n for n in args.rows if n not in ROWS]
    if unknown:
        parser.error(str(UsageError(f"--rows {unknown} not among {list(ROWS)}")))
    budget = split_budget(args.steps, args.rows)
    rounds = max(args.samples - 1, 1)
    print(f"soak: {args.steps} steps over {len(args.rows)} rows in {rounds} rounds: {budget}")
    rows = []
    for i, name in enumerate(args.rows):
        kind = VectorRow if name.startswith("vector/") else ParallelRow
        rows.append(kind(name, ROWS[name][1], args.seed + i))
        rows[-1].res.rss.append(rss_mb())
    t0 = time.perf_counter()
    for k in range(rounds):  # every row advances a share in each round
        for row in rows:
            target = -(-budget[row.res.name] * (k + 1) // rounds)
            row.advance(max(0, target - row.res.steps))
            row.res.rss.append(rss_mb())
        done = sum(r.res.steps for r in rows)
        bad = sum(r.res.nan_obs + r.res.nan_reward + r.res.nan_state for r in rows)
        errors = sum(r.res.exceptions for r in rows)
        print(
            f"  round {k + 1}/{rounds}: {done} steps, {time.perf_counter() - t0:.0f} s, "
            f"RSS {rss_mb():.1f} MB, non-finite {bad}, exceptions {errors}",
            flush=True,
        )
    for row in rows:
        row.close()
    results = [row.res for row in rows]
    print(format_tables(results))
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
