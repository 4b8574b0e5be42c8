"""Multi-agent PPO with parameter sharing on the PettingZoo ParallelEnv (stable-baselines3).

Scheme (no SuperSuit; the wrappers are in :mod:`uavugv_env.rl.shared`):

- **UGVs: one shared policy.** :class:`~uavugv_env.rl.shared.SharedUGVVecEnv` exposes
  every UGV of ``--n-envs`` parallel envs as one slot of an SB3 VecEnv (N · n_envs
  slots); a single PPO model on it is the policy of every UGV (same weights, each on its
  own observation, ``--agent-id`` appends a one-hot index). Every slot receives the team
  reward.
- **UAV: its own policy**, chosen by ``--uav``:
  ``analytic1`` (default) — the paper's Scheme 1, which holds the primary task (centroid
  and variance) by itself, so the UGVs learn the rest (formation, collisions, staying in
  view) against a fixed, competent partner; ``hover`` — the UAV holds still;
  ``ppo`` — a second PPO for the UAV, trained **alternately** with the UGVs' policy:
  phases of ``--phase-steps`` environment steps, first the UAV
  (:class:`~uavugv_env.rl.shared.UAVControlEnv`, UGVs frozen, deterministic), then the
  UGVs (UAV frozen, deterministic), and so on. Each phase is single-agent RL against a
  stationary partner; the alternation is a coordinate ascent, not a joint optimum.

Evaluation every ``--eval-every`` environment steps on fixed seeds (both policies
deterministic) → ``OUT/eval.csv`` and TensorBoard (``OUT/tb``); ``OUT/best`` and
``OUT/last`` hold ``ugv.safetensors`` (+ ``uav.safetensors``) and ``run.json`` (the env,
scheme and network settings; :mod:`uavugv_env.rl.checkpoints`), a format that cannot run
code when loaded. ``OUT/last`` also holds ``ugv.resume.pt`` (+ ``uav.resume.pt``), the
optimizer state and step counters for ``--resume`` (tensors and numbers, read with
``torch.load(weights_only=True)``); no SB3 zip (a pickle) is written.

    python baselines/train_shared.py --observation-mode known_ids --total-timesteps 200000 \\
        --out runs/shared_known
    python baselines/train_shared.py --uav ppo --observation-mode anonymous --extractor set \\
        --out runs/shared_alt
    python baselines/train_shared.py --resume runs/shared_known/last --total-timesteps 400000

``--total-timesteps`` counts environment steps (team frames) over both policies, including
those of a resumed checkpoint; the UGV model's own counter is N times larger (agent steps).

A bad argument (a count below one such as ``--total-timesteps 0`` or ``--n-envs 0``, a
learning rate that is not a finite number > 0, γ outside [0, 1], an unknown choice, an
``--out`` that is not a writable folder, a ``--resume`` without a run of this script to
resume, env settings the env refuses, a missing package) stops the script before any env
is stepped, with one line ``train_shared.py: error: ...`` and exit status 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uavugv_env.cli import check_installed, read_resume_run, usage_exit
from uavugv_env.dataclass_cli import parse_dataclass, record_command


@dataclass
class Args:
    observation_mode: str = "known_ids"
    """env observation mode: known_ids, anonymous, image (image needs --uav hover or ppo)"""
    num_ugvs: int = 4
    """number N of UGVs"""
    max_cycles: int = 900
    """episode length in steps (900 = 30 s)"""
    uav: str = "analytic1"
    """UAV policy: analytic1 (fixed Scheme 1), hover, or ppo (trained alternately)"""
    agent_id: bool = False
    """append a one-hot UGV index to the shared policy's observations"""
    extractor: str = "mlp"
    """features extractor of the UGV policy: mlp, or set (DeepSets; anonymous mode)"""
    n_envs: int = 2
    """parallel envs (each contributes N slots to the UGV VecEnv)"""
    total_timesteps: int = 200_000
    """environment steps to train for, in total (both policies, resumed steps included)"""
    phase_steps: int = 20_000
    """--uav ppo: environment steps per alternation phase"""
    seed: int = 0
    """seed of the envs and of torch"""
    learning_rate: float = 3e-4
    """Adam learning rate (both policies)"""
    n_steps: int = 512
    """rollout steps per VecEnv slot between PPO updates"""
    batch_size: int = 256
    """PPO minibatch size"""
    n_epochs: int = 10
    """PPO epochs per update"""
    gamma: float = 0.99
    """discount factor"""
    termination_penalty: float = 0.0
    """training reward only: extra cost per remaining step charged when an episode
    terminates early (uavugv_env.rl.wrappers). Off by default: the env's alive bonus
    (RewardWeights.alive) already makes ending early cost reward; evaluations report
    the env's own return"""
    log_std_init: float = -1.0
    """initial log standard deviation of the Gaussian policies"""
    hidden: int = 128
    """width of the two hidden layers"""
    eval_every: int = 20_000
    """evaluate every this many environment steps"""
    eval_episodes: int = 5
    """evaluation episodes (fixed seeds)"""
    eval_seed: int = 1_000_000
    """first evaluation seed"""
    out: str = "runs/shared"
    """output directory (checkpoints, eval.csv, TensorBoard logs, COMMAND.txt)"""
    resume: str | None = None
    """checkpoint directory to resume from; the env and scheme settings are its own"""
    progress: bool = True
    """show a progress bar"""
    torch_threads: int = 1
    """torch intra-op threads"""


