"""PPO: Gaussian actor, critic, generalised advantage estimation and the clipped update.

Conventions: actions are in normalised units (the server's action bounds are [-1, 1] per
column); the policy samples a ~ N(mu(s), sigma^2) unclipped, the env receives clip(a, -1, 1),
and log-probabilities are of the unclipped sample. Observations reach the networks already
normalised (normalizer.RunningNormalizer).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

ACTIVATIONS = {"relu": nn.ReLU, "elu": nn.ELU, "tanh": nn.Tanh}


def mlp(in_dim: int, hidden: list[int], out_dim: int, activation: str = "relu") -> nn.Sequential:
    """Linear layers of sizes in_dim -> hidden... -> out_dim with `activation` between."""
    act = ACTIVATIONS[activation]
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), act()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Gaussian policy: mean = MLP(obs); std fixed (a buffer) or learned (log-std parameter)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: list[int],
        std: float,
        learn_std: bool = False,
        activation: str = "relu",
        init_output_scale: float = 0.01,
    ):
        """`std`: initial standard deviation in normalised action units. The mean head's
        weights start at U(-init_output_scale, init_output_scale), bias 0 (actions near 0)."""
        super().__init__()
        self.net = mlp(obs_dim, hidden, act_dim, activation)
        head = self.net[-1]
        nn.init.uniform_(head.weight, -init_output_scale, init_output_scale)
        nn.init.zeros_(head.bias)
        log_std = torch.full((act_dim,), math.log(std))
        if learn_std:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The action mean, shape [..., act_dim]."""
        return self.net(obs)

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """The per-dimension Normal of the policy at `obs`."""
        mean = self.net(obs)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))


