"""baselines/train_fast.py: GAE, the three algorithms end to end, checkpoints, resume."""

import csv
import importlib.util
import json
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import uavugv_env
from uavugv_env.envs import UavUgvParallelEnv

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tf():
    spec = importlib.util.spec_from_file_location(
        "train_fast", ROOT / "baselines" / "train_fast.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules["train_fast"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _learned_vs_analytic():
    """benchmarks/learned_vs_analytic.py as a module."""
    spec = importlib.util.spec_from_file_location(
        "learned_vs_analytic", ROOT / "benchmarks" / "learned_vs_analytic.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def _args(tf, out, **kw):
    base = dict(
        num_envs=8,
        num_steps=8,
        total_timesteps=8 * 8 * 3,
        max_cycles=20,
        num_ugvs=2,
        hidden=16,
        eval_every=0,
        eval_episodes=1,
        progress=False,
        out=str(out),
    )
    base.update(kw)
    return tf.Args(**base)


def test_gae_matches_a_hand_computed_rollout(tf):
    """T = 3, one world, γ = 0.5, λ = 0.5: a truncation at t = 1 bootstraps with
    V(o_2) and cuts the chain; a termination would not bootstrap."""
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[[0.5]], [[1.0]], [[2.0]]])
    nxt = torch.tensor([[4.0]])
    term = torch.zeros(3, 1, dtype=torch.bool)
    done = torch.tensor([[False], [True], [False]])
    adv, ret = tf.gae(r, v, nxt, term, done, 0.5, 0.5)
    # δ2 = 3 + .5·4 − 2 = 3; A2 = 3.  δ1 = 2 + .5·2 − 1 = 2; A1 = 2 (cut).
    # δ0 = 1 + .5·1 − .5 = 1; A0 = 1 + .25·2 = 1.5.
    assert adv.flatten().tolist() == pytest.approx([1.5, 2.0, 3.0])
    assert ret.flatten().tolist() == pytest.approx([2.0, 3.0, 5.0])
    term[1] = True  # terminated instead: δ1 = 2 − 1 = 1
    adv, _ = tf.gae(r, v, nxt, term, done, 0.5, 0.5)
    assert adv.flatten().tolist() == pytest.approx([1.25, 1.0, 3.0])


def test_running_norm_matches_numpy(tf):
    norm = tf.RunningNorm(3)
    rng = np.random.default_rng(0)
    data = [rng.normal(2.0, 3.0, (n, 3)) for n in (5, 17, 64)]
    for d in data:
        norm.update(torch.from_numpy(d))
    allx = np.concatenate(data)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-5)  # 1e-4 prior count
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-4)


def test_vector_env_agent_views_and_state_match_the_parallel_env():
    """World i of the batched env (seed s + i) has the parallel env's state() and
    per-agent observations at reset (seed s + i)."""
    envs = gym.make_vec(
        "UavUgv-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        num_ugvs=2,
        observation_mode="anonymous",
        noise="per_env",
    )
    obs, _ = envs.reset(seed=5)
    uav, ugv = envs.unwrapped.split_observations(obs)
    state = envs.unwrapped.state()
    assert state.shape == (3, 10) and state.dtype == np.float32
    for i in range(3):
        env = uavugv_env.parallel_env(num_ugvs=2, observation_mode="anonymous")
        o, _ = env.reset(seed=5 + i)
        np.testing.assert_allclose(state[i], env.state(), atol=1e-5)
        np.testing.assert_allclose(uav[i], o["uav"], atol=1e-5)
        np.testing.assert_allclose(ugv[i, 1], o["ugv_1"], atol=1e-5)
    with pytest.raises(ValueError, match="expected"):
        envs.unwrapped.split_observations(obs[:, :-1])


def test_ugv_parts_named_like_uav_parts_repeat_the_uav_values(tf):
    """The centralized policy reads only each UGV's own parts; the others are copies."""
    envs = gym.make_vec(
        "UavUgv-v0", num_envs=4, vectorization_mode="vector_entry_point", num_ugvs=3
    )
    venv = envs.unwrapped
    obs, _ = envs.reset(seed=1)
    obs, *_ = envs.step(np.random.default_rng(0).uniform(-1, 1, (4, 9)).astype(np.float32))
    uav, ugv = venv.split_observations(obs)
    own = set(tf.ugv_own_entries(venv))
    shared = [n for n in venv.ugv_layout.slices if n in venv.uav_layout.slices]
    assert shared and own
    for name in shared:
        sl_g, sl_u = venv.ugv_layout.slices[name], venv.uav_layout.slices[name]
        assert not own & set(range(sl_g.start, sl_g.stop))
        np.testing.assert_array_equal(
            ugv[:, :, sl_g], np.broadcast_to(uav[:, None, sl_u], ugv[:, :, sl_g].shape)
        )


