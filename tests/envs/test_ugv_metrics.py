"""The UGV–UGV metrics ``ugv_contacts`` and ``min_ugv_distance_m`` against known answers,
in the parallel env and the batched vector env, on both ground backends."""

from __future__ import annotations

import numpy as np
import pytest

import uavugv_env
from uavugv_env.envs.vector import UavUgvVectorEnv
from uavugv_env.policies import AnalyticPolicy

# Two UGVs 0.5 m apart (centres), heading at each other; a third far away.
START = {"ugv_poses": np.array([[-0.25, 0.0, 0.0], [0.25, 0.0, np.pi], [0.0, 1.2, 0.0]])}
RADIUS = 0.15  # UGVConfig().radius_m


@pytest.mark.parametrize("backend", ["pymunk", "kinematic"])
def test_parallel_env_contacts_and_distance(backend):
    env = uavugv_env.parallel_env(num_ugvs=3, ground_backend=backend, random_yaw=False)
    _, infos = env.reset(seed=0, options=START)
    m = infos["uav"]["metrics"]
    assert m["min_ugv_distance_m"] == pytest.approx(0.5, abs=1e-9)
    assert m["ugv_contacts"] == 0
    act = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    act["ugv_0"][:] = [0.5, 0.0]  # towards each other
    act["ugv_1"][:] = [-0.5, 0.0]
    contacts, dist = [], []
    for _ in range(30):
        _, _, _, _, infos = env.step(act)
        m = infos["uav"]["metrics"]
        contacts.append(m["ugv_contacts"])
        dist.append(m["min_ugv_distance_m"])
        poses = env.core.sim.ground.poses  # the centre distance of the closest pair
        assert dist[-1] == pytest.approx(np.linalg.norm(poses[0, :2] - poses[1, :2]))
    # one contact begins (the pair then stays in contact: no new onset), bodies touching
    assert sum(contacts) == 1
    onset = contacts.index(1)
    assert dist[onset - 1] > 2 * RADIUS - 1e-3
    assert min(dist) == pytest.approx(2 * RADIUS, abs=0.02)
    assert m["collisions"] >= m["ugv_contacts"]


def test_single_ugv_has_no_pair():
    env = uavugv_env.parallel_env(num_ugvs=1)
    _, infos = env.reset(seed=0)
    assert infos["uav"]["metrics"]["min_ugv_distance_m"] == np.inf
    assert infos["uav"]["metrics"]["ugv_contacts"] == 0


@pytest.mark.parametrize("backend", ["pymunk", "kinematic"])
def test_vector_env_metrics_match_known_answers(backend):
    vec = UavUgvVectorEnv(2, num_ugvs=3, ground_backend=backend, random_yaw=False)
    _, infos = vec.reset(seed=0, options=START)
    np.testing.assert_allclose(infos["metrics"]["min_ugv_distance_m"], 0.5, atol=1e-9)
    assert infos["metrics"]["ugv_contacts"].dtype.kind == "i"
    a = np.zeros((2, 3 + 6), np.float32)
    a[0, 3:5] = [0.5, 0.0]  # world 0: the pair drives together; world 1 stands still
    a[0, 5:7] = [-0.5, 0.0]
    total = np.zeros(2, dtype=int)
    for _ in range(30):
        _, _, _, _, infos = vec.step(a)
        total += infos["metrics"]["ugv_contacts"]
        d = infos["metrics"]["min_ugv_distance_m"]
        poses = vec.core.world.ground.poses
        ref = [np.linalg.norm(poses[b, 0, :2] - poses[b, 1, :2]) for b in range(2)]
        np.testing.assert_allclose(d, ref, rtol=1e-12)
    assert total.tolist() == [1, 0]
    assert d[1] == pytest.approx(0.5, abs=1e-6)


def _tight_ring(margin):
    """Six UGVs asked for a ring of R = 0.3 m (neighbours R apart: the bodies would touch)."""
    env = uavugv_env.parallel_env(
        num_ugvs=6, formation_radius_m=0.3, random_yaw=False, max_cycles=450
    )
    obs, _ = env.reset(seed=1)
    policy = AnalyticPolicy(env, scheme=2, separation_margin_m=margin)
    contacts, dist = 0, []
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs))
        contacts += infos["uav"]["metrics"]["ugv_contacts"]
        dist.append(infos["uav"]["metrics"]["min_ugv_distance_m"])
    assert len(dist) == 450  # no early end
    return contacts, np.array(dist)


def test_analytic_policy_keeps_the_robots_apart():
    """On by default: a ring too tight for six bodies makes contacts without the collision
    avoidance, none with it, and every centre distance stays ≥ 2 r + 5 cm after 5 s."""
    off_contacts, off_dist = _tight_ring(None)
    on_contacts, on_dist = _tight_ring(0.1)
    assert off_contacts > 0 and off_dist[150:].min() < 2 * RADIUS + 0.01
    assert on_contacts == 0
    assert on_dist[150:].min() >= 2 * RADIUS + 0.05
