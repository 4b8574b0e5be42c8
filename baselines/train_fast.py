"""Fast PPO on the batched env: centralized PPO, IPPO and MAPPO in one file (CleanRL style).

The trainer steps ``gym.make_vec("UavUgv-v0", num_envs=B,
vectorization_mode="vector_entry_point")`` directly: observations go from the env's
(B, ·) arrays into torch tensors and actions come back as one (B, 3 + 2N) array; there is
no per-env Python. One file holds three algorithms that share the rollout, GAE, the
clipped PPO loss and the checkpoints (``--algo``):

- ``ppo``: one centralized policy and critic on the flat ``UavUgv-v0`` observation,
  acting for the whole team (the SB3 baselines' setting, much faster);
- ``ippo``: decentralized policies with parameter sharing, each on its agent's own
  observation (the parallel env's ``"uav"`` and ``"ugv_k"``): a UAV policy and one UGV
  policy shared by every UGV; each agent has its own value on its own observation
  (the same two networks: a UAV critic and a shared UGV critic);
- ``mappo``: the same decentralized policies, with one centralized critic on the global
  state (the parallel env's ``state()``, from the vector env's ``state()``).

``--network set`` gives ``ppo`` a permutation-invariant policy and critic for the
anonymous observation (:class:`SetNet`: DeepSets over the UAV's detection slots with their
mask, the other entries through an MLP branch), in place of the MLP that has to learn
from data that the slots' order means nothing. Its normalization keeps the symmetry
(:class:`SetInput`): one running mean and variance per slot feature, shared by all slots
and updated from the filled slots only; the mask as is; the other entries as the MLP's.

``--ugv-command zero`` gives ``ppo``'s actor the UAV's 3 action entries only: the UGVs
stand still (their commands are 0, without exploration noise), as they do under the
identity-free analytic controller, which has no task for them without identities; the
formation cannot drift and the UGVs cannot collide, and the policy learns the primary
task with the UAV alone.

``--ugv-command team`` gives ``ppo``'s actor one UGV command in place of N: every UGV's
mean action is the same team velocity, kept inside the unit disc so that no UGV's wheels
saturate, and the exploration noise of that command is drawn once for the team (the
policy is a Gaussian over the UAV's 3 and the team's 2 action entries). The deterministic
policy moves the team as a rigid body; while it explores, a sampled command outside the
disc (clipped per entry, as every action) saturates the UGVs' wheels by their headings
and bends the formation a little. On
identity-free observations a centralized policy cannot tell which detection is which
UGV, so it has nothing to make their commands differ by; identical point velocities move
the team as a rigid body, which keeps the formation and spares the UGVs from running
into each other.

The team reward is shared; the PPO loss sums over agents (mean over the samples and
agents), each agent with its own probability ratio and advantage.

Per update (CleanRL's ``ppo_continuous_action.py``, batched): a rollout of
``--num-steps`` steps in each of the B worlds; GAE(λ) advantages with bootstrapping at
truncation (:func:`gae`); ``--update-epochs`` passes of minibatch SGD on the clipped
surrogate, the clipped value loss and an entropy bonus; observations (and the state)
normalized by running means and variances (updated after each update with its rollout,
so that a rollout and its update see the same statistics), rewards scaled by a running estimate of the
discounted return's standard deviation, advantages normalized per minibatch, the
learning rate annealed linearly to 0 over ``--total-timesteps``.

Autoreset is Gymnasium's ``"NextStep"``: the step after an episode ends resets that world
and its action is ignored; those transitions are left out of the loss, and a truncated
episode is bootstrapped with the value of its final observation.

Every ``--eval-every`` environment steps the deterministic policy plays
``--eval-episodes`` episodes of the parallel env on fixed seeds (the other baselines'
:class:`uavugv_env.rl.evaluation.PeriodicEvaluator`): one row of ``OUT/eval.csv``,
TensorBoard scalars in ``OUT/tb``, and the checkpoints ``OUT/last`` and ``OUT/best``.

Checkpoints are tensors plus JSON, never pickles: ``policy.safetensors`` (the networks
and the observation normalizers, what evaluation needs), ``trainer.pt`` (the optimizer,
the reward scaler and the random generator's state: a torch file read with
``weights_only=True``) and ``run.json`` (``kind: "fast"``, the algorithm, the network
and env settings, the step count). :func:`load_team_policy` builds a parallel-env team
policy from one (``baselines/evaluate.py`` and ``benchmarks/learned_vs_analytic.py``).

    python baselines/train_fast.py --algo ppo --total-timesteps 5000000 --out runs/fast_ppo
    python baselines/train_fast.py --algo mappo --out runs/fast_mappo
    python baselines/train_fast.py --algo ppo --network set --out runs/fast_ppo_set
    python baselines/train_fast.py --resume runs/fast_ppo --total-timesteps 10000000
    tensorboard --logdir runs/fast_ppo/tb

``--resume DIR`` continues from ``DIR/last`` (or a checkpoint directory itself) with its
step count, weights, optimizer and normalizer state; ``--total-timesteps`` counts every
environment step, earlier ones included.

Supported env settings: those of the batched env (observation modes ``known_ids`` and
``anonymous``, the kinematic UAV), either ground backend.

Unusable arguments are refused before any work (:func:`check_args`): one line
``train_fast.py: error: ...`` and exit status 2, before the output folder is created or
any env is stepped (an out-of-range number, an unknown ``--algo``, env settings the
batched env does not support, a ``--resume`` that is not a train_fast checkpoint, an
``--out`` that cannot be written, a missing package of the ``rl`` extra).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from uavugv_env.cli import UsageError, check_installed, usage_exit

#: Packages a run needs (all in the ``rl`` extra).
NEEDED = ("torch", "safetensors", "tqdm", "tensorboard")


def _fail(message) -> None:
    """One line on stderr and exit status 2 (a usage error)."""
    usage_exit("train_fast.py", message)


def check_packages() -> None:
    """Refuse (:func:`_fail`) when a package of :data:`NEEDED` is not installed."""
    try:
        check_installed((m, "rl") for m in NEEDED)
    except UsageError as exc:
        _fail(exc)


if __name__ == "__main__":
    check_packages()  # before the torch import below: one line, not a traceback

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

ALGOS = ("ppo", "ippo", "mappo")
#: ``--ugv-command`` choices (``team``, ``zero``: ``--algo ppo``; one mean command for
#: every UGV, or none: the UGVs stand still and the policy is the UAV's).
UGV_COMMANDS = ("own", "team", "zero")
#: The choices that take the UGV commands out of the actor's hands (``--algo ppo`` only).
SHARED_COMMANDS = ("team", "zero")
#: ``--network`` choices (``set``: ``--algo ppo`` on an observation with detection slots).
NETWORKS = ("mlp", "set")
RUN_FILE = "run.json"
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
POLICY_FILE = "policy.safetensors"
TRAINER_FILE = "trainer.pt"


#: Observation modes with vector observations (the MLP policies read them).
VECTOR_MODES = ("known_ids", "anonymous", "estimated")


@dataclass
class Args:
    algo: str = "ppo"
    """ppo (one centralized policy and critic), ippo (shared decentralized policies, each
    agent's critic on its own observation) or mappo (the same policies, one critic on the
    global state)"""
    observation_mode: str = "anonymous"
    """env observation mode: known_ids or anonymous (the batched env's modes)"""
    num_ugvs: int = 4
    """number N of UGVs"""
    max_cycles: int = 900
    """episode length in steps (900 = 30 s)"""
    ground_backend: str = "kinematic"
    """ground physics: kinematic (numpy, all worlds in one call) or pymunk"""
    reward_weights: str = ""
    """training reward: name=value changes of the env's reward weights, e.g.
    collision=10,formation=1,alive=3.5 (keep alive >= centroid + variance + formation +
    in_view, see RewardWeights; kept in run.json's env_kwargs; the evaluations of
    benchmarks/learned_vs_analytic.py use the default reward)"""
    num_envs: int = 1024
    """B, the worlds stepped together"""
    num_steps: int = 32
    """rollout steps per world between updates (a batch is num_envs × num_steps)"""
    total_timesteps: int = 5_000_000
    """environment steps to train for, in total (a resumed run counts its earlier steps)"""
    seed: int = 0
    """seed of the training worlds (world i: seed + i), of torch and of the sampling"""
    learning_rate: float = 3e-4
    """Adam learning rate (at the start, with --anneal-lr)"""
    anneal_lr: bool = True
    """anneal the learning rate linearly to 0 at --total-timesteps"""
    gamma: float = 0.99
    """discount factor (0.99: a UGV is lost 2 s = 60 steps after it leaves the view; at
    0.95 that loss weighs 0.95⁶⁰ ≈ 0.05 and short runs drifted into it)"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    num_minibatches: int = 32
    """minibatches per epoch (32: minibatches of 1024 samples at the defaults)"""
    update_epochs: int = 4
    """passes over each batch (each batch is B × num_steps = 32k steps at the defaults).
    4 epochs of 32 minibatches (128 gradient steps per batch) learn: 31.9 → 6.6 px
    centroid error in 2M steps (anonymous, N = 4); 2 epochs of 4 (8 gradient steps per
    batch, 3.5× the env-steps/s) did not beat the untrained policy in 3M steps"""
    clip_coef: float = 0.2
    """PPO ratio clipping ε"""
    clip_vloss: bool = True
    """clip the value loss around the rollout's values (±clip_coef)"""
    ent_coef: float = 0.0
    """entropy bonus coefficient"""
    vf_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 0.5
    """gradient norm clipping"""
    norm_adv: bool = True
    """normalize advantages per minibatch"""
    norm_obs: bool = True
    """normalize observations (and the state) by running mean and variance"""
    norm_obs_until: int = 0
    """stop updating the observation statistics after this many env steps (0: they
    follow every rollout, as before); frozen statistics keep the policy's input scale
    fixed once the first learning has set it"""
    norm_reward: bool = True
    """scale rewards by a running std of the discounted return"""
    hidden: int = 64
    """width of the two hidden layers of every policy and critic (and of every layer of
    the set network)"""
    network: str = "mlp"
    """--algo ppo's policy and critic: mlp (the flat input) or set (permutation-invariant
    DeepSets over the UAV's detection slots, the rest through an MLP branch: observation
    modes with detection slots, i.e. anonymous; the class SetNet below)"""
    ugv_command: str = "own"
    """--algo ppo's UGV actions: own (one command per UGV) or team (one command that
    every UGV follows: the same team velocity for every UGV, its mean of norm <= 1, its
    exploration noise drawn once; on identity-free observations the policy cannot
    tell the UGVs apart, and identical point velocities keep the formation) or zero
    (the UGVs stand still: the policy is the UAV's alone, as the identity-free analytic
    Scheme 1 leaves the UGVs without a task)"""
    log_std_init: float = -1.6
    """initial log standard deviation of the Gaussian policies (std 0.2)"""
    eval_every: int = 500_000
    """evaluate every this many environment steps (0: only at the end)"""
    eval_episodes: int = 5
    """evaluation episodes (fixed seeds, the parallel env)"""
    eval_seed: int = 1_000_000
    """first evaluation seed"""
    out: str = "runs/fast"
    """output directory (last/, best/, eval.csv, tb/, COMMAND.txt)"""
    resume: str | None = None
    """run directory (its last/) or checkpoint directory to resume from: the algorithm,
    the env and the networks are the checkpoint's, the other settings this command's"""
    max_minutes: float = 0.0
    """stop after this much wall-clock time (0: no limit); the checkpoint is kept"""
    progress: bool = True
    """show a progress bar"""
    torch_threads: int = 1
    """torch intra-op threads (1: on a shared or small machine more threads only wait on
    each other for these small networks)"""


# --- maths --------------------------------------------------------------------------
def gae(rewards, values, next_value, terminations, dones, gamma: float, lam: float):
    """Generalized advantage estimates and returns of a rollout.

    Args:
        rewards: (T, B) rewards r_t of the transitions.
        values: (T, B, K) value estimates V(o_t) (K agents' or one team value).
        next_value: (B, K) V(o_T) of the observation after the last step.
        terminations: (T, B) the episode terminated at step t (no bootstrap).
        dones: (T, B) the episode ended at step t (terminated or truncated): the
            advantage chain is cut there. A truncated step bootstraps with the value of
            the next observation, which with NextStep autoreset is the final one.

    ``δ_t = r_t + γ (1 − term_t) V_{t+1} − V_t`` and ``A_t = δ_t + γ λ (1 − done_t) A_{t+1}``;
    returns ``(A, A + V)``, both (T, B, K).
    """
    steps = rewards.shape[0]
    adv = torch.zeros_like(values)
    last = torch.zeros_like(next_value)
    for t in reversed(range(steps)):
        nxt = next_value if t == steps - 1 else values[t + 1]
        keep = (1.0 - terminations[t].float())[:, None]
        cont = (1.0 - dones[t].float())[:, None]
        delta = rewards[t][:, None] + gamma * keep * nxt - values[t]
        last = delta + gamma * lam * cont * last
        adv[t] = last
    return adv, adv + values


def minibatch_bounds(m: int, size: int) -> list[tuple[int, int]]:
    """``(lo, hi)`` slices that split ``m`` samples into minibatches of ``size`` (at least
    2), none smaller than 2: a remainder of one sample joins the previous minibatch (one advantage
    has no standard deviation, and its normalization would be NaN), and fewer than 2
    samples (a rollout of resets only) give no minibatch at all."""
    if m < 2:
        return []
    starts = list(range(0, m, max(size, 2)))
    if len(starts) > 1 and m - starts[-1] < 2:
        starts.pop()
    return list(zip(starts, starts[1:] + [m], strict=True))


class RunningNorm(nn.Module):
    """Running mean and variance of vectors (Chan et al.'s parallel update); ``forward``
    standardizes and clips to ±10. Statistics are buffers (in the state_dict)."""

    def __init__(self, size: int, enabled: bool = True) -> None:
        super().__init__()
        self.enabled = enabled
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))
        self._cache = None  # float32 (mean, 1 / std), rebuilt after an update or a load

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        if not self.enabled:
            return
        x = x.reshape(-1, self.mean.shape[0]).double()
        n = x.shape[0]
        mean, var = x.mean(0), x.var(0, unbiased=False)
        delta = mean - self.mean
        total = self.count + n
        self.mean += delta * n / total
        m2 = self.var * self.count + var * n + delta**2 * self.count * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)
        self._cache = None

    def _load_from_state_dict(self, *args, **kwargs):
        self._cache = None
        super()._load_from_state_dict(*args, **kwargs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.enabled:
            return x
        if self._cache is None:
            self._cache = (self.mean.float(), torch.rsqrt(self.var + 1e-8).float())
        mean, inv_std = self._cache
        return torch.clamp((x - mean) * inv_std, -10.0, 10.0)


class ReturnScaler:
    """Scales rewards by the running std of each world's discounted return (as
    Gymnasium's ``NormalizeReward``, for B worlds at once)."""

    def __init__(self, num_envs: int, gamma: float, enabled: bool = True) -> None:
        self.gamma, self.enabled = gamma, enabled
        self.ret = torch.zeros(num_envs, dtype=torch.float64)
        self.stats = RunningNorm(1)

    def __call__(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        if not self.enabled:
            return reward
        self.ret = self.ret * self.gamma * (~done).double() + reward.double()
        self.stats.update(self.ret[:, None])
        return (reward / math.sqrt(float(self.stats.var[0]) + 1e-8)).float()


def _layer(a: int, b: int, std: float) -> nn.Linear:
    lin = nn.Linear(a, b)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.zeros_(lin.bias)
    return lin


def _mlp(inp: int, out: int, hidden: int, out_std: float) -> nn.Sequential:
    return nn.Sequential(
        _layer(inp, hidden, math.sqrt(2)),
        nn.Tanh(),
        _layer(hidden, hidden, math.sqrt(2)),
        nn.Tanh(),
        _layer(hidden, out, out_std),
    )


class SetInput(nn.Module):
    """The set network's input: a flat vector split into its detection slots, their
    mask and the other entries, normalized without breaking the symmetry.

    Args:
        d_in: width of the vector.
        detections: ``[start, stop)`` of the M slots (M × slot_dim entries, slot-major).
        mask: ``[start, stop)`` of the M mask entries (1: a filled slot).
        norm_obs: normalize (as :class:`RunningNorm`) or pass through.

    ``forward(x)`` gives ``(slots, mask, rest)``: ``slots`` (B, M, slot_dim) standardized
    per slot feature by ONE running mean and variance shared by every slot position and
    updated from the filled slots only (so the statistics, and the map applied to each
    slot, do not depend on the slots' order, and the padding's zeros never enter them);
    ``mask`` (B, M) in {0, 1} as is (``> 0.5``); ``rest`` every other entry, standardized
    by its own running statistics (as the MLP's input).
    """

    def __init__(self, d_in: int, detections, mask, norm_obs: bool = True) -> None:
        super().__init__()
        det, msk = range(*[int(i) for i in detections]), range(*[int(i) for i in mask])
        n_slots = len(msk)
        if n_slots == 0 or len(det) % n_slots or not set(det) | set(msk) <= set(range(d_in)):
            raise ValueError(
                f"detections {list(detections)} and mask {list(mask)} are not M slots and M "
                f"mask entries inside a vector of {d_in}"
            )
        if set(det) & set(msk):
            raise ValueError(f"detections {list(detections)} overlap mask {list(mask)}")
        self.n_slots, self.slot_dim = n_slots, len(det) // n_slots
        rest = [i for i in range(d_in) if i not in det and i not in msk]
        self.n_rest = len(rest)
        for name, idx in (("_det", list(det)), ("_mask", list(msk)), ("_rest", rest)):
            self.register_buffer(name, torch.tensor(idx, dtype=torch.long), persistent=False)
        self.norm_slot = RunningNorm(self.slot_dim, norm_obs)
        self.norm_rest = RunningNorm(self.n_rest, norm_obs)

    def split(self, x: torch.Tensor):
        """The raw ``(slots, mask, rest)`` of ``x`` (B, d_in)."""
        slots = x.index_select(1, self._det).reshape(-1, self.n_slots, self.slot_dim)
        mask = (x.index_select(1, self._mask) > 0.5).to(x.dtype)
        return slots, mask, x.index_select(1, self._rest)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        slots, mask, rest = self.split(x)
        filled = slots[mask > 0.5]  # (K, slot_dim): every filled slot of every row
        if filled.shape[0]:
            self.norm_slot.update(filled)
        self.norm_rest.update(rest)

    def forward(self, x: torch.Tensor):
        slots, mask, rest = self.split(x)
        return self.norm_slot(slots), mask, self.norm_rest(rest)


class SetNet(nn.Module):
    """A permutation-invariant network over ``(slots, mask, rest)`` (DeepSets, Zaheer et
    al. 2017; the pooling of :func:`uavugv_env.rl.sets.masked_pool`, shared with the SB3
    ``SetExtractor``)::

        h_j   = φ(d_j)                     per slot, shared weights (slot_dim → H, ReLU)
        z_set = ρ(masked_pool(h, m))       masked mean, masked max, fill fraction (2H+1 → H)
        z_r   = ψ(rest)                    (n_rest → H, tanh)
        out   = head([z_set, z_r])         (2H → H, tanh, → out)

    Permuting the slots (with their mask entries) leaves ``out`` unchanged, and what an
    empty slot holds never reaches it. φ is one ReLU layer: it runs on all M slots of
    every sample, and a second H × H layer there (or tanh) made the update 2–3× slower
    again; ρ and the head do the rest of the work on the pooled H-vectors. Orthogonal initialization as :func:`_mlp` (gain
    √2 on the hidden layers, ``out_std`` on the last).
    """

    def __init__(self, slot_dim: int, n_rest: int, hidden: int, out: int, out_std: float):
        from uavugv_env.rl.sets import masked_pool  # torch only

        super().__init__()
        self._pool = masked_pool
        g = math.sqrt(2)
        self.phi = nn.Sequential(_layer(slot_dim, hidden, g), nn.ReLU())
        self.rho = nn.Sequential(_layer(2 * hidden + 1, hidden, g), nn.Tanh())
        self.psi = nn.Sequential(_layer(n_rest, hidden, g), nn.Tanh()) if n_rest else None
        width = hidden * (2 if n_rest else 1)
        self.head = nn.Sequential(_layer(width, hidden, g), nn.Tanh(), _layer(hidden, out, out_std))

    def forward(self, slots, mask, rest) -> torch.Tensor:
        z = self.rho(self._pool(self.phi(slots), mask))
        if self.psi is not None:
            z = torch.cat([z, self.psi(rest)], dim=1)
        return self.head(z)


def set_slots(layout) -> dict | None:
    """``{"detections": [start, stop], "mask": [start, stop]}`` of a layout's detection
    slots (the anonymous observation's), or None if it has none."""
    sl = layout.slices
    if "detections" not in sl or "mask" not in sl:
        return None
    d, m = sl["detections"], sl["mask"]
    return {"detections": [d.start, d.stop], "mask": [m.start, m.stop]}


class Team(nn.Module):
    """Policies and critics of one algorithm over the flat team observation.

    ``obs`` is (M, d_uav + N d_ugv) (the UAV's vector then each UGV's), ``state`` is
    (M, 4 + 3N). The centralized ``ppo`` networks read the UAV's vector and, of each UGV's,
    only the entries ``ugv_own`` (its own parts: odometry, obstacle, …): the other parts of
    a UGV's vector (the UAV state, the task errors, the detections) are copies of the
    UAV's, and reading them once makes the first layer three times smaller at N = 4.
    With ``arch="set"`` (``ppo`` only) that input goes through :class:`SetInput` (its
    detection slots at ``set_slots``, indices into the UAV's vector) and the actor and
    the critic are two :class:`SetNet` (no shared layers, as the MLPs); otherwise it is
    normalized by one :class:`RunningNorm` and read by two MLPs.

    :meth:`mean` and :meth:`log_std_all` give the Gaussian over the (M, 3 + 2N) team
    action (with ``ugv_command="team"``, over its first 5 entries, the UAV's and the
    team command, which :meth:`sample` copies to every UGV: ``log_std[5:]`` then take no
    part; with ``"zero"`` over the UAV's 3, the UGVs' commands being 0); :meth:`agent_sum` turns per-dimension log-probabilities into per-agent ones, (M, 1)
    for ``ppo`` (one team agent) and (M, 1 + N) otherwise; :meth:`value` is (M, 1) for
    ``ppo`` and ``mappo`` (one value per world) and (M, 1 + N) for ``ippo``.
    """

    def __init__(
        self,
        algo,
        d_uav,
        d_ugv,
        n,
        d_state,
        hidden,
        log_std_init,
        norm_obs,
        ugv_own=None,
        arch: str = "mlp",
        set_slots: dict | None = None,
        ugv_command: str = "own",
    ) -> None:
        super().__init__()
        if algo not in ALGOS:
            raise ValueError(f"algo={algo!r} is not one of {ALGOS}")
        if arch not in NETWORKS:
            raise ValueError(f"arch={arch!r} is not one of {NETWORKS}")
        if arch == "set" and (algo != "ppo" or set_slots is None):
            raise ValueError(
                f"arch='set' needs algo='ppo' and set_slots (got algo={algo!r}, "
                f"set_slots={set_slots!r})"
            )
        if ugv_command not in UGV_COMMANDS:
            raise ValueError(f"ugv_command={ugv_command!r} is not one of {UGV_COMMANDS}")
        if ugv_command in SHARED_COMMANDS and algo != "ppo":
            raise ValueError(f"ugv_command={ugv_command!r} needs algo='ppo' (got algo={algo!r})")
        self.algo, self.n, self.d_uav, self.d_ugv = algo, n, d_uav, d_ugv
        self.arch, self.ugv_command = arch, ugv_command
        act = 3 + 2 * n
        out = {"team": 5, "zero": 3}.get(ugv_command, act)  # the actor's outputs
        if algo == "ppo":
            own = list(range(d_ugv)) if ugv_own is None else [int(i) for i in ugv_own]
            self.register_buffer("ugv_own", torch.tensor(own, dtype=torch.long))
            cols = list(range(d_uav)) + [d_uav + k * d_ugv + i for k in range(n) for i in own]
            self.register_buffer("_columns", torch.tensor(cols, dtype=torch.long), persistent=False)
            d_in = len(cols)
            self.log_std = nn.Parameter(torch.full((act,), log_std_init))
            if arch == "set":  # the UAV's vector comes first: its slices index the input
                self.set_input = SetInput(
                    d_in, set_slots["detections"], set_slots["mask"], norm_obs
                )
                dims = (self.set_input.slot_dim, self.set_input.n_rest, hidden)
                self.actor = SetNet(*dims, out, 0.01)
                self.critic = SetNet(*dims, 1, 1.0)
                return
            self.norm = RunningNorm(d_in, norm_obs)
            self.actor = _mlp(d_in, out, hidden, 0.01)
            self.critic = _mlp(d_in, 1, hidden, 1.0)
            return
        self.norm_uav = RunningNorm(d_uav, norm_obs)
        self.norm_ugv = RunningNorm(d_ugv, norm_obs)  # pooled over the UGVs
        self.actor_uav = _mlp(d_uav, 3, hidden, 0.01)
        self.actor_ugv = _mlp(d_ugv, 2, hidden, 0.01)
        self.log_std_uav = nn.Parameter(torch.full((3,), log_std_init))
        self.log_std_ugv = nn.Parameter(torch.full((2,), log_std_init))
        if algo == "ippo":
            self.critic_uav = _mlp(d_uav, 1, hidden, 1.0)
            self.critic_ugv = _mlp(d_ugv, 1, hidden, 1.0)
        else:
            self.norm_state = RunningNorm(d_state, norm_obs)
            self.critic = _mlp(d_state, 1, hidden, 1.0)

    def _split(self, obs):
        return obs[:, : self.d_uav], obs[:, self.d_uav :].reshape(-1, self.n, self.d_ugv)

    def _team_input(self, obs):
        return torch.index_select(obs, 1, self._columns)

    def _ppo_input(self, obs):
        """The centralized networks' input: normalized (MLP) or the set network's
        normalized ``(slots, mask, rest)``."""
        x = self._team_input(obs)
        return self.set_input(x) if self.arch == "set" else (self.norm(x),)

    def update_norms(self, obs, state) -> None:
        if self.algo == "ppo":
            x = self._team_input(obs)
            (self.set_input if self.arch == "set" else self.norm).update(x)
            return
        uav, ugv = self._split(obs)
        self.norm_uav.update(uav)
        self.norm_ugv.update(ugv)
        if self.algo == "mappo":
            self.norm_state.update(state)

    def _actor_mean(self, x) -> torch.Tensor:
        """The centralized actor's (M, 3 + 2N) mean from its input ``x``: with
        ``ugv_command="team"`` its (M, 5) output, the team velocity repeated N times."""
        mu = self.actor(*x)
        if self.ugv_command == "zero":  # the UGVs stand still
            return torch.cat([mu, mu.new_zeros((mu.shape[0], 2 * self.n))], dim=1)
        if self.ugv_command == "team":
            # The team velocity inside the unit disc: |u| <= the UGVs' max point speed,
            # which no heading saturates (UGVConfig.max_point_speed_mps), so every UGV
            # follows it exactly and the team moves as a rigid body.
            v = mu[:, 3:5]
            v = v / torch.clamp(torch.linalg.vector_norm(v, dim=1, keepdim=True), min=1.0)
            mu = torch.cat([mu[:, :3], v.repeat(1, self.n)], dim=1)
        return mu

    def mean(self, obs) -> torch.Tensor:
        """(M, 3 + 2N) mean action (the deterministic policy, before clipping)."""
        if self.algo == "ppo":
            return self._actor_mean(self._ppo_input(obs))
        uav, ugv = self._split(obs)
        mu_ugv = self.actor_ugv(self.norm_ugv(ugv)).reshape(obs.shape[0], 2 * self.n)
        return torch.cat([self.actor_uav(self.norm_uav(uav)), mu_ugv], dim=1)

    def forward(self, obs, state) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean(obs), value(obs, state))``, the shared inputs computed once."""
        if self.algo != "ppo":
            return self.mean(obs), self.value(obs, state)
        x = self._ppo_input(obs)
        return self._actor_mean(x), self.critic(*x)

    def log_std_all(self) -> torch.Tensor:
        """(3 + 2N,) log standard deviations of the action dimensions."""
        if self.algo == "ppo":
            return self.log_std
        return torch.cat([self.log_std_uav, self.log_std_ugv.repeat(self.n)])

    def sample(self, mean, log_std, gen) -> torch.Tensor:
        """(M, 3 + 2N) actions drawn from the policy around ``mean``: independent normals
        per dimension, except that with ``ugv_command="team"`` the team's one UGV
        command is drawn once and every UGV follows it (the team stays rigid while it
        explores), and with ``ugv_command="zero"`` the UGVs' commands stay 0."""
        action = mean + log_std.exp() * torch.randn(mean.shape, generator=gen)
        if self.ugv_command == "zero":
            return torch.cat([action[:, :3], mean[:, 3:]], dim=1)
        if self.ugv_command == "team":
            action = torch.cat([action[:, :5], action[:, 3:5].repeat(1, self.n - 1)], dim=1)
        return action

    def log_prob(self, action, mean, log_std) -> torch.Tensor:
        """(M, agents) log-densities of ``action`` under N(mean, exp(log_std)²)."""
        z = (action - mean) * torch.exp(-log_std)
        return self.agent_sum(-0.5 * z * z - log_std - _HALF_LOG_2PI)

    def entropy(self, log_std) -> torch.Tensor:
        """(1, agents) entropies of the Gaussian policies."""
        return self.agent_sum((log_std + 0.5 + _HALF_LOG_2PI)[None])

    def agent_sum(self, per_dim) -> torch.Tensor:
        if self.ugv_command == "zero":  # the UAV's entries (the UGVs' are constants)
            return per_dim[:, :3].sum(1, keepdim=True)
        if self.ugv_command == "team":  # the UAV and the one team command (the other
            return per_dim[:, :5].sum(1, keepdim=True)  # UGVs' actions are copies)
        if self.algo == "ppo":
            return per_dim.sum(1, keepdim=True)
        m = per_dim.shape[0]
        ugv = per_dim[:, 3:].reshape(m, self.n, 2).sum(2)
        return torch.cat([per_dim[:, :3].sum(1, keepdim=True), ugv], dim=1)

    def value(self, obs, state) -> torch.Tensor:
        if self.algo == "ppo":
            return self.critic(*self._ppo_input(obs))
        if self.algo == "mappo":
            return self.critic(self.norm_state(state))
        uav, ugv = self._split(obs)
        v_ugv = self.critic_ugv(self.norm_ugv(ugv)).squeeze(-1)
        return torch.cat([self.critic_uav(self.norm_uav(uav)), v_ugv], dim=1)


def ugv_own_entries(venv) -> list[int]:
    """Indices into a UGV's vector of its own parts: those whose name is not a part of
    the UAV's vector (the parts with a UAV part's name hold the same values)."""
    uav = set(venv.uav_layout.slices)
    return [
        i
        for name, sl in venv.ugv_layout.slices.items()
        if name not in uav
        for i in range(sl.start, sl.stop)
    ]


# --- checkpoints: tensors + JSON ------------------------------------------------------
def save_checkpoint(directory, team: Team, trainer_state: dict, run: dict) -> Path:
    """Write ``policy.safetensors`` (the team's state_dict), ``trainer.pt`` (tensors and
    numbers only) and ``run.json`` into ``directory`` (created)."""
    from safetensors.torch import save_file

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in team.state_dict().items()}, d / POLICY_FILE)
    torch.save(trainer_state, d / TRAINER_FILE)
    (d / RUN_FILE).write_text(json.dumps(run, indent=2, sort_keys=True))
    return d