@pytest.mark.parametrize("algo", ["ppo", "ippo", "mappo"])
def test_trainer_end_to_end(tf, tmp_path, algo):
    out = tmp_path / algo
    summary = tf.train(_args(tf, out, algo=algo))
    assert summary["global_step"] == 192 and summary["updates"] == 3
    for key in ("loss/policy", "loss/value", "loss/entropy", "loss/approx_kl"):
        assert math.isfinite(summary[key]), key
    rows = list(csv.DictReader((out / "eval.csv").open()))
    assert len(rows) == 1 and int(rows[0]["timesteps"]) == 192
    assert math.isfinite(float(rows[0]["episode_return"]))
    # Tensors and JSON only: safetensors + a torch file that loads with weights_only.
    from safetensors.torch import load_file

    last = out / "last"
    assert sorted(p.name for p in last.iterdir()) == [
        "policy.safetensors",
        "run.json",
        "trainer.pt",
    ]
    weights = load_file(last / "policy.safetensors")
    state = torch.load(last / "trainer.pt", weights_only=True)
    assert set(state) == {"optimizer", "reward_stats", "generator"}
    run = json.loads((last / "run.json").read_text())
    assert run["kind"] == "fast" and run["algo"] == algo and run["global_step"] == 192
    team, _ = tf.load_checkpoint(out)
    for k, v in team.state_dict().items():
        assert torch.equal(v, weights[k]), k
    # The loaded policy acts on the parallel env, inside the action bounds.
    make_policy, env_kwargs, _ = tf.load_team_policy(out)
    env = UavUgvParallelEnv(**env_kwargs)
    obs, _ = env.reset(seed=0)
    act = make_policy(env).act(obs)
    assert set(act) == set(env.possible_agents)
    assert all(np.all(np.abs(a) <= 1.0) for a in act.values())


def test_mappo_critic_reads_the_state_and_ippo_critics_the_observations(tf):
    mappo = tf.Team("mappo", 5, 4, 2, 10, 8, -1.0, False)
    ippo = tf.Team("ippo", 5, 4, 2, 10, 8, -1.0, False)
    obs, state = torch.randn(3, 13), torch.randn(3, 10)
    assert mappo.value(obs, state).shape == (3, 1)
    assert ippo.value(obs, state).shape == (3, 3)
    assert torch.equal(mappo.value(obs + 1.0, state), mappo.value(obs, state))
    assert not torch.equal(mappo.value(obs, state + 1.0), mappo.value(obs, state))
    assert torch.equal(ippo.value(obs, state + 1.0), ippo.value(obs, state))
    # One shared UGV policy: swapping two UGVs' observations swaps their actions.
    swapped = torch.cat([obs[:, :5], obs[:, 9:13], obs[:, 5:9]], dim=1)
    a, b = ippo.mean(obs), ippo.mean(swapped)
    assert torch.allclose(a[:, 3:5], b[:, 5:7]) and torch.allclose(a[:, 5:7], b[:, 3:5])


def test_log_prob_and_entropy_match_torch_normal(tf):
    team = tf.Team("ippo", 5, 4, 2, 10, 8, -0.7, False)
    obs = torch.randn(6, 13)
    mean, log_std = team.mean(obs), team.log_std_all()
    act = torch.randn(6, 7)
    ref = torch.distributions.Normal(mean, log_std.exp())
    assert torch.allclose(team.log_prob(act, mean, log_std), team.agent_sum(ref.log_prob(act)))
    assert torch.allclose(team.entropy(log_std), team.agent_sum(ref.entropy()[:1]))


