"""Algorithm 2: hierarchical discriminator, local transitions plus a global k-frame window.

- D_L on (Phi_L(s_t), Phi_L(s_t+1)) (the flattened local pair, as baseline AMP);
- D_H on Phi_H(s_t:t+k), the server's global window features (k = ``hier.window``).

Both are trained on their own objective of base.py (classification loss, gradient penalty,
logit regularisation, weight decay) against the reference pairs and windows the server
samples; the discriminator loss is L_L + L_H. The style reward is

    r^S = w_local r_L + w_global r_global,     (w_local, w_global) = softmax(beta)

with r_L, r_H each discriminator's style reward (x disc.reward_scale). The two weights are
learned during training: at every discriminator step beta takes one Adam step
(lr ``hier.weight_lr``) on the combined, entropy-regularised discriminator objective

    L_w(beta) = w_local sg(l_L) + w_global sg(l_H) - tau H(w),   H(w) = -sum_i w_i log w_i

where l_L, l_H are the classification losses of the minibatch and sg() stops gradients (the
weights do not change how the discriminators themselves are trained). Its minimiser is
w_i = softmax(-l_i / tau): the weight moves to the discriminator that separates policy from
reference more easily, i.e. to the scale (local or global) where the policy is furthest from
the reference, and tau (``hier.weight_temperature``) keeps the other one in play.
"""

from __future__ import annotations

import math

import torch

from py_client.discriminators.base import DiscNet, Discriminator, disc_loss_terms


def weight_objective(beta: torch.Tensor, losses: torch.Tensor, tau: float) -> torch.Tensor:
    """sum_i softmax(beta)_i sg(losses_i) - tau H(softmax(beta))."""
    w = torch.softmax(beta, 0)
    entropy = -(w * torch.log_softmax(beta, 0)).sum()
    return (w * losses.detach()).sum() - tau * entropy


class HierarchicalDiscriminator(Discriminator):
    """D_L on local pairs [B, 2*local_dim] and D_H on global windows [B, global_dim]."""

    feature_keys = ("local", "global")

    def __init__(self, cfg, local_dim: int, global_dim: int):
        super().__init__(cfg)
        d, h = cfg.disc, cfg.hier
        self.hcfg = h
        self.local = DiscNet(2 * local_dim, d.hidden, d.norm_clip, d.logit_init_scale)
        self.glob = DiscNet(global_dim, h.global_hidden, d.norm_clip, d.logit_init_scale)
        w = h.w_local_init
        self.beta = torch.nn.Parameter(torch.tensor([math.log(w), math.log(1 - w)]))
        self.build_optimizer()
        self.weight_optimizer = torch.optim.Adam([self.beta], lr=h.weight_lr)

    def nets(self) -> dict[str, DiscNet]:
        return {"local": self.local, "global": self.glob}

    def weights(self) -> torch.Tensor:
        """(w_local, w_global) = softmax(beta), detached."""
        return torch.softmax(self.beta.detach(), 0)

    def loss(self, policy: dict, reference: dict) -> tuple[torch.Tensor, dict[str, float]]:
        loss_l, tl = disc_loss_terms(self.local, reference["local"], policy["local"], self.dcfg)
        loss_h, th = disc_loss_terms(self.glob, reference["global"], policy["global"], self.dcfg)
        stats = {f"local_{k}": float(v.detach()) for k, v in tl.items()}
        stats.update({f"global_{k}": float(v.detach()) for k, v in th.items()})
        stats["loss"] = stats["local_loss"] + stats["global_loss"]
        stats["accuracy"] = 0.5 * (stats["local_accuracy"] + stats["global_accuracy"])
        stats["grad_penalty"] = stats["local_grad_penalty"] + stats["global_grad_penalty"]
        self._class_losses = torch.stack([tl["class_loss"], th["class_loss"]])
        return loss_l + loss_h, stats

    def step(self, policy: dict, reference: dict) -> dict[str, float]:
        stats = super().step(policy, reference)
        obj = weight_objective(self.beta, self._class_losses, self.hcfg.weight_temperature)
        self.weight_optimizer.zero_grad(set_to_none=True)
        obj.backward()
        self.weight_optimizer.step()
        w = self.weights()
        stats.update(w_local=float(w[0]), w_global=float(w[1]))
        return stats

    @torch.no_grad()
    def style_reward(self, feats: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        s = self.dcfg.reward_scale
        r_l = s * self.reward_from_logit(self.local(feats["local"]))
        r_h = s * self.reward_from_logit(self.glob(feats["global"]))
        w = self.weights()
        return w[0] * r_l + w[1] * r_h, {"local": r_l, "global": r_h}

    @torch.no_grad()
    def total_reward(self, r_task: torch.Tensor, feats: dict) -> tuple[torch.Tensor, dict]:
        r_style, parts = self.style_reward(feats)
        total = self.dcfg.task_weight * r_task + self.dcfg.style_weight * r_style
        return total, {
            "task": r_task,
            "style": r_style,
            **{f"style_{k}": v for k, v in parts.items()},
        }

    def end_iteration(self) -> dict[str, float]:
        w = self.weights()
        return {"w_local": float(w[0]), "w_global": float(w[1])}

    def optim_state_dict(self) -> dict:
        return {
            "optimizer": self.optimizer.state_dict(),
            "weight_optimizer": self.weight_optimizer.state_dict(),
        }

    def load_optim_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.weight_optimizer.load_state_dict(state["weight_optimizer"])
