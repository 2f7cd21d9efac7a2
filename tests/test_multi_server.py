"""Several rollout servers for one learner (issue #17 part 2): envs split across servers give
bit-identical rollouts and training metrics; a server killed mid-training is replaced and
training goes on; servers placed by Ray answer and are stopped.

Budget: about 60 s on the project's 2-core machine (the Ray test's local start-up is ~10 s).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from py_client.client import RolloutClient
from py_client.config import Config
from py_client.learner_setup import session_config
from py_client.multi_session import MultiSession, split_envs
from py_client.server_process import DEFAULT_BINARY, ServerProcess
from py_client.vec_env import RolloutVecEnv

REPO = Path(__file__).resolve().parent.parent

FIELDS = (
    "observation",
    "reward",
    "reward_components",
    "terminated",
    "truncated",
    "pose_error",
    "global_error",
    "local_features",
    "global_features",
    "final_observation",
    "final_local_features",
    "final_global_features",
    "physics_reset",
    "ref_clip",
    "ref_time",
    "episode_step",
)

SMALL = [
    "--num-envs",
    "16",
    "--ppo.steps_per_iter",
    "8",
    "--ppo.minibatches",
    "2",
    "--disc.minibatch_size",
    "64",
    "--eval_every",
    "0",
    "--env.server_threads",
    "1",
]


@pytest.fixture(scope="module")
def servers(two_servers):
    return two_servers


def _config(n: int, seed: int = 3):
    cfg = Config()
    cfg.env.num_envs = n
    cfg.env.episode_length = 6  # 20 steps cross three resets
    return session_config(cfg, seed)


def test_split_envs_blocks():
    assert split_envs(16, 2) == [(0, 8), (8, 8)]
    assert split_envs(16, 3) == [(0, 6), (6, 5), (11, 5)]
    with pytest.raises(ValueError):
        split_envs(1, 2)


def _rollout(clients, n: int, steps: int = 20) -> list[dict]:
    s = (
        MultiSession(clients, _config(n))
        if len(clients) > 1
        else clients[0].create_session(_config(n))
    )
    try:
        rng = np.random.default_rng(0)
        out = [s.reset()]
        for _ in range(steps):
            a = rng.uniform(-1, 1, (n, s.act_dim)).astype(np.float32)
            out.append(s.step(a))
        return [{f: np.array(getattr(r, f)) for f in FIELDS} for r in out]
    finally:
        s.close()


def test_split_rollouts_are_bit_identical(servers):
    a, b = (RolloutClient(x) for x in servers)
    try:
        one = _rollout([a], 16)
        two = _rollout([a, b], 16)
        three = _rollout([a, b, a], 16)  # uneven blocks 6 + 5 + 5, two on one server
    finally:
        a.close()
        b.close()
    assert sum(r["terminated"].sum() + r["truncated"].sum() for r in one) > 0
    for k, (x, y, z) in enumerate(zip(one, two, three, strict=True)):
        for f in FIELDS:
            np.testing.assert_array_equal(y[f], x[f], err_msg=f"step {k}: {f} (2 servers)")
            np.testing.assert_array_equal(z[f], x[f], err_msg=f"step {k}: {f} (3 blocks)")


def test_vec_env_over_two_servers(servers):
    clients = [RolloutClient(x) for x in servers]
    env = RolloutVecEnv(clients, _config(6))
    try:
        obs, info = env.reset()
        assert obs.shape == (6, env.single_observation_space.shape[0])
        assert env.session_spec.num_envs == 6
        obs, reward, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert reward.shape == term.shape == (6,) and info["final_obs"].shape == obs.shape
        local, glob = env.sample_reference(8, seed=5)
        assert local.shape[0] == 8 and glob.shape[0] == 8
        part, _ = env.reset(options={"env_ids": [1, 4]})
        assert part.shape == obs.shape
        a, _ = env.reset(seed=9)
        b, _ = env.reset(seed=9)
        np.testing.assert_array_equal(a, b)
    finally:
        env.close()
        for c in clients:
            c.close()


def _metrics(run: Path) -> list[dict]:
    return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]


def test_training_on_two_servers_matches_one(servers, tmp_path):
    from py_client.train import main

    torch.set_num_threads(1)
    common = ["--algo", "hier", "--iterations", "3", *SMALL]
    assert main([*common, "--server", servers[0], "--run-dir", str(tmp_path / "one")]) == 0
    both = ",".join(servers)
    assert main([*common, "--server", both, "--run-dir", str(tmp_path / "two")]) == 0
    one, two = _metrics(tmp_path / "one"), _metrics(tmp_path / "two")
    assert len(one) == len(two) == 3
    for m1, m2 in zip(one, two, strict=True):
        assert m2["perf/servers"] == 2
        for key, value in m1.items():
            if not key.startswith("perf/"):  # timings
                assert m2[key] == value, f"{key}: 2 servers {m2[key]!r} != 1 server {value!r}"


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            with open(task / "children") as f:
                out += [int(x) for x in f.read().split()]
        except FileNotFoundError:  # a thread that ended since the listing (overlap's collector)
            continue
    return sorted(out)


def _train_killing_a_server(run: Path, servers_args: list[str], kill) -> None:
    """Runs a 6-iteration train.py into `run` with `servers_args`, calls `kill(pid)` after its
    second iteration, and checks that training went on: every iteration logged, one server
    replaced, every metric finite."""
    cmd = [sys.executable, str(REPO / "py_client" / "train.py"), "--algo", "amp"]
    cmd += ["--iterations", "6", "--run-dir", str(run), *servers_args, *SMALL]
    cmd += ["--progress", "false"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        metrics = run / "metrics.jsonl"
        while not (metrics.is_file() and metrics.read_text().count("\n") >= 2):
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no iterations within 120 s"
            time.sleep(0.05)
        kill(proc.pid)
        out, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    m = _metrics(run)
    assert [x["iteration"] for x in m] == [1, 2, 3, 4, 5, 6]
    assert m[-1]["perf/servers_replaced"] == 1, [x["perf/servers_replaced"] for x in m]
    for x in m:
        for key, value in x.items():
            if isinstance(value, float):
                assert np.isfinite(value), f"iteration {x['iteration']}: {key} = {value}"


@pytest.mark.parametrize("block", [0, 1])
def test_a_killed_server_is_replaced_and_training_goes_on(tmp_path, block):
    def kill(pid: int) -> None:
        servers = [p for p in _children(pid) if "server" in Path(f"/proc/{p}/comm").read_text()]
        assert len(servers) == 2, servers
        # Started in block order; block 0's server also draws the reference samples.
        os.kill(servers[block], signal.SIGKILL)

    _train_killing_a_server(tmp_path / "fault", ["--env.local_servers", "2"], kill)


def test_a_server_dead_before_the_session_is_replaced():
    from py_client.rollout_cluster import LocalServers

    with LocalServers(2, DEFAULT_BINARY, threads=1) as pool:
        os.kill(pool.pids()[1], signal.SIGKILL)
        time.sleep(0.3)
        s = MultiSession(pool.clients, _config(4), replace=pool.replace)
        try:
            assert pool.replaced == 1
            assert s.reset().observation.shape[0] == 4
        finally:
            s.close()


def test_rollout_cluster_on_local_ray():
    pytest.importorskip("ray")
    from py_client.rollout_cluster import RolloutCluster

    with RolloutCluster(2, DEFAULT_BINARY, threads=1) as cluster:
        assert len(cluster.clients) == 2
        assert len({c.address for c in cluster.clients}) == 2
        for c in cluster.clients:
            assert c.server_info().models
        s = MultiSession(cluster.clients, _config(4), replace=cluster.replace)
        s.reset()
        first = s.step(np.zeros((4, s.act_dim), np.float32))
        os.kill(cluster.pids()[0], signal.SIGKILL)
        time.sleep(0.5)
        r = s.step(np.zeros((4, s.act_dim), np.float32))  # block 0's server is replaced
        assert cluster.replaced == 1 and s.replacements == 1
        assert r.truncated[:2].all() and not r.truncated[2:].any()
        np.testing.assert_array_equal(r.final_observation[:2], first.observation[:2])
        assert np.isfinite(r.observation).all()
        s.close()
        pids = cluster.pids()
    for pid in pids:  # stopped at exit
        assert (
            not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()
        )


def test_rollout_cluster_places_servers_on_the_nodes_of_a_cluster(monkeypatch):
    """Two Ray nodes of one CPU each (ray.cluster_utils.Cluster, on this machine): the two
    servers land on different nodes, are reached by node address, step as one session and
    a killed one is replaced."""
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    from py_client.rollout_cluster import RolloutCluster

    # Ray's files (and the "current cluster" address it records) in a directory of their
    # own, so that no other Ray program on this machine connects to this cluster later.
    ray_tmp = tempfile.mkdtemp(prefix="rt", dir="/tmp")  # short: Ray's socket paths
    monkeypatch.setenv("RAY_TMPDIR", ray_tmp)
    os.mkdir(f"{ray_tmp}/ray")  # Ray's temp dir under RAY_TMPDIR
    node = {"num_cpus": 1, "temp_dir": f"{ray_tmp}/ray", "object_store_memory": 80 * 1024 * 1024}
    cluster = Cluster(initialize_head=True, head_node_args={**node, "include_dashboard": False})
    try:
        cluster.add_node(**node)
        cluster.wait_for_nodes()
        with RolloutCluster(2, DEFAULT_BINARY, threads=1, ray_address=cluster.address) as rc:
            assert len(set(rc.node_ids())) == 2, "both servers on one node"
            s = MultiSession(rc.clients, _config(4), replace=rc.replace)
            try:
                s.reset()
                s.step(np.zeros((4, s.act_dim), np.float32))
                os.kill(rc.pids()[1], signal.SIGKILL)
                time.sleep(0.5)
                r = s.step(np.zeros((4, s.act_dim), np.float32))
                assert rc.replaced == 1 and r.truncated[2:].all() and not r.truncated[:2].any()
            finally:
                s.close()
    finally:
        cluster.shutdown()
        shutil.rmtree(ray_tmp, ignore_errors=True)


def test_given_servers_take_over_a_dead_ones_envs_until_none_is_left():
    """Servers given by address cannot be restarted: a dead one's block moves to the next given
    server that answers; when none does, the error says so."""
    from py_client.cli import ServerUnavailable
    from py_client.learner_setup import Servers

    with (
        ServerProcess(DEFAULT_BINARY, threads=1) as a,
        ServerProcess(DEFAULT_BINARY, threads=1) as b,
    ):
        servers = Servers([RolloutClient(a.address), RolloutClient(b.address)])
        s = MultiSession(servers.clients, _config(4), replace=servers.replace)
        zeros = np.zeros((4, s.act_dim), np.float32)
        try:
            s.reset()
            first = s.step(zeros)
            os.kill(b.proc.pid, signal.SIGKILL)
            time.sleep(0.3)
            r = s.step(zeros)
            assert servers.replaced == 1 and servers.clients[1] is servers.clients[0]
            assert r.truncated[2:].all() and not r.truncated[:2].any()
            np.testing.assert_array_equal(r.final_observation[2:], first.observation[2:])
            r = s.step(zeros)  # both blocks now on server a
            assert not r.truncated[2:].any() and np.isfinite(r.observation).all()
            os.kill(a.proc.pid, signal.SIGKILL)
            time.sleep(0.3)
            with pytest.raises(ServerUnavailable, match="no other given server answers"):
                s.step(zeros)
        finally:
            s.close()
            servers.close()


def test_training_on_given_servers_goes_on_when_one_dies(tmp_path):
    with (
        ServerProcess(DEFAULT_BINARY, threads=1) as a,
        ServerProcess(DEFAULT_BINARY, threads=1) as b,
    ):
        given = ["--server", f"{a.address},{b.address}"]
        _train_killing_a_server(
            tmp_path / "given", given, lambda _: os.kill(b.proc.pid, signal.SIGKILL)
        )
