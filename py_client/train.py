"""Train a humanoid to imitate mocap with PPO and one of three discriminator algorithms.

    python py_client/train.py --algo amp|adaptive|hier [--dataset NAME] [--iterations N]
        [--config configs/default.yaml] [--set section.field=value ...] [--server HOST:PORT]
        [--resume RUN_DIR_OR_CHECKPOINT]

Without --server the script starts target/release/server on a free loopback port and stops
it at exit. With several servers (--server A,B, env.servers, env.local_servers = N or, placed
by Ray, env.cluster_servers = N) the envs are split across them and stepped concurrently
(py_client/multi_session.py); the rollouts are the same as on one server. Every config field
is listed by ``--help`` (and in py_client/README.md).

One iteration, in the order of this file:
  1. env      (re)create the session when due (seeded from (seed, iteration); see below)
  2. rollout  T steps of all envs with the stochastic policy; features, pose errors
  3. reward   r = algorithm's mix of the pose-tracking reward r^G and the style reward,
              computed with the discriminator as it was before this iteration's update
  4. GAE      advantages, terminations and truncations handled separately
  5. PPO      clipped-surrogate epochs over minibatches
  6. disc     discriminator steps on rollout + replay samples against reference samples
  7. log      TensorBoard scalars, metrics.jsonl, progress bar; periodic evaluation
  8. save     versioned checkpoint every ``checkpoint_every`` iterations

Exact resume: the envs' physical state cannot be read back from the server, so the training
session is re-created with a seed derived from (seed, iteration) at every checkpoint
boundary (an episode boundary for all envs; each rollout's end is a bootstrap point anyway).
A run resumed from the checkpoint at iteration k therefore replays iteration k exactly as
the uninterrupted run did: same session seed, same networks, optimisers, normalisers,
replay buffer and RNG states.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from google.protobuf import json_format

from py_client import checkpoint as ckpt
from py_client.client import RolloutClient
from py_client.clip_sampling import ClipReweighter
from py_client.collect import (
    EpisodeTracker,
    Rollout,
    collect_rollout,
    collect_rollout_pipelined,
)
from py_client.config import (
    Config,
    add_config_arguments,
    config_from_args,
    from_dict,
    to_dict,
)
from py_client.constants import REPO_ROOT
from py_client.discriminators.base import mean_stats
from py_client.evaluate import run_evaluation
from py_client.learner_setup import (
    Learner,
    Servers,
    build_learner,
    checkpoint_state,
    connect_server,
    connect_servers,
    derived_seed,
    git_revision,
    learner_threads,
    restore,
    session_config,
)
from py_client.ppo import Batch, BehaviourPolicy, compute_gae, lr_factor
from py_client.timing import PhaseTimes, phase
from py_client.vec_env import RolloutVecEnv

# ============================================================================================
# 1. Config
# ============================================================================================


def parse_args(argv: list[str] | None) -> tuple[Config, argparse.Namespace, dict | None]:
    """(config, parsed arguments, checkpoint to resume from or None)."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--resume", type=Path, default=None, help="run directory or checkpoint to continue"
    )
    add_config_arguments(parser)
    args = parser.parse_args(argv)
    state = None
    if args.resume is not None:
        state = ckpt.load(args.resume)
        cfg = config_from_args(args, base=from_dict(state["config"]))
    else:
        cfg = config_from_args(args)
    return cfg, args, state


def run_dir_given(args: argparse.Namespace) -> str | None:
    """The run directory named on this command line (--run-dir, --run_dir or --set
    run_dir=...), or None."""
    given = None
    for key in ("alias:run_dir", "field:run_dir"):
        if getattr(args, key, None) is not None:
            given = getattr(args, key)
    for item in args.set:
        key, _, value = item.partition("=")
        if key.strip() == "run_dir":
            given = value.strip()
    return given


def holds_a_run(path: Path) -> bool:
    """Whether `path` already holds a training run (metrics or checkpoints)."""
    return (path / "metrics.jsonl").exists() or ckpt.latest(path) is not None


