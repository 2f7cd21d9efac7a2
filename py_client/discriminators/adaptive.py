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

That rule (``adaptive.rule: relative``, the paper's, the default) compares the two losses in
their own units, which are not the same: with a well-trained discriminator L_disc sits near 1
while the residual policy's L_pose is near 0.1, so the imbalance is persistently positive and
alpha runs into alpha_max within ~50 iterations whatever the policy does. It measures the
scales, not the balance.

The repaired rule (``adaptive.rule: normalized``) is scale-free: each smoothed loss is measured
in units of its own first value (rho = L~ / L~_first, so rho = 1 where the objective started
and rho -> 0 as it is solved), and alpha is a bounded function of the normalised difference,
approached at most eta per iteration:

    imb    = (rho_disc - rho_pose) / (rho_disc + rho_pose + 1e-8)          in [-1, 1]
    alpha* = alpha_min + (alpha_max - alpha_min) sigmoid(kappa imb + theta_0)
    alpha <- alpha + clip(alpha* - alpha, -eta, eta)

kappa = ``adaptive.gain``; theta_0 = logit((alpha_init - alpha_min) / (alpha_max - alpha_min)),
so alpha* = alpha_init when both objectives made the same relative progress. Multiplying
either loss by a constant changes nothing. Weight moves to the objective that lags behind in
relative terms (the one whose rho is larger), and alpha* stays strictly inside the bounds:
with kappa = 2 and the defaults, alpha* is in [0.195, 0.805].
"""

from __future__ import annotations

import math

import torch

from py_client.discriminators.amp import AMPDiscriminator
from py_client.discriminators.base import realness


def adaptive_alpha_step(
    alpha: float, pose_loss: float, disc_loss: float, step: float, lo: float, hi: float
) -> float:
    """clip(alpha + step (disc_loss - pose_loss) / (disc_loss + pose_loss + 1e-8), lo, hi)."""
    imbalance = (disc_loss - pose_loss) / (disc_loss + pose_loss + 1e-8)
    return float(min(hi, max(lo, alpha + step * imbalance)))


def normalized_alpha_target(
    pose_ratio: float, disc_ratio: float, gain: float, alpha_init: float, lo: float, hi: float
) -> float:
    """alpha* = lo + (hi - lo) sigmoid(gain imb + theta_0) with imb = (rho_d - rho_p) /
    (rho_d + rho_p + 1e-8) and theta_0 = logit((alpha_init - lo) / (hi - lo))."""
    if hi <= lo:
        return lo
    imbalance = (disc_ratio - pose_ratio) / (disc_ratio + pose_ratio + 1e-8)
    u0 = min(max((alpha_init - lo) / (hi - lo), 1e-6), 1 - 1e-6)
    theta = gain * imbalance + math.log(u0 / (1 - u0))
    return lo + (hi - lo) / (1 + math.exp(-theta))


def normalized_alpha_step(
    alpha: float,
    pose_ratio: float,
    disc_ratio: float,
    step: float,
    gain: float,
    alpha_init: float,
    lo: float,
    hi: float,
) -> float:
    """alpha moved toward ``normalized_alpha_target`` by at most `step`."""
    target = normalized_alpha_target(pose_ratio, disc_ratio, gain, alpha_init, lo, hi)
    return float(alpha + min(step, max(-step, target - alpha)))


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
        # normalized rule: the smoothed losses' first values (their scales); NaN until then.
        self.register_buffer("pose_loss_first", torch.tensor(float("nan"), dtype=torch.float64))
        self.register_buffer("disc_loss_first", torch.tensor(float("nan"), dtype=torch.float64))
        self._pending: tuple[float, float] | None = None

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """Checkpoints written before the normalized rule lack its first-value buffers: they
        load as NaN (set at the next update), as in a fresh run."""
        state = dict(state_dict)
        for name in ("pose_loss_first", "disc_loss_first"):
            state.setdefault(name, torch.tensor(float("nan"), dtype=torch.float64))
        return super().load_state_dict(state, strict=strict, assign=assign)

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
        a = self.acfg
        out = {"pose_loss": pose_loss, "disc_loss": disc_loss}
        if a.rule == "relative":
            new = adaptive_alpha_step(
                float(self.alpha),
                float(self.pose_loss_ema),
                float(self.disc_loss_ema),
                a.alpha_step,
                a.alpha_min,
                a.alpha_max,
            )
        else:
            if torch.isnan(self.pose_loss_first):
                self.pose_loss_first.fill_(max(float(self.pose_loss_ema), 1e-8))
                self.disc_loss_first.fill_(max(float(self.disc_loss_ema), 1e-8))
            pose_ratio = float(self.pose_loss_ema / self.pose_loss_first)
            disc_ratio = float(self.disc_loss_ema / self.disc_loss_first)
            new = normalized_alpha_step(
                float(self.alpha),
                pose_ratio,
                disc_ratio,
                a.alpha_step,
                a.gain,
                a.alpha_init,
                a.alpha_min,
                a.alpha_max,
            )
            out.update({"pose_ratio": pose_ratio, "disc_ratio": disc_ratio})
        self.alpha.fill_(new)
        return {"alpha": new, **out}
