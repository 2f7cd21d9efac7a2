"""Rollout collection: T steps of every env with the stochastic policy.

Two collectors fill the same :class:`Rollout`:

- :func:`collect_rollout`, the plain loop: per step, the policy acts for all envs, then one
  Step of all envs, the learner waiting while the server steps and the server idle while the
  learner acts. The observation normaliser is updated with s_t before s_t is normalised.
- :func:`collect_rollout_pipelined` (``collect.pipeline``): the envs in G groups
  (``RolloutVecEnv(groups=G)``), group g's Step sent as soon as its actions are computed, so
  the server steps one group while the learner acts for (and records) the others. The
  normaliser then lags one step: s_t is normalised with the statistics of s_0..s_{t-1}, and
  merged in once every group's s_t is in (before that, group 0's actions for s_t are already
  on their way). Everything else is the same: one step's action noise is drawn for all envs
  at once in env order, an actor row does not depend on the other rows of its batch, and the
  values are evaluated for all envs at once (a [B, 1] layer's rows do depend on B), so
  G = 1, 2, 3... give bit-identical rollouts, and the plain loop's too where the normaliser
  is frozen (tests/test_pipelined_collection.py).

`policy` (default the learner's PPO) is what acts: overlapped learning passes a
:class:`~py_client.ppo.BehaviourPolicy`, a copy taken before the update.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from py_client.constants import SUCCESS_THRESHOLD_M
from py_client.tensor_views import as_torch
from py_client.timing import phase


@dataclass
class Rollout:
    """T steps of N envs (tensors [T, N, ...]) and per-episode results that ended in it."""

    obs: torch.Tensor
    actions: torch.Tensor
    logp: torch.Tensor
    values: torch.Tensor
    next_values: torch.Tensor
    reward_task: torch.Tensor
    reward_components: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    pose_error: torch.Tensor
    global_error: torch.Tensor
    clip: torch.Tensor  # [T, N] clip index of each transition's reference
    features: dict  # "local" [T*N, 2*local_dim], "global" [T*N, global_dim]
    episodes: dict  # lists over episodes that ended: length, success, terminated


class EpisodeTracker:
    """Per-env running episode length, return (sum of the env's reward r^G) and max global
    error, and the clip of the current state's reference (`clip`, from the last response's
    ``ref_clip``). An episode succeeds when it was not terminated (it ran to its length) and
    its global error stayed <= SUCCESS_THRESHOLD_M."""

    def __init__(self, n: int, clip: np.ndarray):
        self.length = np.zeros(n, np.int64)
        self.ret = np.zeros(n, np.float64)
        self.max_err = np.zeros(n, np.float64)
        self.clip = np.array(clip, np.int64) if len(clip) else np.zeros(n, np.int64)

    def step(
        self,
        global_error: np.ndarray,
        terminated: np.ndarray,
        done: np.ndarray,
        reward: np.ndarray | None = None,
    ) -> dict:
        """Account one transition (call before `next_clip`); returns the ended episodes."""
        self.length += 1
        if reward is not None:
            self.ret += reward
        self.max_err = np.maximum(self.max_err, global_error)
        ok = (self.max_err <= SUCCESS_THRESHOLD_M) & ~np.asarray(terminated, bool)
        ended = {
            "length": self.length[done].tolist(),
            "return": self.ret[done].tolist(),
            "success": ok[done].tolist(),
            "terminated": terminated[done].tolist(),
        }
        self.length[done] = 0
        self.ret[done] = 0.0
        self.max_err[done] = 0.0
        return ended

    def next_clip(self, ref_clip: np.ndarray) -> None:
        """The clips after the step (new episodes' clips where done)."""
        if len(ref_clip):
            self.clip[:] = ref_clip


class _Recorder:
    """Accumulates a rollout step by step: what the policy did, what the env returned, the
    bootstrap values of episodes that ended, the discriminator features and the episodes."""

    def __init__(self, learner, tracker: EpisodeTracker, policy):
        self.norm, self.tracker, self.policy = learner.obs_norm, tracker, policy
        self.keys = learner.disc.feature_keys
        self.buf: dict[str, list] = {
            k: [] for k in Rollout.__dataclass_fields__ if k not in ("episodes", "features")
        }
        self.feats: dict[str, list] = {k: [] for k in self.keys}
        self.episodes: dict[str, list] = {
            "length": [],
            "return": [],
            "success": [],
            "terminated": [],
        }

    def record(self, x, action, logp, value, reward, term, trunc, info) -> None:
        """One step of all N envs: normalised obs `x` and the policy's outputs at it, and the
        env's reward, flags and info (arrays over all envs, in env order)."""
        buf, tracker = self.buf, self.tracker
        n = x.shape[0]
        done = term | trunc
        next_value = torch.zeros(n)
        if done.any():
            idx = np.flatnonzero(done)
            final = as_torch(info["final_obs"][idx]).float()
            next_value[idx] = self.policy.critic(self.norm(final))
        if "local" in self.keys:
            lf = np.where(done[:, None, None], info["final_local_features"], info["local_features"])
            self.feats["local"].append(torch.from_numpy(lf.reshape(n, -1).astype(np.float32)))
        if "global" in self.keys:
            gf = np.where(done[:, None], info["final_global_features"], info["global_features"])
            self.feats["global"].append(torch.from_numpy(gf.astype(np.float32)))
        buf["clip"].append(torch.from_numpy(tracker.clip.copy()))
        for k, v in tracker.step(info["global_error"], term, done, reward).items():
            self.episodes[k] += v
        tracker.next_clip(info["ref_clip"])
        buf["obs"].append(x)
        buf["actions"].append(action)
        buf["logp"].append(logp)
        buf["values"].append(value)
        buf["next_values"].append(next_value)
        buf["reward_task"].append(torch.from_numpy(np.array(reward, dtype=np.float32)))
        buf["reward_components"].append(torch.tensor(np.array(info["reward_components"])))
        buf["terminated"].append(torch.from_numpy(term.copy()))
        buf["truncated"].append(torch.from_numpy(trunc.copy()))
        buf["pose_error"].append(torch.from_numpy(np.array(info["pose_error"])))
        buf["global_error"].append(torch.from_numpy(np.array(info["global_error"])))

    def finish(self, last_obs: np.ndarray) -> Rollout:
        """The rollout, bootstrapped from V of `last_obs` (the observation after step T)."""
        last_value = self.policy.critic(self.norm(_float32(last_obs)))
        out = {k: torch.stack(v) for k, v in self.buf.items()}
        # Where an episode did not end, the next state's value is V of the next step's obs.
        following = torch.cat([out["values"][1:], last_value[None]])
        ended = out["terminated"] | out["truncated"]
        out["next_values"] = torch.where(ended, out["next_values"], following)
        return Rollout(
            **out,
            features={k: torch.cat(v) for k, v in self.feats.items()},
            episodes=self.episodes,
        )


def _float32(obs: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.array(obs, dtype=np.float32))


@torch.no_grad()
def collect_rollout(env, learner, obs: np.ndarray, tracker: EpisodeTracker, cfg, policy=None):
    """Run ``ppo.steps_per_iter`` steps from `obs` (the plain loop); returns the rollout and
    the last obs."""
    policy = learner.ppo if policy is None else policy
    norm = learner.obs_norm
    rec = _Recorder(learner, tracker, policy)
    for _ in range(cfg.ppo.steps_per_iter):
        with phase("collect/policy"):
            raw = _float32(obs)
            norm.update(raw)
            x = norm(raw)
            action, logp, value = policy.act(x, learner.gen)
            env_action = learner.env_action(obs, action)
        with phase("collect/step"):
            obs_next, reward, term, trunc, info = env.step(env_action)
        with phase("collect/record"):
            rec.record(x, action, logp, value, reward, term, trunc, info)
        obs = obs_next
    with phase("collect/record"):
        return rec.finish(obs), obs


def merge_group_steps(parts: list[tuple]) -> tuple:
    """The pipeline groups' ``step`` tuples as one, every array concatenated in env order."""
    obs, reward, term, trunc = (np.concatenate([p[i] for p in parts]) for i in range(4))
    info = {k: np.concatenate([p[4][k] for p in parts]) for k in parts[0][4]}
    return obs, reward, term, trunc, info


@torch.no_grad()
def collect_rollout_pipelined(
    env, learner, obs: np.ndarray, tracker: EpisodeTracker, cfg, policy=None
):
    """Run ``ppo.steps_per_iter`` steps from `obs` with the env's pipeline groups
    (``env.groups``; see the module docstring); returns the rollout and the last obs."""
    policy = learner.ppo if policy is None else policy
    norm = learner.obs_norm
    rec = _Recorder(learner, tracker, policy)
    T, n_envs = cfg.ppo.steps_per_iter, env.num_envs
    act_dim = env.single_action_space.shape[0]

    def draw_noise() -> torch.Tensor:  # what sample_action draws for a batch of all envs
        return torch.randn((n_envs, act_dim), generator=learner.gen, dtype=torch.float32)

    def act_and_send(g: int, raw: np.ndarray, noise: torch.Tensor):
        """Group g's actions at its raw observations `raw`, sent; (pending step, outputs)."""
        with phase("collect/policy"):
            x = norm(_float32(raw))
            action, logp, _ = policy.act(x, learner.gen, noise=noise, value=False)
            env_action = learner.env_action(raw, action)
        return env.step_group_async(g, env_action), (x, action, logp)

    def rows(a, g: int):
        offset, count = env.groups[g]
        return a[offset : offset + count]

    noise = draw_noise()
    in_flight = [act_and_send(g, rows(obs, g), rows(noise, g)) for g in range(len(env.groups))]
    norm.update(_float32(obs))
    for t in range(T):
        noise = draw_noise() if t + 1 < T else None
        parts, outputs = [], []
        for g in range(len(env.groups)):
            pending, out = in_flight[g]
            with phase("collect/step"):
                part = pending()
            parts.append(part)
            outputs.append(out)
            if t + 1 < T:  # group g's next step goes out while the others are recorded
                in_flight[g] = act_and_send(g, part[0], rows(noise, g))
        with phase("collect/record"):
            obs, reward, term, trunc, info = merge_group_steps(parts)
            x, action, logp = (torch.cat(c) for c in zip(*outputs, strict=True))
            value = policy.critic(x)  # all groups at once, as the plain loop does
            rec.record(x, action, logp, value, reward, term, trunc, info)
        if t + 1 < T:
            with phase("collect/policy"):
                norm.update(_float32(obs))
    with phase("collect/record"):
        return rec.finish(obs), obs