def checkpoint_dir(path) -> Path:
    """A checkpoint directory from a run directory (its ``last/``) or itself."""
    p = Path(path)
    for d in (p / "last", p):
        if (d / RUN_FILE).exists() and (d / POLICY_FILE).exists():
            return d
    raise FileNotFoundError(
        f"{str(p)!r} holds no train_fast checkpoint ({RUN_FILE} + {POLICY_FILE})"
    )


def build_team(run: dict) -> Team:
    """An untrained :class:`Team` with the network settings of ``run`` (``run.json``)."""
    net = run["network"]
    return Team(
        run["algo"],
        net["d_uav"],
        net["d_ugv"],
        run["env_kwargs"]["num_ugvs"],
        net["d_state"],
        net["hidden"],
        net["log_std_init"],
        net["norm_obs"],
        net.get("ugv_own"),
        net.get("arch", "mlp"),  # checkpoints from before --network: the MLP
        net.get("set_slots"),
        net.get("ugv_command", "own"),  # checkpoints from before --ugv-command: own
    )


def load_checkpoint(path, with_trainer: bool = False):
    """``(team, run)`` (and the trainer state with ``with_trainer``) of a checkpoint;
    nothing is unpickled (safetensors, and ``torch.load(weights_only=True)``)."""
    from safetensors.torch import load_file

    d = checkpoint_dir(path)
    run = json.loads((d / RUN_FILE).read_text())
    if run.get("kind") != "fast":
        raise ValueError(f"{d / RUN_FILE} has kind {run.get('kind')!r}; expected 'fast'")
    team = build_team(run)
    team.load_state_dict(load_file(d / POLICY_FILE))
    if not with_trainer:
        return team, run
    return team, run, torch.load(d / TRAINER_FILE, weights_only=True)


