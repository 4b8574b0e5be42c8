"""Train a centralized PPO (or SAC) policy on ``gym.make("UavUgv-v0")`` with stable-baselines3.

One policy acts for the whole team (action (3 + 2N,)). Every observation mode works:
flat ``Box`` modes use ``MlpPolicy`` — with ``--extractor set`` a permutation-invariant
DeepSets extractor over the UAV's anonymous detection set
(:class:`uavugv_env.rl.SetExtractor`) — and ``image`` uses ``MultiInputPolicy`` (a small CNN on
the camera image, :class:`uavugv_env.rl.SmallImageExtractor`, plus an MLP on the vector).

Every ``--eval-every`` environment steps the policy is evaluated deterministically on
``--eval-episodes`` fixed seeds (``--eval-seed``, ``--eval-seed`` + 1, …) and the env's
metrics are appended to ``OUT/eval.csv`` and logged to TensorBoard (``OUT/tb``);
``OUT/best`` keeps the best evaluation (mean return), ``OUT/last`` the latest; each
holds ``policy.safetensors`` (the policy's tensors) and ``run.json`` (the env and network
settings; :mod:`uavugv_env.rl.checkpoints`), a format that cannot run code when loaded
(load with ``baselines/evaluate.py``). ``OUT/last`` also holds ``resume.pt``, the
optimizer state and step counters for ``--resume`` (tensors and numbers, read with
``torch.load(weights_only=True)``); no SB3 ``model.zip`` (a pickle) is written.

    python baselines/train_ppo.py --observation-mode anonymous --extractor set \\
        --total-timesteps 200000 --n-envs 2 --out runs/ppo_anonymous_set
    python baselines/train_ppo.py --resume runs/ppo_anonymous_set/last --total-timesteps 400000
    tensorboard --logdir runs/ppo_anonymous_set/tb

The defaults (learning rate 1e-4, 5 epochs, γ = 0.95, initial std 0.2, world-frame task
features) are those of the shipped checkpoints in ``baselines/checkpoints/``, chosen from
3-minute runs; each checkpoint's ``COMMAND.txt`` holds its full command.

``--total-timesteps`` counts environment steps in total, including those of a resumed
checkpoint. A resumed run keeps the checkpoint's env settings, network and algorithm
hyperparameters (``run.json``). SAC resumes its weights but not its replay buffer.

A bad argument (a count below one such as ``--total-timesteps 0`` or ``--n-envs 0``, a
learning rate that is not a finite number > 0, γ or λ outside [0, 1], an unknown choice,
an ``--out`` that is not a writable folder, a ``--resume`` without a run of this script
to resume, env settings the env refuses, a missing package) stops the script before any
env is stepped, with one line ``train_ppo.py: error: ...`` and exit status 2.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from uavugv_env.cli import check_installed, read_resume_run, usage_exit
from uavugv_env.dataclass_cli import parse_dataclass, record_command


@dataclass
class Args:
    algo: str = "ppo"
    """learning algorithm: ppo or sac"""
    observation_mode: str = "known_ids"
    """env observation mode: known_ids, anonymous, image (or any other mode of the env)"""
    extractor: str = "mlp"
    """features extractor for Box modes: mlp or set (DeepSets over the detections)"""
    world_task: bool = True
    """append the centroid error e_σ rotated into world axes by the IMU yaw (2 features,
    uavugv_env.rl.extractors.WorldTask) to the policy's input: the UAV's action is a
    world-frame velocity but the image turns with the (random) yaw; not with --cnn nature"""
    num_ugvs: int = 4
    """number N of UGVs"""
    max_cycles: int = 900
    """episode length in steps (900 = 30 s)"""
    n_envs: int = 2
    """parallel training envs (worlds)"""
    vec_env: str = "dummy"
    """how the n_envs worlds run: dummy (SB3's DummyVecEnv of gym.make envs) or batched
    (one batched vector env, uavugv_env.rl.vec_env.BatchedVecEnv, every mode and UAV
    model; the fast choice for many envs)"""
    ground_backend: str = "pymunk"
    """ground physics: pymunk (faithful contacts) or kinematic (numpy, for large batches)"""
    total_timesteps: int = 200_000
    """environment steps to train for, in total (a resumed run counts its earlier steps)"""
    seed: int = 0
    """seed of the training envs and of torch"""
    learning_rate: float = 1e-4
    """Adam learning rate"""
    n_steps: int = 1024
    """PPO: rollout steps per env between updates"""
    batch_size: int = 256
    """minibatch size"""
    n_epochs: int = 5
    """PPO: epochs per update"""
    gamma: float = 0.95
    """discount factor (0.95: a 20-step, 0.7 s horizon; with the alive bonus an early end
    still costs about 55 steps' worth of reward)"""
    gae_lambda: float = 0.95
    """PPO: GAE lambda"""
    ent_coef: float = 0.0
    """PPO: entropy bonus coefficient"""
    termination_penalty: float = 0.0
    """training reward only: extra cost per remaining step charged when an episode
    terminates early (uavugv_env.rl.wrappers). Off by default: the env's alive bonus
    (RewardWeights.alive) already makes ending early cost reward; evaluations report
    the env's own return"""
    normalize_reward: bool = True
    """scale training rewards by a running estimate of the return's std (SB3 VecNormalize,
    observations untouched, so checkpoints need no statistics at inference)"""
    log_std_init: float = -1.6
    """initial log standard deviation of the Gaussian policy (std 0.2)"""
    hidden: int = 128
    """width of the two hidden layers of the policy and value networks"""
    cnn: str = "small"
    """image mode: CNN on the camera image, small (uavugv_env.rl.SmallImageExtractor, a
    checkpoint of about 2 MB) or nature (SB3's NatureCNN via CombinedExtractor, ~6 MB)"""
    cnn_features: int = 64
    """image mode: output size of the CNN on the camera image"""
    buffer_size: int = 200_000
    """SAC: replay buffer size"""
    learning_starts: int = 1000
    """SAC: random steps before learning"""
    eval_every: int = 20_000
    """evaluate every this many environment steps"""
    eval_episodes: int = 5
    """evaluation episodes (fixed seeds)"""
    eval_seed: int = 1_000_000
    """first evaluation seed"""
    out: str = "runs/ppo"
    """output directory (checkpoints, eval.csv, TensorBoard logs, COMMAND.txt)"""
    resume: str | None = None
    """checkpoint directory (OUT/last) to resume from; its env settings, network and
    hyperparameters are used"""
    trust_pickle: bool = False
    """--resume from an older run's SB3 model.zip (a pickle: it runs any code it carries,
    so only for files whose source you trust)"""
    max_minutes: float = 0.0
    """stop after this much wall-clock time (0: no limit); checkpoints are kept"""
    progress: bool = True
    """show a progress bar"""
    torch_threads: int = 1
    """torch intra-op threads"""


def parse_args(argv=None) -> Args:
    """Command-line flags from the dataclass fields; help texts from their docstrings."""
    return parse_dataclass(Args, argv, __doc__.split("\n")[0])


def _fail(message) -> None:
    """One line on stderr and exit status 2 (a usage error)."""
    usage_exit("train_ppo.py", message)


def check_args(args: Args) -> tuple[dict | None, dict]:
    """Refuse unusable arguments before any work (module docstring); returns the resumed
    run's ``run.json`` (or ``None``) and the env settings of this run."""
    from uavugv_env.cli import UsageError, check_number, writable_dir

    for flag, value, allowed in (
        ("--algo", args.algo, ("ppo", "sac")),
        ("--extractor", args.extractor, ("mlp", "set")),
        ("--cnn", args.cnn, ("small", "nature")),
        ("--vec-env", args.vec_env, ("dummy", "batched")),
    ):
        if value not in allowed:
            _fail(f"{flag} {value!r} is not one of {', '.join(allowed)}")
    if args.vec_env == "batched" and args.termination_penalty:
        _fail("--termination-penalty needs --vec-env dummy (it wraps each env)")
    try:
        for flag, value, low in (
            ("--total-timesteps", args.total_timesteps, 1),
            ("--n-envs", args.n_envs, 1),
            ("--n-steps", args.n_steps, 1),
            ("--batch-size", args.batch_size, 2 if args.algo == "ppo" else 1),
            ("--n-epochs", args.n_epochs, 1),
            ("--hidden", args.hidden, 1),
            ("--cnn-features", args.cnn_features, 1),
            ("--buffer-size", args.buffer_size, 1),
            ("--learning-starts", args.learning_starts, 0),
            ("--eval-every", args.eval_every, 1),
            ("--eval-episodes", args.eval_episodes, 1),
            ("--eval-seed", args.eval_seed, 0),
            ("--seed", args.seed, 0),
            ("--torch-threads", args.torch_threads, 1),
            ("--ent-coef", args.ent_coef, 0.0),
            ("--termination-penalty", args.termination_penalty, 0.0),
            ("--max-minutes", args.max_minutes, 0.0),
        ):
            check_number(flag, value, low)
        check_number("--learning-rate", args.learning_rate, 0.0, strict=True)
        check_number("--gamma", args.gamma, 0.0, 1.0)
        check_number("--gae-lambda", args.gae_lambda, 0.0, 1.0)
        check_number("--log-std-init", args.log_std_init)
        if args.algo == "ppo" and args.n_steps * args.n_envs < 2:
            raise UsageError("--n-steps times --n-envs must be at least 2 (PPO's rollout)")
    except UsageError as exc:
        _fail(exc)
    try:
        check_installed((m, "rl") for m in ("torch", "stable_baselines3"))
    except UsageError as exc:
        _fail(exc)

    # The run to resume: a run.json of this script and the files --resume reads.
    env_kwargs = {
        "num_ugvs": args.num_ugvs,
        "observation_mode": args.observation_mode,
        "max_cycles": args.max_cycles,
        "ground_backend": args.ground_backend,
    }
    previous = None
    if args.resume:
        from uavugv_env.rl.checkpoints import RESUME_FILE

        try:
            previous = read_resume_run(args.resume, "sb3", "train_ppo.py")
        except UsageError as exc:
            _fail(exc)
        resume = Path(args.resume)
        resume = resume.parent if resume.is_file() else resume
        if "networks" in previous and not (resume / RESUME_FILE).is_file():
            _fail(f"--resume {args.resume}: no {RESUME_FILE} (resume from OUT/last)")
        if "networks" not in previous:
            if not (resume / "model.zip").is_file():
                _fail(f"--resume {args.resume}: neither networks in run.json nor a model.zip")
            if not args.trust_pickle:
                _fail(
                    f"--resume {args.resume}: only SB3's model.zip, a pickle that runs any "
                    "code it carries; add --trust-pickle if you trust its source"
                )
        env_kwargs = previous["env_kwargs"]
        extractor = previous["extractor"]
    else:
        extractor = args.extractor

    # The env settings, as the training envs will get them (built, never stepped).
    if env_kwargs["observation_mode"] == "image" and extractor == "set":
        _fail("--extractor set needs a Box observation (not image)")
    try:
        if args.vec_env == "batched":  # the vector env BatchedVecEnv wraps
            from uavugv_env.envs.vector import UavUgvVectorEnv

            UavUgvVectorEnv(1, autoreset_mode="SameStep", **env_kwargs).close()
        else:
            import gymnasium as gym

            import uavugv_env  # noqa: F401  (registers UavUgv-v0)

            probe = gym.make("UavUgv-v0", **env_kwargs)
            if previous is None and extractor == "set":
                from uavugv_env.rl.extractors import set_extractor_kwargs

                set_extractor_kwargs(probe)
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

    # Heavy imports after parsing, so --help is instant.
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    import uavugv_env  # noqa: F401  (registers UavUgv-v0)
    from uavugv_env.envs import UavUgvParallelEnv
    from uavugv_env.rl.checkpoints import (
        RESUME_FILE,
        load_resume_state,
        network_policy_class,
        policy_kwargs_from_spec,
        save_networks,
        save_resume_state,
        write_run,
    )
    from uavugv_env.rl.evaluation import PeriodicEvaluator, SB3TeamPolicy
    from uavugv_env.rl.extractors import (
        FlatWorldExtractor,
        SetExtractor,
        SmallImageExtractor,
        set_extractor_kwargs,
        world_task_kwargs,
    )
    from uavugv_env.rl.vec_env import BatchedVecEnv
    from uavugv_env.rl.wrappers import TerminationPenalty

    torch.set_num_threads(args.torch_threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = record_command(out, argv)

    # 1. The run's description (the env settings of a resumed checkpoint win).
    if previous is not None:
        asked = {
            "num_ugvs": args.num_ugvs,
            "observation_mode": args.observation_mode,
            "max_cycles": args.max_cycles,
            "ground_backend": args.ground_backend,
        }
        if env_kwargs != asked:
            print(f"resuming: using the checkpoint's env settings {env_kwargs}")
        args.algo, args.extractor = previous["algo"], previous["extractor"]
        args.world_task = previous.get("world_task", False)
    image = env_kwargs["observation_mode"] == "image"
    if args.algo == "ppo":
        algo_kwargs = {
            "n_steps": args.n_steps,
            "n_epochs": args.n_epochs,
            "gae_lambda": args.gae_lambda,
            "ent_coef": args.ent_coef,
        }
    else:
        algo_kwargs = {"buffer_size": args.buffer_size, "learning_starts": args.learning_starts}
    algo_kwargs.update(
        learning_rate=args.learning_rate, batch_size=args.batch_size, gamma=args.gamma
    )
    if previous is not None and "algo_kwargs" in previous:
        algo_kwargs = previous["algo_kwargs"]
        args.gamma = algo_kwargs["gamma"]
    run = {
        "kind": "sb3",
        "algo": args.algo,
        "extractor": args.extractor,
        "world_task": args.world_task,
        "termination_penalty": args.termination_penalty,
        "env_kwargs": env_kwargs,
        "algo_kwargs": algo_kwargs,
        "command": command,
    }
    write_run(out, run)

    # 2. Vectorized training envs (Monitor-wrapped by make_vec_env), seeded.
    # The Monitor (episode stats in the logs) sees the env's reward, before the penalty.
    if args.vec_env == "batched":
        venv = VecMonitor(BatchedVecEnv(args.n_envs, **env_kwargs))
        venv.seed(args.seed)
    else:
        venv = make_vec_env(
            "UavUgv-v0",
            n_envs=args.n_envs,
            seed=args.seed,
            env_kwargs=env_kwargs,
            wrapper_class=TerminationPenalty if args.termination_penalty else None,
            wrapper_kwargs={"per_step": args.termination_penalty}
            if args.termination_penalty
            else None,
        )
    if args.normalize_reward:
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=args.gamma)

    # 3. The model: new, or resumed from a checkpoint.
    algo_cls = {"ppo": PPO, "sac": SAC}[args.algo]
    tb_dir = str(out / "tb")
    common = {
        "env": venv,
        "seed": args.seed,
        "device": "cpu",
        "tensorboard_log": tb_dir,
        "verbose": 0,
        **algo_kwargs,
    }
    resume_dir = Path(args.resume) if args.resume else None
    if resume_dir is not None and resume_dir.is_file():
        resume_dir = resume_dir.parent
    if resume_dir is not None and "networks" in previous:
        # The same network (from run.json), then its weights, optimizer and counters.
        spec = previous["networks"]["policy"]
        policy_kwargs = policy_kwargs_from_spec(spec)
        use_sde = policy_kwargs.pop("use_sde", False)
        model = algo_cls(
            network_policy_class(spec),
            policy_kwargs=policy_kwargs,
            use_sde=use_sde,
            **common,
        )
        load_resume_state(model, resume_dir / RESUME_FILE)
        print(f"resumed {resume_dir} at {model.num_timesteps} steps")
    elif resume_dir is not None:  # an older run's model.zip (--trust-pickle checked)
        zip_path = resume_dir / "model.zip"
        model = algo_cls.load(zip_path, env=venv, device="cpu", tensorboard_log=tb_dir)
        print(f"resumed {zip_path} at {model.num_timesteps} steps")
    else:
        policy_kwargs = {"net_arch": [args.hidden, args.hidden], "log_std_init": args.log_std_init}
        probe = gym.make("UavUgv-v0", **env_kwargs)
        world = {"world_task": world_task_kwargs(probe)} if args.world_task else {}
        if args.extractor == "set":
            policy_kwargs["features_extractor_class"] = SetExtractor
            policy_kwargs["features_extractor_kwargs"] = {**set_extractor_kwargs(probe), **world}
        elif image and args.cnn == "small":
            policy_kwargs["features_extractor_class"] = SmallImageExtractor
            policy_kwargs["features_extractor_kwargs"] = {
                "cnn_features": args.cnn_features,
                **world,
            }
        elif image:
            policy_kwargs["features_extractor_kwargs"] = {"cnn_output_dim": args.cnn_features}
        elif world:
            policy_kwargs["features_extractor_class"] = FlatWorldExtractor
            policy_kwargs["features_extractor_kwargs"] = world
        probe.close()
        policy = "MultiInputPolicy" if image else "MlpPolicy"
        model = algo_cls(policy, policy_kwargs=policy_kwargs, **common)

    # 4. Periodic evaluation on fixed seeds; best and last checkpoints.
    evaluator = PeriodicEvaluator(
        env_kwargs,
        range(args.eval_seed, args.eval_seed + args.eval_episodes),
        out,
        termination_penalty=args.termination_penalty,
    )
    eval_env = UavUgvParallelEnv(**env_kwargs)

    def save(tag: str) -> None:
        save_networks(out / tag, run, {"policy": model})  # tensors + run.json
        if tag == "last":
            save_resume_state(model, out / tag / RESUME_FILE)

    class EvalCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.last_eval = model.num_timesteps

        def evaluate(self) -> None:
            self.last_eval = self.num_timesteps
            team = SB3TeamPolicy(self.model, eval_env)
            means, best = evaluator(team, self.num_timesteps, log=self.logger.record)
            self.logger.dump(self.num_timesteps)
            save("last")
            if best:
                save("best")
            print(
                f"[eval @ {self.num_timesteps}] return {means['episode_return']:.1f}  "
                f"all-in-view {means['all_in_view_frac']:.3f}  "
                f"centroid {means['centroid_error_px']:.2f} px" + ("  (best)" if best else "")
            )

        def _on_rollout_start(self) -> None:  # after an update: evaluate fresh weights
            if self.num_timesteps - self.last_eval >= args.eval_every:
                self.evaluate()

        def _on_step(self) -> bool:
            return not (args.max_minutes and time.time() - started > 60 * args.max_minutes)

        def _on_training_end(self) -> None:  # the final weights become "last"
            if self.num_timesteps > self.last_eval or not (out / "last").exists():
                self.evaluate()

    # 5. Train.
    started = time.time()
    remaining = max(args.total_timesteps - model.num_timesteps, 0)
    model.learn(
        total_timesteps=remaining,
        callback=EvalCallback(),
        reset_num_timesteps=args.resume is None,
        progress_bar=args.progress,
        tb_log_name=args.algo.upper(),
    )
    venv.close()
    print(f"done: {model.num_timesteps} steps; checkpoints in {out / 'best'} and {out / 'last'}")


if __name__ == "__main__":
    main()