def test_resume_continues_from_the_saved_step_with_identical_state(tf, tmp_path):
    out = tmp_path / "run"
    tf.train(_args(tf, out, total_timesteps=128))
    team0, run0, state0 = tf.load_checkpoint(out, with_trainer=True)
    assert run0["global_step"] == 128 and run0["updates"] == 2
    # Save again from the loaded objects: the files hold the same tensors (round trip).
    opt = torch.optim.Adam(team0.parameters(), lr=1e-3)
    opt.load_state_dict(state0["optimizer"])
    tf.save_checkpoint(tmp_path / "copy", team0, state0, run0)
    team1, _, state1 = tf.load_checkpoint(tmp_path / "copy", with_trainer=True)
    for k, v in team0.state_dict().items():
        assert torch.equal(v, team1.state_dict()[k])
    assert torch.equal(state0["generator"], state1["generator"])
    exp0 = state0["optimizer"]["state"][0]["exp_avg"]
    assert torch.equal(exp0, state1["optimizer"]["state"][0]["exp_avg"])
    # The checks accept the checkpoint: its env settings, its run folder as --out.
    args = tf.Args(resume=str(out / "last"), progress=False)
    assert tf.check_args(args) == run0["env_kwargs"] and args.out == str(out)
    # A network that does not fit its env is refused before any work (one line, status 2).
    bad = tmp_path / "bad"
    tf.save_checkpoint(bad, team0, state0, run0 | {"network": run0["network"] | {"d_ugv": 3}})
    with pytest.raises(SystemExit) as exc:
        tf.check_args(tf.Args(resume=str(bad), out=str(tmp_path / "never")))
    assert exc.value.code == 2 and not (tmp_path / "never").exists()
    # Resume: the step count, the update count and the settings continue.
    summary = tf.train(_args(tf, out, total_timesteps=192, resume=str(out), algo="mappo"))
    assert summary["global_step"] == 192 and summary["updates"] == 3
    run = json.loads((out / "last" / "run.json").read_text())
    assert run["algo"] == "ppo"  # the checkpoint's algorithm wins
    rows = list(csv.DictReader((out / "eval.csv").open()))
    assert [int(r["timesteps"]) for r in rows] == [128, 192]


def test_a_checkpoint_of_another_kind_is_refused(tf, tmp_path):
    d = tmp_path / "other"
    d.mkdir()
    (d / "run.json").write_text(json.dumps({"kind": "sb3"}))
    (d / "policy.safetensors").write_bytes(b"")
    with pytest.raises(ValueError, match="kind"):
        tf.load_checkpoint(d)
    with pytest.raises(FileNotFoundError):
        tf.load_checkpoint(tmp_path)


def test_bad_algo_is_refused(tf, tmp_path):
    with pytest.raises(ValueError, match="algo"):
        tf.train(_args(tf, tmp_path, algo="dqn"))


def test_learned_vs_analytic_evaluates_fast_checkpoints(tf, tmp_path):
    """Single runs keep their row; ``fast_ppo_s0`` and ``fast_ppo_s1`` (two training
    seeds, one of them the set network) make the row ``fast_ppo (2 seeds)``: the mean of
    the two runs' means (listed in ``table_seeds.csv``) and the t-interval over them."""
    ckpts = tmp_path / "checkpoints"
    tf.train(_args(tf, ckpts / "fast_mappo", algo="mappo", total_timesteps=64))
    tf.train(_args(tf, ckpts / "fast_ppo_s0", seed=0, total_timesteps=64))
    tf.train(_args(tf, ckpts / "fast_ppo_s1", seed=1, network="set", total_timesteps=64))
    bench = _learned_vs_analytic()
    out = tmp_path / "bench"
    rows = bench.main(
        [
            "--seeds",
            "1",
            "--max-cycles",
            "10",
            "--checkpoints",
            str(ckpts),
            "--out",
            str(out),
            "--no-plots",
            "--num-ugvs",
            "2",
        ]
    )
    by_name = {r["policy"]: r for r in rows}
    assert "fast_ppo_s0" not in by_name and "fast_ppo_s1" not in by_name
    for name, k in (("fast_mappo", 1), ("fast_ppo (2 seeds)", 2)):
        row = by_name[name]
        assert row["mode"] == "anonymous" and row["train_seeds"] == k
        assert math.isfinite(row["centroid_error_px"][0])
        assert row["length"][0] == 10  # max_cycles overridden as for every row
    seeds = {r["policy"]: r for r in csv.DictReader((out / "table_seeds.csv").open())}
    assert set(seeds) == {"fast_ppo_s0", "fast_ppo_s1"}
    assert {r["family"] for r in seeds.values()} == {"fast_ppo (2 seeds)"}
    group = by_name["fast_ppo (2 seeds)"]
    for key in ("centroid_error_px", "episode_return"):
        m = [float(r[f"{key}_mean"]) for r in seeds.values()]
        assert group[key][0] == pytest.approx(np.mean(m))
        half = 12.706204736174707 * abs(m[0] - m[1]) / 2  # t(0.975, 1) · s / √2
        assert group[key][2] - group[key][0] == pytest.approx(half, abs=1e-9)
    table = (out / "table.md").read_text()
    assert "| fast_ppo (2 seeds) | anonymous |" in table and "; eval [" in table
    flat = {r["policy"]: r for r in csv.DictReader((out / "table.csv").open())}
    assert flat["fast_ppo (2 seeds)"]["train_seeds"] == "2"