class FastTeamPolicy:
    """A :class:`Team` acting deterministically on the parallel env's observations (the
    mean action, clipped), for :func:`uavugv_env.rl.evaluation.run_episodes`."""

    def __init__(self, team: Team, env) -> None:
        self.team = team
        self.agents = list(env.possible_agents)

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: dict) -> dict:
        flat = np.concatenate([obs[a] for a in self.agents]).astype(np.float32)
        with torch.no_grad():
            a = self.team.mean(torch.from_numpy(flat)[None])[0].clamp(-1.0, 1.0).numpy()
        out = {"uav": a[:3]}
        for k in range(len(self.agents) - 1):
            out[f"ugv_{k}"] = a[3 + 2 * k : 5 + 2 * k]
        return out


def load_team_policy(path):
    """``(make_policy, env_kwargs, run)`` as :func:`uavugv_env.rl.checkpoints.load_checkpoint`
    returns them: ``make_policy(env)`` acts on a parallel env made with ``env_kwargs``."""
    team, run = load_checkpoint(path)
    team.eval()
    return (lambda env: FastTeamPolicy(team, env)), dict(run["env_kwargs"]), run


# --- training -------------------------------------------------------------------------
def parse_args(argv=None) -> Args:
    """Command-line flags from the dataclass fields; help texts from their docstrings."""
    from uavugv_env.dataclass_cli import parse_dataclass

    return parse_dataclass(Args, argv, __doc__.split("\n")[0])


