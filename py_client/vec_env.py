"""A Gymnasium vector env over one rollout session (all envs stepped by one RPC).

``RolloutVecEnv(client, config)`` creates the session and follows Gymnasium's VectorEnv API
with SAME_STEP autoreset, which is what the server does: an env that ends returns its reward,
terminated/truncated flags and TRUE final observation in the same step, and its row of the
returned observation is already the first observation of the next episode.

    obs, info = env.reset(seed=None)
    obs, reward, terminated, truncated, info = env.step(actions)   # actions [N, act_dim]

``info`` (NumPy arrays, zero-copy views of the response, shaped per env):
  - ``final_obs`` [N, obs_dim] and its mask ``_final_obs`` [N] (rows valid where done),
  - ``pose_error``, ``global_error`` [N] in metres, ``reward_components`` [N, C],
  - ``local_features`` [N, 2, local_dim] (Phi_L(s_t), Phi_L(s_t+1)), ``global_features``
    [N, global_dim] (window ending at s_t+1), ``final_local_features``,
    ``final_global_features`` (rows valid where done), ``physics_reset`` [N],
  - ``ref_clip``, ``ref_time``, ``episode_step`` [N] of the current state, and with
    ``return_state=True`` (attribute) ``q``, ``body_pos``, ``ref_body_pos`` (else empty).
The reward is the server's pose-tracking reward r^G.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from py_client.client import RolloutClient, Session, StepResult


def _info(r: StepResult) -> dict:
    done = r.terminated | r.truncated
    return {
        "final_obs": r.final_observation,
        "_final_obs": done,
        "pose_error": r.pose_error,
        "global_error": r.global_error,
        "reward_components": r.reward_components,
        "local_features": r.local_features,
        "global_features": r.global_features,
        "final_local_features": r.final_local_features,
        "final_global_features": r.final_global_features,
        "physics_reset": r.physics_reset,
        "step_count": r.step_count,
        "ref_clip": r.ref_clip,
        "ref_time": r.ref_time,
        "episode_step": r.episode_step,
        "q": r.q,
        "body_pos": r.body_pos,
        "ref_body_pos": r.ref_body_pos,
    }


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

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, client: RolloutClient, config):
        """`config`: a rollout.v1 SessionConfig message."""
        self.client = client
        self.config = config
        self.session: Session = client.create_session(config)
        spec = self.session.spec
        self.spec = spec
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
        #: Ask the server for q, body_pos and ref_body_pos with every reset and step.
        self.return_state = False
        self.closed = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every env (or ``options['env_ids']``); returns (obs, info).

        The session's seed is fixed at creation: a `seed` here is rejected rather than
        silently ignored (create a new env with SessionConfig.seed instead)."""
        if seed is not None:
            raise ValueError("RolloutVecEnv: seed the session through SessionConfig.seed")
        env_ids = (options or {}).get("env_ids")
        r = self.session.reset(env_ids, return_state=self.return_state)
        return r.observation, _info(r)

    def step(self, actions: np.ndarray):
        """Step all envs with `actions` [N, act_dim] (clipped to the action bounds)."""
        a = np.clip(actions, self.single_action_space.low, self.single_action_space.high)
        r = self.session.step(a, return_state=self.return_state)
        return r.observation, r.reward, r.terminated, r.truncated, _info(r)

    def sample_reference(self, n: int, seed: int = 0, local_only: bool = False):
        """Reference (local pairs [n, 2, local_dim], global windows [n, global_dim] or None
        with `local_only`)."""
        return self.session.sample_reference(n, seed, local_only)

    def sample_reference_async(self, n: int, seed: int = 0, local_only: bool = False):
        """:meth:`sample_reference` sent now; returns a function that waits for the result."""
        return self.session.sample_reference_async(n, seed, local_only)

    def close(self, **kwargs) -> None:
        if not self.closed:
            self.session.close()
            self.closed = True