def resume_run_dir(args: argparse.Namespace) -> Path:
    """Where a resumed run writes: the run directory of --resume itself, wherever this command
    runs from (the path stored in the checkpoint is not used: the run may have been moved or
    copied), or --run-dir when this command line gives one, which must not hold another run."""
    source = ckpt.run_dir_of(args.resume).resolve()
    given = run_dir_given(args)
    if given is None:
        return source
    target = Path(given).resolve()
    if target != source and holds_a_run(target):
        raise FileExistsError(
            f"--run-dir {given} already holds another run; --resume {args.resume} continues "
            f"{source}: leave out --run-dir to continue it there, or choose an empty --run-dir"
        )
    return target


def new_run_dir(cfg: Config) -> Path:
    """The run directory of a new run (absolute; created by :func:`write_run_dir`)."""
    if cfg.run_dir:
        path = Path(cfg.run_dir)
        if holds_a_run(path):
            raise FileExistsError(
                f"run directory {path} already holds a run: continue it with --resume {path}, "
                "or remove it / choose another --run-dir"
            )
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = REPO_ROOT / "runs" / f"{cfg.algo}_{cfg.env.dataset or 'default'}_s{cfg.seed}_{stamp}"
    return path.resolve()


# ============================================================================================
# 2. Env and 3. Networks
# ============================================================================================
# The session config (reseeded at every checkpoint boundary), the server connection and the
# learner's networks are built by py_client/learner_setup.py, which evaluate.py shares:
# session_config, connect_server / connect_servers, build_learner.


# ============================================================================================
# 4. Rollout
# ============================================================================================


# Rollout, EpisodeTracker and the two collectors (plain and pipelined) live in
# py_client/collect.py.


# ============================================================================================
# 5. Advantage estimation
# ============================================================================================


def estimate_advantages(rollout: Rollout, reward: torch.Tensor, cfg: Config) -> Batch:
    """GAE on the total reward; the rollout flattened to [T*N, ...] for the update."""
    adv, ret = compute_gae(
        reward,
        rollout.values,
        rollout.next_values,
        rollout.terminated,
        rollout.truncated,
        cfg.ppo.gamma,
        cfg.ppo.lam,
    )
    flat = lambda t: t.reshape(-1, *t.shape[2:])  # noqa: E731
    return Batch(
        obs=flat(rollout.obs),
        actions=flat(rollout.actions),
        logp=flat(rollout.logp),
        values=flat(rollout.values),
        advantages=flat(adv),
        returns=flat(ret),
    )


# ============================================================================================
# 6. Discriminator update
# ============================================================================================