def test_command_line_flags_from_the_dataclass(tf):
    args = tf.parse_args(["--algo", "mappo", "--no-norm-obs", "--num-envs", "64"])
    assert (args.algo, args.norm_obs, args.num_envs) == ("mappo", False, 64)
    assert args.clip_vloss and args.anneal_lr


@pytest.mark.parametrize("algo", ["ppo", "mappo"])
def test_with_a_zero_learning_rate_every_ratio_is_one(tf, tmp_path, algo):
    """The update sees the rollout's policy exactly (same weights, same normalization
    statistics), so without learning the KL estimate is 0 and nothing is clipped."""
    summary = tf.train(_args(tf, tmp_path, algo=algo, learning_rate=0.0, eval_episodes=1))
    assert abs(summary["loss/approx_kl"]) < 1e-6
    assert summary["loss/clip_frac"] == 0.0


@settings(max_examples=200, deadline=None)
@given(m=st.integers(0, 5000), size=st.integers(1, 2048))
def test_minibatches_cover_the_samples_and_none_is_smaller_than_two(tf, m, size):
    """Consecutive slices covering [0, m) exactly, each of 2 samples or more and at most
    ``max(size, 2) + 1`` (a one-sample remainder joins its neighbour); none for m < 2."""
    bounds = tf.minibatch_bounds(m, size)
    if m < 2:
        assert bounds == []
        return
    assert bounds[0][0] == 0 and bounds[-1][1] == m
    assert all(a[1] == b[0] for a, b in zip(bounds, bounds[1:], strict=False))
    assert all(2 <= hi - lo <= max(size, 2) + 1 for lo, hi in bounds)


def test_rollouts_of_resets_only_and_one_sample_remainders_keep_the_weights_finite(tf, tmp_path):
    """Two worlds truncated together after 3 steps, rollouts of one step: every fourth
    rollout holds only reset steps (no valid transition) and the others one sample per
    world; the trainer skips the empty update and the weights and normalizers stay
    finite (a one-sample minibatch made the advantage normalization NaN)."""
    args = _args(
        tf,
        tmp_path / "run",
        num_envs=2,
        num_steps=1,
        num_minibatches=1,
        total_timesteps=2 * 1 * 12,
        max_cycles=3,
    )
    tf.train(args, [])
    from safetensors.torch import load_file

    state = load_file(tmp_path / "run" / "last" / "policy.safetensors")
    assert state and all(torch.isfinite(t.float()).all() for t in state.values())


def test_evaluate_script_reads_fast_checkpoints(tf, tmp_path):
    """``baselines/evaluate.py --checkpoint`` evaluates a train_fast run (its run folder
    or its ``best/``) in the env the run was trained in, without ``--trust-pickle``."""
    tf.train(_args(tf, tmp_path / "run", algo="mappo", total_timesteps=64))
    spec = importlib.util.spec_from_file_location(
        "evaluate_script", ROOT / "baselines" / "evaluate.py"
    )
    evaluate = importlib.util.module_from_spec(spec)
    sys.modules["evaluate_script"] = evaluate  # dataclasses look their module up
    spec.loader.exec_module(evaluate)
    for path in (tmp_path / "run", tmp_path / "run" / "last"):
        out = evaluate.main(["--checkpoint", str(path), "--episodes", "1", "--max-cycles", "10"])
        assert out["summary"]["length"][0] == 10


# --- --network set: the permutation-invariant policy for the anonymous observation -----
def _set_team(tf, num_ugvs=2, hidden=8):
    """A ``ppo`` set team on the anonymous layout of ``num_ugvs`` UGVs, its normalizers
    fed with some observations (non-trivial statistics), and that layout."""
    envs = gym.make_vec(
        "UavUgv-v0",
        num_envs=4,
        vectorization_mode="vector_entry_point",
        num_ugvs=num_ugvs,
        observation_mode="anonymous",
    )
    venv = envs.unwrapped
    run = {
        "algo": "ppo",
        "env_kwargs": {"num_ugvs": num_ugvs},
        "network": {
            "d_uav": venv.uav_layout.size,
            "d_ugv": venv.ugv_layout.size,
            "d_state": 4 + 3 * num_ugvs,
            "hidden": hidden,
            "log_std_init": -1.0,
            "norm_obs": True,
            "ugv_own": tf.ugv_own_entries(venv),
            "arch": "set",
            "set_slots": tf.set_slots(venv.uav_layout),
        },
    }
    torch.manual_seed(0)
    team = tf.build_team(run)
    obs, _ = envs.reset(seed=3)
    team.update_norms(torch.from_numpy(obs), None)
    return team, venv.uav_layout, venv.ugv_layout.size


