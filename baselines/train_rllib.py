"""Multi-agent PPO with Ray RLlib on the PettingZoo ParallelEnv: policies ``uav`` and ``ugv``.

The env is wrapped by RLlib's ``ParallelPettingZooEnv`` (new API stack, Ray 2.61). Two
RLModules are trained: ``uav`` for the UAV and ``ugv``, shared by every UGV (the policy
mapping sends ``ugv_k`` → ``ugv``: parameter sharing). Both get the team reward.
Flat-vector observation modes only (``known_ids``, ``anonymous``, …); ``image`` is not
supported here (use ``train_ppo.py``).

Ray runs locally by default (``ray.init(num_cpus=2)``, sampling in the driver); pass
``--address auto`` (or ``ray://host:10001``) to join an existing cluster, with
``--num-env-runners`` remote samplers (``uavugv_env`` must be installed on the workers).

Every ``--eval-every`` environment steps the two modules are evaluated deterministically
in the driver on fixed seeds → ``OUT/eval.csv`` and TensorBoard (``OUT/tb``); ``OUT/best``
and ``OUT/last`` are RLlib checkpoints (plus ``run.json``) that
``baselines/evaluate.py`` loads without a Ray cluster. RLlib checkpoints are pickles
(the modules' state and constructors; :mod:`uavugv_env.rl.checkpoints`), and unpickling
a crafted one runs any code it carries, so ``evaluate.py`` refuses them unless given
``--trust-pickle``: ``python baselines/evaluate.py --checkpoint runs/rllib/best
--trust-pickle``, only for checkpoints you made or whose source you trust.

    python baselines/train_rllib.py --observation-mode anonymous --total-timesteps 200000 \\
        --out runs/rllib
    python baselines/train_rllib.py --address auto --num-env-runners 8 --out runs/rllib
    python baselines/train_rllib.py --resume runs/rllib/last --trust-pickle --total-timesteps 400000

``--total-timesteps`` counts environment steps in total (a resumed run counts its own).
Resuming unpickles the checkpoint, so ``--resume`` needs ``--trust-pickle`` too.

A bad argument (a count below one such as ``--total-timesteps 0``, a learning rate that
is not a finite number > 0, γ outside [0, 1], an ``--out`` that is not a writable folder,
a ``--resume`` without an RLlib run of this script to resume, env settings the env
refuses or the image mode, Ray or torch not installed) stops the script before Ray starts
or any env is stepped, with one line ``train_rllib.py: error: ...`` and exit status 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uavugv_env.cli import check_installed, read_resume_run, usage_exit
from uavugv_env.dataclass_cli import parse_dataclass, record_command


@dataclass
class Args:
    observation_mode: str = "known_ids"
    """env observation mode: known_ids, anonymous (any flat-vector mode)"""
    num_ugvs: int = 4
    """number N of UGVs"""
    max_cycles: int = 900
    """episode length in steps (900 = 30 s)"""
    total_timesteps: int = 200_000
    """environment steps to train for, in total (a resumed run counts its earlier steps)"""
    train_batch_size: int = 4000
    """environment steps sampled per training iteration"""
    minibatch_size: int = 256
    """PPO minibatch size"""
    num_epochs: int = 10
    """PPO epochs per iteration"""
    learning_rate: float = 3e-4
    """Adam learning rate"""
    gamma: float = 0.99
    """discount factor"""
    termination_penalty: float = 0.0
    """training reward only: extra cost per remaining step charged when an episode
    terminates early (uavugv_env.rl.wrappers). Off by default: the env's alive bonus
    (RewardWeights.alive) already makes ending early cost reward; evaluations report
    the env's own return"""
    hidden: int = 128
    """width of the two hidden layers of every module"""
    seed: int = 0
    """RLlib seed"""
    address: str | None = None
    """Ray cluster address (e.g. auto); default: start a local Ray"""
    num_cpus: int = 2
    """CPUs of the local Ray (ignored with --address)"""
    num_env_runners: int = 0
    """remote sampling workers (0: sample in the driver)"""
    eval_every: int = 20_000
    """evaluate every this many environment steps"""
    eval_episodes: int = 5
    """evaluation episodes (fixed seeds)"""
    eval_seed: int = 1_000_000
    """first evaluation seed"""
    out: str = "runs/rllib"
    """output directory (checkpoints, eval.csv, TensorBoard logs, COMMAND.txt)"""
    resume: str | None = None
    """RLlib checkpoint directory to resume from; the env settings are its own"""
    trust_pickle: bool = False
    """allow ``--resume`` to unpickle the RLlib checkpoint (a pickle runs any code it
    carries: only for checkpoints you made or whose source you trust)"""
    progress: bool = True
    """show a progress bar"""
    torch_threads: int = 1
    """torch intra-op threads in the driver"""