def disc_batch(rollout: Rollout, cfg: Config) -> tuple[int, int, int]:
    """(policy samples m, minibatch size, minibatches per epoch) of the disc update."""
    m = next(iter(rollout.features.values())).shape[0]
    mb = min(cfg.disc.minibatch_size, m)
    return m, mb, max(1, m // mb)


def request_reference(
    env: RolloutVecEnv, learner: Learner, rollout: Rollout, cfg: Config, iteration: int
):
    """Asks the server for the reference samples of this iteration's disc update now, so that
    it draws them while the PPO update runs; returns the function that waits for them. The
    draw depends only on (seed, iteration), not on timing."""
    _, mb, steps_per_epoch = disc_batch(rollout, cfg)
    n_ref = cfg.disc.epochs * steps_per_epoch * mb
    local_only = "global" not in learner.disc.feature_keys
    return env.sample_reference_async(
        n_ref, seed=derived_seed(cfg.seed, iteration, 3), local_only=local_only
    )


def disc_update(learner: Learner, rollout: Rollout, cfg: Config, pending_reference) -> dict:
    """``disc.epochs`` passes over the rollout's policy samples (part replaced by replay
    samples) against as many fresh reference samples (``pending_reference``: from
    :func:`request_reference`); then the rollout enters the replay."""
    disc = learner.disc
    policy = rollout.features
    m, mb, steps_per_epoch = disc_batch(rollout, cfg)
    with phase("disc/reference_wait"):
        local, glob = pending_reference()
    n_ref = local.shape[0]
    reference = {"local": torch.from_numpy(local.reshape(n_ref, -1).astype(np.float32))}
    if "global" in disc.feature_keys:
        reference["global"] = torch.from_numpy(np.array(glob, dtype=np.float32))
    with phase("disc/normalizers"):
        disc.update_normalizers(policy, reference)
    with phase("disc/steps"):
        history = _disc_steps(learner, policy, reference, m, mb, steps_per_epoch, cfg)
    learner.replay.add(policy)
    return mean_stats(history)


def _disc_steps(learner: Learner, policy, reference, m, mb, steps_per_epoch, cfg) -> list:
    """The minibatch steps of :func:`disc_update`; their statistics."""
    dc, disc = cfg.disc, learner.disc
    history = []
    k = 0
    for _ in range(dc.epochs):
        perm = torch.from_numpy(learner.rng.permutation(m))
        for j in range(steps_per_epoch):
            idx = perm[j * mb : (j + 1) * mb]
            n_replay = int(round(mb * dc.replay_fraction)) if len(learner.replay) >= mb else 0
            pol = {key: v[idx[: mb - n_replay]] for key, v in policy.items()}
            if n_replay:
                old = learner.replay.sample(n_replay, learner.rng)
                pol = {key: torch.cat([pol[key], old[key]]) for key in pol}
            ref = {key: v[k * mb : (k + 1) * mb] for key, v in reference.items()}
            k += 1
            history.append(disc.step(pol, ref))
    return history


# ============================================================================================
# 7. Logging and evaluation
# ============================================================================================


class Logger:
    """TensorBoard scalars plus one JSON line per iteration in <run>/metrics.jsonl."""

    def __init__(self, run_dir: Path, start_iteration: int):
        from torch.utils.tensorboard import SummaryWriter

        self.tb = SummaryWriter(str(run_dir / "tb"))
        self.run_dir = run_dir
        for name in ("metrics.jsonl", "eval.jsonl"):  # drop lines past a resumed checkpoint
            path = run_dir / name
            if path.is_file():
                keep = [
                    line
                    for line in path.read_text().splitlines()
                    if line.strip() and json.loads(line)["iteration"] <= start_iteration
                ]
                path.write_text("".join(line + "\n" for line in keep))

    def write(self, name: str, iteration: int, step: int, scalars: dict[str, float]) -> None:
        for key, value in scalars.items():
            if value is not None and math.isfinite(value):
                self.tb.add_scalar(key, value, iteration)
        with open(self.run_dir / name, "a") as f:
            f.write(json.dumps({"iteration": iteration, "global_step": step, **scalars}) + "\n")

    def close(self) -> None:
        self.tb.close()


def rollout_scalars(rollout: Rollout, reward_parts: dict, total: torch.Tensor, names) -> dict:
    """Reward components, tracking errors and episode statistics of one rollout."""
    ep = rollout.episodes
    out = {
        "reward/total": float(total.mean()),
        "tracking/pose_error": float(rollout.pose_error.mean()),
        "tracking/global_error": float(rollout.global_error.mean()),
        "tracking/success_rate": float(np.mean(ep["success"])) if ep["success"] else None,
        # CleanRL's names: the mean return (of the env's reward r^G) and length of the
        # episodes that ended in this rollout.
        "charts/episodic_return": float(np.mean(ep["return"])) if ep["return"] else None,
        "charts/episodic_length": float(np.mean(ep["length"])) if ep["length"] else None,
        "episode/termination_rate": float(np.mean(ep["terminated"])) if ep["terminated"] else None,
        "episode/count": float(len(ep["length"])),
    }
    for key, value in reward_parts.items():
        out[f"reward/{key}"] = float(value.mean())
    comps = rollout.reward_components
    for i, name in enumerate(names):
        if comps.ndim == 3 and i < comps.shape[-1]:
            out[f"reward/component_{name}"] = float(comps[..., i].mean())
    return out


def clip_scalars(rollout: Rollout, spec) -> dict:
    """Per clip (datasets of several clips): the session's episode-start weight, and this
    rollout's mean pose error (m) and failure hazard (terminations per transition); NaN where
    no transition had that clip."""
    names = list(spec.clip_names)
    if len(names) < 2:
        return {}
    clips = rollout.clip.numpy().ravel()
    count = np.bincount(clips, minlength=len(names))
    err = np.bincount(clips, weights=rollout.pose_error.numpy().ravel(), minlength=len(names))
    term = np.bincount(clips, weights=rollout.terminated.numpy().ravel(), minlength=len(names))
    weights = list(spec.config.clip_weights) or [float("nan")] * len(names)
    out = {}
    for c, name in enumerate(names):
        out[f"clips/weight/{name}"] = float(weights[c])
        out[f"clips/pose_error/{name}"] = float(err[c] / count[c]) if count[c] else math.nan
        out[f"clips/hazard/{name}"] = float(term[c] / count[c]) if count[c] else math.nan
    return out


def evaluate_all(client: RolloutClient, cfg: Config, learner: Learner) -> dict:
    """Evaluation scalars: the training dataset's as eval/<metric>, each of
    ``cfg.eval_datasets`` as eval/<name>/<metric> (py_client/evaluate.py)."""
    own = run_evaluation(client, cfg, learner.ppo, learner.obs_norm)
    # Dataset means, and per clip on a dataset of several (eval/clips/<metric>/<clip>).
    out = {f"eval/{k}": v for k, v in {**own.summary(), **own.clip_scalars()}.items()}
    for name in cfg.eval_datasets:
        res = own
        if name != cfg.env.dataset:  # the training dataset's is not run twice
            res = run_evaluation(client, cfg, learner.ppo, learner.obs_norm, dataset=name)
        scalars = {**res.summary(), **res.clip_scalars()}
        out.update({f"eval/{name}/{k}": v for k, v in scalars.items()})
    return out


# ============================================================================================
# 8. Checkpoint
# ============================================================================================
# The checkpoint dict and its restore (networks, optimisers, normalisers, replay, RNG
# states) are learner_setup.checkpoint_state and learner_setup.restore; checkpoint.py
# writes and reads the files.


# ============================================================================================
# One iteration's learning, and where its rollout comes from
# ============================================================================================


@dataclass
class Learned:
    """What one iteration's update produced: the reward it optimised and the statistics."""

    total: torch.Tensor  # [T, N] total reward
    parts: dict  # reward components to log
    algo_stats: dict
    ppo_stats: dict
    disc_stats: dict


def learn(
    env: RolloutVecEnv,
    learner: Learner,
    rollout: Rollout,
    cfg: Config,
    iteration: int,
    off_policy: bool = False,
):
    """Steps 3-6 on `rollout`: its reward (the discriminator before its update), advantages,
    the PPO update (while the server draws the reference samples), the discriminator update.
    `off_policy`: the rollout came from an older behaviour policy (collect.overlap); with
    ppo.decoupled the update then clips around the current policy (see PPOConfig)."""
    shape = rollout.reward_task.shape
    with phase("reward"):
        feats = rollout.features
        total, parts = learner.disc.total_reward(rollout.reward_task.reshape(-1), feats)
        total = total.reshape(shape)
        algo_stats = learner.disc.end_iteration()
    pending_reference = request_reference(env, learner, rollout, cfg, iteration)
    with phase("gae"):
        batch = estimate_advantages(rollout, total, cfg)
    with phase("ppo"):
        if off_policy and cfg.ppo.decoupled:
            batch.logp_prox = learner.ppo.log_prob(batch.obs, batch.actions)
        ppo_stats = learner.ppo.update(batch, learner.rng)
    with phase("disc"):
        disc_stats = disc_update(learner, rollout, cfg, pending_reference)
    return Learned(total, parts, algo_stats, ppo_stats, disc_stats)


def iteration_scalars(
    rollout: Rollout, learned: Learned, component_names, env: RolloutVecEnv, cfg: Config
) -> dict:
    """The iteration's metrics but the perf/ ones."""
    scalars = rollout_scalars(rollout, learned.parts, learned.total, component_names)
    scalars.update(clip_scalars(rollout, env.session_spec))
    scalars.update({f"ppo/{k}": v for k, v in learned.ppo_stats.items()})
    # What the algorithm logs under its own prefix (hier/w_local) is not repeated
    # under disc/ (the value after the discriminator step, one iteration later).
    algo_stats = learned.algo_stats
    scalars.update({f"disc/{k}": v for k, v in learned.disc_stats.items() if k not in algo_stats})
    prefix = {"amp": "amp", "adaptive": "adaptive", "hier": "hier"}[cfg.algo]
    scalars.update({f"{prefix}/{k}": v for k, v in algo_stats.items()})
    return scalars


@dataclass
class Collected:
    """A rollout, the observation after it, the collector's phase times and wall time."""

    rollout: Rollout
    last_obs: np.ndarray
    times: PhaseTimes
    collect_s: float
    overlapped: bool = False


class RolloutSource:
    """Each iteration's rollout: collected when asked (:meth:`next`), or, with
    ``collect.overlap``, collected in a background thread during the previous iteration's
    update (:meth:`prefetch`) by a copy of the policy taken before that update. Collection
    (obs normaliser, action-noise generator, tracker, session) and the update (networks,
    optimisers, minibatch RNG) share no state, so the result does not depend on timing."""

    def __init__(self, cfg: Config, learner: Learner):
        self.cfg, self.learner = cfg, learner
        self.collector = collect_rollout_pipelined if cfg.collect.pipeline else collect_rollout
        self.overlap = cfg.collect.overlap
        self.behaviour = BehaviourPolicy(learner.ppo) if self.overlap else None
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="collect") if self.overlap else None
        self.pending: Future | None = None

    def _collect(self, env, obs, tracker, policy) -> Collected:
        times = PhaseTimes()
        with times.active():
            t = time.monotonic()
            with phase("collect"):
                rollout, last_obs = self.collector(
                    env, self.learner, obs, tracker, self.cfg, policy
                )
        return Collected(rollout, last_obs, times, time.monotonic() - t)

    def next(self, env, obs, tracker) -> Collected:
        """The rollout from `obs` (the prefetched one if there is one)."""
        if self.pending is None:
            return self._collect(env, obs, tracker, None)
        with phase("collect/wait"):
            got = self.pending.result()
        self.pending = None
        got.overlapped = True
        return got

    def prefetch(self, env, obs, tracker) -> None:
        """With overlap: start collecting the next rollout from `obs` now, with the policy as
        it is before this iteration's update."""
        if self.overlap:
            policy = self.behaviour.sync(self.learner.ppo)
            self.pending = self.pool.submit(self._collect, env, obs, tracker, policy)

    def settle(self) -> None:
        """Wait until no collection runs (its result stays for :meth:`next`)."""
        if self.pending is not None:
            wait([self.pending])

    def close(self) -> None:
        self.settle()
        if self.pool is not None:
            self.pool.shutdown()


