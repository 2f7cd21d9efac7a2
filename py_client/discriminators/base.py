"""The pieces every discriminator shares: network, losses, regularisers, style reward.

Notation: x is a discriminator input (a transition pair Phi(s_t), Phi(s_t+1) flattened, or a
k-frame window), x~ = normalise(x) its normalised form, d = D(x~) the raw logit.

Losses (config ``disc.loss``), reference samples M and policy samples pi:

- ``lsgan`` (Peng et al. 2021, least squares with targets +1 / -1):
      L_cls = 1/2 (E_M[(d - 1)^2] + E_pi[(d + 1)^2]),   r = max(0, 1 - (d - 1)^2 / 4)
- ``bce`` (logistic; reference = 1, policy = 0):
      L_cls = 1/2 (E_M[-log sigma(d)] + E_pi[-log(1 - sigma(d))]),
      r = -log(max(1 - sigma(d), 1e-4))

Regularisers added to L_cls:

- gradient penalty on reference samples, w.r.t. the NORMALISED input, with create_graph so
  that it is differentiated through:  (w_gp / 2) E_M[ |grad_x~ d|^2 ]
- logit-weight regularisation:  logit_reg * sum(W_logit^2)
- weight decay:  weight_decay * sum over hidden Linear layers of sum(W^2)

Every discriminator also exposes a "realness score" s(d) in [0, 1] (lsgan: its style reward;
bce: sigma(d)), used by Algorithm 1 to measure how far the policy is from the reference.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from py_client.normalizer import RunningNormalizer
from py_client.timing import phase


def lsgan_loss(d_ref: torch.Tensor, d_pol: torch.Tensor) -> torch.Tensor:
    """1/2 (E[(d_ref - 1)^2] + E[(d_pol + 1)^2])."""
    return 0.5 * ((d_ref - 1.0).square().mean() + (d_pol + 1.0).square().mean())


def bce_loss(d_ref: torch.Tensor, d_pol: torch.Tensor) -> torch.Tensor:
    """1/2 (E[-log sigma(d_ref)] + E[-log(1 - sigma(d_pol))]), via softplus."""
    return 0.5 * (F.softplus(-d_ref).mean() + F.softplus(d_pol).mean())


def lsgan_reward(d: torch.Tensor) -> torch.Tensor:
    """max(0, 1 - (d - 1)^2 / 4), in [0, 1]: 1 at the reference target d = 1."""
    return (1.0 - 0.25 * (d - 1.0).square()).clamp(min=0.0)


def bce_reward(d: torch.Tensor) -> torch.Tensor:
    """-log(max(1 - sigma(d), 1e-4)), in [0, 9.21]."""
    return -torch.log((1.0 - torch.sigmoid(d)).clamp(min=1e-4))


LOSSES = {"lsgan": (lsgan_loss, lsgan_reward), "bce": (bce_loss, bce_reward)}


def realness(d: torch.Tensor, loss: str) -> torch.Tensor:
    """s(d) in [0, 1]: lsgan -> max(0, 1 - (d-1)^2/4); bce -> sigma(d)."""
    return lsgan_reward(d) if loss == "lsgan" else torch.sigmoid(d)


def gradient_penalty(net: nn.Module, x_norm: torch.Tensor) -> torch.Tensor:
    """E[|grad_x d|^2] at the normalised inputs `x_norm` (a graph is kept for backward)."""
    x = x_norm.detach().requires_grad_(True)
    d = net(x)
    (grad,) = torch.autograd.grad(d.sum(), x, create_graph=True)
    return grad.square().sum(-1).mean()


class DiscNet(nn.Module):
    """normalise -> MLP (ReLU) -> logit. Input: [B, in_dim] raw features; output: d [B]."""

    def __init__(self, in_dim: int, hidden: list[int], norm_clip: float, logit_init: float):
        super().__init__()
        self.norm = RunningNormalizer(in_dim, clip=norm_clip)
        layers: list[nn.Module] = []
        d = in_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        self.trunk = nn.Sequential(*layers)
        self.logit = nn.Linear(d, 1)
        nn.init.uniform_(self.logit.weight, -logit_init, logit_init)
        nn.init.zeros_(self.logit.bias)

    def from_normalised(self, x_norm: torch.Tensor) -> torch.Tensor:
        """d from an already normalised input."""
        return self.logit(self.trunk(x_norm)).squeeze(-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.from_normalised(self.norm(x))

    def logit_reg(self) -> torch.Tensor:
        """sum(W_logit^2)."""
        return self.logit.weight.square().sum()

    def weight_decay(self) -> torch.Tensor:
        """Sum of squared hidden-layer weights (biases excluded)."""
        return sum(m.weight.square().sum() for m in self.trunk if isinstance(m, nn.Linear))


def disc_loss_terms(
    net: DiscNet, x_ref: torch.Tensor, x_pol: torch.Tensor, cfg
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total loss of one discriminator on raw reference/policy inputs, and its terms.

    total = L_cls + (w_gp/2) E_M|grad d|^2 + logit_reg sum W_logit^2 + weight_decay sum W^2,
    E_M over the first ``cfg.grad_penalty_samples`` reference rows (all of them when 0).
    `cfg` is a config.DiscConfig.
    """
    loss_fn, _ = LOSSES[cfg.loss]
    x_ref_n = net.norm(x_ref)
    d_ref = net.from_normalised(x_ref_n)
    d_pol = net(x_pol)
    cls = loss_fn(d_ref, d_pol)
    with phase("disc/gradient_penalty"):  # its forward and first backward (create_graph)
        n_gp = cfg.grad_penalty_samples or x_ref_n.shape[0]
        gp = (
            gradient_penalty(net.from_normalised, x_ref_n[:n_gp])
            if cfg.grad_penalty > 0
            else cls * 0
        )
    lreg = net.logit_reg()
    wd = net.weight_decay()
    total = cls + 0.5 * cfg.grad_penalty * gp + cfg.logit_reg * lreg + cfg.weight_decay * wd
    with torch.no_grad():
        acc = 0.5 * ((d_ref > 0).float().mean() + (d_pol < 0).float().mean())
    terms = {
        "loss": total,
        "class_loss": cls,
        "grad_penalty": gp,
        "logit_reg": lreg,
        "weight_decay": wd,
        "accuracy": acc,
        "d_reference": d_ref.mean(),
        "d_policy": d_pol.mean(),
    }
    return total, terms


