"""Throughput: single envs, the batched vector env, PPO training, next to mpe2 in one run.

Rows (each measured in a fresh subprocess, which also gives its peak memory):

- mpe2 ``simple_spread_v3`` (N = 4, continuous actions; ``pip install --no-deps mpe2``,
  since its pygame-ce dependency would replace pygame), the reference: measured at the
  start and at the end of the run, and the ratios use the mean of the two;
- the single envs (PettingZoo parallel, Gymnasium) at N ∈ {4, 16, 64}, pymunk backend,
  and at N = 4 with the kinematic backend (N = 64 starts at 7.5–8.5 m, where the team
  fits in the camera's footprint);
- the vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``) at
  B ∈ {1, 64, 1024, 4096} for both ground backends (env-steps per second = B × batched
  steps per second);
- the pymunk vector env's cost against the bare pymunk ``Space.step`` calls it performs
  (B × substeps per frame);
- PPO wall-clock training steps per second with :class:`uavugv_env.rl.vec_env.BatchedVecEnv`
  against SB3's ``DummyVecEnv`` and ``SubprocVecEnv`` of ``gym.make("UavUgv-v0")`` at the
  same number of envs.

Random actions are pre-sampled; episodes reset when they end (their cost is included).
The machine is shared: compare ratios measured in one run, not absolute numbers across
runs.

Usage::

    python benchmarks/throughput.py            # everything (≈10 min)
    python benchmarks/throughput.py --quick    # fewer steps, no B = 4096 pymunk row

Prints a markdown table, then the issue's targets with the measured ratios.
"""

from __future__ import annotations

import importlib.util
import multiprocessing as mp
import resource
import sys
import time

MODE = "known_ids"


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _mpe(seconds: float) -> tuple[float, float]:
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=4, continuous_actions=True, max_cycles=25)
    return _run_parallel(env, seconds), _peak_mb()


def _run_parallel(env, seconds: float) -> float:
    env.reset(seed=0)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(i)
    acts = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(64)]
    for i in range(20):  # warm-up
        if not env.agents:
            env.reset()
        env.step({a: acts[i % 64][a] for a in env.agents})
    steps, t0 = 0, time.perf_counter()
    while steps % 50 or time.perf_counter() - t0 < seconds:
        if not env.agents:
            env.reset()
        env.step({a: acts[steps % 64][a] for a in env.agents})
        steps += 1
    return steps / (time.perf_counter() - t0)


def _single(kind: str, n: int, backend: str, seconds: float) -> tuple[float, float]:
    import gymnasium as gym

    import uavugv_env

    kw = dict(num_ugvs=n, observation_mode=MODE, ground_backend=backend)
    if n > 16:  # a large team starts from higher up, to fit in the camera's footprint
        kw.update(init_height_m=(7.5, 8.5), init_spread=0.8)
    if kind == "parallel":
        return _run_parallel(uavugv_env.parallel_env(**kw), seconds), _peak_mb()
    env = gym.make("UavUgv-v0", **kw)
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(64)]
    for i in range(20):  # warm-up
        _, _, term, trunc, _ = env.step(acts[i % 64])
        if term or trunc:
            env.reset()
    steps, t0 = 0, time.perf_counter()
    while steps % 50 or time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(acts[steps % 64])
        if term or trunc:
            env.reset()
        steps += 1
    return steps / (time.perf_counter() - t0), _peak_mb()


def _vector(b: int, backend: str, seconds: float) -> tuple[float, float]:
    import gymnasium as gym
    import numpy as np

    import uavugv_env  # noqa: F401

    env = gym.make_vec(
        "UavUgv-v0",
        num_envs=b,
        vectorization_mode="vector_entry_point",
        observation_mode=MODE,
        ground_backend=backend,
    )
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [
        rng.uniform(-1, 1, (b, env.single_action_space.shape[0])).astype(np.float32)
        for _ in range(8)
    ]
    for i in range(3):
        env.step(acts[i])
    steps, t0 = 0, time.perf_counter()
    while steps < 3 or time.perf_counter() - t0 < seconds:
        env.step(acts[steps % 8])
        steps += 1
    return b * steps / (time.perf_counter() - t0), _peak_mb()


def _pymunk_cost(b: int, seconds: float) -> tuple[float, float]:
    """(vector-env seconds per step) / (bare Space.step seconds for the same worlds)."""
    import gymnasium as gym
    import numpy as np

    import uavugv_env  # noqa: F401

    env = gym.make_vec(
        "UavUgv-v0", num_envs=b, vectorization_mode="vector_entry_point", observation_mode=MODE
    )
    env.reset(seed=0)
    a = np.zeros((b, env.single_action_space.shape[0]), np.float32)
    worlds = env.ground.worlds
    dt, sub = worlds[0].dt_physics, worlds[0].substeps
    vec_t = bare_t = 0.0
    reps = 0
    while reps < 3 or vec_t + bare_t < seconds:
        t0 = time.perf_counter()
        env.step(a)
        t1 = time.perf_counter()
        for w in worlds:
            for _ in range(sub):
                w.space.step(dt)
        t2 = time.perf_counter()
        vec_t += t1 - t0
        bare_t += t2 - t1
        reps += 1
    return vec_t / bare_t, _peak_mb()