def _random_obs(layout, d_ugv, n, rng, rows=3):
    obs = rng.uniform(-1.5, 1.5, (rows, layout.size + n * d_ugv)).astype(np.float32)
    m = layout.slices["mask"]
    obs[:, m] = rng.integers(0, 2, (rows, m.stop - m.start))
    return obs


def _permute_slots(obs, layout, perm):
    """``obs`` with the UAV's detection slots (and their mask entries) reordered."""
    out = obs.copy()
    d, m = layout.slices["detections"], layout.slices["mask"]
    slots = obs[:, d].reshape(obs.shape[0], len(perm), -1)
    out[:, d] = slots[:, perm].reshape(obs.shape[0], -1)
    out[:, m] = obs[:, m][:, perm]
    return out


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_set_policy_is_invariant_to_a_permutation_of_the_detection_slots(tf, seed):
    """The Gaussian's mean (and, state-independent, its std), so the action
    distribution, and the value are the same for any order of the slots; an empty slot's
    content changes nothing; the MLP on the same input is not invariant (the test can
    fail)."""
    team, layout, d_ugv = _set_team(tf)
    rng = np.random.default_rng(seed)
    obs = _random_obs(layout, d_ugv, 2, rng)
    m = layout.slices["mask"]
    perm = rng.permutation(m.stop - m.start)
    perm_obs = _permute_slots(obs, layout, perm)
    x, y = torch.from_numpy(obs), torch.from_numpy(perm_obs)
    with torch.no_grad():
        (mu_x, v_x), (mu_y, v_y) = team(x, None), team(y, None)
        act = mu_x + 0.3
        log_std = team.log_std_all()
        lp_x, lp_y = team.log_prob(act, mu_x, log_std), team.log_prob(act, mu_y, log_std)
    assert torch.allclose(mu_x, mu_y, atol=1e-5) and torch.allclose(v_x, v_y, atol=1e-5)
    assert torch.allclose(lp_x, lp_y, atol=1e-4)
    # Garbage in the empty slots: the same outputs.
    d = layout.slices["detections"]
    junk = obs.copy()
    empty = np.repeat(obs[:, m] < 0.5, 2, axis=1)
    junk[:, d] = np.where(empty, rng.uniform(-9, 9, empty.shape), obs[:, d])
    with torch.no_grad():
        assert torch.allclose(team.mean(torch.from_numpy(junk)), mu_x, atol=1e-6)
    # The same statistics from permuted observations (shared across slots, filled only).
    other, *_ = _set_team(tf)
    other.update_norms(y, None)
    team.update_norms(x, None)
    pairs = zip(
        team.set_input.state_dict().values(), other.set_input.state_dict().values(), strict=True
    )
    for a, b in pairs:
        assert torch.allclose(a, b, rtol=1e-9)


def test_the_mlp_is_not_invariant_to_the_slot_order(tf):
    """The reference point of the test above: a plain MLP does see the order."""
    team, layout, d_ugv = _set_team(tf)
    mlp = tf.Team("ppo", layout.size, d_ugv, 2, 10, 8, -1.0, False, team.ugv_own.tolist())
    obs = _random_obs(layout, d_ugv, 2, np.random.default_rng(1))
    obs[:, layout.slices["mask"]] = 1.0
    m = layout.slices["mask"]
    perm = np.roll(np.arange(m.stop - m.start), 1)
    with torch.no_grad():
        a = mlp.mean(torch.from_numpy(obs))
        b = mlp.mean(torch.from_numpy(_permute_slots(obs, layout, perm)))
    assert not torch.allclose(a, b, atol=1e-5)