# ============================================================================================
# The loop
# ============================================================================================


def train(
    cfg: Config,
    client: RolloutClient | None,
    run_dir: Path,
    resume: dict | None,
    servers: Servers | None = None,
) -> dict:
    """Run iterations until ``cfg.iterations`` (or the time budget); returns the last
    iteration's scalars (with the last evaluation's under 'eval/...').

    With `servers` the training envs are split across them (evaluation runs on the first:
    fixed starts, one session); `client` is then unused."""
    torch.set_num_threads(learner_threads(cfg))
    start = int(resume["iteration"]) if resume else 0
    step = int(resume["global_step"]) if resume else 0
    wall_before = float(resume["wall_time_s"]) if resume else 0.0

    # Where episodes start. Restored before the first session, whose clip weights close the
    # checkpoint's window exactly as the uninterrupted run did at this boundary.
    clip_sampling = ClipReweighter(cfg.env.clip_reweight)
    if resume and "clip_sampling" in resume:
        clip_sampling.load_state_dict(resume["clip_sampling"])

    groups = cfg.collect.groups if cfg.collect.pipeline else 1

    def new_session(iteration: int) -> RolloutVecEnv:
        weights = clip_sampling.next_weights()
        config = session_config(cfg, derived_seed(cfg.seed, iteration, 0), clip_weights=weights)
        if servers is None:
            clients, replace = [client], None
        else:
            clients, replace = servers.clients, servers.replace
        # Zero-copy views, read only.
        env = RolloutVecEnv(clients, config, writable=False, replace=replace, groups=groups)
        clip_sampling.attach(env.session_spec.config.clip_weights)
        return env

    def eval_client() -> RolloutClient:
        return client if servers is None else servers.clients[0]

    env = new_session(start)
    # The session's config as the server filled it in: its defaults for what cfg left at 0.
    session_json = json_format.MessageToDict(
        env.session_spec.config,
        preserving_proto_field_name=True,
        always_print_fields_with_no_presence=True,
    )
    (run_dir / "session_config.json").write_text(json.dumps(session_json, indent=1) + "\n")
    learner = build_learner(cfg, env)
    if resume:
        restore(learner, resume)
    component_names = list(env.session_spec.reward_components.column_names)
    obs, info = env.reset()
    tracker = EpisodeTracker(env.num_envs, info["ref_clip"])
    logger = Logger(run_dir, start)
    bar = None
    if cfg.progress:
        from tqdm import tqdm

        # In a log file (not a terminal) one line a minute, not one per iteration.
        interactive = sys.stderr.isatty()
        bar = tqdm(
            total=cfg.iterations,
            initial=start,
            desc=cfg.algo,
            unit="it",
            dynamic_ncols=True,
            mininterval=0.1 if interactive else 60.0,
        )
    source = RolloutSource(cfg, learner)
    times = PhaseTimes()  # this thread's phases; the collector's come with each rollout
    t0 = time.monotonic()
    last: dict = {}
    last_eval: dict = {}
    iteration = start
    try:
        with times.active():
            if cfg.eval_every and start == 0:  # the untrained policy: the curves' first point
                last_eval = evaluate_all(eval_client(), cfg, learner)
                logger.write("eval.jsonl", 0, 0, {**last_eval, "perf/wall_time_s": 0.0})
            while iteration < cfg.iterations:
                if cfg.time_budget_s and wall_before + time.monotonic() - t0 >= cfg.time_budget_s:
                    break
                t_iteration = time.monotonic()
                # 1. env: a fresh session at every checkpoint boundary (exact resume).
                if iteration != start and iteration % cfg.checkpoint_every == 0:
                    with phase("session"):
                        env.close()
                        env = new_session(iteration)
                        obs, info = env.reset()
                        tracker = EpisodeTracker(env.num_envs, info["ref_clip"])
                lr = lr_factor(
                    cfg.ppo.lr_schedule, iteration, cfg.iterations, cfg.ppo.lr_min_factor
                )
                learner.ppo.set_lr_factor(lr)

                # 2. rollout: collected now, or during the previous update (collect.overlap)
                got = source.next(env, obs, tracker)
                rollout, obs = got.rollout, got.last_obs
                times.merge(got.times)
                clip_sampling.observe(rollout.clip.numpy(), rollout.terminated.numpy())
                # The next rollout starts now (with overlap), unless a session begins there.
                following = iteration + 1
                if following < cfg.iterations and following % cfg.checkpoint_every != 0:
                    source.prefetch(env, obs, tracker)
                tl = time.monotonic()

                # 3.-6. reward, advantages, PPO and discriminator updates
                learned = learn(env, learner, rollout, cfg, iteration, got.overlapped)
                learn_s = time.monotonic() - tl
                iteration_s = time.monotonic() - t_iteration

                iteration += 1
                n_steps = rollout.reward_task.numel()
                step += n_steps

                # 7. logging
                with phase("log"):
                    scalars = iteration_scalars(rollout, learned, component_names, env, cfg)
                    scalars.update(
                        {
                            "perf/steps_per_s": n_steps / iteration_s,
                            "perf/collect_steps_per_s": n_steps / got.collect_s,
                            "perf/collect_s": got.collect_s,
                            "perf/learn_s": learn_s,
                            "perf/iteration_s": iteration_s,
                            "perf/overlapped": float(got.overlapped),
                            "perf/wall_time_s": wall_before + time.monotonic() - t0,
                            "ppo/lr_factor": lr,
                        }
                    )
                    if servers is not None:
                        scalars["perf/servers"] = len(servers.clients)
                        scalars["perf/servers_replaced"] = servers.replaced
                    # Phase times: this iteration's, and the evaluation and checkpoint that
                    # followed the previous one.
                    scalars.update(times.pop())
                    logger.write("metrics.jsonl", iteration, step, scalars)
                last = scalars
                is_last = iteration >= cfg.iterations or (
                    cfg.time_budget_s and wall_before + time.monotonic() - t0 >= cfg.time_budget_s
                )
                if cfg.eval_every and (iteration % cfg.eval_every == 0 or is_last):
                    source.settle()  # evaluation reads the normaliser the collector updates
                    with phase("eval"):
                        last_eval = evaluate_all(eval_client(), cfg, learner)
                    wall = {"perf/wall_time_s": scalars["perf/wall_time_s"]}
                    logger.write("eval.jsonl", iteration, step, {**last_eval, **wall})
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(
                        sps=f"{scalars['perf/steps_per_s']:.0f}",
                        collect=f"{got.collect_s:.2f}s",
                        learn=f"{learn_s:.2f}s",
                        pose_err=f"{scalars['tracking/pose_error']:.3f}m",
                        eval_err=f"{last_eval.get('eval/pose_error', float('nan')):.3f}m",
                        refresh=False,  # the bar redraws at its own interval
                    )

                # 8. checkpoint
                if iteration % cfg.checkpoint_every == 0 or is_last:
                    source.settle()  # the RNG and normaliser states, not mid-rollout
                    with phase("checkpoint"):
                        wall = wall_before + time.monotonic() - t0
                        state = checkpoint_state(learner, clip_sampling, cfg, iteration, step, wall)
                        path = ckpt.checkpoint_path(run_dir, iteration)
                        ckpt.save(path, state, cfg.keep_checkpoints)
    finally:
        source.close()
        if bar is not None:
            bar.close()
        logger.close()
        env.close()
    return {**last, **last_eval, "iteration": iteration, "global_step": step}


