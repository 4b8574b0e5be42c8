"""Throughput: single envs, the batched vector env, training, next to mpe2 and VMAS in one run.

Rows (each measured in a fresh subprocess, which also gives its peak memory):

- mpe2 ``simple_spread`` (N = 4, continuous actions; ``simple_spread_v4`` since mpe2
  1.2.0, ``simple_spread_v3`` before; ``pip install --no-deps mpe2``, since its pygame-ce
  dependency would replace pygame), the reference: measured at the start and at the end
  of the run, and the ratios use the mean of the two;
- VMAS ``simple_spread`` (N = 4, continuous actions, 25-step episodes, CPU, torch threads
  = the machine's cores, the comparison; and with 1 thread, since on a loaded machine
  torch's intra-op threads can cost more than they give; ``pip install --no-deps vmas gym
  gym-notices six``, so that pip leaves the installed torch alone) at B ∈ {1, 64, 1024,
  4096}; the "× VMAS" column is against the threads = cores row of the same B;
- the single envs (PettingZoo parallel, Gymnasium) at N ∈ {4, 16, 64}, pymunk backend,
  and at N = 4 with the kinematic backend (N = 64 starts at 7.5–8.5 m, where the team
  fits in the camera's footprint);
- the vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``) for every
  observation mode at B ∈ {1, 64, 1024, 4096} with both ground backends (``estimated`` at
  B ∈ {1, 64, 256} and ``image`` at B ∈ {1, 64, 256, 1024}, their heaviest per-world work),
  its compiled kernels on one thread (the default); and at B ∈ {1024, 4096} (anonymous,
  kinematic ground) on threads = cores (``uavugv_env.sim.set_num_threads``), the setting
  of the VMAS comparison;
- the pymunk vector env's cost against the bare pymunk ``Space.step`` calls it performs
  (B × substeps per frame);
- training, env-steps per second end to end (collection and updates): SB3 PPO with
  :class:`uavugv_env.rl.vec_env.BatchedVecEnv` against SB3's ``DummyVecEnv`` and
  ``SubprocVecEnv`` of ``gym.make("UavUgv-v0")`` at 16 envs, next to
  ``baselines/train_fast.py`` (PPO) at the same settings; then, at B = 1024 worlds
  (anonymous, kinematic ground), SB3 PPO over ``BatchedVecEnv`` and ``train_fast.py``'s
  PPO, IPPO and MAPPO at the same settings (rollout 32 steps, 2 epochs of 4 minibatches,
  two hidden layers of 64), and ``train_fast.py``'s PPO at its defaults (4 epochs of 32
  minibatches: the settings that learn, 16× the gradient steps). The rate per CPU-second (the measuring process's CPU time) is
  given too: on a loaded machine it is the steadier figure.

With ``--targets-only`` each round also measures mpe2 and the single envs of the targets
(the parallel env on both grounds, the gym env and the vector env at B = 1, all at N =
4) interleaved in one process: blocks of 400 steps of each env in turn, so that all of
them meet the same changes of the host's speed (:func:`_interleaved`); the targets are
given from these and from the separate rows.

Warm-up (building the env, the first reset and the first steps; the first rollout and
update for the trainers) is excluded from every rate and reported in its own column.
Random actions are pre-sampled; episodes reset when they end (their cost is included).
The machine is shared: compare ratios measured in one run, not absolute numbers across
runs; the load average is printed with the table.

Usage::

    python benchmarks/throughput.py            # everything (≈15 min)
    python benchmarks/throughput.py --quick    # fewer steps, no B = 4096 pymunk row
    python benchmarks/throughput.py --targets-only  # only the rows of issue 13's targets
    python benchmarks/throughput.py --targets-only --repeats 5  # 5 rounds: each target's
                                                    # ratio per round, median, min, max
    python benchmarks/throughput.py --estimated-only  # the estimated rows, compiled vs
                                                      # reference filter (≈1 min)

Prints a markdown table, then the issue's targets with the measured ratios.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import multiprocessing as mp
import os
import resource
import statistics
import sys
import time
from pathlib import Path

MODE = "known_ids"
ROOT = Path(__file__).resolve().parents[1]
SIZES = (1, 64, 1024, 4096)
#: Every mode runs batched (one core for one world and for B worlds).
BATCHED_MODES = ("known_ids", "anonymous", "estimated", "image")
#: Batch sizes of the modes whose per-world work is heaviest (B = 256: the issue's target).
MODE_SIZES = {"estimated": (1, 64, 256), "image": (1, 64, 256, 1024)}
#: The vector rows of ``--targets-only`` (batch size, mode).
MODE_VEC = "vector_entry_point"
TARGET_ROWS = {(1, MODE), (4096, "anonymous"), (256, "estimated"), (256, "image")}
#: Random actions (or action batches) each of our rows cycles through.
ACTION_CYCLE = 64


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def mpe_spread():
    """mpe2's simple_spread module (``simple_spread_v4`` since mpe2 1.2.0, ``_v3`` before)
    and its name, or ``(None, None)`` without mpe2."""
    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            spec = importlib.util.find_spec(f"mpe2.{name}")
        except ModuleNotFoundError:  # no mpe2 at all
            return None, None
        if spec is not None:
            return importlib.import_module(f"mpe2.{name}"), name
    return None, None


def _mpe(seconds: float) -> tuple[float, float]:
    module, _ = mpe_spread()
    env = module.parallel_env(N=4, continuous_actions=True, max_cycles=25)
    return _run_parallel(env, seconds), _peak_mb()


def _vmas(b: int, seconds: float, threads: int | None = None) -> tuple[float, float, float]:
    """VMAS simple_spread, B worlds on the CPU with ``threads`` torch threads (default: the
    machine's cores): (env-steps/s, peak MB, warm-up s)."""
    import torch
    import vmas

    torch.set_num_threads(threads or os.cpu_count() or 1)
    t0 = time.perf_counter()
    env = vmas.make_env(
        "simple_spread",
        num_envs=b,
        device="cpu",
        continuous_actions=True,
        n_agents=4,
        max_steps=25,
        seed=0,
    )
    env.reset()
    gen = torch.Generator().manual_seed(0)
    acts = [[torch.rand((b, 2), generator=gen) * 2 - 1 for _ in env.agents] for _ in range(8)]

    def step(i):
        _, _, dones, _ = env.step(acts[i % 8])
        if bool(dones.all()):  # every world ends at step 25 together
            env.reset()

    for i in range(3):
        step(i)
    warm = time.perf_counter() - t0
    steps, t0 = 0, time.perf_counter()
    while steps < 3 or time.perf_counter() - t0 < seconds:
        step(steps)
        steps += 1
    return b * steps / (time.perf_counter() - t0), _peak_mb(), warm


def _parallel_stepper(env):
    """``step(t)`` of a PettingZoo parallel env, reset with seed 0: the t-th of
    :data:`ACTION_CYCLE` pre-sampled random action dicts (each agent's space seeded with
    its index), resetting an ended episode first."""
    env.reset(seed=0)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(i)
    acts = [
        {a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(ACTION_CYCLE)
    ]

    def step(t):
        if not env.agents:
            env.reset()
        env.step({a: acts[t % ACTION_CYCLE][a] for a in env.agents})

    return step


def _gym_stepper(env):
    """``step(t)`` of a Gymnasium env, reset with seed 0: the t-th of
    :data:`ACTION_CYCLE` pre-sampled random actions (space seeded with 0), resetting
    an episode that ended."""
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(ACTION_CYCLE)]

    def step(t):
        _, _, term, trunc, _ = env.step(acts[t % ACTION_CYCLE])
        if term or trunc:
            env.reset()

    return step


def _rate(step, seconds: float) -> float:
    """Steps per second of ``step`` (a stepper's) over ``seconds`` (whole 50s of steps),
    after 20 warm-up steps."""
    for i in range(20):
        step(i)
    steps, t0 = 0, time.perf_counter()
    while steps % 50 or time.perf_counter() - t0 < seconds:
        step(steps)
        steps += 1
    return steps / (time.perf_counter() - t0)


def _run_parallel(env, seconds: float) -> float:
    return _rate(_parallel_stepper(env), seconds)


def _single(kind: str, n: int, backend: str, seconds: float) -> tuple[float, float]:
    import gymnasium as gym

    import uavugv_env

    kw = dict(num_ugvs=n, observation_mode=MODE, ground_backend=backend)
    if n > 16:  # a large team starts from higher up, to fit in the camera's footprint
        kw.update(init_height_m=(7.5, 8.5), init_spread=0.8)
    if kind == "parallel":
        return _run_parallel(uavugv_env.parallel_env(**kw), seconds), _peak_mb()
    return _rate(_gym_stepper(gym.make("UavUgv-v0", **kw)), seconds), _peak_mb()


#: The envs of the interleaved measurement (:func:`_interleaved`), in its rotation order.
PAIRED = ("mpe2", "parallel kinematic", "parallel pymunk", "gym kinematic", "vector B=1")
#: Steps of one env in a row in the interleaved measurement: long enough for its code
#: and data to be back in the caches (blocks of 50 measured ours 15 % slower against
#: mpe2 than the separate rows do), short enough (≈ 0.2 s of mpe2) to follow the host.
BLOCK_STEPS = 400


def _blocks(kind: str):
    """A function running one block of :data:`BLOCK_STEPS` steps of the env ``kind``
    (:data:`PAIRED`), each with the next of :data:`ACTION_CYCLE` pre-sampled random
    actions, resetting ended episodes."""
    import gymnasium as gym

    import uavugv_env

    kw = dict(num_ugvs=4, observation_mode=MODE)
    if kind == "mpe2":
        step = _parallel_stepper(
            mpe_spread()[0].parallel_env(N=4, continuous_actions=True, max_cycles=25)
        )
    elif kind.startswith("parallel"):
        step = _parallel_stepper(uavugv_env.parallel_env(ground_backend=kind.split()[1], **kw))
    elif kind == "gym kinematic":
        step = _gym_stepper(gym.make("UavUgv-v0", ground_backend="kinematic", **kw))
    else:  # the vector env at B = 1, with the gym env's actions
        env = gym.make_vec(
            "UavUgv-v0", num_envs=1, vectorization_mode=MODE_VEC, ground_backend="kinematic", **kw
        )
        env.reset(seed=0)
        env.single_action_space.seed(0)
        acts = [env.single_action_space.sample()[None] for _ in range(ACTION_CYCLE)]

        def step(t):
            env.step(acts[t % ACTION_CYCLE])

    count = [0]

    def block():
        t = count[0]
        for i in range(t, t + BLOCK_STEPS):
            step(i)
        count[0] = t + BLOCK_STEPS

    return block


def _interleaved(seconds: float) -> tuple:
    """Steps per second of every env of :data:`PAIRED` (mpe2's None without mpe2),
    measured side by side: blocks of :data:`BLOCK_STEPS` steps of each env in turn
    (each round starting one env further on), for ``seconds`` in all and at least one
    round (3 warm-up blocks each first), each env's rate its steps over its blocks' time.
    The host's speed changes from minute to minute; interleaved, every env meets the
    same changes, so the ratios are steadier than those of rows measured one after the
    other."""
    kinds = [k for k in PAIRED if k != "mpe2" or mpe_spread()[0] is not None]
    blocks = {k: _blocks(k) for k in kinds}
    for _ in range(3):
        for k in kinds:
            blocks[k]()
    spent = dict.fromkeys(kinds, 0.0)
    n, t_end = 0, time.perf_counter() + seconds
    while n == 0 or time.perf_counter() < t_end:
        # each round starts one env further on: no env always follows the same one
        for k in kinds[n % len(kinds) :] + kinds[: n % len(kinds)]:
            t0 = time.perf_counter()
            blocks[k]()
            spent[k] += time.perf_counter() - t0
        n += 1
    return tuple(BLOCK_STEPS * n / spent[k] if k in spent else None for k in PAIRED)


def _step_timed(env, b: int, seconds: float) -> tuple[float, float, float]:
    """Reset a vector env of B worlds, take three warm-up steps, then step it with random
    actions for ``seconds`` (at least 3 steps): (env-steps/s, env-steps per CPU-second,
    ``time.perf_counter()`` at the end of the warm-up).

    The actions cycle through 64 random batches, as the single envs' rows cycle through
    64 random actions: the same episode lengths (≈ 270–290 steps at N = 4), so the rows
    reset as often. (A cycle of 8 drifts the UAV further each cycle and ends episodes
    twice as early.)"""
    import numpy as np

    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [
        rng.uniform(-1, 1, (b, env.single_action_space.shape[0])).astype(np.float32)
        for _ in range(ACTION_CYCLE)
    ]
    for i in range(3):
        env.step(acts[i])
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while steps < 3 or time.perf_counter() - t0 < seconds:
        env.step(acts[steps % ACTION_CYCLE])
        steps += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return b * steps / wall, b * steps / max(cpu, 1e-9), t0


def _vector(
    b: int,
    backend: str,
    seconds: float,
    mode: str = MODE,
    vectorization: str = "vector_entry_point",
    threads: int = 1,
) -> tuple[float, float, float]:
    """(env-steps/s, peak MB, warm-up s) of ``gym.make_vec`` with B worlds, the compiled
    kernels on ``threads`` threads."""
    import gymnasium as gym
    import numba

    import uavugv_env  # noqa: F401
    from uavugv_env.sim import set_num_threads

    set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))

    t0 = time.perf_counter()
    env = gym.make_vec(
        "UavUgv-v0",
        num_envs=b,
        vectorization_mode=vectorization,
        observation_mode=mode,
        ground_backend=backend,
    )
    rate, _, warm_end = _step_timed(env, b, seconds)
    env.close()
    return rate, _peak_mb(), warm_end - t0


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
    worlds = env.unwrapped.core.world.ground.worlds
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