def test_set_input_rejects_slices_that_are_not_slots(tf):
    with pytest.raises(ValueError, match="are not M slots"):
        tf.SetInput(10, [0, 5], [5, 7])  # 5 entries do not split into 2 slots
    with pytest.raises(ValueError, match="overlap"):
        tf.SetInput(10, [0, 4], [2, 4])
    with pytest.raises(ValueError, match="arch='set' needs algo='ppo'"):
        tf.Team("mappo", 5, 4, 2, 10, 8, -1.0, False, arch="set", set_slots={})


def test_set_network_trains_saves_loads_and_resumes(tf, tmp_path):
    """A few thousand steps end to end; run.json records the network; the loaded policy
    (load_team_policy, as evaluate.py and learned_vs_analytic.py load it) acts exactly
    as the saved weights; a resume keeps the set network and continues the count."""
    out = tmp_path / "set"
    args = _args(tf, out, network="set", num_envs=32, num_steps=16, total_timesteps=2048)
    summary = tf.train(args)
    assert summary["global_step"] == 2048 and summary["updates"] == 4
    assert all(math.isfinite(summary[k]) for k in ("loss/policy", "loss/value"))
    run = json.loads((out / "last" / "run.json").read_text())
    assert run["network"]["arch"] == "set" and run["args"]["network"] == "set"
    assert run["network"]["set_slots"] == {"detections": [0, 12], "mask": [12, 18]}
    team, _ = tf.load_checkpoint(out)
    assert isinstance(team.actor, tf.SetNet) and isinstance(team.critic, tf.SetNet)
    # Round trip: save the loaded team again, load it: identical actions on real episodes.
    _, run0, state0 = tf.load_checkpoint(out, with_trainer=True)
    tf.save_checkpoint(tmp_path / "copy", team, state0, run0)
    make_a, env_kwargs, _ = tf.load_team_policy(out)
    make_b, _, _ = tf.load_team_policy(tmp_path / "copy")
    env = UavUgvParallelEnv(**env_kwargs)
    pa, pb = make_a(env), make_b(env)
    obs, _ = env.reset(seed=4)
    for _ in range(5):
        a, b = pa.act(obs), pb.act(obs)
        assert all(np.array_equal(a[k], b[k]) for k in a)
        flat = np.concatenate([obs[k] for k in env.possible_agents])[None]
        with torch.no_grad():
            mu = team.mean(torch.from_numpy(flat.astype(np.float32)))[0].clamp(-1, 1)
        assert np.array_equal(a["uav"], mu[:3].numpy())
        obs, *_ = env.step(a)
    # Resume: the set network, its statistics and the step count continue.
    args = tf.Args(resume=str(out), progress=False, network="mlp")
    tf.check_args(args)
    summary = tf.train(
        _args(tf, out, resume=str(out), num_envs=32, num_steps=16, total_timesteps=2560)
    )
    assert summary["global_step"] == 2560
    resumed, run1 = tf.load_checkpoint(out)
    assert run1["network"]["arch"] == "set" and isinstance(resumed.actor, tf.SetNet)
    assert resumed.set_input.norm_slot.count > team.set_input.norm_slot.count


def test_reward_weights_train_on_the_changed_reward_and_are_scored_on_the_default(tf, tmp_path):
    """``--reward-weights`` goes into run.json's env_kwargs and the trained env; a bad
    one is refused with status 2 before any work; learned_vs_analytic scores the run on
    the default reward (its note says so)."""
    assert tf.parse_reward_weights(" collision=10 ,formation=1") == {
        "collision": 10.0,
        "formation": 1.0,
    }
    for text, code in (("collision", 2), ("collision=x", 2), ("colision=1", 2)):
        out = tmp_path / f"never_{code}_{len(text)}"
        with pytest.raises(SystemExit) as exc:
            tf.check_args(tf.Args(reward_weights=text, out=str(out)))
        assert exc.value.code == code and not out.exists(), text
    ckpts = tmp_path / "checkpoints"
    out = ckpts / "fast_rw"
    tf.train(_args(tf, out, total_timesteps=64, reward_weights="collision=9"))
    run = json.loads((out / "last" / "run.json").read_text())
    assert run["env_kwargs"]["reward_weights"] == {"collision": 9.0}
    _, env_kwargs, _ = tf.load_team_policy(out)
    assert UavUgvParallelEnv(**env_kwargs).config.reward_weights.collision == 9.0
    bench = _learned_vs_analytic()
    argv = ["--seeds", "1", "--max-cycles", "10", "--no-plots", "--num-ugvs", "2"]
    rows = bench.main([*argv, "--checkpoints", str(ckpts), "--out", str(tmp_path / "b")])
    assert "fast_rw" in {r["policy"] for r in rows}
    assert (
        "fast_rw: trained on reward weights {'collision': 9.0}"
        in (tmp_path / "b" / "table.md").read_text()
    )