class Critic(nn.Module):
    """State value V(s) = MLP(obs)."""

    def __init__(self, obs_dim: int, hidden: list[int], activation: str = "relu"):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 1, activation)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """V(obs), shape [...]."""
        return self.net(obs).squeeze(-1)


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a rollout of T steps and N envs.

    All inputs have shape [T, N]. For step t of env i:
      - ``values[t]`` = V(s_t);
      - ``next_values[t]`` = V(s'_{t+1}) of the state the step reached: the next observation,
        or, where the episode ended at t, the TRUE FINAL observation (not the reset one);
      - ``terminated[t]``: the episode ended in a terminal state (no bootstrap: V = 0);
      - ``truncated[t]``: it was cut by the time limit (bootstrap from next_values[t]).

        delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t
        A_t     = delta_t + gamma * lam * (1 - done_t) * A_{t+1},  done = terminated | truncated

    with A_T = 0 after the last step (the rollout end is a bootstrap point, next_values[T-1]
    being V of the observation after the last step). Returns (advantages, returns = A + V).
    """
    term = terminated.to(rewards.dtype)
    done = torch.maximum(term, truncated.to(rewards.dtype))
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        delta = rewards[t] + gamma * (1.0 - term[t]) * next_values[t] - values[t]
        last = delta + gamma * lam * (1.0 - done[t]) * last
        adv[t] = last
    return adv, adv + values


def explained_variance(pred: torch.Tensor, target: torch.Tensor) -> float:
    """1 - Var[target - pred] / Var[target] (NaN if the target is constant)."""
    var = target.var()
    return float("nan") if var <= 0 else float(1.0 - (target - pred).var() / var)


def lr_factor(schedule: str, iteration: int, total: int, floor: float) -> float:
    """Learning-rate multiplier at `iteration` of `total`: constant, linear or cosine decay
    from 1 to `floor`."""
    if schedule == "constant" or total <= 1:
        return 1.0
    p = min(1.0, iteration / (total - 1))
    if schedule == "linear":
        return 1.0 - (1.0 - floor) * p
    if schedule == "cosine":
        return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * p))
    raise ValueError(f"unknown lr schedule {schedule!r}")


@dataclass
class Batch:
    """One rollout, flattened to [T*N, ...] for the update."""

    obs: torch.Tensor  # normalised observations
    actions: torch.Tensor  # unclipped sampled actions
    logp: torch.Tensor  # log pi_old(a|s), summed over action dims
    values: torch.Tensor  # V_old(s)
    advantages: torch.Tensor
    returns: torch.Tensor
    # log pi_prox(a|s) of the policy at the update's start, when the samples came from an older
    # behaviour policy (`logp`) and the objective is decoupled; None: on-policy, prox = old.
    logp_prox: torch.Tensor | None = None


def policy_loss(
    logp: torch.Tensor,
    logp_old: torch.Tensor,
    adv: torch.Tensor,
    clip: float,
    weight: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Clipped surrogate: -E[w min(rho A, clip(rho, 1-eps, 1+eps) A)], rho = pi/pi_old, w = 1
    or the given per-sample `weight` (decoupled PPO: pi_old is the proximal policy and
    w = pi_prox/pi_behaviour).

    Returns (loss, approx KL = E[(rho - 1) - log rho], clip fraction = P(|rho - 1| > eps)).
    """
    log_ratio = logp - logp_old
    ratio = log_ratio.exp()
    surr = torch.minimum(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv)
    if weight is not None:
        surr = weight * surr
    with torch.no_grad():
        kl = ((ratio - 1.0) - log_ratio).mean()
        clip_frac = ((ratio - 1.0).abs() > clip).float().mean()
    return -surr.mean(), kl, clip_frac


def value_loss(
    v: torch.Tensor, v_old: torch.Tensor, returns: torch.Tensor, clip: float
) -> torch.Tensor:
    """0.5 E[(V - R)^2]; with clip > 0 the max with the clipped-change version (PPO2)."""
    loss = (v - returns).square()
    if clip > 0:
        v_clip = v_old + (v - v_old).clamp(-clip, clip)
        loss = torch.maximum(loss, (v_clip - returns).square())
    return 0.5 * loss.mean()


def bound_loss(mean: torch.Tensor) -> torch.Tensor:
    """E[sum_j max(0, |mu_j| - 1)^2]: keeps the action mean inside the bounds [-1, 1]."""
    return (mean.abs() - 1.0).clamp(min=0.0).square().sum(-1).mean()


@torch.no_grad()
def sample_action(
    actor: Actor,
    critic: Critic | None,
    obs: torch.Tensor,
    generator: torch.Generator | None,
    deterministic: bool = False,
    noise: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(action, log-prob, value) at normalised `obs` [B, obs_dim]:

        a = mu(s) + sigma * eps,  eps ~ N(0, 1) drawn from `generator` ([B, act_dim]),

    or given as `noise` (the pipelined collector draws one step's noise for all envs at once
    and hands each group its rows); a = mu(s) if `deterministic`. The value is None without
    a `critic` (the pipelined collector evaluates it for all groups at once: a [B, 1] output
    layer's rows are not the same bits in every batch size)."""
    mean = actor(obs)
    std = actor.log_std.exp()
    if deterministic:
        action = mean
    else:
        if noise is None:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        action = mean + std * noise
    logp = torch.distributions.Normal(mean, std.expand_as(mean)).log_prob(action).sum(-1)
    return action, logp, None if critic is None else critic(obs)


class ActorCritic:
    """What samples actions: an ``actor`` and a ``critic``, and :meth:`act` on them."""

    actor: Actor
    critic: Critic

    @torch.no_grad()
    def act(
        self,
        obs: torch.Tensor,
        generator: torch.Generator | None,
        deterministic: bool = False,
        noise: torch.Tensor | None = None,
        value: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """(action, log-prob, value or None without `value`) at normalised `obs`: see
        :func:`sample_action`."""
        critic = self.critic if value else None
        return sample_action(self.actor, critic, obs, generator, deterministic, noise)


class BehaviourPolicy(ActorCritic):
    """A frozen copy of a PPO's actor and critic, with the same ``act`` and ``critic``: what
    overlapped collection samples with while the update changes the originals. The samples'
    log-probabilities are this policy's, so PPO's ratios are taken against it."""

    def __init__(self, ppo: PPO):
        self.actor = copy.deepcopy(ppo.actor).requires_grad_(False)
        self.critic = copy.deepcopy(ppo.critic).requires_grad_(False)

    def sync(self, ppo: PPO) -> BehaviourPolicy:
        """Copy `ppo`'s current parameters in; returns self."""
        with torch.no_grad():
            self.actor.load_state_dict(ppo.actor.state_dict())
            self.critic.load_state_dict(ppo.critic.state_dict())
        return self


class PPO(ActorCritic):
    """Actor and critic with their Adam optimisers and the clipped-surrogate update."""

    def __init__(self, obs_dim: int, act_dim: int, cfg):
        """`cfg`: a config.PPOConfig."""
        self.cfg = cfg
        self.actor = Actor(
            obs_dim, act_dim, cfg.actor_hidden, cfg.action_std, cfg.learn_std, cfg.activation
        )
        self.critic = Critic(obs_dim, cfg.critic_hidden, cfg.activation)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)

    def set_lr_factor(self, factor: float) -> None:
        """Scale both learning rates to factor x their configured values."""
        for g in self.actor_opt.param_groups:
            g["lr"] = self.cfg.actor_lr * factor
        for g in self.critic_opt.param_groups:
            g["lr"] = self.cfg.critic_lr * factor

    def update(self, batch: Batch, rng: np.random.Generator) -> dict[str, float]:
        """Minibatch epochs of the PPO loss over `batch`; returns mean statistics."""
        cfg = self.cfg
        n = batch.obs.shape[0]
        adv = batch.advantages
        if cfg.norm_adv:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            if cfg.adv_clip > 0:
                adv = adv.clamp(-cfg.adv_clip, cfg.adv_clip)
        mb_size = max(1, n // cfg.minibatches)
        # Decoupled: ratios against the proximal policy, weighted by pi_prox / pi_behaviour.
        logp_ref, weight = batch.logp, None
        if batch.logp_prox is not None:
            logp_ref, weight = batch.logp_prox, (batch.logp_prox - batch.logp).exp()
        stats = {k: 0.0 for k in ("policy_loss", "value_loss", "bound_loss", "entropy")}
        stats.update(approx_kl=0.0, clip_fraction=0.0)
        steps = 0
        stop = False
        for _ in range(cfg.epochs):
            perm = torch.from_numpy(rng.permutation(n))
            for k in range(cfg.minibatches):
                idx = perm[k * mb_size : (k + 1) * mb_size]
                dist = self.actor.distribution(batch.obs[idx])
                logp = dist.log_prob(batch.actions[idx]).sum(-1)
                entropy = dist.entropy().sum(-1).mean()
                w = None if weight is None else weight[idx]
                pl, kl, cf = policy_loss(logp, logp_ref[idx], adv[idx], cfg.clip, w)
                bl = bound_loss(dist.mean)
                actor_loss = pl + cfg.bound_coef * bl - cfg.entropy_coef * entropy
                self.actor_opt.zero_grad(set_to_none=True)
                actor_loss.backward()
                if cfg.max_grad_norm > 0:
                    nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
                self.actor_opt.step()

                v = self.critic(batch.obs[idx])
                vl = value_loss(v, batch.values[idx], batch.returns[idx], cfg.value_clip)
                self.critic_opt.zero_grad(set_to_none=True)
                vl.backward()
                if cfg.max_grad_norm > 0:
                    nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
                self.critic_opt.step()

                steps += 1
                for key, val in (
                    ("policy_loss", pl),
                    ("value_loss", vl),
                    ("bound_loss", bl),
                    ("entropy", entropy),
                    ("approx_kl", kl),
                    ("clip_fraction", cf),
                ):
                    stats[key] += float(val.detach())
                if cfg.target_kl > 0 and float(kl) > 1.5 * cfg.target_kl:
                    stop = True
                    break
            if stop:
                break
        out = {k: v / max(steps, 1) for k, v in stats.items()}
        out["minibatch_steps"] = float(steps)
        out["explained_variance"] = explained_variance(batch.values, batch.returns)
        out["action_std"] = float(self.actor.log_std.exp().mean())
        if weight is not None:
            out["behaviour_weight_mean"] = float(weight.mean())
            out["behaviour_weight_max"] = float(weight.max())
        return out

    @torch.no_grad()
    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a|s) of the current actor, summed over action dims."""
        return self.actor.distribution(obs).log_prob(actions).sum(-1)

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
