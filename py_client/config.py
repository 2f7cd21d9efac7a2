"""Training configuration: typed dataclasses whose every field carries its meaning and unit.

A configuration is built in three layers, later ones winning:

1. the dataclass defaults below (the documented values),
2. a YAML file (``configs/default.yaml`` unless ``--config`` names another), nested by section,
3. command-line overrides: a flag per field (``--ppo.actor_lr 1e-4``), the short aliases
   ``--algo``, ``--dataset``, ``--seed``, ``--iterations``, ``--server``, and any number of
   ``--set section.field=value`` (values parsed as YAML, so ``--set ppo.actor_hidden=[128,128]``).

Every field is listed, with type, default and meaning, by ``python py_client/train.py --help``
and by ``python py_client/config.py --markdown`` (the table in py_client/README.md).

Defaults are chosen for a 2-core CPU machine: 128 envs x 32 steps = 4096 transitions per
iteration keeps one iteration near a second (measured: docs/benchmarks.md, "Training speed on
the study's datasets"), the MLPs are [256, 256] (the [1024, 512] of the published AMP code
would make the learn phase dominate on 2 cores), Adam instead of SGD with
momentum (fewer samples to the same loss), gamma 0.95 as in DeepMimic's imitation setting (the
pose-tracking reward is dense, so a short horizon learns faster), and a fixed action std of 0.1
in normalised action units (MimicKit uses 0.05 with 64x more samples per iteration; a little more
exploration pays off at this scale).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from py_client.constants import REPO_ROOT

#: The default YAML config.
DEFAULT_CONFIG_PATH = REPO_ROOT / "configs" / "default.yaml"

#: The algorithms of ``--algo``.
ALGOS = ("amp", "adaptive", "hier")


def doc(default: Any, help: str) -> Any:
    """A dataclass field with a default (copied if mutable) and its documentation string."""
    if isinstance(default, list | dict):
        return field(default_factory=lambda d=default: type(d)(d), metadata={"help": help})
    return field(default=default, metadata={"help": help})


@dataclass
class EnvConfig:
    """The rollout session (SessionConfig of proto/rollout/v1/rollout.proto)."""

    dataset: str = doc(
        "",
        "motion dataset: '' = the server's default clip (default_walk); a name NAME = the "
        "manifest datasets/NAME.yaml, served by the server train.py starts (with --server "
        "it must be among that server's ServerInfo.datasets)",
    )
    model: str = doc("", "character model name from ServerInfo.models; '' = default humanoid")
    num_envs: int = doc(128, "parallel envs of the training session")
    control_hz: float = doc(
        0.0,
        "policy (control) rate, Hz; one env step is 1/control_hz s; 0 = the server's default "
        "(what is in force: the run's session_config.json)",
    )
    substeps: int = doc(0, "physics steps per control step; 0 = the server's default")
    episode_length: int = doc(
        0, "control steps before an episode is truncated; 0 = the server's default"
    )
    enable_termination: bool = doc(
        True, "end an episode (terminated, no bootstrap) when a non-foot body touches the ground"
    )
    contact_allowed_bodies: list[str] = doc(
        [], "bodies whose ground contact does not terminate; [] = the server default (the feet)"
    )
    rsi_start_at_zero_prob: float = doc(
        0.1, "probability that reference state initialisation starts a clip at t = 0"
    )
    tracking_termination_m: float = doc(
        0.5,
        "with enable_termination, also end an episode when some body is farther than this from "
        "its reference (max over bodies of the world-frame position error, m; PM3's "
        "tracking_error termination uses 0.5); 0 = off",
    )
    clip_reweight: float = doc(
        0.5,
        "failure-weighted episode starts, beta in [0, 1]: each training session (every "
        "checkpoint_every iterations) starts episodes on clip c with weight (1 - beta) * "
        "dataset weight + beta * (clip's share of the last session's terminations per "
        "transition); 0 = the dataset's weights (py_client/clip_sampling.py)",
    )
    reference_frames_in_obs: int = doc(
        1, "future reference frames appended to the policy observation (0 = pure AMP, no target)"
    )
    reward: dict[str, float] = doc(
        {},
        "overrides of the server's pose-tracking reward weights and scales (RewardWeights "
        "fields: pose, velocity, end_effector, root and *_scale); a field not given keeps the "
        "server's default (what is in force: the run's session_config.json)",
    )
    server_threads: int = doc(
        0,
        "physics threads of a server that train.py starts; 0 = all, or with collect.overlap "
        "the CPUs the learner's threads leave (shared among env.local_servers)",
    )
    servers: list[str] = doc(
        [],
        "HOST:PORT of running servers to split the envs across (as --server A,B does; added "
        "to --server's); every server must serve env.dataset; [] = --server's, or one server "
        "train.py starts",
    )
    local_servers: int = doc(
        0,
        "start this many servers on loopback (server_threads physics threads each) and split "
        "the envs across them; a server that dies is replaced; 0 or 1 = the one server "
        "train.py starts",
    )
    cluster_servers: int = doc(
        0,
        "start this many servers through Ray (py_client/rollout_cluster.py: one actor each, "
        "max(server_threads, 1) CPUs) and split the envs across them; a server that dies is "
        "replaced; 0 = off",
    )
    ray_address: str = doc(
        "",
        "with cluster_servers: the Ray cluster (head HOST:PORT or 'auto'); '' = a local Ray "
        "instance of train.py's own",
    )


@dataclass
class PPOConfig:
    """Proximal policy optimisation (actor, critic, advantage estimation, update)."""

    steps_per_iter: int = doc(32, "control steps per env per iteration (rollout length T)")
    epochs: int = doc(4, "passes over the rollout per iteration")
    minibatches: int = doc(4, "minibatches per epoch (minibatch = num_envs*T/minibatches)")
    gamma: float = doc(0.95, "discount per control step")
    lam: float = doc(0.95, "GAE lambda")
    clip: float = doc(0.2, "PPO ratio clip epsilon")
    value_clip: float = doc(0.0, "clip of the value change around the old value; 0 = off")
    actor_lr: float = doc(3e-4, "Adam learning rate of the actor (before the schedule)")
    critic_lr: float = doc(1e-3, "Adam learning rate of the critic (before the schedule)")
    lr_schedule: str = doc(
        "constant", "learning-rate factor over train.iterations: constant | linear | cosine"
    )
    lr_min_factor: float = doc(0.1, "floor of the linear/cosine schedule factor")
    max_grad_norm: float = doc(1.0, "global gradient-norm clip per network; 0 = off")
    entropy_coef: float = doc(0.0, "entropy bonus weight (only useful with learn_std)")
    bound_coef: float = doc(
        10.0, "weight of the action-bound loss: sum of squared excess of |mean| over 1"
    )
    action_std: float = doc(0.1, "Gaussian policy std in normalised action units (initial)")
    learn_std: bool = doc(False, "learn a per-dimension log std instead of the fixed std")
    residual_actions: bool = doc(
        True,
        "the policy outputs an offset from the reference action (PD targets at the next "
        "reference frame's joint positions, read from the observation), so tracking starts "
        "from the clip instead of from scratch; needs env.reference_frames_in_obs >= 1",
    )
    actor_hidden: list[int] = doc([256, 256], "actor MLP hidden sizes")
    critic_hidden: list[int] = doc([256, 256], "critic MLP hidden sizes")
    activation: str = doc("relu", "hidden activation of actor and critic: relu | elu | tanh")
    norm_adv: bool = doc(True, "normalise advantages over the whole rollout (mean 0, std 1)")
    adv_clip: float = doc(4.0, "clip of the normalised advantages; 0 = off")
    target_kl: float = doc(0.0, "stop the epochs early when approx KL > 1.5 x target; 0 = off")
    decoupled: bool = doc(
        True,
        "for rollouts of an older behaviour policy (collect.overlap): clip the ratio around "
        "the policy at the update's start (proximal) and weight each sample by "
        "pi_prox/pi_behaviour (decoupled PPO, Hilton et al. 2022); false: clip around the "
        "behaviour policy. No effect on on-policy rollouts",
    )
    obs_clip: float = doc(10.0, "clip of normalised observations, in std units")
    obs_norm_max_samples: int = doc(
        100_000_000, "observation samples after which the running mean/std is frozen"
    )


@dataclass
class CollectConfig:
    """How rollouts are collected and overlapped with learning (py_client/collect.py)."""

    pipeline: bool = doc(
        False,
        "pipelined collection: the envs in `groups` groups, the server stepping one while the "
        "learner acts for another; the observation normaliser then lags one step",
    )
    groups: int = doc(2, "env groups of the pipelined collection (a session each per server)")
    overlap: bool = doc(
        True,
        "collect the next rollout while this iteration's update runs, with a copy of the "
        "policy from before the update (one iteration old; see ppo.decoupled for how PPO "
        "treats it); not across checkpoint boundaries, so resuming stays exact",
    )


@dataclass
class DiscConfig:
    """Discriminators (shared by amp, adaptive and hier) and the reward mixing of amp/hier."""

    loss: str = doc(
        "lsgan",
        "lsgan: targets +1 (reference) / -1 (policy), r = max(0, 1 - (d-1)^2/4); "
        "bce: logistic, r = -log(max(1 - sigmoid(d), 1e-4))",
    )
    hidden: list[int] = doc([256, 128], "discriminator MLP hidden sizes (ReLU), then a logit")
    lr: float = doc(1e-4, "Adam learning rate of the discriminators")
    epochs: int = doc(1, "passes over the rollout's policy samples per iteration")
    minibatch_size: int = doc(1024, "policy samples per discriminator step (as many reference)")
    grad_penalty: float = doc(
        10.0, "w_gp: loss += (w_gp/2) E_ref |grad_x D(x)|^2, x the normalised input"
    )
    grad_penalty_samples: int = doc(
        256,
        "reference samples of each step that E_ref |grad_x D|^2 is averaged over (the first "
        "ones of the step's random draw); 0: all of them. Fewer estimate the same expectation "
        "with more noise, at a cost that falls with them (the double backward)",
    )
    logit_reg: float = doc(0.05, "loss += logit_reg * sum of squared logit-layer weights")
    weight_decay: float = doc(1e-4, "loss += weight_decay * sum of squared hidden weights")
    logit_init_scale: float = doc(1.0, "logit-layer weights ~ U(-scale, scale), bias 0")
    norm_clip: float = doc(10.0, "clip of normalised discriminator inputs, in std units")
    replay_size: int = doc(32768, "replay buffer of past policy samples, in transitions (FIFO)")
    replay_fraction: float = doc(
        0.5, "fraction of each step's policy samples drawn from the replay buffer"
    )
    reward_scale: float = doc(1.0, "multiplies the style reward r^S")
    task_weight: float = doc(0.5, "w^G of the pose-tracking reward (amp and hier)")
    style_weight: float = doc(0.5, "w^S of the style reward (amp and hier)")


@dataclass
class AdaptiveConfig:
    """Algorithm 1: adaptive reward weighting (see discriminators/adaptive.py)."""

    rule: str = doc(
        "relative",
        "alpha update: relative (the paper's, (L_disc - L_pose) / (L_disc + L_pose)) | "
        "normalized (scale-free: each loss over its own first value, alpha a bounded sigmoid)",
    )
    gain: float = doc(
        2.0, "kappa of the normalized rule: alpha* = lo + (hi - lo) sigmoid(kappa imb)"
    )
    alpha_init: float = doc(0.5, "initial alpha, the weight of the discriminator reward")
    alpha_step: float = doc(0.05, "eta: alpha change per iteration at full imbalance")
    alpha_min: float = doc(0.1, "lower bound of alpha")
    alpha_max: float = doc(0.9, "upper bound of alpha")
    loss_ema: float = doc(
        0.9, "smoothing of the two losses across iterations (0 = this iteration only)"
    )
    w_pose: float = doc(1.0, "w_pose: scale of the pose-tracking reward")
    w_disc: float = doc(1.0, "w_disc: scale of the discriminator (style) reward")


@dataclass
class HierConfig:
    """Algorithm 2: hierarchical discriminator (see discriminators/hierarchical.py)."""

    window: int = doc(
        0, "k: frames of the global window Phi_H(s_t:t+k) (SessionConfig); 0 = the server's default"
    )
    global_hidden: list[int] = doc([256, 128], "MLP hidden sizes of the global discriminator")
    weight_lr: float = doc(0.01, "Adam learning rate of the weight logits beta")
    weight_temperature: float = doc(
        0.2, "tau: entropy weight of the weight objective; equilibrium w ~ softmax(-loss/tau)"
    )
    w_local_init: float = doc(0.5, "initial w_local (w_global = 1 - w_local)")


@dataclass
class Config:
    """Everything train.py needs. Sections: env, ppo, disc, adaptive, hier."""

    algo: str = doc("hier", "amp | adaptive | hier")
    seed: int = doc(0, "seed of PyTorch, NumPy and the server sessions")
    iterations: int = doc(300, "PPO iterations to run (total, counting resumed ones)")
    time_budget_s: float = doc(0.0, "also stop after this much training wall time, s; 0 = off")
    eval_every: int = doc(
        25, "evaluate before training, every this many iterations and at the end; 0 = off"
    )
    eval_envs: int = doc(
        16,
        "evaluation episodes spread over the dataset: clip c gets max(ceil(duration / "
        "episode), round(eval_envs * weight), 1), starting at times that tile the clip",
    )
    eval_steps: int = doc(150, "control steps of one deterministic evaluation episode")
    eval_datasets: list[str] = doc(
        [],
        "more datasets evaluated at every evaluation besides the training dataset (logged as "
        "eval/<name>/...); the server train.py starts serves them too",
    )
    checkpoint_every: int = doc(
        25, "checkpoint every this many iterations (and at the end); envs are re-seeded then"
    )
    keep_checkpoints: int = doc(3, "checkpoints kept in the run directory (oldest removed)")
    run_dir: str = doc("", "run directory; '' = runs/<algo>_<dataset>_s<seed>_<timestamp>")
    server: str = doc(
        "",
        "HOST:PORT of a running server (HOST:PORT,HOST:PORT,...: several, the envs split "
        "across them); '' = start target/release/server",
    )
    server_binary: str = doc("target/release/server", "server binary train.py starts")
    torch_threads: int = doc(
        1,
        "PyTorch intra-op threads; 1 because the learn phase is small-matrix work that "
        "OpenMP's second thread slows down as soon as anything else uses a core; 0 = the "
        "CPUs this process may use, one less with collect.overlap (the server's share)",
    )
    progress: bool = doc(True, "show a progress bar")
    env: EnvConfig = field(default_factory=EnvConfig, metadata={"help": "rollout session"})
    ppo: PPOConfig = field(default_factory=PPOConfig, metadata={"help": "PPO"})
    collect: CollectConfig = field(
        default_factory=CollectConfig, metadata={"help": "rollout collection"}
    )
    disc: DiscConfig = field(default_factory=DiscConfig, metadata={"help": "discriminators"})
    adaptive: AdaptiveConfig = field(
        default_factory=AdaptiveConfig, metadata={"help": "Algorithm 1"}
    )
    hier: HierConfig = field(default_factory=HierConfig, metadata={"help": "Algorithm 2"})


# --------------------------------------------------------------------------------------------
# Introspection
# --------------------------------------------------------------------------------------------


def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def iter_fields(cls: type = Config, prefix: str = ""):
    """Yield (dotted name, type, default, help) for every leaf field of `cls`, in order."""
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if _is_section(tp):
            yield from iter_fields(tp, f"{prefix}{f.name}.")
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        yield f"{prefix}{f.name}", tp, default, f.metadata.get("help", "")


def type_name(tp: Any) -> str:
    """A short readable name of a field type (``list[int]``, ``float``...)."""
    if isinstance(tp, type) and typing.get_origin(tp) is None:
        return tp.__name__
    return str(tp).replace("typing.", "")


class ConfigError(ValueError):
    """A config value, field name or file that cannot be used (one line, for the user)."""


class UnknownConfigField(ConfigError, KeyError):
    """A config field or section name that does not exist."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


