"""A new user's first try: SB3 PPO with every default, against the zero action.

Trains exactly what a new user would write,

    PPO("MlpPolicy", make_vec_env("UavUgv-v0", n_envs=8, env_kwargs={"observation_mode": "anonymous"}))
    model.learn(150_000)

then evaluates the trained policy (deterministic, SB3's ``predict(deterministic=True)``)
and the zero action (every robot stands still) on the same held-out seeds with
``max_cycles`` 600, and prints one table row per policy: mean centroid error (px),
fraction of steps with every UGV in view, formation error (m²), episode length and
return. The check passes when the trained policy's mean centroid error is below the zero
action's and its all-in-view fraction is at least the zero action's − 0.02
(issue 12, item 3).

``--diagnose`` adds the rows that explain a failure: the trained policy acting
stochastically (as during training), the mean of each reward term per step and how the
episodes ended (truncated, lost UGV, altitude limit).

    nice -n 10 python benchmarks/first_try.py                 # ~2–4 min on 2 busy cores
    nice -n 10 python benchmarks/first_try.py --diagnose --seed 0
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--timesteps", type=int, default=150_000, help="PPO training steps")
    p.add_argument("--n-envs", type=int, default=8, help="training envs (make_vec_env)")
    p.add_argument("--seed", type=int, default=None, help="training seed (SB3 default: None)")
    p.add_argument("--eval-seeds", type=int, default=10, help="held-out evaluation seeds")
    p.add_argument("--eval-seed", type=int, default=2_000_000, help="first evaluation seed")
    p.add_argument("--max-cycles", type=int, default=600, help="evaluation episode length")
    p.add_argument(
        "--diagnose",
        action="store_true",
        help="also the stochastic policy, reward terms, episode ends",
    )
    p.add_argument("--torch-threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument(
        "--env-kwargs",
        default="{}",
        help="JSON of extra env keywords for training and evaluation (diagnosis only, e.g. "
        "'{\"random_yaw\": true}' for the env's earlier default); the check is without",
    )
    return p.parse_args(argv)


def evaluate(env, act, seeds) -> dict:
    """Mean metrics, reward terms and episode ends of ``act(obs) -> action`` over seeds."""
    from uavugv_env.envs.reward import REWARD_TERMS

    cent, view, form, lengths, returns = [], [], [], [], []
    terms = dict.fromkeys(REWARD_TERMS, 0.0)
    ends = {"truncated": 0, "lost_ugv": 0, "altitude": 0}
    steps = 0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        c = v = f = r = 0.0
        n = 0
        while True:
            obs, rew, term, trunc, info = env.step(act(obs))
            m = info["metrics"]
            c += m["centroid_error_px"]
            v += m["ugvs_in_fov"] == m["num_ugvs"]
            f += m["formation_error_m2"]
            r += rew
            n += 1
            for k in REWARD_TERMS:
                terms[k] += float(info["reward_terms"][k])
            if term or trunc:
                break
        steps += n
        h = m["uav_height_m"]
        uav = env.unwrapped.config.sim.uav
        if trunc and not term:
            ends["truncated"] += 1
        elif h <= uav.min_height_m + 1e-6 or h >= uav.max_height_m - 1e-6:
            ends["altitude"] += 1
        else:
            ends["lost_ugv"] += 1
        cent.append(c / n)
        view.append(v / n)
        form.append(f / n)
        lengths.append(n)
        returns.append(r)
    return {
        "centroid_error_px": float(np.mean(cent)),
        "all_in_view_frac": float(np.mean(view)),
        "formation_error_m2": float(np.mean(form)),
        "length": float(np.mean(lengths)),
        "return": float(np.mean(returns)),
        "terms": {k: v / steps for k, v in terms.items()},
        "ends": ends,
    }


def main(argv=None) -> bool:
    args = parse_args(argv)
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import uavugv_env  # noqa: F401  (registers UavUgv-v0)

    torch.set_num_threads(args.torch_threads)
    extra = json.loads(args.env_kwargs)

    # 1. Exactly the first try: every default but the observation mode.
    t0 = time.time()
    venv = make_vec_env(
        "UavUgv-v0",
        n_envs=args.n_envs,
        seed=args.seed,
        env_kwargs={"observation_mode": "anonymous", **extra},
    )
    model = PPO("MlpPolicy", venv, seed=args.seed, device="cpu")
    model.learn(args.timesteps)
    venv.close()
    train_s = time.time() - t0

    # 2. The trained policy and the zero action on the same held-out seeds.
    env = gym.make("UavUgv-v0", observation_mode="anonymous", max_cycles=args.max_cycles, **extra)
    seeds = range(args.eval_seed, args.eval_seed + args.eval_seeds)
    zero = np.zeros(env.action_space.shape, np.float32)
    rows = {
        "zero action": evaluate(env, lambda obs: zero, seeds),
        "PPO defaults": evaluate(env, lambda o: model.predict(o, deterministic=True)[0], seeds),
    }
    if args.diagnose:
        torch.manual_seed(0)
        rows["PPO stochastic"] = evaluate(
            env, lambda o: model.predict(o, deterministic=False)[0], seeds
        )

    # 3. The table and the check.
    print(
        f"SB3 PPO defaults, {args.n_envs} envs, {args.timesteps} steps, anonymous: "
        f"trained in {train_s:.0f} s; eval seeds {seeds[0]}..{seeds[-1]}, "
        f"{args.max_cycles} steps" + (f"; env {extra}" if extra else "")
    )
    print("| policy | centroid err (px) | all in view | formation err (m²) | length | return |")
    print("|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(
            f"| {name} | {r['centroid_error_px']:.1f} | {r['all_in_view_frac']:.3f} | "
            f"{r['formation_error_m2']:.3f} | {r['length']:.0f} | {r['return']:.0f} |"
        )
    if args.diagnose:
        print("\nmean reward term per step, and episode ends")
        for name, r in rows.items():
            terms = "  ".join(f"{k} {v:+.3f}" for k, v in r["terms"].items())
            print(f"{name}: {terms}  | ends {r['ends']}")
    z, p = rows["zero action"], rows["PPO defaults"]
    ok_c = p["centroid_error_px"] < z["centroid_error_px"]
    ok_v = p["all_in_view_frac"] >= z["all_in_view_frac"] - 0.02
    print(
        f"\ncentroid {p['centroid_error_px']:.1f} < {z['centroid_error_px']:.1f}: "
        f"{'pass' if ok_c else 'FAIL'};  all in view {p['all_in_view_frac']:.3f} >= "
        f"{z['all_in_view_frac'] - 0.02:.3f}: {'pass' if ok_v else 'FAIL'}"
    )
    print("PASS" if ok_c and ok_v else "FAIL")
    return ok_c and ok_v


if __name__ == "__main__":
    main()
