"""RolloutVecEnv as Gymnasium's tools use it, on the real server: seeded resets, repr and
render, both autoreset modes (NEXT_STEP through the server's SessionConfig.autoreset), one
info entry per env, writable arrays, and Gymnasium's own vector wrappers (NormalizeObservation,
DictInfoToList, ClipReward, RecordEpisodeStatistics) around it.

Budget: about 15 s on the project's 2-core machine.
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import vector as wrappers

from py_client.client import RolloutClient
from py_client.config import Config
from py_client.learner_setup import session_config
from py_client.server_process import DEFAULT_BINARY, ServerProcess
from py_client.vec_env import RolloutVecEnv

REPO = Path(__file__).resolve().parent.parent

N = 4
EPISODE = 5


@pytest.fixture(scope="module")
def client():
    if not DEFAULT_BINARY.is_file():
        pytest.fail(f"{DEFAULT_BINARY} not found: build it with `make build`", pytrace=False)
    with ServerProcess(DEFAULT_BINARY) as proc:
        c = RolloutClient(proc.address)
        yield c
        c.close()


def _config(seed: int = 1):
    cfg = Config()
    cfg.env.num_envs = N
    cfg.env.episode_length = EPISODE
    cfg.env.tracking_termination_m = 0.0
    return session_config(cfg, seed)


def _make(client, **kwargs) -> RolloutVecEnv:
    return RolloutVecEnv(client, _config(), **kwargs)


def _zeros(env) -> np.ndarray:
    return np.zeros(env.action_space.shape, np.float32)


def test_reset_with_a_seed_is_deterministic(client):
    env = _make(client)
    try:
        a, _ = env.reset(seed=5)
        first_session = env.session.id
        b, _ = env.reset(seed=5)
        assert env.session.id != first_session  # a new session with that seed
        c, _ = env.reset(seed=6)
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)
        steps_a = [env.reset(seed=5)[0]] + [env.step(_zeros(env))[0] for _ in range(3)]
        steps_b = [env.reset(seed=5)[0]] + [env.step(_zeros(env))[0] for _ in range(3)]
        for x, y in zip(steps_a, steps_b, strict=True):
            np.testing.assert_array_equal(x, y)
        assert env.observation_space.contains(a)
        with pytest.raises(ValueError, match="every env"):
            env.reset(seed=1, options={"env_ids": [0]})
    finally:
        env.close()


def test_repr_print_render_and_gymnasium_spec(client):
    env = _make(client)
    try:
        assert env.spec is None  # Gymnasium's EnvSpec; the server's spec is session_spec
        assert env.session_spec.num_envs == N
        text = repr(env)
        assert "RolloutVecEnv(num_envs=4" in text and "SAME_STEP" in text
        assert str(env) == text
        env.reset(seed=0)
        assert env.render() is None
        wrapped = wrappers.RecordEpisodeStatistics(env)
        assert "RolloutVecEnv" in repr(wrapped)
    finally:
        env.close()


def test_info_has_one_entry_per_env_and_arrays_are_writable(client):
    env = _make(client)
    try:
        obs, info = env.reset(seed=0)
        obs, reward, term, trunc, info = env.step(_zeros(env))
        for key, value in info.items():
            assert isinstance(value, np.ndarray) and value.shape[0] == N, key
        assert info["q"].shape == (N, 0)  # return_state off
        for a in (obs, reward, term, trunc, *info.values()):
            assert a.flags.writeable
        obs[0, 0] = 123.0  # a copy: the env is unaffected
        env.return_state = True
        _, _, _, _, info = env.step(_zeros(env))
        assert info["q"].shape[0] == N and info["q"].shape[1] > 7
        assert info["body_pos"].shape == (N, len(env.body_names), 3)
        listed = wrappers.DictInfoToList(env)
        _, infos = listed.reset(seed=0)
        assert isinstance(infos, list) and len(infos) == N
        _, _, _, _, infos = listed.step(_zeros(env))
        assert len(infos) == N and np.shape(infos[0]["q"])[0] > 7
    finally:
        env.close()


def test_zero_copy_views_on_request(client):
    env = _make(client, writable=False)
    try:
        obs, _ = env.reset(seed=0)
        assert not obs.flags.writeable
    finally:
        env.close()


def test_next_step_autoreset_reports_the_end_then_starts_the_next_episode(client):
    same = _make(client)
    nxt = _make(client, autoreset_mode=AutoresetMode.NEXT_STEP)
    try:
        assert nxt.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        same.reset(seed=3)
        nxt.reset(seed=3)
        for _ in range(EPISODE - 1):
            same.step(_zeros(same))
            nxt.step(_zeros(nxt))
        obs_s, _, _, trunc_s, info_s = same.step(_zeros(same))
        obs_n, _, _, trunc_n, _ = nxt.step(_zeros(nxt))
        assert trunc_s.all() and trunc_n.all()
        np.testing.assert_array_equal(obs_n, info_s["final_obs"])  # the end, as an observation
        obs_n2, reward, term, trunc, _ = nxt.step(np.ones(nxt.action_space.shape, np.float32))
        np.testing.assert_array_equal(obs_n2, obs_s)  # the next episode's first observation
        assert (reward == 0).all() and not term.any() and not trunc.any()
    finally:
        same.close()
        nxt.close()


def test_gymnasium_wrappers_accept_the_env(client):
    # Gymnasium's observation wrappers refuse SAME_STEP (their own check) ...
    with pytest.raises(ValueError, match="NEXT_STEP"):
        env = _make(client)
        try:
            wrappers.NormalizeObservation(env)
        finally:
            env.close()
    # ... and accept NEXT_STEP.
    env = _make(client, autoreset_mode=AutoresetMode.NEXT_STEP)
    try:
        wrapped = wrappers.ClipReward(
            wrappers.RecordEpisodeStatistics(wrappers.NormalizeObservation(env)), 0.0, 0.5
        )
        obs, _ = wrapped.reset(seed=0)
        assert obs.shape == env.observation_space.shape
        episodes = 0
        for _ in range(2 * EPISODE + 2):
            obs, reward, term, trunc, info = wrapped.step(_zeros(env))
            assert np.isfinite(obs).all() and (reward >= 0).all() and (reward <= 0.5).all()
            if "episode" in info:
                episodes += int(info["_episode"].sum())
        assert episodes == 2 * N  # two whole episodes of every env, counted by Gymnasium
    finally:
        env.close()


def test_an_unknown_autoreset_mode_is_refused(client):
    with pytest.raises(ValueError, match="autoreset_mode"):
        _make(client, autoreset_mode=AutoresetMode.DISABLED)
    assert isinstance(gym.vector.AutoresetMode.SAME_STEP, AutoresetMode)


def test_the_client_library_does_not_import_torch():
    """A learner of another stack drives the server with requirements-client.txt alone."""
    import subprocess

    code = (
        "import sys; "
        "import py_client.client, py_client.vec_env, py_client.server_process, "
        "py_client.multi_session, py_client.rollout_cluster; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'mujoco')))"
    )
    # From outside the checkout: py_client is imported as the installed package.
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/"
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
    required = (REPO / "requirements-client.txt").read_text()
    assert "torch" not in required and "gymnasium==" in required and "grpcio==" in required


def test_the_stubs_come_from_the_build_step_only(tmp_path):
    """Importing the client never runs protoc; where the stubs are missing or older than the
    .proto, the error names the command that generates them (make stubs)."""
    import os

    from py_client.client import StubsMissing, check_stubs

    proto = tmp_path / "rollout.proto"
    proto.write_text("")
    gen = tmp_path / "_gen"
    with pytest.raises(StubsMissing, match=r"not generated .* run make stubs"):
        check_stubs(gen, proto)
    (gen / "rollout" / "v1").mkdir(parents=True)
    for name in ("rollout_pb2.py", "rollout_pb2_grpc.py"):
        (gen / "rollout" / "v1" / name).write_text("")
    os.utime(proto, (2e9, 2e9))  # edited after the stubs were made
    with pytest.raises(StubsMissing, match=r"older than .* run make stubs"):
        check_stubs(gen, proto)
    os.utime(proto, (1e9, 1e9))
    check_stubs(gen, proto)
    assert not (gen / "rollout" / "v1" / "rollout_pb2.py").read_text()  # not regenerated