def parse_args(argv=None) -> Args:
    """Command-line flags from the dataclass fields; help texts from their docstrings."""
    return parse_dataclass(Args, argv, __doc__.split("\n")[0])


def _fail(message) -> None:
    """One line on stderr and exit status 2 (a usage error)."""
    usage_exit("train_shared.py", message)


def check_args(args: Args) -> tuple[dict | None, dict]:
    """Refuse unusable arguments before any work (module docstring); returns the resumed
    run's ``run.json`` (or ``None``) and the env settings of this run."""
    from uavugv_env.cli import UsageError, check_number, writable_dir

    for flag, value, allowed in (
        ("--uav", args.uav, ("analytic1", "hover", "ppo")),
        ("--extractor", args.extractor, ("mlp", "set")),
    ):
        if value not in allowed:
            _fail(f"{flag} {value!r} is not one of {', '.join(allowed)}")
    try:
        for flag, value, low in (
            ("--total-timesteps", args.total_timesteps, 1),
            ("--n-envs", args.n_envs, 1),
            ("--phase-steps", args.phase_steps, 1),
            ("--n-steps", args.n_steps, 1),
            ("--batch-size", args.batch_size, 2),
            ("--n-epochs", args.n_epochs, 1),
            ("--hidden", args.hidden, 1),
            ("--eval-every", args.eval_every, 1),
            ("--eval-episodes", args.eval_episodes, 1),
            ("--eval-seed", args.eval_seed, 0),
            ("--seed", args.seed, 0),
            ("--torch-threads", args.torch_threads, 1),
            ("--termination-penalty", args.termination_penalty, 0.0),
        ):
            check_number(flag, value, low)
        check_number("--learning-rate", args.learning_rate, 0.0, strict=True)
        check_number("--gamma", args.gamma, 0.0, 1.0)
        check_number("--log-std-init", args.log_std_init)
    except UsageError as exc:
        _fail(exc)
    try:
        check_installed((m, "rl") for m in ("torch", "stable_baselines3", "tqdm"))
    except UsageError as exc:
        _fail(exc)

    # The run to resume: a run.json of this script and the optimizer states it needs.
    env_kwargs = {
        "num_ugvs": args.num_ugvs,
        "observation_mode": args.observation_mode,
        "max_cycles": args.max_cycles,
    }
    previous = None
    uav, extractor = args.uav, args.extractor
    if args.resume:
        try:
            previous = read_resume_run(args.resume, "shared", "train_shared.py")
        except UsageError as exc:
            _fail(exc)
        if "networks" not in previous:
            _fail(
                f"--resume {args.resume}: no safetensors networks in its run.json (an older "
                "run with SB3 zips, which are pickles: convert it with "
                "uavugv_env.rl.checkpoints.convert_pickled_checkpoint if you trust it)"
            )
        resume = Path(args.resume)
        resume = resume.parent if resume.is_file() else resume
        for name in ("ugv", "uav") if previous["uav"] == "ppo" else ("ugv",):
            if not (resume / f"{name}.resume.pt").is_file():
                _fail(f"--resume {args.resume}: no {name}.resume.pt (resume from OUT/last)")
        env_kwargs = previous["env_kwargs"]
        uav, extractor = previous["uav"], previous["extractor"]

    # The env settings, as the training envs will get them (built, never stepped).
    if env_kwargs["observation_mode"] == "image" and uav == "analytic1":
        _fail("the analytic UAV needs detections: use --uav hover or ppo in image mode")
    try:
        from uavugv_env.envs import UavUgvParallelEnv

        probe = UavUgvParallelEnv(**env_kwargs)
        if previous is None and extractor == "set":
            from uavugv_env.rl.extractors import set_extractor_kwargs

            set_extractor_kwargs(None, layout=probe.ugv_layout)
        probe.close()
    except (ValueError, TypeError) as exc:
        _fail(exc)
    try:
        writable_dir(args.out, "--out")
    except UsageError as exc:
        _fail(exc)
    return previous, env_kwargs