def parse_args(argv=None) -> Args:
    """Command-line flags from the dataclass fields; help texts from their docstrings."""
    return parse_dataclass(Args, argv, __doc__.split("\n")[0])


def env_creator(config: dict):
    """RLlib env factory: the ParallelEnv wrapped by ``ParallelPettingZooEnv``.

    ``config`` holds the env's keyword arguments and ``termination_penalty`` (c): when an
    episode terminates early every agent's last reward is lowered by
    c · (max_cycles − steps), as :class:`uavugv_env.rl.wrappers.TerminationPenalty` does.
    """
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import uavugv_env
    from uavugv_env.rl.wrappers import termination_penalty

    config = dict(config)
    per_step = float(config.pop("termination_penalty", 0.0))

    class PenalizedEnv(ParallelPettingZooEnv):
        def step(self, action_dict):
            obs, rew, term, trunc, info = super().step(action_dict)
            if per_step and term["__all__"]:
                core = self.par_env.core
                cost = termination_penalty(per_step, core.steps, self.par_env.max_cycles)
                rew = {a: r - cost for a, r in rew.items()}
            return obs, rew, term, trunc, info

    return PenalizedEnv(uavugv_env.parallel_env(**config))


def policy_mapping(agent_id, episode=None, **kwargs) -> str:
    """``uav`` → module ``uav``; every ``ugv_k`` → the shared module ``ugv``."""
    return "uav" if agent_id == "uav" else "ugv"


def _fail(message) -> None:
    """One line on stderr and exit status 2 (a usage error)."""
    usage_exit("train_rllib.py", message)


