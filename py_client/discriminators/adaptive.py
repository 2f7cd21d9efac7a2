"""Algorithm 1: adaptive reward weighting between the pose-tracking and discriminator rewards.

The discriminator is the baseline AMP one (amp.py); what changes is the reward:

    r = (1 - alpha) w_pose r_pose + alpha w_disc r_disc

with r_pose = r^G (the server's pose-tracking reward, in [0, 1]) and r_disc the style reward
(x disc.reward_scale). alpha starts at ``adaptive.alpha_init`` (0.5) and is updated ONCE per
iteration, after the rollout, from two losses of that iteration's policy samples:

    pose loss           L_pose = 1 - E_pi[r_pose]                      in [0, 1]
    discriminator loss  L_disc = 1 - E_pi[s(D(x))]                     in [0, 1]

where s is the discriminator's realness score (lsgan: max(0, 1 - (d-1)^2/4), i.e. the style
reward before scaling; bce: sigma(d)). Both measure how far the policy is from that
objective's optimum: L_pose = 0 is perfect tracking, L_disc = 0 is a policy the discriminator
takes for reference motion. (The discriminator's own training loss is not used: it measures
the discriminator, and it grows as the policy's style improves.) With exponential moving
averages  L~ <- m L~ + (1 - m) L  (m = ``adaptive.loss_ema``; L~ = L at the first update):

    alpha <- clip(alpha + eta (L~_disc - L~_pose) / (L~_disc + L~_pose + 1e-8),
                  alpha_min, alpha_max)

eta = ``adaptive.alpha_step``. The relative imbalance is in [-1, 1], so alpha moves at most
eta per iteration: when the pose loss is the larger one alpha falls (weight moves to the pose
reward), when the discriminator loss is the larger one alpha rises (weight moves to style).
The bounds keep both rewards in play.
"""

from __future__ import annotations

import torch

from py_client.discriminators.amp import AMPDiscriminator
from py_client.discriminators.base import realness


def adaptive_alpha_step(
    alpha: float, pose_loss: float, disc_loss: float, step: float, lo: float, hi: float
) -> float:
    """clip(alpha + step (disc_loss - pose_loss) / (disc_loss + pose_loss + 1e-8), lo, hi)."""
    imbalance = (disc_loss - pose_loss) / (disc_loss + pose_loss + 1e-8)
    return float(min(hi, max(lo, alpha + step * imbalance)))


class AdaptiveDiscriminator(AMPDiscriminator):
    """AMP's discriminator with the alpha-weighted reward of Algorithm 1."""

    def __init__(self, cfg, local_dim: int, global_dim: int = 0):
        super().__init__(cfg, local_dim, global_dim)
        self.acfg = cfg.adaptive
        self.register_buffer(
            "alpha", torch.tensor(float(self.acfg.alpha_init), dtype=torch.float64)
        )
        # Smoothed losses; NaN until the first update.
        self.register_buffer("pose_loss_ema", torch.tensor(float("nan"), dtype=torch.float64))
        self.register_buffer("disc_loss_ema", torch.tensor(float("nan"), dtype=torch.float64))
        self._pending: tuple[float, float] | None = None

    @torch.no_grad()
    def total_reward(self, r_task: torch.Tensor, feats: dict) -> tuple[torch.Tensor, dict]:
        r_disc, parts = self.style_reward(feats)
        a = float(self.alpha)
        total = (1 - a) * self.acfg.w_pose * r_task + a * self.acfg.w_disc * r_disc
        pose_loss = float((1.0 - r_task.mean()).clamp(min=0.0))
        disc_loss = float(1.0 - realness(parts["logit"], self.dcfg.loss).mean())
        self._pending = (pose_loss, disc_loss)
        return total, {"task": r_task, "style": r_disc}

    def end_iteration(self) -> dict[str, float]:
        """Update alpha from the losses of the last ``total_reward`` call."""
        if self._pending is None:
            return {"alpha": float(self.alpha)}
        pose_loss, disc_loss = self._pending
        self._pending = None
        m = self.acfg.loss_ema
        if torch.isnan(self.pose_loss_ema):
            self.pose_loss_ema.fill_(pose_loss)
            self.disc_loss_ema.fill_(disc_loss)
        else:
            self.pose_loss_ema.mul_(m).add_((1 - m) * pose_loss)
            self.disc_loss_ema.mul_(m).add_((1 - m) * disc_loss)
        new = adaptive_alpha_step(
            float(self.alpha),
            float(self.pose_loss_ema),
            float(self.disc_loss_ema),
            self.acfg.alpha_step,
            self.acfg.alpha_min,
            self.acfg.alpha_max,
        )
        self.alpha.fill_(new)
        return {"alpha": new, "pose_loss": pose_loss, "disc_loss": disc_loss}