def main(argv=None) -> None:
    args = parse_args(argv)
    previous, env_kwargs = check_args(args)

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv
    from tqdm import tqdm

    from uavugv_env.envs import UavUgvParallelEnv
    from uavugv_env.rl.checkpoints import (
        load_resume_state,
        network_policy_class,
        policy_kwargs_from_spec,
        save_networks,
        save_resume_state,
        write_run,
    )
    from uavugv_env.rl.evaluation import PeriodicEvaluator, SharedTeamPolicy
    from uavugv_env.rl.extractors import SetExtractor, set_extractor_kwargs
    from uavugv_env.rl.shared import SharedUGVVecEnv, UAVControlEnv
    from uavugv_env.rl.wrappers import TerminationPenalty

    torch.set_num_threads(args.torch_threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = record_command(out, argv)

    # 1. The run's description (a resumed checkpoint's settings win).
    if previous is not None:
        args.uav, args.agent_id = previous["uav"], previous["agent_id"]
        args.extractor = previous["extractor"]
    image = env_kwargs["observation_mode"] == "image"
    algo_kwargs = {
        "learning_rate": args.learning_rate,
        "n_steps": args.n_steps,
        "batch_size": args.batch_size,
        "n_epochs": args.n_epochs,
        "gamma": args.gamma,
    }
    if previous is not None and "algo_kwargs" in previous:
        algo_kwargs = previous["algo_kwargs"]  # a resumed run keeps its hyperparameters
        args.n_steps = algo_kwargs["n_steps"]
    run = {
        "kind": "shared",
        "algo_kwargs": algo_kwargs,
        "uav": args.uav,
        "agent_id": args.agent_id,
        "extractor": args.extractor,
        "termination_penalty": args.termination_penalty,
        "env_kwargs": env_kwargs,
        "command": command,
    }
    write_run(out, run)
    n = env_kwargs["num_ugvs"]

    # 2. The shared UGV policy on its VecEnv (N · n_envs slots).
    ugv_venv = SharedUGVVecEnv(
        env_kwargs,
        args.n_envs,
        uav="hover",
        agent_id=args.agent_id,
        termination_penalty=args.termination_penalty,
    )
    ugv_venv.seed(args.seed)
    tb_dir = str(out / "tb")
    ppo_kwargs = {
        **algo_kwargs,
        "seed": args.seed,
        "device": "cpu",
        "tensorboard_log": tb_dir,
        "verbose": 0,
    }

    def resumed(name: str, venv, n_steps: int):
        """The network ``name`` of the resumed run, with its optimizer and counters."""
        spec = previous["networks"][name]
        kwargs = policy_kwargs_from_spec(spec)
        use_sde = kwargs.pop("use_sde", False)
        model = PPO(
            network_policy_class(spec),
            venv,
            policy_kwargs=kwargs,
            use_sde=use_sde,
            **{**ppo_kwargs, "n_steps": n_steps},
        )
        resume = Path(args.resume)
        load_resume_state(
            model, (resume.parent if resume.is_file() else resume) / f"{name}.resume.pt"
        )
        return model

    if args.resume:
        ugv_model = resumed("ugv", ugv_venv, args.n_steps)
    else:
        ugv_policy_kwargs = {"net_arch": [args.hidden] * 2, "log_std_init": args.log_std_init}
        if args.extractor == "set":
            probe = UavUgvParallelEnv(**env_kwargs)
            ugv_policy_kwargs["features_extractor_class"] = SetExtractor
            ugv_policy_kwargs["features_extractor_kwargs"] = set_extractor_kwargs(
                None, layout=probe.ugv_layout
            )
        ugv_model = PPO("MlpPolicy", ugv_venv, policy_kwargs=ugv_policy_kwargs, **ppo_kwargs)

    # 3. The UAV: a fixed controller, or a second PPO on the UAV-only env (UGVs frozen).
    uav_model = None
    if args.uav == "ppo":

        def frozen_ugvs(rows):
            return ugv_model.predict(rows, deterministic=True)[0]

        def make_uav_env():  # the Monitor sees the env's reward, before the penalty
            env = Monitor(UAVControlEnv(env_kwargs, frozen_ugvs, args.agent_id))
            return TerminationPenalty(env, args.termination_penalty)

        uav_venv = DummyVecEnv([make_uav_env] * args.n_envs)
        uav_venv.seed(args.seed + 10_000)
        if args.resume:
            uav_model = resumed("uav", uav_venv, args.n_steps * n)
        else:
            uav_model = PPO(
                "MultiInputPolicy" if image else "MlpPolicy",
                uav_venv,
                policy_kwargs={"net_arch": [args.hidden] * 2, "log_std_init": args.log_std_init},
                **{**ppo_kwargs, "n_steps": args.n_steps * n},
            )
        ugv_venv.set_uav(uav_model)
    else:
        ugv_venv.set_uav(args.uav)
    uav_for_eval = uav_model if uav_model is not None else args.uav

    def env_steps() -> int:
        """Environment steps consumed so far (UGV slots count N agent steps per frame)."""
        return ugv_model.num_timesteps // n + (uav_model.num_timesteps if uav_model else 0)

    # 4. Periodic evaluation, checkpoints and progress, shared by both phases.
    evaluator = PeriodicEvaluator(
        env_kwargs,
        range(args.eval_seed, args.eval_seed + args.eval_episodes),
        out,
        termination_penalty=args.termination_penalty,
    )
    eval_env = UavUgvParallelEnv(**env_kwargs)
    bar = tqdm(
        total=args.total_timesteps, initial=env_steps(), disable=not args.progress, unit="step"
    )

    def save(tag: str) -> None:
        models = {"ugv": ugv_model} if uav_model is None else {"ugv": ugv_model, "uav": uav_model}
        save_networks(out / tag, run, models)  # tensors + run.json
        if tag == "last":
            for name, model in models.items():
                save_resume_state(model, out / tag / f"{name}.resume.pt")

    state = {"last_eval": env_steps()}
    eval_logger = configure(str(out / "tb" / "eval"), ["tensorboard"])

    def evaluate() -> None:
        steps = env_steps()
        state["last_eval"] = steps
        team = SharedTeamPolicy(ugv_model, uav_for_eval, eval_env, args.agent_id)
        means, best = evaluator(team, steps, log=eval_logger.record)
        eval_logger.dump(steps)
        save("last")
        if best:
            save("best")
        bar.write(
            f"[eval @ {steps}] return {means['episode_return']:.1f}  "
            f"all-in-view {means['all_in_view_frac']:.3f}  "
            f"formation {means['formation_error_m2']:.3f} m2" + ("  (best)" if best else "")
        )

    class Callback(BaseCallback):
        def _on_rollout_start(self) -> None:  # after an update: evaluate fresh weights
            if env_steps() - state["last_eval"] >= args.eval_every:
                evaluate()

        def _on_step(self) -> bool:
            bar.n = min(env_steps(), args.total_timesteps)
            bar.refresh()
            return env_steps() < args.total_timesteps

    # 5. Train: the UGVs alone, or alternating phases (UAV first, then UGVs, …).
    first = args.resume is None
    while env_steps() < args.total_timesteps:
        remaining = args.total_timesteps - env_steps()
        if uav_model is None:
            ugv_model.learn(
                remaining * n, callback=Callback(), reset_num_timesteps=first, tb_log_name="ugv"
            )
        else:
            phase = min(args.phase_steps, remaining)
            uav_turn = uav_model.num_timesteps <= ugv_model.num_timesteps // n
            if uav_turn:
                uav_model.learn(
                    phase, callback=Callback(), reset_num_timesteps=first, tb_log_name="uav"
                )
            else:
                ugv_model.learn(
                    phase * n, callback=Callback(), reset_num_timesteps=first, tb_log_name="ugv"
                )
        first = False
    if env_steps() > state["last_eval"] or not (out / "last").exists():
        evaluate()
    bar.close()
    ugv_venv.close()
    print(f"done: {env_steps()} environment steps; checkpoints in {out / 'best'}, {out / 'last'}")


if __name__ == "__main__":
    main()