def main(argv: list[str] | None = None) -> int:
    cfg, args, resume = parse_args(argv)
    # The run directory is chosen (and checked) first, but written only once the servers
    # answer: a run that cannot start leaves nothing behind.
    run_dir = resume_run_dir(args) if resume is not None else new_run_dir(cfg)
    servers = connect_servers(cfg)
    client, proc = connect_server(cfg) if servers is None else (None, None)
    try:
        write_run_dir(run_dir, cfg)
        result = train(cfg, client, run_dir, resume, servers=servers)
    finally:
        if servers is not None:
            servers.close()
        if client is not None:
            client.close()
        if proc is not None:
            proc.stop()
    summary = {k: result[k] for k in sorted(result) if k.startswith(("eval/", "tracking/"))}
    print(json.dumps({"run_dir": str(run_dir), "iteration": result["iteration"], **summary}))
    return 0


def write_run_dir(run_dir: Path, cfg: Config) -> None:
    """Create `run_dir` with config.yaml and a line in git.txt (``cfg.run_dir`` set to it)."""
    import yaml

    run_dir.mkdir(parents=True, exist_ok=True)
    cfg.run_dir = str(run_dir)  # absolute in config.yaml and in the checkpoints
    (run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    with open(run_dir / "git.txt", "a") as f:
        f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {git_revision()}\n")
    print(f"run directory: {run_dir}", file=sys.stderr)


if __name__ == "__main__":
    from py_client import cli

    sys.exit(cli.run(main))
