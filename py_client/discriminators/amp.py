"""Baseline AMP (Peng et al. 2021): one discriminator on the transition (Phi(s_t), Phi(s_t+1)).

Total reward:  r = w^G r^G + w^S r^S, with r^G the server's pose-tracking reward and
r^S = disc.reward_scale x (style reward of base.py for the configured loss).
"""

from __future__ import annotations

import torch

from py_client.discriminators.base import DiscNet, Discriminator, disc_loss_terms


class AMPDiscriminator(Discriminator):
    """D(Phi(s_t), Phi(s_t+1)): input the flattened local pair [B, 2*local_dim]."""

    feature_keys = ("local",)

    def __init__(self, cfg, local_dim: int, global_dim: int = 0):
        """`local_dim`: size of Phi_L(s) per frame (SessionSpec.local_features)."""
        super().__init__(cfg)
        d = cfg.disc
        self.local = DiscNet(2 * local_dim, d.hidden, d.norm_clip, d.logit_init_scale)
        self.build_optimizer()

    def nets(self) -> dict[str, DiscNet]:
        return {"local": self.local}

    def loss(self, policy: dict, reference: dict) -> tuple[torch.Tensor, dict[str, float]]:
        total, terms = disc_loss_terms(self.local, reference["local"], policy["local"], self.dcfg)
        return total, {k: float(v.detach()) for k, v in terms.items()}

    @torch.no_grad()
    def style_reward(self, feats: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        d = self.local(feats["local"])
        r = self.dcfg.reward_scale * self.reward_from_logit(d)
        return r, {"logit": d}

    @torch.no_grad()
    def total_reward(self, r_task: torch.Tensor, feats: dict) -> tuple[torch.Tensor, dict]:
        r_style, parts = self.style_reward(feats)
        total = self.dcfg.task_weight * r_task + self.dcfg.style_weight * r_style
        return total, {"task": r_task, "style": r_style}
