"""Unit tests of py_client that need no server: GAE, PPO pieces, discriminator losses, the
gradient penalty, Algorithm 1's alpha update, Algorithm 2's weight learning, replay buffer,
normaliser, checkpoints, config parsing, tensor conversion, glTF export and plotting."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from py_client import checkpoint as ckpt
from py_client.config import (
    Config,
    add_config_arguments,
    config_from_args,
    from_dict,
    iter_fields,
    markdown_table,
    to_dict,
    validate,
)
from py_client.discriminators import make_discriminator
from py_client.discriminators.adaptive import (
    adaptive_alpha_step,
    normalized_alpha_step,
    normalized_alpha_target,
)
from py_client.discriminators.base import (
    DiscNet,
    bce_loss,
    bce_reward,
    disc_loss_terms,
    gradient_penalty,
    lsgan_loss,
    lsgan_reward,
)
from py_client.discriminators.hierarchical import weight_objective
from py_client.normalizer import RunningNormalizer
from py_client.ppo import (
    PPO,
    Batch,
    bound_loss,
    compute_gae,
    explained_variance,
    lr_factor,
    policy_loss,
    value_loss,
)
from py_client.replay import ReplayBuffer

torch.set_num_threads(1)


# --------------------------------------------------------------------------------------------
# GAE
# --------------------------------------------------------------------------------------------


def test_gae_hand_computed_with_termination_and_truncation():
    """gamma 0.9, lambda 0.5. Env 0 never ends. Env 1 is truncated at t=0 (bootstrap from the
    final observation's value 4.0), terminated at t=1 (no bootstrap), then continues."""
    g, lam = 0.9, 0.5
    rewards = torch.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    values = torch.tensor([[0.5, 2.0], [1.0, 3.0], [1.5, 1.0]])
    next_values = torch.tensor([[1.0, 4.0], [1.5, 7.0], [2.0, 2.0]])
    term = torch.tensor([[False, False], [False, True], [False, False]])
    trunc = torch.tensor([[False, True], [False, False], [False, False]])
    adv, ret = compute_gae(rewards, values, next_values, term, trunc, g, lam)
    # env 0: deltas 1 + .9 - .5 = 1.4, 2 + 1.35 - 1 = 2.35, 3 + 1.8 - 1.5 = 3.3
    #        A2 = 3.3, A1 = 2.35 + .45 * 3.3 = 3.835, A0 = 1.4 + .45 * 3.835 = 3.12575
    # env 1: A0 = 1 + .9 * 4 - 2 = 2.6 (truncated: bootstrapped, no accumulation past it)
    #        A1 = 1 + 0 - 3 = -2 (terminated: the value 7.0 is ignored)
    #        A2 = 1 + .9 * 2 - 1 = 1.8
    want = torch.tensor([[3.12575, 2.6], [3.835, -2.0], [3.3, 1.8]])
    torch.testing.assert_close(adv, want, rtol=0, atol=1e-6)
    torch.testing.assert_close(ret, want + values, rtol=0, atol=1e-6)


def _gae_reference(r, v, nv, term, trunc, g, lam):
    """Straightforward per-env NumPy GAE for comparison."""
    T, N = r.shape
    adv = np.zeros((T, N))
    for i in range(N):
        a = 0.0
        for t in reversed(range(T)):
            boot = 0.0 if term[t, i] else nv[t, i]
            delta = r[t, i] + g * boot - v[t, i]
            a = delta + (0.0 if (term[t, i] or trunc[t, i]) else g * lam * a)
            adv[t, i] = a
    return adv


def test_gae_matches_reference_on_random_rollouts():
    rng = np.random.default_rng(0)
    T, N = 17, 6
    r, v, nv = rng.normal(size=(3, T, N))
    term = rng.random((T, N)) < 0.1
    trunc = (rng.random((T, N)) < 0.1) & ~term
    adv, _ = compute_gae(*(torch.tensor(x) for x in (r, v, nv, term, trunc)), gamma=0.97, lam=0.9)
    np.testing.assert_allclose(adv.numpy(), _gae_reference(r, v, nv, term, trunc, 0.97, 0.9))


def test_gae_truncation_differs_from_termination_only_by_the_bootstrap():
    r = torch.tensor([[1.0]])
    v = torch.tensor([[0.0]])
    nv = torch.tensor([[10.0]])
    a_trunc, _ = compute_gae(r, v, nv, torch.tensor([[False]]), torch.tensor([[True]]), 0.5, 1)
    a_term, _ = compute_gae(r, v, nv, torch.tensor([[True]]), torch.tensor([[False]]), 0.5, 1)
    assert float(a_trunc) == pytest.approx(6.0)  # 1 + 0.5 * 10
    assert float(a_term) == pytest.approx(1.0)


# --------------------------------------------------------------------------------------------
# PPO pieces
# --------------------------------------------------------------------------------------------


def test_policy_loss_clips_the_ratio():
    logp_old = torch.zeros(2)
    logp = torch.full((2,), math.log(1.5))
    adv = torch.tensor([1.0, -1.0])
    loss, kl, cf = policy_loss(logp, logp_old, adv, clip=0.2)
    # positive advantage: min(1.5, 1.2) = 1.2; negative: min(-1.5, -1.2) = -1.5
    assert float(loss) == pytest.approx(-(1.2 - 1.5) / 2)
    assert float(cf) == 1.0
    assert float(kl) == pytest.approx(0.5 - math.log(1.5))


def test_decoupled_policy_loss_weights_the_clipped_surrogate_by_prox_over_behaviour():
    """NumPy twin: -mean(w * min(rho A, clip(rho) A)), rho = pi/pi_prox, w = pi_prox/pi_b."""
    rng = np.random.default_rng(5)
    logp, logp_prox, logp_b = (rng.normal(size=64) * 0.3 for _ in range(3))
    adv = rng.normal(size=64)
    rho, w = np.exp(logp - logp_prox), np.exp(logp_prox - logp_b)
    want = -np.mean(w * np.minimum(rho * adv, np.clip(rho, 0.8, 1.2) * adv))
    t = lambda a: torch.from_numpy(a)  # noqa: E731
    loss, _, cf = policy_loss(t(logp), t(logp_prox), t(adv), 0.2, t(w))
    assert float(loss) == pytest.approx(want, rel=1e-12)
    assert float(cf) == pytest.approx(np.mean(np.abs(rho - 1) > 0.2))


def _ppo_batch(seed: int, n: int = 128, epochs: int = 2):
    """A PPO (5 obs, 2 actions, `epochs` x 2 minibatches) and an on-policy batch of `n`
    samples whose advantage rewards the first action dimension."""
    torch.manual_seed(seed)
    cfg = Config().ppo
    cfg.epochs, cfg.minibatches = epochs, 2
    ppo = PPO(5, 2, cfg)
    obs = torch.randn(n, 5)
    with torch.no_grad():
        dist = ppo.actor.distribution(obs)
        actions = dist.sample()
        logp = dist.log_prob(actions).sum(-1)
    adv = actions[:, 0] - actions[:, 0].mean()
    return ppo, Batch(obs, actions, logp, torch.zeros(n), adv, adv.clone())


def test_decoupled_update_with_an_on_policy_batch_is_the_plain_update_bit_for_bit():
    plain, batch = _ppo_batch(6)
    decoupled, batch_d = _ppo_batch(6)
    batch_d.logp_prox = decoupled.log_prob(batch_d.obs, batch_d.actions)
    torch.testing.assert_close(batch_d.logp_prox, batch_d.logp, rtol=0, atol=0)
    s_plain = plain.update(batch, np.random.default_rng(0))
    s_dec = decoupled.update(batch_d, np.random.default_rng(0))
    for a, b in zip(plain.actor.parameters(), decoupled.actor.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert s_dec["behaviour_weight_mean"] == 1.0
    assert s_plain["clip_fraction"] == s_dec["clip_fraction"]


def test_decoupled_update_clips_around_the_proximal_policy_not_the_behaviour_one():
    """Samples from a behaviour policy far from the current one (log-probs 1 lower): plain
    off-policy PPO sees every ratio outside the clip range from the first minibatch on; the
    decoupled update starts inside it."""
    ppo, batch = _ppo_batch(7)
    batch.logp = batch.logp - 1.0  # the behaviour policy gave these actions e^-1 the density
    batch.logp_prox = ppo.log_prob(batch.obs, batch.actions)
    cfg = ppo.cfg
    cfg.epochs, cfg.minibatches = 1, 1
    stats = ppo.update(batch, np.random.default_rng(0))
    assert stats["clip_fraction"] == 0.0
    assert stats["behaviour_weight_mean"] == pytest.approx(math.e)
    ppo, batch = _ppo_batch(7)
    batch.logp = batch.logp - 1.0
    ppo.cfg.epochs, ppo.cfg.minibatches = 1, 1
    assert ppo.update(batch, np.random.default_rng(0))["clip_fraction"] == 1.0


def test_value_and_bound_losses():
    v = torch.tensor([1.0, 3.0])
    ret = torch.tensor([2.0, 1.0])
    assert float(value_loss(v, v, ret, 0.0)) == pytest.approx(0.5 * (1 + 4) / 2)
    v_old = torch.tensor([1.0, 1.0])
    # clipped: v_clip = [1, 1.5] -> errors max((1-2)^2,(1-2)^2)=1, max(4, .25) = 4
    assert float(value_loss(v, v_old, ret, 0.5)) == pytest.approx(0.5 * (1 + 4) / 2)
    mean = torch.tensor([[1.5, -2.0, 0.3]])
    assert float(bound_loss(mean)) == pytest.approx(0.25 + 1.0)


def test_lr_schedules_and_explained_variance():
    assert lr_factor("constant", 5, 10, 0.1) == 1.0
    assert lr_factor("linear", 0, 11, 0.1) == 1.0
    assert lr_factor("linear", 10, 11, 0.1) == pytest.approx(0.1)
    assert lr_factor("cosine", 5, 11, 0.0) == pytest.approx(0.5)
    t = torch.tensor([1.0, 2.0, 3.0])
    assert explained_variance(t, t) == 1.0
    assert explained_variance(torch.zeros(3), t) == pytest.approx(0.0)


def test_ppo_update_improves_the_surrogate_and_respects_fixed_std():
    ppo, batch = _ppo_batch(0, n=256, epochs=4)
    cfg, obs, actions, logp, adv = ppo.cfg, batch.obs, batch.actions, batch.logp, batch.advantages
    stats = ppo.update(batch, np.random.default_rng(0))
    with torch.no_grad():
        new_logp = ppo.actor.distribution(obs).log_prob(actions).sum(-1)
    assert float(((new_logp - logp).exp() * adv).mean()) > float(adv.mean())
    assert stats["action_std"] == pytest.approx(cfg.action_std)
    for key in ("policy_loss", "value_loss", "approx_kl", "clip_fraction", "explained_variance"):
        assert math.isfinite(stats[key])


def test_learned_std_is_a_parameter():
    cfg = Config().ppo
    cfg.learn_std = True
    ppo = PPO(3, 2, cfg)
    assert any(p is ppo.actor.log_std for p in ppo.actor.parameters())


# --------------------------------------------------------------------------------------------
# Discriminator losses, gradient penalty, regularisers
# --------------------------------------------------------------------------------------------


def test_lsgan_and_bce_losses_and_rewards():
    d_ref = torch.tensor([1.0, 0.0])
    d_pol = torch.tensor([-1.0, 1.0])
    assert float(lsgan_loss(d_ref, d_pol)) == pytest.approx(0.5 * (0.5 + 2.0))
    assert float(bce_loss(torch.zeros(3), torch.zeros(3))) == pytest.approx(math.log(2))
    # bce: -log sigma(2) for the reference, -log(1 - sigma(-1)) for the policy
    want = 0.5 * (-math.log(1 / (1 + math.exp(-2))) - math.log(1 - 1 / (1 + math.exp(1))))
    assert float(bce_loss(torch.tensor([2.0]), torch.tensor([-1.0]))) == pytest.approx(want)
    r = lsgan_reward(torch.tensor([1.0, -1.0, 3.0, 0.0, 2.0]))
    torch.testing.assert_close(r, torch.tensor([1.0, 0.0, 0.0, 0.75, 0.75]))
    assert float(bce_reward(torch.tensor(0.0))) == pytest.approx(math.log(2))
    assert float(bce_reward(torch.tensor(50.0))) == pytest.approx(-math.log(1e-4))


def _linear_disc(in_dim: int) -> DiscNet:
    net = DiscNet(in_dim, [], norm_clip=0.0, logit_init=1.0)
    return net


def test_gradient_penalty_of_a_linear_discriminator_is_its_squared_weight_norm():
    torch.manual_seed(0)
    net = _linear_disc(4)
    x = torch.randn(8, 4)
    gp = gradient_penalty(net.from_normalised, x)
    w = net.logit.weight.detach()[0]
    assert float(gp.detach()) == pytest.approx(float(w.square().sum()), rel=1e-6)
    # create_graph: the penalty is differentiable in the weights, d|w|^2/dw = 2w
    gp.backward()
    torch.testing.assert_close(net.logit.weight.grad[0], 2 * w)


def test_gradient_penalty_is_taken_wrt_the_normalised_input():
    """With inputs of std 2 the raw-input gradient is w/2, the normalised one w: the
    penalty must see w."""
    torch.manual_seed(1)
    net = _linear_disc(3)
    net.norm.update(torch.randn(10000, 3) * 2.0 + 5.0)
    x = torch.randn(16, 3) * 2.0 + 5.0
    cfg = Config().disc
    cfg.logit_reg = cfg.weight_decay = 0.0
    _, terms = disc_loss_terms(net, x, x, cfg)
    w = net.logit.weight.detach()[0]
    assert float(terms["grad_penalty"].detach()) == pytest.approx(float(w.square().sum()), rel=1e-6)


def _input_gradients_fd(net: DiscNet, x_norm: torch.Tensor, eps: float = 1e-6) -> np.ndarray:
    """[B, D] central finite differences of the logit with respect to the normalised input."""
    grads = np.zeros(tuple(x_norm.shape))
    with torch.no_grad():
        for j in range(x_norm.shape[1]):
            e = torch.zeros(x_norm.shape[1], dtype=x_norm.dtype)
            e[j] = eps
            grads[:, j] = (
                (net.from_normalised(x_norm + e) - net.from_normalised(x_norm - e)) / (2 * eps)
            ).numpy()
    return grads


def test_gradient_penalty_matches_finite_differences_for_an_mlp():
    torch.manual_seed(2)
    net = DiscNet(5, [16, 16], norm_clip=0.0, logit_init=1.0).double()
    x = torch.randn(6, 5, dtype=torch.float64)
    gp = gradient_penalty(net.from_normalised, x)
    grads = _input_gradients_fd(net, x)
    assert float(gp.detach()) == pytest.approx(float((grads**2).sum(1).mean()), rel=1e-6)


def test_gradient_penalty_samples_average_over_the_first_reference_rows():
    """grad_penalty_samples N: the penalty is the NumPy mean of |grad|^2 over the first N
    normalised reference rows (finite differences); 0 and N >= the batch give all rows."""
    torch.manual_seed(4)
    net = DiscNet(5, [16], norm_clip=0.0, logit_init=1.0).double()
    x_ref = torch.randn(12, 5, dtype=torch.float64)
    x_pol = torch.randn(12, 5, dtype=torch.float64)
    cfg = Config().disc
    with torch.no_grad():
        x_n = net.norm(x_ref)
    sq = (_input_gradients_fd(net, x_n) ** 2).sum(1)
    for n, want in ((0, sq.mean()), (12, sq.mean()), (40, sq.mean()), (4, sq[:4].mean())):
        cfg.grad_penalty_samples = n
        _, t = disc_loss_terms(net, x_ref, x_pol, cfg)
        assert float(t["grad_penalty"].detach()) == pytest.approx(float(want), rel=1e-6), n


def test_disc_total_loss_combines_its_terms():
    torch.manual_seed(3)
    net = DiscNet(4, [8], norm_clip=10.0, logit_init=1.0)
    cfg = Config().disc
    x_ref, x_pol = torch.randn(32, 4) + 1, torch.randn(32, 4) - 1
    total, t = disc_loss_terms(net, x_ref, x_pol, cfg)
    want = (
        t["class_loss"]
        + 0.5 * cfg.grad_penalty * t["grad_penalty"]
        + cfg.logit_reg * t["logit_reg"]
        + cfg.weight_decay * t["weight_decay"]
    )
    assert float(total.detach()) == pytest.approx(float(want.detach()), rel=1e-6)
    with torch.no_grad():
        w_logit = float(net.logit.weight.square().sum())
        w0 = float(net.trunk[0].weight.square().sum())
    assert float(t["logit_reg"].detach()) == pytest.approx(w_logit)
    assert float(t["weight_decay"].detach()) == pytest.approx(w0)
    cfg.loss = "bce"
    _, tb = disc_loss_terms(net, x_ref, x_pol, cfg)
    assert 0 <= float(tb["accuracy"]) <= 1


@pytest.mark.parametrize("loss", ["lsgan", "bce"])
def test_amp_discriminator_learns_to_separate(loss):
    torch.manual_seed(4)
    cfg = Config()
    cfg.algo, cfg.disc.loss, cfg.disc.lr = "amp", loss, 1e-3
    disc = make_discriminator(cfg, local_dim=3, global_dim=0)
    ref = {"local": torch.randn(512, 6) + 1.0}
    pol = {"local": torch.randn(512, 6) - 1.0}
    disc.update_normalizers(pol, ref)
    r_before = disc.style_reward(pol)[0].mean()
    for _ in range(150):
        stats = disc.step(pol, ref)
    assert stats["accuracy"] > 0.9
    assert float(disc.style_reward(ref)[0].mean()) > float(disc.style_reward(pol)[0].mean())
    assert float(disc.style_reward(pol)[0].mean()) < float(r_before)
    total, parts = disc.total_reward(torch.full((512,), 0.4), pol)
    want = cfg.disc.task_weight * 0.4 + cfg.disc.style_weight * parts["style"]
    torch.testing.assert_close(total, want)


# --------------------------------------------------------------------------------------------
# Algorithm 1: alpha
# --------------------------------------------------------------------------------------------


def test_alpha_step_hand_computed_and_bounded():
    # pose loss 0.6 > disc loss 0.2: imbalance (0.2 - 0.6) / 0.8 = -0.5 -> alpha 0.5 - 0.025
    assert adaptive_alpha_step(0.5, 0.6, 0.2, 0.05, 0.1, 0.9) == pytest.approx(0.475)
    assert adaptive_alpha_step(0.5, 0.2, 0.6, 0.05, 0.1, 0.9) == pytest.approx(0.525)
    assert adaptive_alpha_step(0.5, 0.3, 0.3, 0.05, 0.1, 0.9) == pytest.approx(0.5)
    assert adaptive_alpha_step(0.11, 1.0, 0.0, 0.05, 0.1, 0.9) == pytest.approx(0.1)
    assert adaptive_alpha_step(0.89, 0.0, 1.0, 0.05, 0.1, 0.9) == pytest.approx(0.9)


def test_adaptive_discriminator_reward_and_alpha_update():
    cfg = Config()
    cfg.algo = "adaptive"
    cfg.adaptive.loss_ema = 0.5
    disc = make_discriminator(cfg, local_dim=2, global_dim=0)
    feats = {"local": torch.randn(64, 4)}
    r_task = torch.full((64,), 0.2)  # pose loss 0.8
    total, parts = disc.total_reward(r_task, feats)
    torch.testing.assert_close(total, 0.5 * r_task + 0.5 * parts["style"])
    disc_loss = float(1 - parts["style"].mean())  # lsgan realness = style reward (scale 1)
    out = disc.end_iteration()
    want = adaptive_alpha_step(0.5, 0.8, disc_loss, 0.05, 0.1, 0.9)
    assert out["alpha"] == pytest.approx(want)
    assert float(disc.alpha) == pytest.approx(want)
    # second iteration: EMA with m = 0.5 of the pose losses 0.8 and 0.0
    total, parts = disc.total_reward(torch.ones(64), feats)
    torch.testing.assert_close(total, (1 - want) * torch.ones(64) + want * parts["style"])
    disc.end_iteration()
    assert float(disc.pose_loss_ema) == pytest.approx(0.4)


def test_normalized_alpha_target_hand_computed():
    # equal relative progress: alpha* = alpha_init, whatever the losses' scales
    assert normalized_alpha_target(0.3, 0.3, 2.0, 0.5, 0.1, 0.9) == pytest.approx(0.5)
    assert normalized_alpha_target(1.0, 1.0, 2.0, 0.3, 0.1, 0.9) == pytest.approx(0.3)
    # rho_pose 0.2, rho_disc 1.0: imb = 0.8 / 1.2 = 2/3, alpha* = 0.1 + 0.8 sigmoid(4/3)
    want = 0.1 + 0.8 / (1 + np.exp(-4 / 3))
    assert normalized_alpha_target(0.2, 1.0, 2.0, 0.5, 0.1, 0.9) == pytest.approx(want)
    # the extremes stay strictly inside the bounds: 0.1 + 0.8 sigmoid(+-2)
    assert normalized_alpha_target(0.0, 1.0, 2.0, 0.5, 0.1, 0.9) == pytest.approx(
        0.1 + 0.8 / (1 + np.exp(-2)), abs=1e-7
    )
    assert normalized_alpha_target(1.0, 0.0, 2.0, 0.5, 0.1, 0.9) == pytest.approx(
        0.1 + 0.8 / (1 + np.exp(2)), abs=1e-7
    )
    # the step toward the target is limited to eta
    assert normalized_alpha_step(0.5, 0.2, 1.0, 0.05, 2.0, 0.5, 0.1, 0.9) == pytest.approx(0.55)
    assert normalized_alpha_step(0.5, 1.0, 1.0, 0.05, 2.0, 0.5, 0.1, 0.9) == pytest.approx(0.5)


def _alpha_trajectory(rule: str, pose_losses, disc_losses) -> list[float]:
    """alpha after each iteration of an AdaptiveDiscriminator fed these per-iteration losses."""
    cfg = Config()
    cfg.algo = "adaptive"
    cfg.adaptive.rule = rule
    disc = make_discriminator(cfg, local_dim=2, global_dim=0)
    out = []
    for lp, ld in zip(pose_losses, disc_losses, strict=True):
        disc._pending = (float(lp), float(ld))
        out.append(disc.end_iteration()["alpha"])
    return out


def test_normalized_rule_stays_inside_where_the_papers_saturates():
    n = 300
    # What the runs showed: a residual policy's pose loss near 0.1 (slowly improving), the
    # discriminator's near 0.95 (it separates policy and reference easily).
    pose = 0.12 * 0.995 ** np.arange(n) + 0.03
    disc = np.full(n, 0.95) + 0.01 * np.sin(np.arange(n) / 7)
    relative = _alpha_trajectory("relative", pose, disc)
    assert relative[49] == pytest.approx(0.9)  # the paper's rule: at its bound within 50
    normalized = _alpha_trajectory("normalized", pose, disc)
    assert all(0.15 < a < 0.85 for a in normalized), (min(normalized), max(normalized))
    # Scale-free: the same losses in other units give the same alpha.
    scaled = _alpha_trajectory("normalized", 10 * pose, 0.1 * disc)
    np.testing.assert_allclose(scaled, normalized, atol=1e-6)
    # Constant losses of any sizes: no relative progress either way, alpha stays put.
    flat = _alpha_trajectory("normalized", np.full(n, 0.1), np.full(n, 0.95))
    np.testing.assert_allclose(flat, 0.5, atol=1e-9)
    assert _alpha_trajectory("relative", np.full(n, 0.1), np.full(n, 0.95))[-1] == 0.9
    # A pose loss that rises again (the paper's "error increases over time") moves weight
    # back to the pose reward: alpha falls below its start.
    rising = np.concatenate([np.full(50, 0.1), np.linspace(0.1, 0.3, 100), np.full(150, 0.3)])
    back = _alpha_trajectory("normalized", rising, np.full(n, 0.95))
    assert back[-1] < 0.35


def test_adaptive_checkpoint_without_first_value_buffers_loads():
    cfg = Config()
    cfg.algo = "adaptive"
    disc = make_discriminator(cfg, local_dim=2, global_dim=0)
    state = {
        k: v
        for k, v in disc.state_dict().items()
        if k not in ("pose_loss_first", "disc_loss_first")
    }
    disc.load_state_dict(state)
    assert torch.isnan(disc.pose_loss_first)


# --------------------------------------------------------------------------------------------
# Algorithm 2: weights
# --------------------------------------------------------------------------------------------


def test_weight_objective_converges_to_softmax_of_negative_losses():
    beta = torch.nn.Parameter(torch.zeros(2))
    opt = torch.optim.Adam([beta], lr=0.05)
    losses = torch.tensor([0.2, 0.6])
    tau = 0.2
    for _ in range(3000):
        opt.zero_grad()
        weight_objective(beta, losses, tau).backward()
        opt.step()
    want = torch.softmax(-losses / tau, 0)  # (0.881, 0.119)
    torch.testing.assert_close(torch.softmax(beta.detach(), 0), want, atol=2e-3, rtol=0)


def test_hierarchical_weights_move_to_the_discriminator_that_separates():
    """Local features separate policy from reference, global ones do not: w_local grows."""
    torch.manual_seed(5)
    cfg = Config()
    cfg.algo, cfg.disc.lr, cfg.hier.weight_lr = "hier", 1e-3, 0.05
    disc = make_discriminator(cfg, local_dim=2, global_dim=5)
    n = 256
    ref = {"local": torch.randn(n, 4) + 1.5, "global": torch.randn(n, 5)}
    pol = {"local": torch.randn(n, 4) - 1.5, "global": torch.randn(n, 5)}
    disc.update_normalizers(pol, ref)
    for _ in range(200):
        stats = disc.step(pol, ref)
    assert stats["w_local"] > 0.75 > stats["w_global"]
    assert stats["w_local"] + stats["w_global"] == pytest.approx(1.0)
    r, parts = disc.style_reward(pol)
    w = disc.weights()
    torch.testing.assert_close(r, w[0] * parts["local"] + w[1] * parts["global"])
    out = disc.end_iteration()
    assert out["w_local"] == pytest.approx(float(w[0]))


# --------------------------------------------------------------------------------------------
# Replay buffer, normaliser
# --------------------------------------------------------------------------------------------


def test_replay_buffer_fifo_sampling_and_state():
    buf = ReplayBuffer(5)
    buf.add({"x": torch.arange(3.0)[:, None]})
    buf.add({"x": torch.arange(3.0, 7.0)[:, None]})  # wraps: holds 2..6
    assert len(buf) == 5
    assert sorted(buf.data["x"][:, 0].tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    s = buf.sample(100, np.random.default_rng(0))["x"]
    assert set(s[:, 0].tolist()) <= {2.0, 3.0, 4.0, 5.0, 6.0}
    other = ReplayBuffer(1)
    other.load_state_dict(buf.state_dict())
    torch.testing.assert_close(other.data["x"], buf.data["x"])
    assert (other.head, other.size) == (buf.head, buf.size)
    buf.add({"x": torch.arange(10.0, 20.0)[:, None]})  # larger than capacity: keep the last 5
    assert sorted(buf.data["x"][:, 0].tolist()) == [15.0, 16.0, 17.0, 18.0, 19.0]


def test_normalizer_matches_numpy_and_freezes():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(1000, 4))
    norm = RunningNormalizer(4, clip=0.0)
    for chunk in np.array_split(data, 7):
        norm.update(torch.tensor(chunk))
    np.testing.assert_allclose(norm.mean.numpy(), data.mean(0), rtol=1e-12)
    np.testing.assert_allclose(norm.var.numpy(), data.var(0), rtol=1e-10)
    frozen = RunningNormalizer(2, clip=1.0, max_samples=10)
    frozen.update(torch.zeros(10, 2))
    frozen.update(torch.full((10, 2), 100.0))
    assert float(frozen.count) == 10
    assert float(frozen(torch.full((1, 2), 100.0)).max()) == 1.0  # clipped


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def test_checkpoint_round_trip_and_rotation(tmp_path):
    torch.manual_seed(6)
    cfg = Config()
    ppo = PPO(4, 2, cfg.ppo)
    disc = make_discriminator(cfg, 3, 7)
    disc.update_normalizers(
        {"local": torch.randn(8, 6), "global": torch.randn(8, 7)},
        {"local": torch.randn(8, 6), "global": torch.randn(8, 7)},
    )
    disc.step(
        {"local": torch.randn(8, 6), "global": torch.randn(8, 7)},
        {"local": torch.randn(8, 6), "global": torch.randn(8, 7)},
    )
    state = {
        "iteration": 3,
        "config": to_dict(cfg),
        "ppo": ppo.state_dict(),
        "disc": disc.state_dict(),
        "disc_optim": disc.optim_state_dict(),
    }
    for it in (1, 2, 3):
        ckpt.save(ckpt.checkpoint_path(tmp_path, it), state, keep=2)
    assert [p.name for p in sorted((tmp_path / "checkpoints").glob("*.pt"))] == [
        "ckpt_000002.pt",
        "ckpt_000003.pt",
    ]
    loaded = ckpt.load(tmp_path)
    assert loaded["iteration"] == 3 and loaded["format_version"] == ckpt.FORMAT_VERSION
    ppo2, disc2 = PPO(4, 2, cfg.ppo), make_discriminator(cfg, 3, 7)
    ppo2.load_state_dict(loaded["ppo"])
    disc2.load_state_dict(loaded["disc"])
    disc2.load_optim_state_dict(loaded["disc_optim"])
    x = torch.randn(5, 4)
    torch.testing.assert_close(ppo2.actor(x), ppo.actor(x))
    f = {"local": torch.randn(5, 6), "global": torch.randn(5, 7)}
    torch.testing.assert_close(disc2.style_reward(f)[0], disc.style_reward(f)[0])
    assert from_dict(loaded["config"]) == cfg
    bad = tmp_path / "bad.pt"
    torch.save({"format_version": 99}, bad)
    with pytest.raises(ValueError, match="format"):
        ckpt.load(bad)


# --------------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------------


def _parse(argv):
    import argparse

    p = argparse.ArgumentParser()
    add_config_arguments(p)
    return config_from_args(p.parse_args(argv))


def test_config_layers_yaml_flags_and_set(tmp_path):
    y = tmp_path / "c.yaml"
    y.write_text("algo: amp\nppo:\n  actor_lr: 1.0e-5\n  actor_hidden: [64]\nenv:\n  num_envs: 8\n")
    cfg = _parse(
        [
            "--config",
            str(y),
            "--ppo.actor_lr",
            "2e-5",
            "--set",
            "disc.loss=bce",
            "--set",
            "env.reward={pose: 0.7}",
            "--dataset",
            "walk",
            "--env.enable_termination",
            "false",
        ]
    )
    assert cfg.algo == "amp"
    assert cfg.ppo.actor_lr == pytest.approx(2e-5)
    assert cfg.ppo.actor_hidden == [64]
    assert cfg.env.num_envs == 8
    assert cfg.disc.loss == "bce"
    assert cfg.env.reward == {"pose": 0.7}
    assert cfg.env.dataset == "walk"
    assert cfg.env.enable_termination is False
    with pytest.raises(KeyError, match="unknown config field"):
        _parse(["--set", "ppo.nope=1"])
    with pytest.raises(ValueError, match="algo"):
        _parse(["--algo", "gail"])
    with pytest.raises(ValueError, match="integer"):
        _parse(["--env.num_envs", "1.5"])


def test_session_config_leaves_the_server_defaults_to_the_server():
    """Python keeps no copy of the server's defaults: fields it leaves at 0 or unset are the
    server's to fill in (the server echoes them in the spec), and env.reward sends only its
    overrides."""
    from py_client.client import pb
    from py_client.learner_setup import session_config

    cfg = Config()
    msg = session_config(cfg, seed=3)
    assert (msg.control_hz, msg.substeps, msg.episode_length, msg.global_window) == (0, 0, 0, 0)
    assert not msg.HasField("reward")
    cfg.env.reward = {"pose": 0.0, "root_scale": 2.0}
    msg = session_config(cfg, seed=3)
    set_fields = {f.name: v for f, v in msg.reward.ListFields()}
    assert set_fields == {"pose": 0.0, "root_scale": 2.0}
    assert msg.reward.HasField("pose") and not msg.reward.HasField("velocity")
    assert pb.RewardWeights().HasField("pose") is False
    cfg.env.reward = {"pose_weight": 1.0}
    with pytest.raises(ValueError, match="unknown keys.*pose_weight"):
        session_config(cfg, seed=3)


def test_threads_are_shared_between_learner_and_local_servers(monkeypatch):
    """The plain loop gives a started server every CPU (it idles while the learner runs);
    collect.overlap gives it the CPUs the learner's threads leave, shared among
    env.local_servers, at least 1 each; an explicit env.server_threads is kept."""
    from py_client import learner_setup
    from py_client.learner_setup import learner_threads, local_server_threads

    monkeypatch.setattr(learner_setup, "usable_cpus", lambda: 8)
    cfg = Config()
    cfg.collect.overlap, cfg.torch_threads, cfg.env.server_threads = False, 1, 0
    assert (learner_threads(cfg), local_server_threads(cfg)) == (1, 0)
    cfg.collect.overlap = True
    assert local_server_threads(cfg) == 7
    assert local_server_threads(cfg, servers=2) == 3
    cfg.torch_threads = 0  # auto: every CPU but one under overlap
    assert (learner_threads(cfg), local_server_threads(cfg)) == (7, 1)
    assert local_server_threads(cfg, servers=4) == 1
    cfg.env.server_threads = 5
    assert local_server_threads(cfg) == 5
    monkeypatch.setattr(learner_setup, "usable_cpus", lambda: 2)
    cfg.env.server_threads, cfg.torch_threads = 0, 1
    assert local_server_threads(cfg) == 1


def test_default_yaml_matches_the_dataclass_defaults():
    """configs/default.yaml restates the documented defaults (no silent divergence)."""
    assert _parse([]) == Config()


def test_a_negative_gradient_penalty_sample_count_is_refused_by_name():
    cfg = Config()
    cfg.disc.grad_penalty_samples = -1
    with pytest.raises(ValueError, match="disc.grad_penalty_samples must be >= 0"):
        validate(cfg)


def test_every_config_field_is_documented():
    table = markdown_table()
    for name, _, _, help_text in iter_fields():
        assert help_text, f"config field {name} has no documentation"
        assert f"`{name}`" in table


# --------------------------------------------------------------------------------------------
# Tensor conversion, glTF, evaluation geometry, plot
# --------------------------------------------------------------------------------------------


def test_tensor_round_trip_is_zero_copy_on_read():
    from py_client.client import from_numpy, to_numpy
    from py_client.tensor_views import as_torch

    for dtype in (np.float32, np.float64, np.int32, np.int64, np.uint8):
        a = (np.arange(12) % 7).astype(dtype).reshape(3, 4)
        t = from_numpy(a)
        b = to_numpy(t)
        np.testing.assert_array_equal(a, b)
        assert b.dtype == a.dtype and not b.flags.writeable
    t = from_numpy(np.ones((2, 3), np.float32))
    view = to_numpy(t)
    assert view.base is not None and bytes(view.base) == t.data  # a view on the message bytes
    assert np.shares_memory(as_torch(view).numpy(), view)
    np.testing.assert_array_equal(to_numpy(from_numpy(np.array([True, False]))), [1, 0])
    bad = from_numpy(np.ones(3, np.float32))
    bad.shape[:] = [4]
    with pytest.raises(ValueError, match="bytes"):
        to_numpy(bad)


def test_step_results_are_parsed_by_the_spec_outputs():
    """parse_step and the vec env's info follow SessionSpec.outputs alone: an output the spec
    lists is parsed (uint8 as bool; one the response leaves out is empty), one it does not
    list is not, so a new output needs a row in the server's table and nothing here."""
    from py_client.client import from_numpy, parse_step, pb
    from py_client.vec_env import _info

    n = 2
    obs = np.arange(6, dtype=np.float32).reshape(n, 3)
    msg = pb.StepResponse(
        observation=from_numpy(obs),
        reward=from_numpy(np.array([0.5, 0.25], np.float32)),
        terminated=from_numpy(np.array([1, 0], np.uint8)),
        truncated=from_numpy(np.array([0, 0], np.uint8)),
        final_observation=from_numpy(obs + 1),
        qd=from_numpy(np.ones((n, 4))),
        episode_step=from_numpy(np.array([0, 7], np.int32)),
        step_count=9,
    )
    out = pb.OutputSpec
    f32, u8 = pb.DTYPE_FLOAT32, pb.DTYPE_UINT8
    outputs = [
        out(name="observation", dtype=f32, shape=[3]),
        out(name="reward", dtype=f32),
        out(name="terminated", dtype=u8),
        out(name="truncated", dtype=u8),
        out(name="final_observation", dtype=f32, shape=[3]),
        out(name="qd", dtype=pb.DTYPE_FLOAT64, shape=[4], presence=pb.OUTPUT_PRESENCE_WITH_STATE),
        out(name="q", dtype=pb.DTYPE_FLOAT64, shape=[5], presence=pb.OUTPUT_PRESENCE_WITH_STATE),
    ]
    r = parse_step(msg, outputs)
    assert list(r.arrays) == [o.name for o in outputs] and r.step_count == 9
    np.testing.assert_array_equal(r.observation, obs)
    assert r.terminated.dtype == np.bool_ and r.terminated.tolist() == [True, False]
    assert r.qd.shape == (n, 4) and r.q.shape == (0,) and r.q.dtype == np.float64
    with pytest.raises(AttributeError, match="episode_step"):
        _ = r.episode_step  # sent, but not in the spec
    # A row added to the spec is enough for the result and for info.
    r = parse_step(msg, [*outputs, out(name="episode_step", dtype=pb.DTYPE_INT32)])
    assert r.episode_step.tolist() == [0, 7]
    info = _info(r, n, copy=False)
    assert list(info) == ["final_obs", "_final_obs", "qd", "q", "episode_step", "step_count"]
    assert info["_final_obs"].tolist() == [True, False] and info["q"].shape == (n, 0)
    assert info["step_count"].tolist() == [9, 9]
    assert r.replace(reward=np.zeros(n, np.float32)).reward.tolist() == [0.0, 0.0]


def test_glb_export_round_trip(tmp_path):
    from py_client.gltf_export import read_glb, write_glb

    pos = np.random.default_rng(0).normal(size=(5, 3, 3))
    path = write_glb(tmp_path / "a.glb", np.arange(5) / 30, {"sim": pos, "ref": pos + 1})
    doc, blob = read_glb(path)
    assert len(doc["nodes"]) == 2 * 3 + 2
    assert len(doc["animations"][0]["channels"]) == 6
    acc = doc["accessors"][doc["animations"][0]["samplers"][0]["output"]]
    view = doc["bufferViews"][acc["bufferView"]]
    track = np.frombuffer(blob, np.float32, 15, view["byteOffset"]).reshape(5, 3)
    p = pos[:, 0].astype(np.float32)
    np.testing.assert_allclose(track, np.stack([p[:, 0], p[:, 2], -p[:, 1]], 1))


def test_skeleton_parents_of_the_default_humanoid():
    from py_client.evaluate import skeleton_parents

    names = ["pelvis", "torso", "head", "right_thigh", "unknown"]
    parents = skeleton_parents("", names)
    assert parents[:3] == [-1, 0, 1]
    assert parents[3] == 0 and parents[4] == -1


def test_plot_with_seed_bands(tmp_path):
    import json

    from py_client.plot import curves, plot

    runs = []
    for seed in range(2):
        run = tmp_path / f"r{seed}"
        run.mkdir()
        (run / "config.yaml").write_text("algo: amp\n")
        with open(run / "metrics.jsonl", "w") as f:
            for it in range(1, 6):
                f.write(json.dumps({"iteration": it, "tracking/pose_error": 0.1 / it + seed}))
                f.write("\n")
        runs.append(run)
    data = curves(runs, "tracking/pose_error", "iteration", "metrics", "algo")
    xs, mean, std, n = data["amp"]
    assert n == 2 and list(xs) == [1, 2, 3, 4, 5]
    np.testing.assert_allclose(std, 0.5)
    out = plot(runs, tmp_path / "p.png")
    assert out.stat().st_size > 1000


def test_reference_action_maps_reference_joint_positions_to_normalised_actions():
    from py_client.client import pb
    from py_client.vec_env import ReferenceAction

    spec = pb.SessionSpec(
        observation=pb.TensorSpec(column_names=["root_height", "ref1_q_b", "ref1_q_a", "x"]),
        action=pb.TensorSpec(column_names=["a", "b"]),
        action_target_mid=[0.5, -1.0],
        action_target_half=[2.0, 0.5],
    )
    ref = ReferenceAction.build(spec)
    obs = np.array([[0.9, -0.75, 1.5, 7.0], [0.9, 5.0, -9.0, 7.0]], np.float32)
    # a: (1.5 - 0.5) / 2 = 0.5, b: (-0.75 + 1) / 0.5 = 0.5; second row clipped to [-1, 1]
    np.testing.assert_allclose(ref(obs), [[0.5, 0.5], [-1.0, 1.0]])
    no_ref = pb.SessionSpec(
        observation=pb.TensorSpec(column_names=["root_height"]),
        action=pb.TensorSpec(column_names=["a"]),
        action_target_mid=[0.0],
        action_target_half=[1.0],
    )
    assert ReferenceAction.build(no_ref) is None


# --------------------------------------------------------------------------------------------
# Failure-weighted episode starts (clip_sampling.py)
# --------------------------------------------------------------------------------------------


def test_clip_reweighting_by_hand():
    from py_client.clip_sampling import ClipReweighter

    r = ClipReweighter(0.5)
    assert r.next_weights() == []  # before the first session: the dataset's weights
    r.attach([0.5, 0.25, 0.25])
    r.attach([0.1, 0.1, 0.8])  # only the first session's spec counts
    # window 1: clip 0 has 1 termination in 4 transitions, clip 1 0 in 2, clip 2 3 in 4:
    # h = [0.25, 0, 0.75], sum 1
    clips = np.array([[0, 0, 1, 2, 2], [0, 0, 1, 2, 2]])
    term = np.array([[1, 0, 0, 1, 1], [0, 0, 0, 1, 0]], bool)
    r.observe(clips, term)
    w = r.next_weights()
    np.testing.assert_allclose(w, [0.25 + 0.125, 0.125 + 0.0, 0.125 + 0.375], rtol=1e-12)
    # window 2 sees clip 1 only (h_1 = 1/2); clips 0 and 2 keep 0.25 and 0.75; sum 1.5
    r.observe(np.array([1, 1]), np.array([True, False]))
    w = r.next_weights()
    np.testing.assert_allclose(
        w, [0.25 + 0.5 * 0.25 / 1.5, 0.125 + 0.5 * 0.5 / 1.5, 0.125 + 0.5 * 0.75 / 1.5]
    )
    assert sum(w) == pytest.approx(1.0)
    # a state round trip continues identically
    r.observe(np.array([1, 2]), np.array([True, False]))
    twin = ClipReweighter(0.0)
    twin.load_state_dict(r.state_dict())
    assert twin.next_weights() == r.next_weights()


def test_clip_reweighting_off_and_degenerate_cases():
    from py_client.clip_sampling import ClipReweighter

    off = ClipReweighter(0.0)
    off.attach([0.5, 0.5])
    off.observe(np.array([0, 1]), np.array([True, True]))
    assert off.next_weights() == []  # beta = 0: always the dataset's weights
    full = ClipReweighter(1.0)
    full.attach([0.5, 0.5])
    full.observe(np.array([0, 1]), np.array([False, False]))
    assert full.next_weights() == [0.5, 0.5]  # no failure seen: the dataset's weights
    full.observe(np.array([0, 1, 1, 1]), np.array([True, True, True, False]))
    np.testing.assert_allclose(full.next_weights(), [0.6, 0.4])  # h = [1, 2/3]
    with pytest.raises(ValueError, match="clip_reweight"):
        ClipReweighter(1.5)


def test_evaluation_episode_starts_tile_each_clip():
    from py_client.evaluate import episode_starts

    # L = 5 s. A 66 s non-looping walk: ceil(66 / 5) = 14 episodes from 0 to 61 s, the last
    # ending at the clip's end; a 1.2 s loop: round(16 * 0.25) = 4 episodes a quarter apart;
    # a 3 s non-looping clip shorter than L: one episode at 0; weight 0: none.
    clips, times = episode_starts(
        [66.0, 1.2, 3.0, 9.0], [False, True, False, True], [0.5, 0.25, 0.25, 0.0], 16, 5.0
    )
    assert clips == [0] * 14 + [1] * 4 + [2]
    np.testing.assert_allclose(times[:14], np.linspace(0.0, 61.0, 14))
    np.testing.assert_allclose(times[14:18], [0.0, 0.3, 0.6, 0.9])
    assert times[18] == 0.0
    # No weights: equal; at least one episode per clip.
    clips, times = episode_starts([1.0, 2.0], [True, True], [], 0, 5.0)
    assert clips == [0, 1] and times == [0.0, 0.0]


def test_evaluation_does_not_count_steps_past_a_clip_end():
    from py_client.evaluate import EvalResult

    # env 1's clip ended after the first step (NaN): its mean is over the counted step only,
    # and its success ignores the uncounted 0.9 m.
    pose = np.array([[0.1, 0.2], [0.3, np.nan]])
    glob = np.array([[0.2, 0.2], [0.3, np.nan]])
    res = EvalResult(pose, glob, np.array([0, 1]), ["a", "b"], 1 / 30, [0.5, 0.5])
    per = {row["clip"]: row for row in res.per_clip()}
    assert per["a"]["pose_error"] == pytest.approx(0.2)
    assert per["b"]["pose_error"] == pytest.approx(0.2)
    assert res.summary()["success_rate"] == 1.0
    assert res.summary()["pose_error_max"] == pytest.approx(0.3)


def test_evaluation_summary_weighs_clips_by_the_dataset():
    from py_client.evaluate import EvalResult

    # 4 envs: clip 0 has three envs with pose error 0.1, clip 1 one env with 0.4, weights
    # 0.75 / 0.25: summary = 0.75 * 0.1 + 0.25 * 0.4 = 0.175 (the mean over envs is 0.175 by
    # coincidence of the counts; with equal weights it would be 0.25)
    pose = np.array([[0.1, 0.1, 0.1, 0.4], [0.1, 0.1, 0.1, 0.4]])
    glob = np.array([[0.2, 0.2, 0.2, 0.9], [0.2, 0.2, 0.2, 0.3]])
    res = EvalResult(pose, glob, np.array([0, 0, 0, 1]), ["a", "b"], 1 / 30, [0.75, 0.25])
    s = res.summary()
    assert s["pose_error"] == pytest.approx(0.175)
    assert s["global_error"] == pytest.approx(0.75 * 0.2 + 0.25 * 0.6)
    assert s["success_rate"] == pytest.approx(0.75)  # clip b's env went 0.9 m off
    res.clip_weights = [0.5, 0.5]
    assert res.summary()["pose_error"] == pytest.approx(0.25)
    res.clip_of_env = np.full(4, -1)  # clips unknown: all envs equally
    assert res.summary()["pose_error"] == pytest.approx(0.175)
