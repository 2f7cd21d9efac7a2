"""Mechanics of train.py's rollout / advantage / update loop, on an in-process TEST DOUBLE.

``FakeVecEnv`` below is a test double, not a simulator: it only reproduces the vector-env
contract (SAME_STEP autoreset with true final observations in info, features, pose errors)
so that the bookkeeping of train.py can be checked exactly. The training runs against the
real server are in test_py_client_smoke.py.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from py_client.config import Config
from py_client.learner_setup import build_learner
from py_client.train import (
    EpisodeTracker,
    collect_rollout,
    disc_update,
    estimate_advantages,
    request_reference,
)

torch.set_num_threads(1)


class FakeVecEnv:
    """TEST DOUBLE of RolloutVecEnv. Obs row = (episode step, env id, 0...). Episodes of
    env i last 3 + i steps; env 0 is terminated, the others truncated. The final obs has
    100 + step in its first column, so that bootstrapping from it is visible. Env i's k-th
    episode follows clip (i + k) % 2; ``ref_clip`` is the clip after the step, as the
    server's."""

    def __init__(self, n=4, obs_dim=6, act_dim=3, local_dim=2, global_dim=4):
        self.num_envs = n
        self.single_observation_space = SimpleNamespace(shape=(obs_dim,))
        self.single_action_space = SimpleNamespace(shape=(act_dim,))
        self.local_dim, self.global_dim = local_dim, global_dim
        self.t = np.zeros(n, np.int64)
        self.episodes = np.zeros(n, np.int64)
        self.obs_dim = obs_dim

    def _clip(self):
        return ((np.arange(self.num_envs) + self.episodes) % 2).astype(np.int32)

    def _obs(self, t):
        o = np.zeros((self.num_envs, self.obs_dim), np.float32)
        o[:, 0] = t
        o[:, 1] = np.arange(self.num_envs)
        return o

    def reset(self):
        self.t[:] = 0
        self.episodes[:] = 0
        return self._obs(self.t), {"ref_clip": self._clip()}

    def step(self, actions):
        assert actions.shape == (self.num_envs, self.single_action_space.shape[0])
        self.t += 1
        done = self.t >= 3 + np.arange(self.num_envs)
        term = done & (np.arange(self.num_envs) == 0)
        trunc = done & ~term
        final = self._obs(self.t)
        final[:, 0] += 100.0
        self.t[done] = 0
        self.episodes[done] += 1
        n, ld, gd = self.num_envs, self.local_dim, self.global_dim
        info = {
            "final_obs": final,
            "_final_obs": done,
            "pose_error": np.full(n, 0.1, np.float32),
            "global_error": np.where(np.arange(n) == 1, 0.6, 0.2).astype(np.float32),
            "reward_components": np.ones((n, 4), np.float32),
            "local_features": np.zeros((n, 2, ld), np.float32),
            "final_local_features": np.ones((n, 2, ld), np.float32),
            "global_features": np.zeros((n, gd), np.float32),
            "final_global_features": np.ones((n, gd), np.float32),
            "ref_clip": self._clip(),
        }
        return self._obs(self.t), np.full(n, 0.5, np.float32), term, trunc, info

    def sample_reference_async(self, n, seed=0, local_only=False):
        rng = np.random.default_rng(seed)
        local = rng.normal(size=(n, 2, self.local_dim)).astype(np.float32)
        glob = None if local_only else rng.normal(size=(n, self.global_dim)).astype(np.float32)
        return lambda: (local, glob)


def _setup(algo="hier", steps=7):
    cfg = Config()
    cfg.algo = algo
    cfg.ppo.steps_per_iter = steps
    cfg.ppo.minibatches = 2
    cfg.ppo.actor_hidden = cfg.ppo.critic_hidden = [16]
    cfg.disc.hidden = cfg.hier.global_hidden = [16]
    cfg.disc.minibatch_size = 8
    cfg.disc.replay_size = 64
    cfg.ppo.residual_actions = False  # the test double has no reference frames
    env = FakeVecEnv()
    learner = build_learner(cfg, env)
    return cfg, env, learner


def test_rollout_bootstraps_truncations_from_the_true_final_observation():
    cfg, env, learner = _setup()
    obs, info = env.reset()
    tracker = EpisodeTracker(env.num_envs, info["ref_clip"])
    rollout, _ = collect_rollout(env, learner, obs, tracker, cfg)
    T, N = rollout.values.shape
    assert (T, N) == (7, 4)
    norm, critic = learner.obs_norm, learner.ppo.critic
    # env 1 is truncated after 4 steps (t = 3): next value = V(final obs), final[0] = 104
    assert bool(rollout.truncated[3, 1]) and not bool(rollout.terminated[3, 1])
    final = torch.tensor([[104.0, 1, 0, 0, 0, 0]])
    torch.testing.assert_close(rollout.next_values[3, 1], critic(norm(final))[0])
    # where no episode ended, next value = the next step's value
    torch.testing.assert_close(rollout.next_values[0, 1], rollout.values[1, 1])
    # env 0 terminates at t = 2 (step 3): flagged terminated, not truncated
    assert bool(rollout.terminated[2, 0]) and not bool(rollout.truncated[2, 0])
    # features of done rows come from final_* (ones), others from the step (zeros)
    local = rollout.features["local"].reshape(T, N, -1)
    assert float(local[3, 1].min()) == 1.0 and float(local[0, 1].max()) == 0.0
    # episodes: env 1 (global error 0.6 > 0.5) fails, the others succeed
    ep = rollout.episodes
    assert len(ep["length"]) == len(ep["success"]) > 0
    assert set(ep["length"]) <= {3, 4, 5, 6}
    # each transition carries the clip of the state it starts from: env 1's first episode
    # (4 steps) is clip 1, its second clip 0
    assert rollout.clip[:, 1].tolist() == [1, 1, 1, 1, 0, 0, 0]
    assert rollout.clip[:, 0].tolist() == [0, 0, 0, 1, 1, 1, 0]


def test_advantages_update_and_discriminator_step_run_for_every_algorithm():
    for algo in ("amp", "adaptive", "hier"):
        cfg, env, learner = _setup(algo)
        obs, info = env.reset()
        tracker = EpisodeTracker(env.num_envs, info["ref_clip"])
        for it in range(2):
            rollout, obs = collect_rollout(env, learner, obs, tracker, cfg)
            flat_task = rollout.reward_task.reshape(-1)
            total, parts = learner.disc.total_reward(flat_task, rollout.features)
            learner.disc.end_iteration()
            batch = estimate_advantages(rollout, total.reshape(rollout.reward_task.shape), cfg)
            assert batch.obs.shape == (7 * 4, 6)
            pending = request_reference(env, learner, rollout, cfg, it)
            stats = learner.ppo.update(batch, learner.rng)
            assert np.isfinite(stats["policy_loss"])
            dstats = disc_update(learner, rollout, cfg, pending)
            assert np.isfinite(dstats["loss"]) and 0 <= dstats["accuracy"] <= 1
        assert len(learner.replay) == min(64, 2 * 7 * 4)
        if algo == "hier":
            assert set(learner.replay.data) == {"local", "global"}
            assert "w_local" in dstats
        else:
            assert set(learner.replay.data) == {"local"}