def coerce(value: Any, tp: Any, name: str) -> Any:
    """`value` converted to field type `tp`; ValueError naming the field if impossible."""
    origin = typing.get_origin(tp)
    try:
        if tp is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
                return value.lower() in ("true", "1")
            if isinstance(value, int) and value in (0, 1):
                return bool(value)
            raise ValueError(f"not a boolean: {value!r}")
        if tp is int:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError(f"not an integer: {value!r}")
            return int(value)
        if tp is float:
            if isinstance(value, bool):
                raise ValueError(f"not a number: {value!r}")
            return float(value)
        if tp is str:
            return "" if value is None else str(value)
        if origin is list:
            (item,) = typing.get_args(tp)
            if not isinstance(value, list | tuple):
                raise ValueError(f"not a list: {value!r}")
            return [coerce(v, item, name) for v in value]
        if origin is dict:
            _, item = typing.get_args(tp)
            if value is None:
                return {}
            if not isinstance(value, dict):
                raise ValueError(f"not a mapping: {value!r}")
            return {str(k): coerce(v, item, name) for k, v in value.items()}
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config field {name} ({type_name(tp)}): {e}") from None
    raise ConfigError(f"config field {name}: unsupported type {tp}")


# --------------------------------------------------------------------------------------------
# Building a Config
# --------------------------------------------------------------------------------------------


