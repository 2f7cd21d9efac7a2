"""Pipelined collection and overlapped learning (issue #17 part 1), against the real server.

- Pipelining only: 1, 2 and 3 env groups, on one server and on two, give bit-identical
  rollouts (every tensor, the episodes, the normaliser and the noise generator after), and
  the plain loop's rollouts where the observation normaliser is frozen (its one-step lag is
  the only difference).
- Training: the pipelined path's metrics do not depend on the group count; the overlapped
  path is deterministic, its first iteration is the plain path's, its later rollouts come
  from the one-iteration-old policy, and a run resumed from a checkpoint replays the
  uninterrupted run exactly.
- Faults: a server that holds two groups' blocks is replaced once, not twice.

Budget: about 40 s on the project's 2-core machine.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from py_client.client import RolloutClient
from py_client.collect import EpisodeTracker, collect_rollout, collect_rollout_pipelined
from py_client.config import Config
from py_client.learner_setup import build_learner, session_config
from py_client.multi_session import MultiSession, split_groups
from py_client.server_process import DEFAULT_BINARY
from py_client.vec_env import RolloutVecEnv

torch.set_num_threads(1)

SMALL = [
    "--num-envs",
    "12",
    "--ppo.steps_per_iter",
    "8",
    "--ppo.minibatches",
    "2",
    "--disc.minibatch_size",
    "48",
    "--eval_every",
    "0",
    "--torch_threads",
    "1",
    "--progress",
    "false",
    "--env.episode_length",
    "10",
]


@pytest.fixture(scope="module")
def servers(two_servers):
    return two_servers


def test_split_groups_blocks():
    assert split_groups(16, 1, 2) == [(0, 8), (8, 8)]
    assert split_groups(16, 2, 1) == [(0, 8), (8, 8)]
    assert split_groups(16, 2, 2) == [(0, 4), (4, 4), (8, 4), (12, 4)]
    assert split_groups(5, 2, 2) == [(0, 2), (2, 1), (3, 1), (4, 1)]
    with pytest.raises(ValueError, match="pipeline groups"):
        split_groups(2, 3, 1)
    with pytest.raises(ValueError, match="servers"):
        split_groups(4, 2, 3)


def _cfg(algo: str = "hier") -> Config:
    cfg = Config()
    cfg.algo = algo
    cfg.seed = 5
    cfg.env.num_envs = 12
    cfg.env.episode_length = 7  # 16 steps cross two resets
    cfg.ppo.steps_per_iter = 8
    return cfg


def _collect(clients, groups: int, pipelined: bool, frozen_norm: bool = False, rollouts=2):
    """Two rollouts from a fresh learner; (rollouts, normaliser state, generator state)."""
    cfg = _cfg()
    env = RolloutVecEnv(clients, session_config(cfg, 11), writable=False, groups=groups)
    try:
        learner = build_learner(cfg, env)
        obs, info = env.reset()
        if frozen_norm:  # statistics of the first observation, then never updated
            learner.obs_norm.update(torch.from_numpy(np.array(obs, np.float32)))
            learner.obs_norm.max_samples = 1
        tracker = EpisodeTracker(env.num_envs, info["ref_clip"])
        collector = collect_rollout_pipelined if pipelined else collect_rollout
        out = []
        for _ in range(rollouts):
            rollout, obs = collector(env, learner, obs, tracker, cfg)
            out.append(rollout)
        norm = {k: v.clone() for k, v in learner.obs_norm.state_dict().items()}
        return out, norm, learner.gen.get_state()
    finally:
        env.close()


def _assert_same(a, b, label: str) -> None:
    (ra, na, ga), (rb, nb, gb) = a, b
    for k, (x, y) in enumerate(zip(ra, rb, strict=True)):
        for field in x.__dataclass_fields__:
            u, v = getattr(x, field), getattr(y, field)
            if isinstance(u, torch.Tensor):
                assert torch.equal(u, v), f"{label}: rollout {k} field {field}"
            elif field == "features":
                for key in u:
                    assert torch.equal(u[key], v[key]), f"{label}: rollout {k} {key} features"
            else:
                assert u == v, f"{label}: rollout {k} field {field}"
    for key in na:
        assert torch.equal(na[key], nb[key]), f"{label}: normaliser {key}"
    assert torch.equal(ga, gb), f"{label}: action-noise generator state"


def test_pipelined_rollouts_do_not_depend_on_the_group_count(servers):
    a, b = (RolloutClient(x) for x in servers)
    try:
        one = _collect([a], 1, pipelined=True)
        ended = sum(r.terminated.sum() + r.truncated.sum() for r in one[0])
        assert ended > 0, "no episode ended: the test would not cover resets"
        _assert_same(one, _collect([a], 2, pipelined=True), "2 groups")
        _assert_same(one, _collect([a], 3, pipelined=True), "3 groups")
        _assert_same(one, _collect([a, b], 2, pipelined=True), "2 servers x 2 groups")
    finally:
        a.close()
        b.close()


def test_pipelined_rollouts_are_the_plain_ones_with_a_frozen_normaliser(servers):
    a = RolloutClient(servers[0])
    try:
        plain = _collect([a], 1, pipelined=False, frozen_norm=True)
        _assert_same(plain, _collect([a], 2, pipelined=True, frozen_norm=True), "frozen")
        # With a running normaliser the pipelined path lags one step: not the same.
        lagged = _collect([a], 2, pipelined=True)
        assert not torch.equal(_collect([a], 1, pipelined=False)[0][0].obs, lagged[0][0].obs)
    finally:
        a.close()


def _train(tmp_path: Path, name: str, server: str, *extra: str) -> list[dict]:
    from py_client.train import main

    run = tmp_path / name
    args = ["--algo", "amp", "--iterations", "4", *SMALL, "--server", server]
    assert main([*args, "--run-dir", str(run), *extra]) == 0
    return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]


def _behaviour(m: dict) -> dict:
    return {k: v for k, v in m.items() if not k.startswith("perf/")}


def test_training_pipelined_does_not_depend_on_groups(servers, tmp_path):
    pipelined = ["--collect.pipeline", "true", "--collect.overlap", "false"]
    two = _train(tmp_path, "g2", servers[0], *pipelined)
    three = _train(tmp_path, "g3", servers[0], *pipelined, "--collect.groups", "3")
    assert [_behaviour(m) for m in two] == [_behaviour(m) for m in three]
    assert all("perf/time/collect/step_s" in m for m in two)


def test_overlapped_training_is_deterministic_and_starts_as_the_plain_one(servers, tmp_path):
    overlap = ["--collect.overlap", "true", "--checkpoint_every", "50"]
    plain = _train(tmp_path, "plain", servers[0], "--collect.overlap", "false")
    a = _train(tmp_path, "a", servers[0], *overlap)
    b = _train(tmp_path, "b", servers[0], *overlap)
    assert [_behaviour(m) for m in a] == [_behaviour(m) for m in b]
    # Iteration 1's rollout is collected before any update: the plain path's.
    assert _behaviour(a[0]) == _behaviour(plain[0])
    assert [m["perf/overlapped"] for m in a] == [0.0, 1.0, 1.0, 1.0]
    assert [m["perf/overlapped"] for m in plain] == [0.0] * 4
    # Later rollouts come from the policy before the previous update: not the plain ones.
    assert a[1]["tracking/pose_error"] != plain[1]["tracking/pose_error"]


def test_overlapped_training_resumes_exactly(servers, tmp_path):
    from py_client.train import main

    overlap = ["--collect.overlap", "true", "--collect.pipeline", "true"]
    overlap += ["--checkpoint_every", "2", "--eval_every", "2", "--eval_envs", "2"]
    whole = _train(tmp_path, "whole", servers[0], *overlap)
    # Iteration 3 starts a session (checkpoint boundary): collected then, not overlapped.
    assert [m["perf/overlapped"] for m in whole] == [0.0, 1.0, 0.0, 1.0]
    run = tmp_path / "cut"
    args = ["--algo", "amp", *SMALL, "--server", servers[0], "--run-dir", str(run), *overlap]
    assert main([*args, "--iterations", "2"]) == 0
    assert main(["--resume", str(run), "--iterations", "4", "--server", servers[0]]) == 0
    cut = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [_behaviour(m) for m in cut] == [_behaviour(m) for m in whole]


def test_a_server_holding_two_groups_is_replaced_once():
    from py_client.rollout_cluster import LocalServers

    cfg = Config()
    cfg.env.num_envs = 8
    with LocalServers(2, DEFAULT_BINARY, threads=1) as pool:
        s = MultiSession(pool.clients, session_config(cfg, 3), replace=pool.replace, groups=2)
        try:
            assert [s.block_server[b] for b in range(4)] == [0, 1, 0, 1]
            s.reset()
            first = s.step(np.zeros((8, s.act_dim), np.float32))
            os.kill(pool.pids()[0], signal.SIGKILL)
            time.sleep(0.3)
            group0 = s.step_group_async(0, np.zeros((4, s.act_dim), np.float32))()
            group1 = s.step_group_async(1, np.zeros((4, s.act_dim), np.float32))()
            assert pool.replaced == 1 and s.replacements == 2
            # Server 0 held envs 0-1 (group 0) and 4-5 (group 1): those start again.
            assert group0.truncated[:2].all() and not group0.truncated[2:].any()
            assert group1.truncated[:2].all() and not group1.truncated[2:].any()
            np.testing.assert_array_equal(group1.final_observation[:2], first.observation[4:6])
            assert np.isfinite(group0.observation).all() and np.isfinite(group1.observation).all()
        finally:
            s.close()
