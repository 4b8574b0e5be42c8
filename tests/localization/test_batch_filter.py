"""The compiled batch filter (``localization.batch``) against the readable reference
(``localization.filter.RelativeLocalizer``): the same decisions exactly (identities,
associations, hypothesis bookkeeping, ties included), the same poses, covariances,
scores and confidences to rounding, over real episodes; and its building blocks (the
assignment solver against scipy, numpy's pairwise sum) exactly."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

import uavugv_env
from uavugv_env.envs.modes import EstimatedMode
from uavugv_env.localization import RelativeLocalizer
from uavugv_env.localization import _filter_kernels as K
from uavugv_env.localization.batch import BatchRelativeLocalizer
from uavugv_env.sim import SimConfig, Simulator, threads

TOL = 1e-9


# --- building blocks --------------------------------------------------------------------
@pytest.mark.parametrize("integer", [True, False])
def test_lsap_equals_scipy_ties_included(integer):
    """Same assignment as scipy's, on random wide matrices, with many exact ties
    (small integers) and with the filter's shape (scores, a big cost, dummies)."""
    rng = np.random.default_rng(0)
    for _ in range(400):
        nr = int(rng.integers(1, 7))
        nc = nr + int(rng.integers(0, 6))
        if integer:
            cost = rng.integers(0, 3, (nr, nc)).astype(float)
        else:
            cost = -rng.normal(0, 5, (nr, nc))
            cost[rng.random((nr, nc)) < 0.3] = 1e12
            cost = np.concatenate([cost, np.full((nr, nr), 1e11)], axis=1)
        rows, cols = linear_sum_assignment(cost)
        np.testing.assert_array_equal(rows, np.arange(nr))
        np.testing.assert_array_equal(K.lsap(cost), cols, err_msg=str(cost))


def test_pairwise_sum_is_numpys():
    rng = np.random.default_rng(1)
    for n in list(range(0, 140)) + [255, 256, 257, 1000, 4097]:
        a = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, n)
        assert K._pairwise_sum(a, 0, n) == a.sum(), n
        if n > 3:
            assert K._pairwise_sum(a, 2, n - 3) == a[2 : n - 1].sum(), n


def test_wrap_is_numpys_modulo():
    rng = np.random.default_rng(2)
    a = np.concatenate(
        [rng.uniform(-4, 4, 2000), rng.uniform(-100, 100, 2000), [-np.pi, np.pi, 0.0, -0.0]]
    )
    a = np.concatenate([a, np.nextafter(a, np.inf), np.nextafter(a, -np.inf)])
    ref = (a + np.pi) % (2.0 * np.pi) - np.pi
    got = np.array([K._wrap(x) for x in a])
    assert got.tobytes() == ref.tobytes()


# --- the filter against the reference ---------------------------------------------------
def _config(n, p_detect, clutter):
    cfg = SimConfig(num_ugvs=n)
    cam = dataclasses.replace(cfg.camera, detection_prob=p_detect, clutter_rate=clutter)
    return dataclasses.replace(cfg, camera=cam)


