"""What train.py and evaluate.py both set up: the session config, the server connection,
the learner (networks, normalisers, discriminators, replay, RNGs) and its checkpoint state.

- session config: :func:`session_config` (the SessionConfig of a training or evaluation
  session), :func:`dataset_args` (the ``--dataset`` arguments of a server started here),
  :func:`derived_seed`;
- server connection: :func:`connect_server` (one server, given or started here),
  :func:`connect_servers` (several, the envs split across them: :class:`Servers`);
- learner build: :class:`Learner`, :func:`build_learner`, :func:`reference_action`;
- checkpoint state and restore: :func:`checkpoint_state` (the versioned dict of checkpoint.py)
  and :func:`restore`.
"""

from __future__ import annotations

import os
import random
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from py_client.client import RolloutClient, grpc, pb
from py_client.clip_sampling import ClipReweighter
from py_client.config import Config, to_dict
from py_client.constants import REPO_ROOT
from py_client.discriminators import Discriminator, make_discriminator
from py_client.normalizer import RunningNormalizer
from py_client.ppo import PPO
from py_client.replay import ReplayBuffer
from py_client.server_process import ServerProcess
from py_client.vec_env import ReferenceAction, RolloutVecEnv


def derived_seed(*parts: int) -> int:
    """A nonzero 63-bit seed that is a fixed function of the integer `parts`."""
    s = int(np.random.SeedSequence([int(p) & 0xFFFFFFFF for p in parts]).generate_state(2)[0])
    return s or 1


# ============================================================================================
# Session config
# ============================================================================================


def session_config(
    cfg: Config, seed: int, evaluation: bool = False, clip_weights: list[float] | None = None
):
    """The SessionConfig message of the training (or evaluation) session; `clip_weights`
    ([] or None = the dataset's) are where training episodes start (clip_sampling.py)."""
    e = cfg.env
    msg = pb.SessionConfig(
        model=e.model,
        dataset=e.dataset,
        num_envs=cfg.eval_envs if evaluation else e.num_envs,
        control_hz=e.control_hz,
        substeps=e.substeps,
        episode_length=cfg.eval_steps if evaluation else e.episode_length,
        seed=seed,
        contact_allowed_bodies=list(e.contact_allowed_bodies),
        enable_termination=False if evaluation else e.enable_termination,
        rsi_start_at_zero_prob=1.0 if evaluation else e.rsi_start_at_zero_prob,
        tracking_termination_m=e.tracking_termination_m,
        reference_frames_in_obs=e.reference_frames_in_obs,
        global_window=cfg.hier.window,
        clip_weights=[] if evaluation else list(clip_weights or []),
    )
    if e.reward:
        # Only the overrides: the server fills in its defaults for the fields left unset.
        known = set(pb.RewardWeights.DESCRIPTOR.fields_by_name)
        unknown = set(e.reward) - known
        if unknown:
            raise ValueError(f"env.reward: unknown keys {sorted(unknown)}; known: {sorted(known)}")
        msg.reward.CopyFrom(pb.RewardWeights(**e.reward))
    return msg


def manifest_path(name: str) -> Path:
    """datasets/<name>.yaml, or FileNotFoundError listing the known datasets."""
    manifest = REPO_ROOT / "datasets" / f"{name}.yaml"
    if not manifest.is_file():
        known = sorted(p.stem for p in (REPO_ROOT / "datasets").glob("*.yaml"))
        raise FileNotFoundError(f"dataset {name!r}: no {manifest}; known datasets: {known}")
    return manifest


def dataset_args(cfg: Config) -> list[str]:
    """Server arguments that serve ``env.dataset`` (the server's default, first) and
    ``eval_datasets``: the default clip ('' or 'default_walk') or manifests datasets/<name>.yaml."""
    names = [cfg.env.dataset, *cfg.eval_datasets]
    if not cfg.eval_datasets and names[0] in ("", "default_walk"):
        return []
    args: list[str] = []
    seen: set[str] = set()
    for name in names:
        name = "default" if name in ("", "default_walk") else name
        if name not in seen:
            seen.add(name)
            args += ["--dataset", str(manifest_path(name))]
    return args


# ============================================================================================
# Server connection
# ============================================================================================


def server_addresses(cfg: Config) -> list[str]:
    """The running servers to use: ``--server``'s (comma-separated), then ``env.servers``."""
    return [a.strip() for a in cfg.server.split(",") if a.strip()] + list(cfg.env.servers)