def _ppo(venv_kind: str, n_envs: int, backend: str, total: int) -> tuple[float, float]:
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import uavugv_env  # noqa: F401
    from uavugv_env.rl.vec_env import BatchedVecEnv

    torch.set_num_threads(1)  # as the training scripts: more threads only contend here
    kw = dict(observation_mode=MODE, ground_backend=backend)
    if venv_kind == "batched":
        venv = BatchedVecEnv(n_envs, **kw)
    else:
        fns = [lambda: gym.make("UavUgv-v0", **kw) for _ in range(n_envs)]
        venv = DummyVecEnv(fns) if venv_kind == "dummy" else SubprocVecEnv(fns, "fork")
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=2, seed=0, device="cpu")
    model.learn(n_envs * 128)  # warm-up: one rollout and update
    t0 = time.perf_counter()
    model.learn(total, reset_num_timesteps=False)
    rate = total / (time.perf_counter() - t0)
    venv.close()
    return rate, _peak_mb()


def _worker(queue, fn, args) -> None:
    try:
        queue.put((True, fn(*args)))
    except BaseException as exc:  # reported in the parent
        queue.put((False, repr(exc)))


def _measure(fn, *args):
    """Run one measurement in a fresh process (clean peak memory, no shared caches).

    A plain (non-daemonic) process, so that the SubprocVecEnv row can start its own."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_worker, args=(queue, fn, args))
    proc.start()
    while True:
        try:
            ok, value = queue.get(timeout=5.0)
            break
        except Exception:  # queue.Empty: still measuring, unless the process died
            if not proc.is_alive():
                raise RuntimeError(
                    f"{fn.__name__}{args}: the measuring process died (exit code {proc.exitcode})"
                ) from None
    proc.join()
    if not ok:
        raise RuntimeError(f"{fn.__name__}{args} failed: {value}")
    print(f"  {fn.__name__}{args}: {value[0]:,.2f}", file=sys.stderr, flush=True)
    return value


def main(argv=None) -> None:
    from uavugv_env.cli import OneLineParser, positive_float, positive_int

    parser = OneLineParser(prog=__file__.rsplit("/", 1)[-1], description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=positive_float, default=4.0, help="time per row")
    parser.add_argument("--quick", action="store_true", help="1.5 s rows, skip slow rows")
    parser.add_argument("--no-ppo", action="store_true", help="skip the PPO rows")
    parser.add_argument("--ppo-envs", type=positive_int, default=16, help="envs of the PPO rows")
    args = parser.parse_args(argv)
    sec = 1.5 if args.quick else args.seconds

    rows: list[tuple[str, str, str, float, float]] = []  # name, size, backend, rate, MB
    has_mpe = importlib.util.find_spec("mpe2") is not None
    mpe_start = _measure(_mpe, sec) if has_mpe else None

    for kind in ("parallel", "gym"):
        for n in (4, 16, 64):
            rate, mb = _measure(_single, kind, n, "pymunk", sec)
            rows.append((f"single {kind}", f"N={n}", "pymunk", rate, mb))
        rate, mb = _measure(_single, kind, 4, "kinematic", sec)
        rows.append((f"single {kind}", "N=4", "kinematic", rate, mb))
    for backend in ("pymunk", "kinematic"):
        for b in (1, 64, 1024, 4096):
            if backend == "pymunk" and b == 4096 and args.quick:
                continue
            rate, mb = _measure(_vector, b, backend, sec)
            rows.append(("vector env", f"B={b}, N=4", backend, rate, mb))
    cost, _ = _measure(_pymunk_cost, 64, sec)

    ppo = {}
    if not args.no_ppo:
        total = args.ppo_envs * 128 * (2 if args.quick else 6)
        for kind, backend in (
            ("dummy", "pymunk"),
            ("subproc", "pymunk"),
            ("batched", "pymunk"),
            ("batched", "kinematic"),
        ):
            rate, mb = _measure(_ppo, kind, args.ppo_envs, backend, total)
            ppo[(kind, backend)] = rate
            rows.append((f"PPO train, {kind} VecEnv", f"{args.ppo_envs} envs", backend, rate, mb))

    mpe = None
    if mpe_start is not None:
        mpe_end = _measure(_mpe, sec)
        mpe = 0.5 * (mpe_start[0] + mpe_end[0])
        rows.insert(0, ("mpe2 simple_spread_v3 (parallel)", "N=4", "-", mpe, mpe_start[1]))

    print(f"observation_mode={MODE!r}; env-steps per second; peak RSS of the measuring process\n")
    print("| env | size | ground | steps/s | × mpe2 | peak MB |")
    print("|---|---|---|---:|---:|---:|")
    for name, size, backend, rate, mb in rows:
        ratio = f"{rate / mpe:,.2f}" if mpe else "n/a"
        print(f"| {name} | {size} | {backend} | {rate:,.0f} | {ratio} | {mb:,.0f} |")

    def find(name, size, backend):
        return next((r[3] for r in rows if r[:3] == (name, size, backend)), None)

    print("\n| target | measured | met |")
    print("|---|---:|---|")
    if mpe:
        single = find("single parallel", "N=4", "pymunk")
        print(
            f"| single parallel env, N=4 ≥ 15× mpe2 | {single / mpe:.2f}× | {single / mpe >= 15} |"
        )
        kin = find("vector env", "B=4096, N=4", "kinematic")
        print(
            f"| vector env B=4096 kinematic ≥ 500× mpe2 | {kin / mpe:.0f}× | {kin / mpe >= 500} |"
        )
    print(f"| pymunk vector env (B=64) ≤ 2× its bare pymunk steps | {cost:.2f}× | {cost <= 2} |")
    if ppo:
        for backend in ("pymunk", "kinematic"):
            r = ppo[("batched", backend)] / ppo[("dummy", "pymunk")]
            print(
                f"| PPO with BatchedVecEnv ({backend}) ≥ 2× DummyVecEnv (pymunk), "
                f"{args.ppo_envs} envs | {r:.2f}× | {r >= 2} |"
            )
    if mpe is None:
        print("\n(mpe2 not installed: `pip install --no-deps mpe2` to measure the comparison)")


if __name__ == "__main__":
    main()