def _frames(cfg, seed, count):
    """(frame, uav velocity) of a random-motion run: robots driving and turning, the UAV
    moving and turning."""
    n = cfg.num_ugvs
    rng = np.random.default_rng(seed)
    sim = Simulator(cfg)
    starts = np.column_stack([rng.uniform(-0.9, 0.9, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    sim.reset(np.random.default_rng(seed + 100), [0, 0, 4.0], 0.0, starts)
    wheels = rng.uniform(-1.5, 2.5, (n, 2))
    for t in range(count):
        if t % 20 == 0:
            wheels = rng.uniform(-1.5, 2.5, (n, 2))
        sim.step(np.array([0.1 * np.sin(t / 20), 0.05, 0.0]), 0.2 * np.cos(t / 30), wheels)
        yield sim.sense(), np.asarray(sim.uav.velocity, dtype=float)


def _batch_args(frames):
    """The batch filter's step arguments for one frame of each world."""
    d = max(1, max(len(f.detections.features) for f, _ in frames))
    feats = np.zeros((len(frames), d, 2))
    for j, (f, _) in enumerate(frames):
        feats[j, : len(f.detections.features)] = f.detections.features
    return (
        feats,
        [len(f.detections.features) for f, _ in frames],
        [f.sonar.range_m for f, _ in frames],
        [f.sonar.valid for f, _ in frames],
        np.array([f.imu.attitude_rpy for f, _ in frames]),
        np.array([f.imu.gyro_radps for f, _ in frames]),
        np.array([f.odometry_increments for f, _ in frames]),
        np.array([v for _, v in frames]),
    )


def _assert_same(
    ref: RelativeLocalizer, bat: BatchRelativeLocalizer, w: int, t, n_feats: int
) -> float:
    """Exact decisions, rounding-close values; returns the largest value difference."""
    e, g = ref.estimate, bat.estimate(w)
    for name in ("detection_index", "assigned", "in_view"):
        np.testing.assert_array_equal(getattr(e, name), getattr(g, name), err_msg=f"{name} {t}")
    np.testing.assert_array_equal(ref._leads, bat.leads[w], err_msg=f"leads {t}")
    np.testing.assert_array_equal(ref.alive, bat.alive[w], err_msg=f"alive {t}")
    a = ref.alive
    for name in ("assoc", "age", "misses"):
        np.testing.assert_array_equal(
            getattr(ref, name)[a], getattr(bat, name)[w][a], err_msg=f"{name} {t}"
        )
    # The evaluation count: equal in the dense regime (K · M < 4096 pairs); in the tree
    # regime the compiled filter counts only the live slots' candidates (module
    # docstring of ``_filter_kernels``), a subset of the reference's.
    r_ev, b_ev = ref.likelihood_evaluations, int(bat.likelihood_evaluations[w])
    assert b_ev <= r_ev, t
    if ref.mean.shape[0] * n_feats < 4096:
        assert b_ev == r_ev, t
    assert ref.frames == bat.frames[w]
    np.testing.assert_array_equal(np.isnan(e.features), np.isnan(g.features))
    pairs = [
        (ref.mean[a], bat.mean[w][a]),
        (ref.cov[a], bat.cov[w][a]),
        (ref.score[a], bat.score[w][a]),
        (e.position_m, g.position_m),
        (e.heading_rad, g.heading_rad),
        (e.covariance, g.covariance),
        (e.confidence, g.confidence),
        (np.nan_to_num(e.features), np.nan_to_num(g.features)),
        (
            np.array([e.uav_roll_rad, e.uav_pitch_rad, e.uav_yaw_rad, e.uav_height_m]),
            np.array([g.uav_roll_rad, g.uav_pitch_rad, g.uav_yaw_rad, g.uav_height_m]),
        ),
    ]
    worst = 0.0
    for x, y in pairs:
        scale = np.maximum(1.0, np.abs(x))
        worst = max(worst, float((np.abs(x - y) / scale).max(initial=0.0)))
    assert worst < TOL, (t, worst)
    return worst


@pytest.mark.parametrize(
    ("n", "p_detect", "clutter", "seed"),
    [(4, 1.0, 0.0, 0), (4, 0.9, 1.0, 1), (8, 0.9, 1.0, 2), (8, 1.0, 0.0, 3)],
)
def test_compiled_filter_equals_the_reference_over_an_episode(n, p_detect, clutter, seed):
    """Three worlds (different runs and seeds) in one batch, each against its own
    reference filter, frame by frame (misses, clutter, robots meeting and leaving)."""
    cfg = _config(n, p_detect, clutter)
    refs = [
        RelativeLocalizer.from_sim_config(cfg, np.random.default_rng(seed + i)) for i in range(3)
    ]
    bat = BatchRelativeLocalizer.from_sim_config(cfg, 3)
    bat.reset(np.arange(3), [np.random.default_rng(seed + i) for i in range(3)])
    runs = [_frames(cfg, 10 * seed + i, 150) for i in range(3)]
    locked = 0
    for t, frames in enumerate(zip(*runs, strict=True)):
        for ref, (f, v) in zip(refs, frames, strict=True):
            ref.step(f, v)
        bat.step(*_batch_args(frames))
        for w, ref in enumerate(refs):
            _assert_same(ref, bat, w, t, len(frames[w][0].detections.features))
            locked += int(ref.estimate.assigned.all())
    assert locked > 0  # the runs reach assigned identities (the comparison is not vacuous)


def test_a_world_steps_alone_or_in_a_batch_identically():
    """World 1 of a batch whose other worlds are not stepped (``index``) keeps its state,
    and a stepped world is bit-identical to a batch of one (the draw order per world)."""
    cfg = _config(4, 0.9, 1.0)
    frames = list(_frames(cfg, 7, 60))
    one = BatchRelativeLocalizer.from_sim_config(cfg, 1)
    one.reset([0], [np.random.default_rng(3)])
    three = BatchRelativeLocalizer.from_sim_config(cfg, 3)
    three.reset(np.arange(3), [np.random.default_rng(s) for s in (9, 3, 8)])
    for t, fv in enumerate(frames):
        one.step(*_batch_args([fv]))
        if t % 3 == 0:
            three.step(*_batch_args([fv, fv, fv]))
        else:
            before = three.mean[[0, 2]].copy(), three.frames[[0, 2]].copy()
            three.step(*_batch_args([fv]), index=[1])
            assert three.mean[[0, 2]].tobytes() == before[0].tobytes()
            assert three.frames[[0, 2]].tolist() == before[1].tolist()
        for name in ("mean", "cov", "score", "alive", "leads", "est_confidence", "est_position"):
            assert getattr(one, name)[0].tobytes() == getattr(three, name)[1].tobytes(), (t, name)


def test_copies_continue_bit_identically():
    cfg = _config(4, 0.9, 1.0)
    frames = list(_frames(cfg, 5, 50))
    f = BatchRelativeLocalizer.from_sim_config(cfg, 2)
    f.reset(np.arange(2), [np.random.default_rng(0), np.random.default_rng(1)])
    for fv in frames[:25]:
        f.step(*_batch_args([fv, fv]))
    twins = [copy.deepcopy(f), pickle.loads(pickle.dumps(f))]
    for fv in frames[25:]:
        for g in (f, *twins):
            g.step(*_batch_args([fv, fv]))
    for g in twins:
        for name in ("mean", "cov", "score", "leads", "est_position", "est_confidence"):
            assert getattr(f, name).tobytes() == getattr(g, name).tobytes(), name


@pytest.mark.slow
def test_threads_give_the_same_result():
    """16 worlds over two threads (prange over runs of worlds) = one thread, bit for bit."""
    cfg = _config(4, 0.9, 1.0)
    frames = list(_frames(cfg, 11, 30))
    out = []
    for t in (1, 2):
        threads.set_num_threads(t)
        try:
            f = BatchRelativeLocalizer.from_sim_config(cfg, 16)
            f.reset(np.arange(16), [np.random.default_rng(s) for s in range(16)])
            for fv in frames:
                f.step(*_batch_args([fv] * 16))
            out.append((f.mean.tobytes(), f.est_position.tobytes(), f.leads.tobytes()))
        finally:
            threads._reset()
    assert out[0] == out[1]


def test_input_validation_names_the_field_and_world():
    cfg = _config(2, 1.0, 0.0)
    f = BatchRelativeLocalizer.from_sim_config(cfg, 2)
    f.reset(np.arange(2), [np.random.default_rng(0), np.random.default_rng(1)])
    ok = dict(
        features=np.zeros((2, 1, 2)),
        counts=[1, 0],
        sonar_range_m=[4.0, 4.0],
        sonar_valid=[True, True],
        attitude_rpy=np.zeros((2, 3)),
        gyro_radps=np.zeros((2, 3)),
        odometry_increments=np.zeros((2, 2, 3)),
        uav_velocity_mps=np.zeros((2, 3)),
    )
    bad_feats = ok["features"].copy()
    bad_feats[1, 0] = np.nan  # padding of world 1 (count 0): ignored
    f.step(**{**ok, "features": bad_feats})
    bad_feats[0, 0] = np.inf
    with pytest.raises(ValueError, match="features of world 0"):
        f.step(**{**ok, "features": bad_feats})
    odo = ok["odometry_increments"].copy()
    odo[1, 1, 2] = np.nan
    with pytest.raises(ValueError, match="odometry_increments of world 1"):
        f.step(**{**ok, "odometry_increments": odo})
    with pytest.raises(ValueError, match="odometry_increments has shape"):
        f.step(**{**ok, "odometry_increments": np.zeros((2, 3, 3))})
    with pytest.raises(ValueError, match="counts"):
        f.step(**{**ok, "counts": [2, 0]})
    with pytest.raises(ValueError, match="rng"):
        f.reset([0], [1])
    assert f.frames.tolist() == [1, 1]  # the failed steps changed nothing


# --- the env: compiled against the reference --------------------------------------------
def test_estimated_env_equals_the_reference_filter_env():
    """The estimated env with the compiled filter and with the per-world reference filter
    (``EstimatedMode.reference``): the same identities (``visible``) and observations to
    rounding, over an episode with misses and clutter."""
    kw = dict(num_ugvs=4, observation_mode="estimated", detection_prob=0.9, clutter_rate=1.0)
    envs = []
    for ref in (False, True):
        EstimatedMode.reference = ref
        try:
            env = uavugv_env.parallel_env(**kw)
            env.reset(seed=3)
        finally:
            EstimatedMode.reference = False
        envs.append(env)
    assert envs[1].core.mode._reference and not envs[0].core.mode._reference
    rng = np.random.default_rng(0)
    layout = envs[0].core.mode.uav_layout
    for t in range(120):
        act = {a: rng.uniform(-1, 1, envs[0].action_space(a).shape).astype(np.float32)
               for a in envs[0].agents}  # fmt: skip
        (o0, *_), (o1, *_) = envs[0].step(act), envs[1].step(act)
        for agent in o0:
            np.testing.assert_allclose(o0[agent], o1[agent], rtol=0, atol=1e-6, err_msg=str(t))
        v0 = layout.unpack(o0["uav"])["visible"]
        v1 = layout.unpack(o1["uav"])["visible"]
        np.testing.assert_array_equal(v0, v1)
    loc0, loc1 = envs[0].core.localizer, envs[1].core.localizer
    np.testing.assert_array_equal(loc0._leads, loc1._leads)
    assert loc0.likelihood_evaluations == loc1.likelihood_evaluations
