"""A Gymnasium vector env over one rollout session (all envs stepped by one RPC), or over
sessions on several servers (``RolloutVecEnv([client_a, client_b], config)``: the envs split
across them, each server stepped concurrently, results merged in env order).

``RolloutVecEnv(client, config)`` creates the session and follows Gymnasium's VectorEnv API.
Its autoreset mode (``metadata["autoreset_mode"]``) is chosen at construction:

- ``AutoresetMode.SAME_STEP`` (default; training uses it): an env that ends returns its
  reward, terminated/truncated flags and TRUE final observation (``info["final_obs"]``) in the
  same step, and its row of the returned observation is already the next episode's first.
- ``AutoresetMode.NEXT_STEP`` (what Gymnasium's observation wrappers such as
  ``NormalizeObservation`` require): the step that ends an episode returns its final
  observation as the observation; the next step starts the next episode instead (that env's
  action is ignored, reward 0, not done). The server does this (``SessionConfig.autoreset``).

    obs, info = env.reset(seed=None)       # seed=s: a new session with seed s (deterministic)
    obs, reward, terminated, truncated, info = env.step(actions)   # actions [N, act_dim]

Returned arrays are writable copies by default; ``writable=False`` returns the zero-copy,
read-only views of the response instead (what train.py uses: no copy per step).

``info`` (NumPy arrays with one entry per env, so ``DictInfoToList`` applies) holds every
output of the session's spec (``SessionSpec.outputs``) but the four that ``step`` returns,
under its StepResponse name, except ``final_observation``, which is ``final_obs``:
  - ``final_obs`` [N, obs_dim] and its mask ``_final_obs`` [N] (rows valid where done),
  - ``pose_error``, ``global_error`` [N] in metres, ``reward_components`` [N, C],
  - ``local_features`` [N, 2, local_dim] (Phi_L(s_t), Phi_L(s_t+1)), ``global_features``
    [N, global_dim] (window ending at s_t+1), ``final_local_features``,
    ``final_global_features`` (rows valid where done), ``physics_reset`` [N],
  - ``ref_clip``, ``ref_time``, ``episode_step`` [N] of the current state, and with
    ``return_state=True`` (attribute) ``q`` [N, nq], ``qd`` [N, nv], ``body_pos``,
    ``ref_body_pos`` [N, nbody, 3] (without it, [N, 0] arrays),
  - ``step_count`` [N] (the session's step counter, the same in every row).
The reward is the server's pose-tracking reward r^G. The session's spec (a rollout.v1
SessionSpec message) is ``env.session_spec``; ``env.spec`` is Gymnasium's (None).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from py_client.client import RolloutClient, Session, StepResult, pb
from py_client.multi_session import MultiSession


def _per_env(a: np.ndarray, n: int) -> np.ndarray:
    """`a`, or an [n, 0] array where the server sent nothing (one entry per env either way)."""
    return a if a.ndim and a.shape[0] == n else np.zeros((n, 0), a.dtype)


#: Outputs that ``step`` returns itself rather than in ``info``.
_RETURNED = ("observation", "reward", "terminated", "truncated")
#: ``info`` keys that Gymnasium names differently from the output.
_INFO_KEYS = {"final_observation": "final_obs"}


def _info(r: StepResult, n: int, copy: bool) -> dict:
    """``info`` of result `r`: every output but those returned (one entry per env each), the
    ``_final_obs`` mask after ``final_obs``, and ``step_count``."""
    info = {}
    for name, a in r.arrays.items():
        if name in _RETURNED:
            continue
        key = _INFO_KEYS.get(name, name)
        info[key] = _per_env(a, n)
        if key == "final_obs":
            info["_final_obs"] = r.terminated | r.truncated
    info["step_count"] = np.full(n, r.step_count, np.int64)
    return {k: np.array(v) for k, v in info.items()} if copy else info


class ReferenceAction:
    """The action that sets every PD target to the next reference frame's joint position:

        a_ref = clip((q_ref - target_mid) / target_half, -1, 1)   per action column j,

    with q_ref the observation column ``ref1_q_<name_j>`` and target_mid/half from the spec
    (PD target = mid + a * half). Built from a SessionSpec; ``None`` from ``build`` if the
    observation holds no reference frame (``reference_frames_in_obs`` = 0)."""

    def __init__(self, columns: np.ndarray, mid: np.ndarray, half: np.ndarray):
        self.columns, self.mid, self.half = columns, mid, half

    @classmethod
    def build(cls, spec) -> ReferenceAction | None:
        names = {n: i for i, n in enumerate(spec.observation.column_names)}
        cols = [names.get(f"ref1_q_{a}") for a in spec.action.column_names]
        if not cols or any(c is None for c in cols) or not spec.action_target_half:
            return None
        mid = np.asarray(spec.action_target_mid, np.float32)
        half = np.asarray(spec.action_target_half, np.float32)
        return cls(np.asarray(cols), mid, half)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """a_ref [N, act_dim] for raw observations [N, obs_dim]."""
        return np.clip((obs[:, self.columns] - self.mid) / self.half, -1.0, 1.0)


class RolloutVecEnv(VectorEnv):
    """Vector env of `config.num_envs` humanoids on the server behind `client`."""

    def __init__(
        self,
        client: RolloutClient | Sequence[RolloutClient],
        config,
        autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP,
        writable: bool = True,
        replace: Callable[[int], RolloutClient] | None = None,
        groups: int = 1,
    ):
        """`config`: a rollout.v1 SessionConfig message (its `autoreset` is set from
        `autoreset_mode`); `writable`: return copies (True) or read-only zero-copy views.

        `client` may be a list of clients of several servers: the envs are then split across
        them (``py_client.multi_session.MultiSession``; a list of one is the plain session),
        and `replace` (server index → client of a new server) replaces a server that dies.

        `groups` > 1 splits the envs into that many contiguous pipeline groups, each its own
        session (per server), which ``step_group_async`` steps one at a time; the episodes
        are the same as with one group (each env's stream follows its global index)."""
        modes = {
            AutoresetMode.SAME_STEP: pb.AUTORESET_SAME_STEP,
            AutoresetMode.NEXT_STEP: pb.AUTORESET_NEXT_STEP,
        }
        if autoreset_mode not in modes:
            raise ValueError(
                f"RolloutVecEnv: autoreset_mode must be SAME_STEP or NEXT_STEP, "
                f"got {autoreset_mode}"
            )
        self.metadata = {"autoreset_mode": autoreset_mode}
        self.render_mode = None
        self.client = client if isinstance(client, RolloutClient) else client[0]
        self.config = config
        self.config.autoreset = modes[autoreset_mode]
        self.writable = writable
        self.closed = False
        # A list given is kept (not copied): MultiSession writes replaced servers into it.
        self.clients = [client] if isinstance(client, RolloutClient) else client
        if not isinstance(self.clients, list):
            self.clients = list(self.clients)
        self.replace = replace
        self.num_groups = int(groups)
        self.session: Session | MultiSession = self._create_session()
        #: (offset, count) of every pipeline group.
        self.groups = getattr(self.session, "groups", [(0, self.session.num_envs)])
        spec = self.session.spec
        #: The server's SessionSpec (Gymnasium's own ``spec`` attribute stays None).
        self.session_spec = spec
        self.num_envs = self.session.num_envs
        obs_dim, act_dim = self.session.obs_dim, self.session.act_dim
        low = np.asarray(spec.action_low, np.float32) if spec.action_low else -np.ones(act_dim)
        high = np.asarray(spec.action_high, np.float32) if spec.action_high else np.ones(act_dim)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.control_dt = float(spec.control_dt)
        self.local_dim = self.session.local_dim
        self.global_dim = self.session.global_dim
        self.clip_names = list(spec.clip_names)
        self.clip_durations = list(spec.clip_durations)
        self.body_names = list(spec.body_names)
        #: Ask the server for q, qd, body_pos and ref_body_pos with every reset and step.
        self.return_state = False

    def _create_session(self) -> Session | MultiSession:
        if len(self.clients) == 1 and self.num_groups == 1:
            return self.clients[0].create_session(self.config)
        return MultiSession(self.clients, self.config, replace=self.replace, groups=self.num_groups)

    def __repr__(self) -> str:
        dataset = self.config.dataset or "default"
        mode = self.metadata["autoreset_mode"].name
        return (
            f"RolloutVecEnv(num_envs={self.num_envs}, dataset={dataset!r}, "
            f"session={self.session.id!r}, autoreset_mode={mode})"
        )

    def _out(self, a: np.ndarray) -> np.ndarray:
        return np.array(a) if self.writable else a

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every env (or ``options['env_ids']``); returns (obs, info).

        With `seed`, the session is replaced by a new one with ``SessionConfig.seed = seed``
        and every env reset: the same seed gives the same observations (and episodes)."""
        env_ids = (options or {}).get("env_ids")
        if seed is not None:
            if env_ids is not None:
                raise ValueError("RolloutVecEnv.reset: a seed resets every env, not env_ids")
            if not 0 <= int(seed) < 2**64:
                raise ValueError(f"RolloutVecEnv.reset: seed must be in [0, 2^64), got {seed}")
            self.config.seed = int(seed)
            old, self.session = self.session, self._create_session()
            old.close()
            self.session_spec = self.session.spec
        r = self.session.reset(env_ids, return_state=self.return_state)
        return self._out(r.observation), _info(r, self.num_envs, self.writable)

    def step(self, actions: np.ndarray):
        """Step all envs with `actions` [N, act_dim] (clipped to the action bounds)."""
        a = np.clip(actions, self.single_action_space.low, self.single_action_space.high)
        r = self.session.step(a, return_state=self.return_state)
        return self._step_tuple(r, self.num_envs)

    def step_group_async(self, group: int, actions: np.ndarray) -> Callable[[], tuple]:
        """Step pipeline group `group` alone (`actions` [its count, act_dim]); returns the
        function that waits for its result, ``step``'s tuple for that group's envs."""
        a = np.clip(actions, self.single_action_space.low, self.single_action_space.high)
        n = self.groups[group][1]
        if isinstance(self.session, MultiSession):
            pending = self.session.step_group_async(group, a, return_state=self.return_state)
        else:
            pending = self.session.step_async(a, return_state=self.return_state)
        return lambda: self._step_tuple(pending(), n)

    def _step_tuple(self, r: StepResult, n: int) -> tuple:
        out = self._out
        info = _info(r, n, self.writable)
        return out(r.observation), out(r.reward), out(r.terminated), out(r.truncated), info

    def render(self) -> None:
        """Nothing to render here (``render_mode`` is None): evaluate.py renders rollouts."""
        return None

    def sample_reference(self, n: int, seed: int = 0, local_only: bool = False):
        """Reference (local pairs [n, 2, local_dim], global windows [n, global_dim] or None
        with `local_only`)."""
        return self.session.sample_reference(n, seed, local_only)

    def sample_reference_async(self, n: int, seed: int = 0, local_only: bool = False):
        """:meth:`sample_reference` sent now; returns a function that waits for the result."""
        return self.session.sample_reference_async(n, seed, local_only)

    def close(self, **kwargs) -> None:
        if not self.closed and hasattr(self, "session"):
            self.session.close()
        self.closed = True