def connect_server(cfg: Config) -> tuple[RolloutClient, ServerProcess | None]:
    """A client of ``cfg.server`` (the first of several), or of a server process started
    here."""
    proc = None
    address = (server_addresses(cfg) or [""])[0]
    if not address:
        proc = ServerProcess(
            cfg.server_binary, threads=local_server_threads(cfg), extra_args=dataset_args(cfg)
        )
        address = proc.start()
    client = RolloutClient(address)
    try:
        # A server of our own has answered already; another one gets a few seconds.
        client.wait_ready(30.0 if proc is not None else 5.0)
    except BaseException:
        client.close()
        if proc is not None:
            proc.stop()
        raise
    return client, proc


class Servers:
    """The servers the training envs are split across (py_client/multi_session.py):
    ``clients`` in block order, and ``replace`` (server index → a client to put in its place).

    Servers train.py started (`pool`: LocalServers or RolloutCluster) are replaced by new
    ones. Servers it was given by address cannot be restarted from here: a dead one's envs
    move to the next given server (in order after it) that still answers, which then holds
    both blocks; training ends only when none answers."""

    #: How long a given server may take to answer before it counts as gone too, s.
    ANSWER_TIMEOUT_S = 2.0

    def __init__(self, clients: list[RolloutClient], pool=None):
        self.clients = clients
        self.pool = pool
        #: The clients of the servers given by address, as given (those still in use or not).
        self.given = [] if pool is not None else list(clients)
        self._moved = 0
        if pool is not None:
            self.clients = pool.clients
            self.replace = pool.replace
        else:
            self.replace = self._survivor

    @property
    def replaced(self) -> int:
        """Servers replaced so far (started anew, or their envs moved to a survivor)."""
        return self.pool.replaced if self.pool is not None else self._moved

    def _survivor(self, s: int) -> RolloutClient:
        """The client of the next given server after slot `s`'s that still answers."""
        from py_client.cli import ServerUnavailable

        dead = self.clients[s]
        n = len(self.given)
        start = next((i for i, c in enumerate(self.given) if c is dead), s % n)
        for k in range(1, n):
            c = self.given[(start + k) % n]
            try:
                c.wait_ready(self.ANSWER_TIMEOUT_S)
                c.server_info()
            except (grpc.RpcError, ServerUnavailable):
                continue
            self._moved += 1
            return c
        raise ServerUnavailable(
            f"the rollout server at {dead.address} stopped answering and no other given "
            f"server answers ({', '.join(c.address for c in self.given)})"
        )

    def close(self) -> None:
        if self.pool is not None:
            self.pool.stop()
        else:
            for c in self.given:
                c.close()


def connect_servers(cfg: Config) -> Servers | None:
    """Several servers to split the envs across (``--server A,B``, ``env.servers``,
    ``env.local_servers`` or ``env.cluster_servers``), or None for the single server of
    :func:`connect_server`."""
    e = cfg.env
    addresses = server_addresses(cfg)
    if e.cluster_servers > 0 or e.local_servers > 1:
        if addresses:
            raise ValueError("--server/env.servers and env.local_servers/cluster_servers")
        from py_client.rollout_cluster import LocalServers, RolloutCluster

        if e.cluster_servers > 0:
            pool = RolloutCluster(
                e.cluster_servers,
                cfg.server_binary,
                e.server_threads,
                dataset_args(cfg),
                ray_address=e.ray_address,
            )
        else:
            threads = local_server_threads(cfg, e.local_servers)
            pool = LocalServers(e.local_servers, cfg.server_binary, threads, dataset_args(cfg))
        pool.start()
        return Servers(pool.clients, pool)
    if len(addresses) <= 1:
        return None
    clients = [RolloutClient(a) for a in addresses]
    try:
        for c in clients:
            c.wait_ready(5.0)
    except BaseException:
        for c in clients:
            c.close()
        raise
    return Servers(clients)


# ============================================================================================
# Learner
# ============================================================================================