def set_field(cfg: Config, dotted: str, value: Any) -> None:
    """Set ``cfg.<dotted>`` to `value` (coerced); KeyError for an unknown name."""
    parts = dotted.split(".")
    obj = cfg
    for p in parts[:-1]:
        if not hasattr(obj, p) or not dataclasses.is_dataclass(getattr(obj, p)):
            raise UnknownConfigField(f"unknown config section {p!r} in {dotted!r}")
        obj = getattr(obj, p)
    hints = _hints(type(obj))
    leaf = parts[-1]
    if leaf not in hints or _is_section(hints[leaf]):
        known = ", ".join(n for n, *_ in iter_fields())
        raise UnknownConfigField(f"unknown config field {dotted!r}; known fields: {known}")
    setattr(obj, leaf, coerce(value, hints[leaf], dotted))


def apply_mapping(cfg: Config, data: dict, prefix: str = "") -> None:
    """Apply a nested mapping (as read from YAML) onto `cfg`; sections recurse."""
    for key, value in (data or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and _is_nested_section(cfg, name):
            apply_mapping(cfg, value, f"{name}.")
        else:
            set_field(cfg, name, value)


def _is_nested_section(cfg: Config, dotted: str) -> bool:
    obj: Any = cfg
    for p in dotted.split("."):
        obj = getattr(obj, p, None)
    return dataclasses.is_dataclass(obj)


def to_dict(cfg: Config) -> dict:
    """The config as a plain nested dict (for YAML, checkpoints and TensorBoard)."""
    return dataclasses.asdict(cfg)


def from_dict(data: dict) -> Config:
    """A Config from `to_dict`'s output (unknown keys are an error)."""
    cfg = Config()
    apply_mapping(cfg, data)
    validate(cfg)
    return cfg


def validate(cfg: Config) -> None:
    """Raise ValueError for values outside their documented domain."""
    checks = [
        (cfg.algo in ALGOS, f"algo must be one of {ALGOS}, got {cfg.algo!r}"),
        (cfg.env.num_envs >= 1, "env.num_envs must be >= 1"),
        (0 <= cfg.env.clip_reweight <= 1, "env.clip_reweight must be in [0, 1]"),
        (cfg.ppo.steps_per_iter >= 1, "ppo.steps_per_iter must be >= 1"),
        (cfg.collect.groups >= 1, "collect.groups must be >= 1"),
        (cfg.torch_threads >= 0, "torch_threads must be >= 0 (0 = auto)"),
        (cfg.ppo.minibatches >= 1, "ppo.minibatches must be >= 1"),
        (0 < cfg.ppo.gamma <= 1, "ppo.gamma must be in (0, 1]"),
        (0 <= cfg.ppo.lam <= 1, "ppo.lam must be in [0, 1]"),
        (cfg.ppo.action_std > 0, "ppo.action_std must be > 0"),
        (cfg.ppo.lr_schedule in ("constant", "linear", "cosine"), "ppo.lr_schedule invalid"),
        (cfg.ppo.activation in ("relu", "elu", "tanh"), "ppo.activation invalid"),
        (cfg.disc.loss in ("lsgan", "bce"), "disc.loss must be lsgan or bce"),
        (0 <= cfg.disc.replay_fraction <= 1, "disc.replay_fraction must be in [0, 1]"),
        (cfg.disc.grad_penalty_samples >= 0, "disc.grad_penalty_samples must be >= 0"),
        (
            0 <= cfg.adaptive.alpha_min <= cfg.adaptive.alpha_init <= cfg.adaptive.alpha_max <= 1,
            "need 0 <= adaptive.alpha_min <= alpha_init <= alpha_max <= 1",
        ),
        (0 <= cfg.adaptive.loss_ema < 1, "adaptive.loss_ema must be in [0, 1)"),
        (
            cfg.adaptive.rule in ("relative", "normalized"),
            f"adaptive.rule must be relative or normalized, got {cfg.adaptive.rule!r}",
        ),
        (cfg.adaptive.gain > 0, "adaptive.gain must be > 0"),
        (cfg.hier.window == 0 or cfg.hier.window >= 2, "hier.window must be 0 or >= 2"),
        (cfg.hier.weight_temperature > 0, "hier.weight_temperature must be > 0"),
        (0 < cfg.hier.w_local_init < 1, "hier.w_local_init must be in (0, 1)"),
        (cfg.checkpoint_every >= 1, "checkpoint_every must be >= 1"),
        (cfg.env.local_servers >= 0, "env.local_servers must be >= 0"),
        (cfg.env.cluster_servers >= 0, "env.cluster_servers must be >= 0"),
        (
            not (cfg.env.local_servers > 1 and cfg.env.cluster_servers > 0),
            "env.local_servers and env.cluster_servers: one or the other",
        ),
        (
            cfg.env.num_envs >= max(cfg.env.local_servers, cfg.env.cluster_servers),
            "env.num_envs must be at least the number of servers (one env each)",
        ),
    ]
    for ok, msg in checks:
        if not ok:
            raise ConfigError(msg)


def load_yaml(path: Path) -> dict:
    """The mapping of a YAML config file ({} for an empty file)."""
    with open(path) as f:
        try:
            data = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise ConfigError(f"{path}: not valid YAML: {' '.join(str(e).split())}") from None
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{path}: a config file must hold a mapping")
    return data or {}


#: Short command-line aliases of nested or long fields (top-level fields such as --algo,
#: --seed, --iterations and --server are flags under their own names).
ALIASES = {
    "dataset": "env.dataset",
    "num-envs": "env.num_envs",
    "run-dir": "run_dir",
    "time-budget": "time_budget_s",
}


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --config, --set, the aliases and one flag per config field to `parser`."""
    parser.add_argument(
        "--config", type=Path, default=None, help=f"YAML config (default {DEFAULT_CONFIG_PATH})"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field, e.g. --set ppo.actor_lr=1e-4 (value parsed as YAML)",
    )
    for alias, dotted in ALIASES.items():
        parser.add_argument(
            f"--{alias}",
            dest=f"alias:{dotted}",
            default=None,
            metavar="VALUE",
            help=f"= --{dotted}",
        )
    group = parser.add_argument_group("config fields (type, default: meaning)")
    for name, tp, default, help_text in iter_fields():
        group.add_argument(
            f"--{name}",
            dest=f"field:{name}",
            default=None,
            metavar=type_name(tp).upper(),
            help=f"{type_name(tp)}, default {default!r}: {help_text}".replace("%", "%%"),
        )


def config_from_args(args: argparse.Namespace, base: Config | None = None) -> Config:
    """Build the Config from parsed arguments (see the module docstring for the layers).

    With `base` (a resumed run's config) the YAML file is read only if --config is given.
    """
    if base is None:
        cfg = Config()
        path = args.config or DEFAULT_CONFIG_PATH
        if path.is_file():
            apply_mapping(cfg, load_yaml(path))
        elif args.config is not None:
            raise FileNotFoundError(f"config file {path} not found")
    else:
        cfg = from_dict(to_dict(base))
        if args.config is not None:
            apply_mapping(cfg, load_yaml(args.config))
    for key, raw in vars(args).items():
        if raw is None:
            continue
        if key.startswith("alias:") or key.startswith("field:"):
            set_field(cfg, key.split(":", 1)[1], _parse_value(raw))
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set expects KEY=VALUE, got {item!r}")
        key, raw = item.split("=", 1)
        set_field(cfg, key.strip(), _parse_value(raw))
    validate(cfg)
    return cfg


def _parse_value(raw: str) -> Any:
    """A command-line value parsed as YAML ('1e-4' -> 0.0001, '[1,2]' -> list, 'x' -> 'x')."""
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        return raw
    # YAML 1.1 reads '1e-4' as a string; accept plain float syntax as a number.
    if isinstance(value, str):
        try:
            return float(value) if any(c in value for c in ".eE") else value
        except ValueError:
            return value
    return value


def markdown_table() -> str:
    """Every field as a Markdown table: name, type, default, meaning."""
    lines = ["| field | type | default | meaning |", "|---|---|---|---|"]
    for name, tp, default, help_text in iter_fields():
        cell = help_text.replace("|", "\\|")
        lines.append(f"| `{name}` | {type_name(tp)} | `{default!r}` | {cell} |")
    return "\n".join(lines)


if __name__ == "__main__":
    if "--markdown" in sys.argv:
        print(markdown_table())
    else:
        print(yaml.safe_dump(to_dict(Config()), sort_keys=False))