class Discriminator(nn.Module):
    """Base of the three algorithms' discriminators.

    Subclasses set ``feature_keys`` (which rollout features they read: "local" transition
    pairs [B, 2*local_dim] and/or "global" windows [B, global_dim]) and implement
    ``style_reward``, ``loss`` and ``total_reward``. The optimisers live here so that the
    training loop is the same for every algorithm.
    """

    feature_keys: tuple[str, ...] = ("local",)

    def __init__(self, cfg):
        """`cfg`: the whole config.Config (disc section plus the algorithm's own)."""
        super().__init__()
        self.cfg = cfg
        self.dcfg = cfg.disc
        self.optimizer: torch.optim.Optimizer | None = None

    def nets(self) -> dict[str, DiscNet]:
        """The discriminator networks by feature key."""
        raise NotImplementedError

    def build_optimizer(self) -> None:
        """Adam over the networks (call after construction)."""
        params = [p for net in self.nets().values() for p in net.parameters()]
        self.optimizer = torch.optim.Adam(params, lr=self.dcfg.lr)

    @torch.no_grad()
    def update_normalizers(self, policy: dict, reference: dict) -> None:
        """Merge policy and reference inputs into each network's running statistics."""
        for key, net in self.nets().items():
            net.norm.update(torch.cat([policy[key], reference[key]]))

    def loss(self, policy: dict, reference: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """The discriminator objective on one minibatch, and its logged terms."""
        raise NotImplementedError

    def step(self, policy: dict, reference: dict) -> dict[str, float]:
        """One optimiser step on the objective of ``loss``."""
        loss, stats = self.loss(policy, reference)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return stats

    @torch.no_grad()
    def style_reward(self, feats: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """r^S per sample, already x disc.reward_scale, and its per-discriminator parts."""
        raise NotImplementedError

    @torch.no_grad()
    def total_reward(self, r_task: torch.Tensor, feats: dict) -> tuple[torch.Tensor, dict]:
        """The reward the policy optimises, and the components to log (tensors)."""
        raise NotImplementedError

    def end_iteration(self) -> dict[str, float]:
        """Per-iteration update after the discriminator steps (Algorithm 1's alpha)."""
        return {}

    def reward_from_logit(self, d: torch.Tensor) -> torch.Tensor:
        """The configured loss's style reward of logits `d`."""
        return LOSSES[self.dcfg.loss][1](d)

    def optim_state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict()}

    def load_optim_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])


def mean_stats(history: list[dict[str, float]]) -> dict[str, float]:
    """Key-wise mean of a list of stats dicts."""
    if not history:
        return {}
    return {k: float(np.mean([h[k] for h in history])) for k in history[0]}