def usable_cpus() -> int:
    """The CPUs this process may run on."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return cpus or 1


def learner_threads(cfg: Config) -> int:
    """PyTorch's intra-op threads: ``torch_threads``, or with 0 the CPUs this process may use
    (the server idles while the learner runs), one less with ``collect.overlap`` (the server
    then steps the next rollout meanwhile)."""
    if cfg.torch_threads:
        return cfg.torch_threads
    return max(1, usable_cpus() - (1 if cfg.collect.overlap else 0))


def local_server_threads(cfg: Config, servers: int = 1) -> int:
    """Physics threads of each of `servers` servers train.py starts on this machine:
    ``env.server_threads``, or with 0 every CPU (the server idles while the learner runs),
    and with ``collect.overlap`` the CPUs the learner's threads leave, shared out (the update
    and the next rollout run at the same time: more threads than CPUs slow both,
    docs/benchmarks.md#training-throughput-on-one-machine)."""
    if cfg.env.server_threads:
        return cfg.env.server_threads
    if not cfg.collect.overlap:
        return 0
    return max(1, (usable_cpus() - learner_threads(cfg)) // max(servers, 1))


def seed_everything(seed: int) -> torch.Generator:
    """Seed Python, NumPy and PyTorch; returns the generator of the action noise."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    gen = torch.Generator()
    gen.manual_seed(derived_seed(seed, 1))
    return gen


@dataclass
class Learner:
    """Everything that learns or is updated from data, and is checkpointed."""

    ppo: PPO
    obs_norm: RunningNormalizer
    disc: Discriminator
    replay: ReplayBuffer
    gen: torch.Generator  # action noise
    rng: np.random.Generator  # minibatch permutations and replay sampling
    ref_action: ReferenceAction | None  # residual actions: env action = a_ref(obs) + policy

    def env_action(self, raw_obs: np.ndarray, policy_action: torch.Tensor) -> np.ndarray:
        """The action sent to the env: the policy's, plus a_ref with residual actions."""
        a = policy_action.numpy()
        return a if self.ref_action is None else a + self.ref_action(raw_obs)


def build_learner(cfg: Config, env: RolloutVecEnv) -> Learner:
    """Networks for the session's observation, action and feature sizes."""
    gen = seed_everything(cfg.seed)
    obs_dim = env.single_observation_space.shape[0]
    act_dim = env.single_action_space.shape[0]
    ppo = PPO(obs_dim, act_dim, cfg.ppo)
    obs_norm = RunningNormalizer(
        obs_dim, clip=cfg.ppo.obs_clip, max_samples=cfg.ppo.obs_norm_max_samples
    )
    disc = make_discriminator(cfg, env.local_dim, env.global_dim)
    return Learner(
        ppo=ppo,
        obs_norm=obs_norm,
        disc=disc,
        replay=ReplayBuffer(cfg.disc.replay_size),
        gen=gen,
        rng=np.random.default_rng(derived_seed(cfg.seed, 2)),
        ref_action=reference_action(cfg, env),
    )


def reference_action(cfg: Config, env) -> ReferenceAction | None:
    """The residual actions' a_ref of the session (None when ``ppo.residual_actions`` is off)."""
    if not cfg.ppo.residual_actions:
        return None
    ref = ReferenceAction.build(env.session_spec)
    if ref is None:
        raise ValueError(
            "ppo.residual_actions needs reference frames in the observation "
            "(env.reference_frames_in_obs >= 1) and the spec's action targets"
        )
    return ref


# ============================================================================================
# Checkpoint state and restore
# ============================================================================================


def git_revision() -> str:
    """`git describe`-like revision of the checkout: commit hash, '+dirty' if modified."""
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
        ).stdout.strip()
        return (rev or "unknown") + ("+dirty" if dirty else "")
    except OSError:
        return "unknown"


def checkpoint_state(
    learner: Learner,
    clip_sampling: ClipReweighter,
    cfg: Config,
    iteration: int,
    step: int,
    wall: float,
):
    """The checkpoint dict (see checkpoint.py)."""
    return {
        "iteration": iteration,
        "global_step": step,
        "config": to_dict(cfg),
        "git": git_revision(),
        "ppo": learner.ppo.state_dict(),
        "obs_norm": learner.obs_norm.state_dict(),
        "disc": learner.disc.state_dict(),
        "disc_optim": learner.disc.optim_state_dict(),
        "replay": learner.replay.state_dict(),
        "clip_sampling": clip_sampling.state_dict(),
        "rng": {
            "python": random.getstate(),
            "numpy_global": np.random.get_state(),
            "numpy": learner.rng.bit_generator.state,
            "torch": torch.get_rng_state(),
            "action_noise": learner.gen.get_state(),
        },
        "wall_time_s": wall,
    }


def restore(learner: Learner, state: dict) -> None:
    """Load a checkpoint dict into `learner` (networks, optimisers, buffers, RNGs)."""
    learner.ppo.load_state_dict(state["ppo"])
    learner.obs_norm.load_state_dict(state["obs_norm"])
    learner.disc.load_state_dict(state["disc"])
    learner.disc.load_optim_state_dict(state["disc_optim"])
    learner.replay.load_state_dict(state["replay"])
    rng = state["rng"]
    random.setstate(rng["python"])
    np.random.set_state(rng["numpy_global"])
    learner.rng.bit_generator.state = rng["numpy"]
    torch.set_rng_state(rng["torch"])
    learner.gen.set_state(rng["action_noise"])