def _read_resume(path) -> tuple[Path, dict]:
    """The checkpoint directory and ``run.json`` of ``--resume path``, checked to hold
    what :func:`train` reads (raises ``UsageError`` naming the problem)."""

    p = Path(path)
    if not p.exists():
        raise UsageError(f"--resume {path}: does not exist")
    d = p / "last" if (p / "last" / RUN_FILE).is_file() else p
    if not (d / RUN_FILE).is_file():
        raise UsageError(f"--resume {path}: has no {RUN_FILE} (nor last/{RUN_FILE})")
    try:
        run = json.loads((d / RUN_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise UsageError(f"--resume {path}: {d / RUN_FILE} is not readable JSON ({exc})") from None
    if not isinstance(run, dict):
        raise UsageError(f"--resume {path}: {d / RUN_FILE} is not a JSON object")
    if run.get("kind") != "fast":
        raise UsageError(f"--resume {path}: a {run.get('kind')!r} run, not one of train_fast.py")
    if run.get("algo") not in ALGOS:
        raise UsageError(
            f"--resume {path}: algo {run.get('algo')!r} in {RUN_FILE} is not one of "
            f"{', '.join(ALGOS)}"
        )
    net, env_kwargs = run.get("network"), run.get("env_kwargs")
    keys = ("d_uav", "d_ugv", "d_state", "hidden", "log_std_init", "norm_obs")
    if not isinstance(net, dict) or any(k not in net for k in keys):
        raise UsageError(f"--resume {path}: {RUN_FILE} lacks a network with {', '.join(keys)}")
    if not isinstance(env_kwargs, dict):
        raise UsageError(f"--resume {path}: {RUN_FILE} lacks env_kwargs")
    command = net.get("ugv_command", "own")
    if command not in UGV_COMMANDS or (command in SHARED_COMMANDS and run["algo"] != "ppo"):
        raise UsageError(
            f"--resume {path}: network ugv_command {command!r} in {RUN_FILE} is not one of "
            f"{', '.join(UGV_COMMANDS)} (team, zero: algo ppo only)"
        )
    arch = net.get("arch", "mlp")
    if arch not in NETWORKS or (arch == "set" and run["algo"] != "ppo"):
        raise UsageError(
            f"--resume {path}: network arch {arch!r} in {RUN_FILE} is not one of "
            f"{', '.join(NETWORKS)} (set: algo ppo only)"
        )
    for key in ("global_step", "updates"):
        if isinstance(run.get(key), bool) or not isinstance(run.get(key), int):
            raise UsageError(f"--resume {path}: {RUN_FILE} lacks an integer {key}")
    for name in (POLICY_FILE, TRAINER_FILE):
        if not (d / name).is_file():
            raise UsageError(f"--resume {path}: no {name} in {str(d)!r}")
    return d, run


def parse_reward_weights(text: str) -> dict:
    """``--reward-weights`` ("collision=10,formation=1,alive=3.5") as a dict of floats; names and
    values are checked by the env config (:func:`uavugv_env.envs.config.make_env_config`).

    >>> parse_reward_weights("collision=10, formation=1, alive=3.5")
    {'collision': 10.0, 'formation': 1.0, 'alive': 3.5}
    >>> parse_reward_weights("")
    {}
    """
    out = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise UsageError(
                f"--reward-weights {text!r}: {item!r} is not name=number (e.g. collision=10)"
            ) from None
    return out


def new_env_kwargs(args: Args) -> dict:
    """The env settings of a new run (``run.json``'s ``env_kwargs``)."""
    kwargs = {
        "num_ugvs": args.num_ugvs,
        "observation_mode": args.observation_mode,
        "max_cycles": args.max_cycles,
        "ground_backend": args.ground_backend,
    }
    weights = parse_reward_weights(args.reward_weights)
    if weights:
        kwargs["reward_weights"] = weights
    return kwargs


def check_args(args: Args) -> dict:
    """Refuse unusable arguments before any work (module docstring): exits with one line
    and status 2 (:func:`_fail`). Sets ``args.out`` to the resumed run's folder when it
    is the default, and returns the env settings of this run (the checkpoint's when
    resuming). The env is built (configuration checks), never reset or stepped; ``--out``
    is checked (and created) last, so a refused command leaves no folder."""
    from uavugv_env.cli import UsageError, check_number, writable_dir

    if args.algo not in ALGOS:
        _fail(f"--algo {args.algo!r} is not one of {', '.join(ALGOS)}")
    if args.network not in NETWORKS:
        _fail(f"--network {args.network!r} is not one of {', '.join(NETWORKS)}")
    if args.ugv_command not in UGV_COMMANDS:
        _fail(f"--ugv-command {args.ugv_command!r} is not one of {', '.join(UGV_COMMANDS)}")
    if args.ugv_command in SHARED_COMMANDS and args.algo != "ppo" and not args.resume:
        _fail(
            f"--ugv-command {args.ugv_command} is for --algo ppo (the centralized policy); got --algo "
            f"{args.algo} (whose UGV policy is already one policy shared by every UGV)"
        )
    if args.network == "set" and args.algo != "ppo" and not args.resume:
        _fail(f"--network set is for --algo ppo (the centralized policy); got --algo {args.algo}")
    try:
        for flag, value, low in (
            ("--num-envs", args.num_envs, 1),
            ("--num-steps", args.num_steps, 1),
            ("--total-timesteps", args.total_timesteps, 1),
            ("--seed", args.seed, 0),
            ("--num-minibatches", args.num_minibatches, 1),
            ("--update-epochs", args.update_epochs, 1),
            ("--ent-coef", args.ent_coef, 0.0),
            ("--vf-coef", args.vf_coef, 0.0),
            ("--hidden", args.hidden, 1),
            ("--eval-every", args.eval_every, 0),
            ("--eval-episodes", args.eval_episodes, 1),
            ("--eval-seed", args.eval_seed, 0),
            ("--norm-obs-until", args.norm_obs_until, 0),
            ("--max-minutes", args.max_minutes, 0.0),
            ("--torch-threads", args.torch_threads, 1),
        ):
            check_number(flag, value, low)
        check_number("--learning-rate", args.learning_rate, 0.0, strict=True)
        check_number("--max-grad-norm", args.max_grad_norm, 0.0, strict=True)
        check_number("--gamma", args.gamma, 0.0, 1.0)
        check_number("--gae-lambda", args.gae_lambda, 0.0, 1.0)
        check_number("--clip-coef", args.clip_coef, 0.0, 1.0, strict=True)
        check_number("--log-std-init", args.log_std_init)
        if args.num_envs * args.num_steps < 2 * args.num_minibatches:
            raise UsageError(
                f"--num-envs times --num-steps ({args.num_envs * args.num_steps}) must be at "
                f"least 2 × --num-minibatches ({args.num_minibatches}): minibatches of at "
                "least 2 samples"
            )
    except UsageError as exc:
        _fail(exc)
    check_packages()

    run = None
    if args.resume:
        try:
            d, run = _read_resume(args.resume)
        except UsageError as exc:
            _fail(exc)
        env_kwargs = dict(run["env_kwargs"])
        if args.out == Args.out:  # continue in the run directory the checkpoint belongs to
            args.out = str(d.parent if d.name in ("last", "best") else d)
    else:
        try:
            env_kwargs = new_env_kwargs(args)
        except UsageError as exc:
            _fail(exc)

    # The env settings, as train() will pass them (built, never reset or stepped).
    from uavugv_env.envs.vector import UavUgvVectorEnv

    mode = env_kwargs.get("observation_mode", "known_ids")
    if mode not in VECTOR_MODES:
        where = f"--resume {args.resume}: observation_mode" if run else "--observation-mode"
        _fail(
            f"{where} {mode!r} is not one of {', '.join(VECTOR_MODES)} (the modes with "
            "vector observations, which train_fast.py's MLP policies read)"
        )
    try:
        probe = UavUgvVectorEnv(1, **env_kwargs)
    except (ValueError, TypeError) as exc:
        _fail(f"--resume {args.resume}: {exc}" if run else exc)
    sizes = {"d_uav": probe.uav_layout.size, "d_ugv": probe.ugv_layout.size}
    slots = set_slots(probe.uav_layout)
    probe.close()
    if run is None and args.network == "set" and slots is None:
        _fail(
            f"--network set needs the detection slots of the observation (parts "
            f"'detections' and 'mask'): --observation-mode {mode} has none; use anonymous"
        )
    if run is not None:
        if run["network"].get("arch") == "set" and run["network"].get("set_slots") != slots:
            _fail(
                f"--resume {args.resume}: network set_slots {run['network'].get('set_slots')} "
                f"does not match its env ({slots})"
            )
        for key, size in sizes.items():
            if run["network"][key] != size:
                _fail(
                    f"--resume {args.resume}: network {key} {run['network'][key]} does not "
                    f"match its env ({size})"
                )
    if run is None or Path(args.out).resolve() not in (d.resolve(), d.resolve().parent):
        held = [name for name in ("eval.csv", "last") if (Path(args.out) / name).exists()]
        if held:
            _fail(
                f"--out {args.out} already holds a run ({', '.join(held)}): a new run would "
                f"mix its evaluations and its best checkpoint with that one's; continue it "
                f"with --resume {args.out}, or give another --out"
            )
    try:
        writable_dir(args.out, "--out")
    except UsageError as exc:
        _fail(exc)
    return env_kwargs


def train(args: Args, argv=None, log_every: int = 1) -> dict:
    """Run the training loop of ``args``; returns a summary: steps and updates, the rate
    in env-steps per second of wall and of CPU time (collection and updates, evaluations
    excluded, the call's first update excluded as warm-up: ``warmup_s``), the last
    update's losses."""
    import gymnasium as gym
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    import uavugv_env  # noqa: F401  (registers UavUgv-v0)
    from uavugv_env.dataclass_cli import record_command
    from uavugv_env.rl.evaluation import PeriodicEvaluator

    if args.algo not in ALGOS:
        raise ValueError(f"--algo {args.algo!r} is not one of {ALGOS}")
    torch.set_num_threads(args.torch_threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = record_command(out, argv)

    # 1. The run: new, or the resumed checkpoint's settings.
    resumed = None
    if args.resume:
        team, run, resumed = load_checkpoint(args.resume, with_trainer=True)
        # the checkpoint's settings win (and are what run.json's "args" records)
        args.algo = run["algo"]
        args.network = run["network"].get("arch", "mlp")
        args.ugv_command = run["network"].get("ugv_command", "own")
        weights = run["env_kwargs"].get("reward_weights") or {}
        args.reward_weights = ",".join(f"{k}={v}" for k, v in weights.items())
        env_kwargs = run["env_kwargs"]
    else:
        env_kwargs = new_env_kwargs(args)
    b, t_len = args.num_envs, args.num_steps
    envs = gym.make_vec(
        "UavUgv-v0", num_envs=b, vectorization_mode="vector_entry_point", **env_kwargs
    )
    venv = envs.unwrapped
    n = venv.n
    d_uav, d_ugv = venv.uav_layout.size, venv.ugv_layout.size
    d_obs, d_act, d_state = d_uav + n * d_ugv, 3 + 2 * n, 4 + 3 * n
    if not args.resume:
        torch.manual_seed(args.seed)
        run = {
            "kind": "fast",
            "algo": args.algo,
            "env_kwargs": env_kwargs,
            "network": {
                "d_uav": d_uav,
                "d_ugv": d_ugv,
                "d_state": d_state,
                "hidden": args.hidden,
                "log_std_init": args.log_std_init,
                "norm_obs": args.norm_obs,
                "ugv_own": ugv_own_entries(venv),
                "arch": args.network,
                "set_slots": set_slots(venv.uav_layout) if args.network == "set" else None,
                "ugv_command": args.ugv_command,
            },
        }
        team = build_team(run)
    run["args"] = asdict(args)
    run["command"] = command
    optimizer = torch.optim.Adam(team.parameters(), lr=args.learning_rate, eps=1e-5)
    scaler = ReturnScaler(b, args.gamma, args.norm_reward)
    gen = torch.Generator().manual_seed(args.seed)
    global_step = updates = 0
    if resumed is not None:
        optimizer.load_state_dict(resumed["optimizer"])
        scaler.stats.load_state_dict(resumed["reward_stats"])
        gen.set_state(resumed["generator"])
        global_step, updates = int(run["global_step"]), int(run["updates"])
        print(f"resumed {checkpoint_dir(args.resume)} at {global_step} steps")

    def trainer_state() -> dict:
        return {
            "optimizer": optimizer.state_dict(),
            "reward_stats": scaler.stats.state_dict(),
            "generator": gen.get_state(),
        }

    def save(tag: str) -> None:
        run.update(global_step=global_step, updates=updates)
        save_checkpoint(out / tag, team, trainer_state(), run)

    evaluator = PeriodicEvaluator(
        env_kwargs, range(args.eval_seed, args.eval_seed + args.eval_episodes), out
    )
    eval_env = evaluator.env
    writer = SummaryWriter(str(out / "tb"))

    def evaluate() -> dict:
        team.eval()
        means, best = evaluator(FastTeamPolicy(team, eval_env), global_step)
        team.train()
        for k, v in means.items():
            writer.add_scalar(f"eval/{k}", v, global_step)
        save("last")
        if best:
            save("best")
        print(
            f"[eval @ {global_step}] return {means['episode_return']:.1f}  all-in-view "
            f"{means['all_in_view_frac']:.3f}  centroid {means['centroid_error_px']:.2f} px"
            + ("  (best)" if best else "")
        )
        return means

    # 2. Rollout storage (torch tensors for the whole batch).
    k_val = 1 + n if args.algo == "ippo" else 1
    obs_buf = torch.zeros((t_len, b, d_obs))
    state_buf = torch.zeros((t_len, b, d_state))
    act_buf = torch.zeros((t_len, b, d_act))
    logp_buf = torch.zeros((t_len, b, 1 if args.algo == "ppo" else 1 + n))
    val_buf = torch.zeros((t_len, b, k_val))
    rew_buf = torch.zeros((t_len, b))
    term_buf = torch.zeros((t_len, b), dtype=torch.bool)
    done_buf = torch.zeros((t_len, b), dtype=torch.bool)
    valid_buf = torch.zeros((t_len, b), dtype=torch.bool)

    # A resumed run restarts its worlds from seeds it has not used (no env state is saved).
    obs_np, _ = envs.reset(seed=args.seed + global_step)
    next_obs = torch.from_numpy(obs_np)
    next_state = torch.from_numpy(venv.state())
    next_valid = torch.ones(b, dtype=torch.bool)
    batch = t_len * b
    minibatch = max(batch // args.num_minibatches, 1)
    if resumed is None:  # first statistics from the first observations
        team.update_norms(next_obs, next_state)
    if args.eval_every and not args.resume:
        evaluate()  # the untrained policy: the curve's start
    started, cpu_started = time.time(), time.process_time()
    steady = None  # (wall, CPU, step) at the end of this call's first update
    start_step = global_step
    env_s = 0.0  # wall time in envs.step, the rest of the loop is the learner's
    last_eval = global_step
    total = args.total_timesteps
    bar = tqdm(total=total, initial=global_step, disable=not args.progress, unit="step")
    stats: dict = {}
    while global_step < total:
        if args.max_minutes and time.time() - started > 60 * args.max_minutes:
            break
        if args.anneal_lr:
            frac = max(1.0 - global_step / total, 0.0)
            optimizer.param_groups[0]["lr"] = frac * args.learning_rate
        # 3. Rollout.
        team.eval()
        raw_reward = 0.0
        for t in range(t_len):
            obs_buf[t], state_buf[t], valid_buf[t] = next_obs, next_state, next_valid
            with torch.no_grad():
                mean, val_buf[t] = team(next_obs, next_state)
                log_std = team.log_std_all()
                action = team.sample(mean, log_std, gen)
                logp_buf[t] = team.log_prob(action, mean, log_std)
            act_buf[t] = action
            t0 = time.perf_counter()
            obs_np, rew, term, trunc, _ = envs.step(action.clamp(-1.0, 1.0).numpy())
            env_s += time.perf_counter() - t0
            term_t, done_t = torch.from_numpy(term), torch.from_numpy(term | trunc)
            raw_reward += float(rew.sum())
            rew_buf[t] = scaler(torch.from_numpy(rew), done_t)
            term_buf[t], done_buf[t] = term_t, done_t
            next_obs = torch.from_numpy(obs_np)
            next_state = torch.from_numpy(venv.state())
            next_valid = ~done_t  # the next step of an ended world only resets it
        with torch.no_grad():
            next_value = team.value(next_obs, next_state)
        adv, ret = gae(
            rew_buf, val_buf, next_value, term_buf, done_buf, args.gamma, args.gae_lambda
        )
        global_step += batch
        updates += 1
        bar.update(batch)

        # 4. PPO update on the valid transitions.
        team.train()
        keep = valid_buf.reshape(-1)
        f_obs = obs_buf.reshape(batch, d_obs)[keep]
        f_state = state_buf.reshape(batch, d_state)[keep]
        f_act = act_buf.reshape(batch, d_act)[keep]
        f_logp = logp_buf.reshape(batch, -1)[keep]
        f_val = val_buf.reshape(batch, k_val)[keep]
        f_adv = adv.reshape(batch, k_val)[keep]
        f_ret = ret.reshape(batch, k_val)[keep]
        m = f_obs.shape[0]
        bounds = minibatch_bounds(m, minibatch)
        clip_fracs = []
        for _ in range(args.update_epochs if bounds else 0):
            perm = torch.randperm(m, generator=gen)
            for lo, hi in bounds:
                idx = perm[lo:hi]
                mean, value = team(f_obs[idx], f_state[idx])
                log_std = team.log_std_all()
                logp = team.log_prob(f_act[idx], mean, log_std)
                log_ratio = logp - f_logp[idx]
                ratio = log_ratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - log_ratio).mean()
                    clip_fracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean())
                mb_adv = f_adv[idx]
                if args.norm_adv:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_adv * ratio,
                    -mb_adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef),
                ).mean()
                v_loss_plain = (value - f_ret[idx]) ** 2
                if args.clip_vloss:
                    v_clip = f_val[idx] + (value - f_val[idx]).clamp(
                        -args.clip_coef, args.clip_coef
                    )
                    v_loss = 0.5 * torch.max(v_loss_plain, (v_clip - f_ret[idx]) ** 2).mean()
                else:
                    v_loss = 0.5 * v_loss_plain.mean()
                entropy = team.entropy(log_std).mean()
                loss = pg_loss - args.ent_coef * entropy + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(team.parameters(), args.max_grad_norm)
                optimizer.step()
        wall = max(time.time() - started, 1e-9)
        # The rollout's observations join the statistics after its update, so that a
        # rollout and its update normalize with the same statistics.
        follow = not args.norm_obs_until or global_step <= args.norm_obs_until
        if bounds and follow:  # (no update, no new statistics for a rollout of resets only)
            team.update_norms(obs_buf.reshape(batch, d_obs)[keep], f_state)
        if steady is None:
            steady = (time.time(), time.process_time(), global_step)
            warmup_s = steady[0] - started
        rate = (global_step - steady[2]) / max(time.time() - steady[0], 1e-9)
        if clip_fracs:
            stats = {
                "loss/policy": float(pg_loss.detach()),
                "loss/value": float(v_loss.detach()),
                "loss/entropy": float(entropy.detach()),
                "loss/approx_kl": float(approx_kl),
                "loss/clip_frac": float(torch.stack(clip_fracs).mean()),
                "charts/learning_rate": optimizer.param_groups[0]["lr"],
                "charts/steps_per_s": rate,
                "charts/env_time_frac": env_s / wall,
                "charts/reward": raw_reward / batch,  # the env's, per step (resets: 0)
            }
            if updates % log_every == 0:
                for key, v in stats.items():
                    writer.add_scalar(key, v, global_step)
            bar.set_postfix(sps=f"{rate:,.0f}", v=f"{stats['loss/value']:.3g}")
        if args.eval_every and global_step - last_eval >= args.eval_every:
            last_eval = global_step
            evaluate()
    bar.close()
    if steady is None or steady[2] == global_step:  # one update: rate over all of it
        steady, warmup_s = (started, cpu_started, start_step), 0.0
    elapsed, cpu = time.time() - steady[0], time.process_time() - steady[1]
    if global_step > last_eval or not (out / "last").exists():
        evaluate()
    writer.close()
    envs.close()
    return {
        "global_step": global_step,
        "updates": updates,
        "steps_per_s": (global_step - steady[2]) / max(elapsed, 1e-9),
        "cpu_steps_per_s": (global_step - steady[2]) / max(cpu, 1e-9),
        "warmup_s": warmup_s,
        "env_time_frac": env_s / max(time.time() - started, 1e-9),
        **stats,
    }


def main(argv=None) -> None:
    args = parse_args(argv)
    check_args(args)  # sets args.out to a resumed run's folder when it is the default
    summary = train(args, argv)
    print(
        f"done: {summary['global_step']} steps at {summary['steps_per_s']:,.0f} steps/s "
        f"({summary['cpu_steps_per_s']:,.0f} per CPU-second, {summary['env_time_frac']:.0%} in the env); "
        f"checkpoints in {Path(args.out) / 'best'} and {Path(args.out) / 'last'}"
    )


if __name__ == "__main__":
    main()