def test_team_ugv_command_gives_every_ugv_the_same_mean_and_keeps_the_formation(tf, tmp_path):
    """``--ugv-command team``: one actor output for all UGVs (the mean of every UGV's
    action is the same), one exploration draw for the team, saved and loaded with the setting;
    on the kinematic ground the deterministic policy moves the team as a rigid body, so
    the formation error does not change; the refusals."""
    out = tmp_path / "team"
    tf.train(_args(tf, out, network="set", ugv_command="team", num_ugvs=3, total_timesteps=64))
    team, run = tf.load_checkpoint(out)
    assert run["network"]["ugv_command"] == "team"
    assert team.log_std.shape == (3 + 2 * 3,)
    obs = torch.randn(7, run["network"]["d_uav"] + 3 * run["network"]["d_ugv"])
    assert team.actor(*team._ppo_input(obs)).shape == (7, 5)
    mu = team.mean(obs)
    for k in (1, 2):
        assert torch.equal(mu[:, 3:5], mu[:, 3 + 2 * k : 5 + 2 * k])
    assert torch.all(torch.linalg.vector_norm(mu[:, 3:5], dim=1) <= 1.0 + 1e-6)
    # Exploration: one draw for the team; the density is the 5-entry Gaussian's.
    log_std = team.log_std_all()
    act = team.sample(mu, log_std, torch.Generator().manual_seed(0))
    for k in (1, 2):
        assert torch.equal(act[:, 3:5], act[:, 3 + 2 * k : 5 + 2 * k])
    _assert_gaussian_of_first(team, act, mu, log_std, 5)
    make_policy, env_kwargs, _ = tf.load_team_policy(out)
    env = UavUgvParallelEnv(**{**env_kwargs, "max_cycles": 200})
    obs, _ = env.reset(seed=4)
    policy = make_policy(env)
    policy.team.actor.apply(  # a policy that drives the team (the trained one barely moves)
        lambda m: (
            torch.nn.init.normal_(m.weight, std=1.0) if isinstance(m, torch.nn.Linear) else None
        )
    )
    errors = []
    start = env.core.sim.ground.point_positions.copy()
    while env.agents:
        act = policy.act(obs)
        assert np.linalg.norm(act["ugv_0"]) <= 1.0 + 1e-6  # no wheel saturates
        obs, _, _, _, infos = env.step(act)
        errors.append(infos["uav"]["metrics"]["formation_error_m2"])
    moved = np.abs(env.core.sim.ground.point_positions - start).max()
    # (to 1e-5 m²: a command on the disc's rim may round just above it, where the
    # ground integrates numerically instead of exactly)
    assert moved > 0.05 and np.ptp(errors) < 1e-5
    # Resume keeps the team command (whatever this command line says) and records it.
    tf.train(_args(tf, out, total_timesteps=128, resume=str(out), ugv_command="own"))
    run = json.loads((out / "last" / "run.json").read_text())
    assert run["network"]["ugv_command"] == "team" and run["args"]["ugv_command"] == "team"
    assert run["global_step"] == 128
    with pytest.raises(ValueError, match="ugv_command='team' needs algo='ppo'"):
        tf.Team("mappo", 10, 10, 2, 10, 8, -1.0, True, ugv_command="team")
    with pytest.raises(ValueError, match="ugv_command='x' is not one of"):
        tf.Team("ppo", 10, 10, 2, 10, 8, -1.0, True, ugv_command="x")
    for kw in ({"ugv_command": "team", "algo": "ippo"}, {"ugv_command": "all"}):
        never = tmp_path / f"never_{len(kw)}"
        with pytest.raises(SystemExit) as exc:
            tf.check_args(tf.Args(out=str(never), **kw))
        assert exc.value.code == 2 and not never.exists()


def _assert_gaussian_of_first(team, act, mu, log_std, m: int) -> None:
    """The policy's log-density and entropy are the m-entry diagonal Gaussian's of the
    action's first m entries (the others: copies or zeros, no density of their own)."""
    expect = torch.distributions.Normal(mu[:, :m], log_std[:m].exp()).log_prob(act[:, :m])
    torch.testing.assert_close(team.log_prob(act, mu, log_std), expect.sum(1, keepdim=True))
    expect_h = log_std[:m].sum() + m * (0.5 + 0.5 * math.log(2 * math.pi))
    torch.testing.assert_close(team.entropy(log_std), expect_h.reshape(1, 1))