def _ppo(
    venv_kind: str,
    n_envs: int,
    backend: str,
    total: int,
    mode: str = MODE,
    n_steps: int = 128,
    batch_size: int = 256,
    n_epochs: int = 2,
) -> tuple[float, float, float, float]:
    """SB3 PPO: (env-steps/s, peak MB, warm-up s, env-steps per CPU-second)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import uavugv_env  # noqa: F401
    from uavugv_env.rl.vec_env import BatchedVecEnv

    torch.set_num_threads(1)  # as the training scripts: more threads only contend here
    t0 = time.perf_counter()
    kw = dict(observation_mode=mode, ground_backend=backend)
    if venv_kind == "batched":
        venv = BatchedVecEnv(n_envs, **kw)
    else:
        fns = [lambda: gym.make("UavUgv-v0", **kw) for _ in range(n_envs)]
        venv = DummyVecEnv(fns) if venv_kind == "dummy" else SubprocVecEnv(fns, "fork")
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=n_steps,
        batch_size=batch_size,
        n_epochs=n_epochs,
        seed=0,
        device="cpu",
    )
    model.learn(n_envs * n_steps)  # warm-up: one rollout and update
    warm = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total, reset_num_timesteps=False)
    rate = total / (time.perf_counter() - t0)
    cpu = total / max(time.process_time() - c0, 1e-9)  # a SubprocVecEnv's workers excluded
    venv.close()
    return rate, _peak_mb(), warm, cpu


def _fast(
    algo: str,
    n_envs: int,
    backend: str,
    total: int,
    mode: str = MODE,
    n_steps: int = 128,
    batch_size: int = 256,
    n_epochs: int = 2,
) -> tuple[float, float, float, float]:
    """``baselines/train_fast.py`` at the SB3 row's settings (SB3's MLP: two hidden
    layers of 64; its learning rate 3e-4): (env-steps/s, peak MB, warm-up s, per CPU-s).
    Its first update is the warm-up (excluded, as for SB3); ``total`` counts the rest."""
    import tempfile

    spec = importlib.util.spec_from_file_location(
        "train_fast", ROOT / "baselines" / "train_fast.py"
    )
    tf = importlib.util.module_from_spec(spec)
    sys.modules["train_fast"] = tf
    spec.loader.exec_module(tf)
    with tempfile.TemporaryDirectory() as out:
        args = tf.Args(
            algo=algo,
            observation_mode=mode,
            ground_backend=backend,
            num_envs=n_envs,
            num_steps=n_steps,
            num_minibatches=max(n_envs * n_steps // batch_size, 1),
            update_epochs=n_epochs,
            hidden=64,
            learning_rate=3e-4,
            total_timesteps=total + n_envs * n_steps,
            eval_every=0,
            eval_episodes=1,
            progress=False,
            out=out,
        )
        with contextlib.redirect_stdout(io.StringIO()):  # its evaluation line
            summary = tf.train(args)
    rate, cpu = summary["steps_per_s"], summary["cpu_steps_per_s"]
    return rate, _peak_mb(), summary["warmup_s"], cpu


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
    first = next((v for v in value if v is not None), None)  # (the interleaved rates
    shown = "-" if first is None else f"{first:,.2f}"  # have None without mpe2)
    print(f"  {fn.__name__}{args}: {shown}", file=sys.stderr, flush=True)
    return value


def _estimated(b: int, seconds: float, reference: bool) -> tuple[float, float]:
    """(env-steps/s, env-steps per CPU-second) of the estimated vector env (kinematic
    ground, N = 4, B worlds) with the compiled filter, or the per-world reference one."""
    import gymnasium as gym

    import uavugv_env  # noqa: F401
    from uavugv_env.envs.modes import EstimatedMode

    EstimatedMode.reference = bool(reference)
    env = gym.make_vec(
        "UavUgv-v0",
        num_envs=b,
        vectorization_mode="vector_entry_point",
        observation_mode="estimated",
        ground_backend="kinematic",
    )
    rate, cpu_rate, _ = _step_timed(env, b, seconds)
    env.close()
    return rate, cpu_rate


def _estimated_rows(sec: float) -> None:
    """The estimated mode's rows (kinematic ground, N = 4) with the compiled filter and
    with the per-world reference filter, side by side (one subprocess per row; threads
    of the compiled kernels: ``UAVUGV_NUM_THREADS``, default 1)."""
    print(
        "| B | compiled (env-steps/s) | per CPU-s | reference (env-steps/s) | per CPU-s | ratio |"
    )
    print("|---|---|---|---|---|---|")
    for b in MODE_SIZES["estimated"]:
        new, new_cpu = _measure(_estimated, b, sec, False)
        old, old_cpu = _measure(_estimated, b, sec, True)
        print(
            f"| {b} | {new:,.0f} | {new_cpu:,.0f} | {old:,.0f} | {old_cpu:,.0f} "
            f"| {new / old:.1f}x |",
            flush=True,
        )


def main(argv=None) -> None:
    from uavugv_env.cli import OneLineParser, positive_float, positive_int

    parser = OneLineParser(prog=__file__.rsplit("/", 1)[-1], description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=positive_float, default=4.0, help="time per row")
    parser.add_argument("--quick", action="store_true", help="1.5 s rows, skip slow rows")
    parser.add_argument("--no-ppo", action="store_true", help="skip the training rows")
    parser.add_argument(
        "--ppo-envs", type=positive_int, default=16, help="envs of the SB3-settings rows"
    )
    parser.add_argument(
        "--big-envs", type=positive_int, default=1024, help="worlds of the B-settings rows"
    )
    parser.add_argument(
        "--targets-only",
        action="store_true",
        help="only the rows of issue 13's targets (≈2 min)",
    )
    parser.add_argument(
        "--repeats",
        type=positive_int,
        default=1,
        help="with --targets-only: measure every target row this many times, in rounds "
        "(each round all the rows, one after the other), and print each target's ratio "
        "in every round with their median, min and max",
    )
    parser.add_argument(
        "--estimated-only",
        action="store_true",
        help="only the estimated rows (kinematic ground), compiled and reference filter",
    )
    args = parser.parse_args(argv)
    sec = 1.5 if args.quick else args.seconds
    if args.estimated_only:
        _estimated_rows(sec)
        return
    if args.repeats > 1 and not args.targets_only:
        parser.error("--repeats: only with --targets-only")
    # the cores this process may run on (VMAS's torch threads and our kernels' threads)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cores = cores or 1
    rounds = [_measure_rows(args, sec, cores) for _ in range(args.repeats)]
    m = rounds[-1]
    _print_tables(m, cores)
    results = [_targets(r, cores, args.big_envs) for r in rounds]
    print("\n| target | measured | met |")
    print("|---|---:|---|")
    for label, value, unit, threshold, at_most in results[-1]:
        met = value <= threshold if at_most else value >= threshold
        print(f"| {label} | {_fmt(value, unit)} | {met} |")
    if len(rounds) > 1:
        print(f"\n{len(rounds)} rounds (each target's ratio within one round):\n")
        print("| target | rounds | median | min | max | met (median) |")
        print("|---|---|---:|---:|---:|---|")
        for j, (label, _, unit, threshold, at_most) in enumerate(results[-1]):
            values = [res[j][1] for res in results]
            med = statistics.median(values)
            met = med <= threshold if at_most else med >= threshold
            each = ", ".join(_fmt(v, unit) for v in values)
            print(
                f"| {label} | {each} | {_fmt(med, unit)} | {_fmt(min(values), unit)} "
                f"| {_fmt(max(values), unit)} | {met} |"
            )
    if m["mpe"] is None:
        print("\n(mpe2 not installed: `pip install --no-deps mpe2` to measure the comparison)")
    if not m["vmas"]:
        print("(VMAS not installed: `pip install --no-deps vmas gym gym-notices six`)")


def _fmt(value: float, unit: str) -> str:
    return f"{value:.2f}×" if unit == "x" else f"{value:,.0f}"


def _measure_rows(args, sec: float, cores: int) -> dict:
    """One round of every row the arguments ask for: ``rows`` (name, size, ground, mode,
    rate, MB, warm-up s), ``train_rows``, the mpe2 rate (the mean of the first and the
    last measurement), the VMAS rates by B (threads = cores, and 1 thread) and the
    pymunk cost ratio."""
    targets = args.targets_only
    rows: list[tuple] = []
    mpe_mod, mpe_name = mpe_spread()
    mpe_start = _measure(_mpe, sec) if mpe_mod is not None else None
    vmas, vmas1 = {}, {}  # threads = cores (the comparison), and 1 thread
    if importlib.util.find_spec("vmas") is not None:
        for b in (4096,) if targets else SIZES:
            rate, mb, warm = _measure(_vmas, b, sec, cores)
            vmas[b] = rate
            name = f"VMAS simple_spread (CPU, {cores} threads)"
            rows.append((name, f"B={b}, N=4", "-", "-", rate, mb, warm))
            if cores > 1:
                rate, mb, warm = _measure(_vmas, b, sec, 1)
                vmas1[b] = rate
                name = "VMAS simple_spread (CPU, 1 thread)"
                rows.append((name, f"B={b}, N=4", "-", "-", rate, mb, warm))

    for kind in ("parallel", "gym"):
        for n in (4,) if targets else (4, 16, 64):
            rate, mb = _measure(_single, kind, n, "pymunk", sec)
            rows.append((f"single {kind}", f"N={n}", "pymunk", MODE, rate, mb, None))
        rate, mb = _measure(_single, kind, 4, "kinematic", sec)
        rows.append((f"single {kind}", "N=4", "kinematic", MODE, rate, mb, None))
    for mode in BATCHED_MODES:
        for backend in ("pymunk", "kinematic"):
            for b in MODE_SIZES.get(mode, SIZES):
                if backend == "pymunk" and b == 4096 and args.quick:
                    continue
                if targets and (backend != "kinematic" or (b, mode) not in TARGET_ROWS):
                    continue
                rate, mb, warm = _measure(_vector, b, backend, sec, mode)
                rows.append(("vector env", f"B={b}, N=4", backend, mode, rate, mb, warm))
    if cores > 1:  # the large batches again with the kernels on every core, as VMAS
        name = f"vector env ({cores} threads)"
        for b in (4096,) if targets else (1024, 4096):
            rate, mb, warm = _measure(_vector, b, "kinematic", sec, "anonymous", MODE_VEC, cores)
            rows.append((name, f"B={b}, N=4", "kinematic", "anonymous", rate, mb, warm))
    cost = None if targets else _measure(_pymunk_cost, 64, sec)[0]
    paired = _measure(_interleaved, 5 * sec) if targets else None

    train_rows: list[tuple] = []  # trainer, settings, rate, per CPU-s, MB, warm-up s
    if not (args.no_ppo or targets):
        small = dict(n_steps=128, batch_size=256, n_epochs=2)
        total = args.ppo_envs * 128 * (2 if args.quick else 6)
        label = f"{args.ppo_envs} envs, known_ids, 128 steps × 2 epochs, batch 256"
        for kind, backend in (
            ("dummy", "pymunk"),
            ("subproc", "pymunk"),
            ("batched", "pymunk"),
            ("batched", "kinematic"),
        ):
            r = _measure(_ppo, kind, args.ppo_envs, backend, total, MODE, *small.values())
            train_rows.append((f"SB3 PPO, {kind} VecEnv", label, backend, r[0], r[3], r[1], r[2]))
        r = _measure(_fast, "ppo", args.ppo_envs, "kinematic", total, MODE, *small.values())
        train_rows.append(("train_fast.py PPO", label, "kinematic", r[0], r[3], r[1], r[2]))
        big_b = args.big_envs
        big = dict(n_steps=32, batch_size=big_b * 32 // 4, n_epochs=2)  # few updates
        total = big_b * 32 * (2 if args.quick else 5)
        label = f"{big_b} envs, anonymous, 32 steps × 2 epochs, batch {big['batch_size']}"
        r = _measure(_ppo, "batched", big_b, "kinematic", total, "anonymous", *big.values())
        train_rows.append(("SB3 PPO, batched VecEnv", label, "kinematic", r[0], r[3], r[1], r[2]))
        for algo in ("ppo", "ippo", "mappo"):
            r = _measure(_fast, algo, big_b, "kinematic", total, "anonymous", *big.values())
            name = f"train_fast.py {algo.upper()}"
            train_rows.append((name, label, "kinematic", r[0], r[3], r[1], r[2]))
        # train_fast.py's defaults: 4 epochs of 32 minibatches (the settings that learn)
        learn = dict(n_steps=32, batch_size=big_b * 32 // 32, n_epochs=4)
        label = f"{big_b} envs, anonymous, 32 steps × 4 epochs, batch {learn['batch_size']}"
        r = _measure(_fast, "ppo", big_b, "kinematic", total, "anonymous", *learn.values())
        train_rows.append(("train_fast.py PPO", label, "kinematic", r[0], r[3], r[1], r[2]))

    mpe = None
    if mpe_start is not None:
        mpe_end = _measure(_mpe, sec)
        mpe = 0.5 * (mpe_start[0] + mpe_end[0])
        rows.insert(0, (f"mpe2 {mpe_name} (parallel)", "N=4", "-", "-", mpe, mpe_start[1], None))
    return dict(
        rows=rows, train_rows=train_rows, mpe=mpe, vmas=vmas, vmas1=vmas1, cost=cost, paired=paired
    )


def _print_tables(m: dict, cores: int) -> None:
    """The rows of one round (:func:`_measure_rows`) as markdown tables."""
    mpe, vmas = m["mpe"], m["vmas"]
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print("env-steps per second (warm-up excluded); peak RSS of the measuring process\n")
    print(
        "| env | size | ground | mode | steps/s | × mpe2 | × VMAS (same B) | warm-up s | peak MB |"
    )
    print("|---|---|---|---|---:|---:|---:|---:|---:|")
    for name, size, backend, mode, rate, mb, warm in m["rows"]:
        if rate is None:
            print(f"| {name} | {size} | {backend} | {mode} | not batched | | | | |")
            continue
        ratio = f"{rate / mpe:,.2f}" if mpe else "n/a"
        b = int(size.split(",")[0][2:]) if size.startswith("B=") else None
        vr = f"{rate / vmas[b]:.2f}" if b in vmas and not name.startswith("VMAS") else ""
        w = f"{warm:.2f}" if warm is not None else ""
        print(
            f"| {name} | {size} | {backend} | {mode} | {rate:,.0f} | {ratio} | {vr} | {w} | {mb:,.0f} |"
        )
    if m["paired"] is not None:
        print(
            f"\nInterleaved (blocks of {BLOCK_STEPS} steps of each env in turn, one process; "
            "N = 4)\n"
        )
        print("| env | steps/s | × mpe2 (interleaved) |")
        print("|---|---:|---:|")
        ref = m["paired"][0]
        for kind, rate in zip(PAIRED, m["paired"], strict=True):
            if rate is not None:
                ratio = f"{rate / ref:,.2f}" if ref else "n/a"
                print(f"| {kind} | {rate:,.0f} | {ratio} |")
    if m["train_rows"]:
        print("\nTraining, env-steps per second end to end (collection + updates)\n")
        print("| trainer | settings | ground | steps/s | per CPU-s | warm-up s | peak MB |")
        print("|---|---|---|---:|---:|---:|---:|")
        for name, label, backend, rate, cpu, mb, warm in m["train_rows"]:
            print(
                f"| {name} | {label} | {backend} | {rate:,.0f} | {cpu:,.0f} | {warm:.1f} | {mb:,.0f} |"
            )


def _targets(m: dict, cores: int, big_envs: int) -> list[tuple]:
    """Issue 13's targets from one round: ``(label, value, unit ("x" a ratio, "" a
    count), threshold, at_most)`` (met when ``value >= threshold``, or ``<=`` when
    ``at_most``)."""
    rows, mpe, vmas, vmas1 = m["rows"], m["mpe"], m["vmas"], m["vmas1"]

    def find(name, size, backend, mode=MODE):
        return next((r[4] for r in rows if r[:4] == (name, size, backend, mode)), None)

    out = []
    paired = m.get("paired")
    if paired is not None:  # the single-env targets from the interleaved measurement
        mp, kin, pym, gym1, vec1 = paired
        if mp:
            out.append(
                ("single parallel env (kinematic), N=4 ≥ 10× mpe2 (interleaved)", kin / mp, "x",
                 10, False)
            )  # fmt: skip
            out.append(
                ("single parallel env (pymunk), N=4 ≥ 5× mpe2 (interleaved)", pym / mp, "x", 5,
                 False)
            )  # fmt: skip
        out.append(
            ("vector env B=1 within 10 % of the single gym env (kinematic, interleaved)",
             vec1 / gym1, "x", 0.9, False)
        )  # fmt: skip
    if mpe:
        single = find("single parallel", "N=4", "kinematic")
        out.append(
            ("single parallel env (kinematic), N=4 ≥ 10× mpe2", single / mpe, "x", 10, False)
        )
        single = find("single parallel", "N=4", "pymunk")
        out.append(("single parallel env (pymunk), N=4 ≥ 5× mpe2", single / mpe, "x", 5, False))
        kin = find("vector env", "B=4096, N=4", "kinematic")
        if kin is not None:
            out.append(("vector env B=4096 kinematic ≥ 500× mpe2", kin / mpe, "x", 500, False))
    if 4096 in vmas:
        kin = find("vector env", "B=4096, N=4", "kinematic", "anonymous")
        many = find(f"vector env ({cores} threads)", "B=4096, N=4", "kinematic", "anonymous")
        if many is not None:
            label = (
                f"vector env B=4096 kinematic anonymous ≥ 1.5× VMAS (B=4096), both on "
                f"{cores} threads"
            )
            out.append((label, many / vmas[4096], "x", 1.5, False))
        if 4096 in vmas1:
            out.append(("(same, both on 1 thread)", kin / vmas1[4096], "x", 1.5, False))
    b1 = find("vector env", "B=1, N=4", "kinematic")
    s1 = find("single gym", "N=4", "kinematic")
    out.append(
        ("vector env B=1 within 10 % of the single gym env (kinematic)", b1 / s1, "x", 0.9, False)
    )
    if m["cost"] is not None:
        out.append(("pymunk vector env (B=64) ≤ 2× its bare pymunk steps", m["cost"], "x", 2, True))
    for mode in ("estimated", "image"):
        rate = find("vector env", "B=256, N=4", "kinematic", mode)
        if rate is not None:
            out.append((f"vector env {mode} B=256 (kinematic) ≥ 10k", rate, "", 10_000, False))
    fast = next(
        (r for r in m["train_rows"] if r[0] == "train_fast.py PPO" and "anonymous" in r[1]), None
    )
    if fast:
        label = (
            f"train_fast.py PPO ≥ 50k env-steps/s end to end ({big_envs} envs, anonymous, "
            f"kinematic; per CPU-s {fast[4]:,.0f})"
        )
        out.append((label, fast[3], "", 50_000, False))
    return out


if __name__ == "__main__":
    main()