def check_args(args: Args) -> dict:
    """Refuse unusable arguments before any work (module docstring); returns the env
    settings of this run (a resumed run's own)."""
    from uavugv_env.cli import UsageError, check_number, writable_dir

    try:
        for flag, value, low in (
            ("--total-timesteps", args.total_timesteps, 1),
            ("--train-batch-size", args.train_batch_size, 1),
            ("--minibatch-size", args.minibatch_size, 1),
            ("--num-epochs", args.num_epochs, 1),
            ("--hidden", args.hidden, 1),
            ("--num-cpus", args.num_cpus, 1),
            ("--num-env-runners", args.num_env_runners, 0),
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
    except UsageError as exc:
        _fail(exc)
    try:
        check_installed((("ray", "rllib"), ("torch", "rl"), ("tqdm", "rl")))
    except UsageError as exc:
        _fail(exc)

    env_kwargs = {
        "num_ugvs": args.num_ugvs,
        "observation_mode": args.observation_mode,
        "max_cycles": args.max_cycles,
    }
    if args.resume:
        try:
            previous = read_resume_run(args.resume, "rllib", "train_rllib.py")
        except UsageError as exc:
            _fail(exc)
        resume = Path(args.resume)
        if not (resume / "learner_group").is_dir():
            _fail(f"--resume {args.resume}: not an RLlib checkpoint (resume from OUT/last)")
        if not args.trust_pickle:
            _fail(
                f"--resume {args.resume}: an RLlib checkpoint is a pickle, which runs any "
                "code it carries; give --trust-pickle only for a checkpoint you made or "
                "whose source you trust"
            )
        env_kwargs = previous["env_kwargs"]
    if env_kwargs["observation_mode"] == "image":
        _fail("train_rllib.py supports flat-vector observation modes, not image")
    try:
        from uavugv_env.envs import UavUgvParallelEnv

        UavUgvParallelEnv(**env_kwargs).close()  # built, never stepped
    except (ValueError, TypeError) as exc:
        _fail(exc)
    try:
        writable_dir(args.out, "--out")
    except UsageError as exc:
        _fail(exc)
    return env_kwargs


def main(argv=None) -> None:
    args = parse_args(argv)
    env_kwargs = check_args(args)

    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    from uavugv_env.envs import UavUgvParallelEnv
    from uavugv_env.rl.checkpoints import RLlibTeamPolicy, read_run, write_run
    from uavugv_env.rl.evaluation import PeriodicEvaluator

    torch.set_num_threads(args.torch_threads)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    command = record_command(out, argv)

    # 1. The run's description (a resumed checkpoint's env settings win).
    run = {
        "kind": "rllib",
        "termination_penalty": args.termination_penalty,
        "env_kwargs": env_kwargs,
        "command": command,
    }
    write_run(out, run)

    # 2. Ray: local (2 CPUs by default) or an existing cluster.
    if args.address:
        ray.init(address=args.address, log_to_driver=False)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    register_env("uavugv_parallel", env_creator)

    # 3. PPO with two modules; every UGV maps to the shared "ugv" module.
    module = RLModuleSpec(model_config={"fcnet_hiddens": [args.hidden] * 2})
    config = (
        PPOConfig()
        .environment(
            "uavugv_parallel",
            env_config={**env_kwargs, "termination_penalty": args.termination_penalty},
        )
        .env_runners(num_env_runners=args.num_env_runners)
        .multi_agent(policies={"uav", "ugv"}, policy_mapping_fn=policy_mapping)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"uav": module, "ugv": module}))
        .training(
            train_batch_size_per_learner=args.train_batch_size,
            minibatch_size=args.minibatch_size,
            num_epochs=args.num_epochs,
            lr=args.learning_rate,
            gamma=args.gamma,
        )
        .debugging(seed=args.seed)
    )
    algo = config.build_algo()
    env_steps = 0
    if args.resume:
        algo.restore_from_path(str(Path(args.resume).resolve()))
        env_steps = int(read_run(args.resume).get("env_steps", 0))
        print(f"resumed {args.resume} at {env_steps} steps")

    # 4. Evaluation in the driver, checkpoints, logs.
    evaluator = PeriodicEvaluator(
        env_kwargs,
        range(args.eval_seed, args.eval_seed + args.eval_episodes),
        out,
        termination_penalty=args.termination_penalty,
    )
    eval_env = UavUgvParallelEnv(**env_kwargs)
    writer = SummaryWriter(str(out / "tb"))

    def save(tag: str) -> None:
        algo.save_to_path(str(out / tag))
        write_run(out / tag, {**run, "env_steps": env_steps})

    def evaluate() -> None:
        modules = {m: algo.get_module(m) for m in ("uav", "ugv")}
        team = RLlibTeamPolicy(modules, eval_env)
        means, best = evaluator(
            team, env_steps, log=lambda k, v: writer.add_scalar(k, v, env_steps)
        )
        save("last")
        if best:
            save("best")
        bar.write(
            f"[eval @ {env_steps}] return {means['episode_return']:.1f}  "
            f"all-in-view {means['all_in_view_frac']:.3f}  "
            f"centroid {means['centroid_error_px']:.2f} px" + ("  (best)" if best else "")
        )

    # 5. Train: one iteration samples ~train_batch_size environment steps.
    bar = tqdm(total=args.total_timesteps, initial=env_steps, disable=not args.progress)
    last_eval = env_steps
    while env_steps < args.total_timesteps:
        result = algo.train()
        sampled = int(result["env_runners"]["num_env_steps_sampled"])
        env_steps += sampled
        bar.update(sampled)
        ret = result["env_runners"].get("episode_return_mean")
        if ret is not None:
            writer.add_scalar("train/episode_return_mean", float(ret), env_steps)
        if env_steps - last_eval >= args.eval_every:
            evaluate()
            last_eval = env_steps
    if env_steps > last_eval or not (out / "last").exists():
        evaluate()
    bar.close()
    writer.close()
    algo.stop()
    ray.shutdown()
    print(f"done: {env_steps} environment steps; checkpoints in {out / 'best'}, {out / 'last'}")


if __name__ == "__main__":
    main()