def test_zero_ugv_command_leaves_the_ugvs_still(tf, tmp_path):
    """``--ugv-command zero``: the actor gives the UAV's 3 entries, every UGV command is 0
    (mean and samples); the density is the 3-entry Gaussian's; saved and loaded with the
    setting, the deterministic policy leaves the UGVs where they start; the refusals."""
    out = tmp_path / "zero"
    tf.train(_args(tf, out, ugv_command="zero", num_ugvs=3, total_timesteps=64))
    team, run = tf.load_checkpoint(out)
    assert run["network"]["ugv_command"] == "zero"
    obs = torch.randn(7, run["network"]["d_uav"] + 3 * run["network"]["d_ugv"])
    assert team.actor(*team._ppo_input(obs)).shape == (7, 3)
    mu = team.mean(obs)
    assert mu.shape == (7, 9) and torch.all(mu[:, 3:] == 0)
    log_std = team.log_std_all()
    act = team.sample(mu, log_std, torch.Generator().manual_seed(0))
    assert torch.all(act[:, 3:] == 0) and not torch.equal(act[:, :3], mu[:, :3])
    _assert_gaussian_of_first(team, act, mu, log_std, 3)
    make_policy, env_kwargs, _ = tf.load_team_policy(out)
    env = UavUgvParallelEnv(**{**env_kwargs, "max_cycles": 60})
    obs, _ = env.reset(seed=4)
    policy = make_policy(env)
    start = env.core.sim.ground.point_positions.copy()
    uav_start = env.core.sim.uav.position.copy()
    while env.agents:
        act = policy.act(obs)
        assert all(np.all(act[f"ugv_{k}"] == 0) for k in range(3))
        obs, *_ = env.step(act)
    # (to rounding: the ground recomputes its points from the poses every step)
    np.testing.assert_allclose(env.core.sim.ground.point_positions, start, rtol=0, atol=1e-12)
    assert np.abs(env.core.sim.uav.position - uav_start).max() > 0  # the UAV did move
    with pytest.raises(ValueError, match="ugv_command='zero' needs algo='ppo'"):
        tf.Team("ippo", 10, 10, 2, 10, 8, -1.0, True, ugv_command="zero")
    never = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        tf.check_args(tf.Args(out=str(never), ugv_command="zero", algo="mappo"))
    assert exc.value.code == 2 and not never.exists()


def test_a_new_run_into_a_run_folder_is_refused(tf, tmp_path):
    """Without --resume, an --out that holds a run (eval.csv, last/) is refused before any
    work: the evaluator would append to its eval.csv and keep its best checkpoint."""
    out = tmp_path / "run"
    tf.train(_args(tf, out, total_timesteps=64))
    before = (out / "eval.csv").read_text()
    with pytest.raises(SystemExit) as exc:
        tf.check_args(tf.Args(out=str(out)))
    assert exc.value.code == 2 and (out / "eval.csv").read_text() == before
    assert tf.check_args(tf.Args(out=str(out), resume=str(out)))  # resuming it is fine


def test_resume_into_another_run_folder_is_refused(tf, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    tf.train(_args(tf, a, total_timesteps=64))
    tf.train(_args(tf, b, total_timesteps=64))
    with pytest.raises(SystemExit) as exc:
        tf.check_args(tf.Args(resume=str(a), out=str(b)))
    assert exc.value.code == 2
    assert tf.check_args(tf.Args(resume=str(a / "last"), out=str(a)))


def test_norm_obs_until_freezes_the_observation_statistics(tf, tmp_path):
    """``--norm-obs-until``: the statistics follow the rollouts up to that step, then stay
    as they are (the first observations and the first rollout's: 8 envs x 8 steps)."""
    counts = {}
    for until in (0, 64):
        out = tmp_path / f"until_{until}"
        tf.train(_args(tf, out, norm_obs_until=until, total_timesteps=8 * 8 * 4))
        team, _ = tf.load_checkpoint(out)
        counts[until] = float(team.norm.count)
    assert counts[64] == pytest.approx(8 + 8 * 8, abs=1e-3)  # reset obs + one rollout
    # every rollout's (less the autoreset steps, which the loss leaves out too)
    assert counts[0] > counts[64] + 2 * 8 * 8
    with pytest.raises(SystemExit):
        tf.check_args(tf.Args(out=str(tmp_path / "never"), norm_obs_until=-1))
