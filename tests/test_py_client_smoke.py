"""Training through the REAL rollout server (target/release/server): client, vector env and
server process against the service, a short run of each algorithm in which the evaluation
pose error falls, exact resume from a checkpoint, and the evaluation/plot tools.

Budget: the whole file runs in about 3 minutes on the project's 2-core machine (sizes
below). Nothing here skips: an unbuilt server FAILS with the command that builds it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from py_client import checkpoint as ckpt
from py_client.client import RolloutClient
from py_client.server_process import DEFAULT_BINARY, ServerProcess

REPO = Path(__file__).resolve().parent.parent

#: Smoke-run sizes: small enough for ~40 s per algorithm on 2 cores, large enough to learn.
SMOKE = [
    "--num-envs",
    "32",
    "--ppo.steps_per_iter",
    "16",
    "--ppo.minibatches",
    "2",
    "--disc.minibatch_size",
    "256",
    "--eval_envs",
    "8",
    "--eval_steps",
    "30",
    "--checkpoint_every",
    "100",
    "--progress",
    "false",
    "--torch_threads",
    "1",
]


@pytest.fixture(scope="module")
def server():
    if not DEFAULT_BINARY.is_file():
        pytest.fail(
            f"{DEFAULT_BINARY} not found: build it with `cargo build --release --workspace` "
            "(or `make build`)",
            pytrace=False,
        )
    with ServerProcess(DEFAULT_BINARY) as proc:
        yield proc.address


def _train(args: list[str]) -> dict:
    from py_client.train import main

    torch.set_num_threads(1)
    assert main(args) == 0
    run = Path(args[args.index("--run-dir") + 1])

    def lines(name):
        path = run / name
        return [json.loads(x) for x in path.read_text().splitlines()] if path.is_file() else []

    return {"metrics": lines("metrics.jsonl"), "eval": lines("eval.jsonl")}


def test_vec_env_contract_on_the_real_server(server):
    from py_client.config import Config
    from py_client.learner_setup import session_config
    from py_client.vec_env import RolloutVecEnv

    cfg = Config()
    cfg.env.num_envs = 4
    cfg.env.episode_length = 5
    cfg.env.tracking_termination_m = 0.0  # zero actions drift off the clip within 5 steps
    client = RolloutClient(server)
    env = RolloutVecEnv(client, session_config(cfg, 123), writable=False)
    try:
        obs, info = env.reset()
        assert obs.shape == (4, env.single_observation_space.shape[0])
        assert not obs.flags.writeable  # a zero-copy view of the response bytes
        a = np.zeros((4, env.single_action_space.shape[0]), np.float32)
        for _ in range(5):
            obs, r, term, trunc, info = env.step(a)
            assert r.shape == (4,) and term.dtype == np.bool_
            assert info["local_features"].shape == (4, 2, env.local_dim)
            assert info["global_features"].shape == (4, env.global_dim)
        assert (trunc | term).all()  # episode_length 5
        done = trunc & ~term
        # the final observation is the pre-reset one, the observation the new episode's first
        assert not np.allclose(info["final_obs"][done], obs[done])
        local, glob = env.sample_reference(16, seed=5)
        assert local.shape == (16, 2, env.local_dim) and glob.shape == (16, env.global_dim)
        local2, _ = env.sample_reference(16, seed=5)
        np.testing.assert_array_equal(local, local2)
        # local_only: the same pairs, no windows; the asynchronous call gives the same
        local3, glob3 = env.sample_reference(16, seed=5, local_only=True)
        np.testing.assert_array_equal(local, local3)
        assert glob3 is None
        local4, glob4 = env.sample_reference_async(16, seed=5)()
        np.testing.assert_array_equal(local, local4)
        np.testing.assert_array_equal(glob, glob4)
    finally:
        env.close()
        client.close()


@pytest.mark.parametrize("algo", ["amp", "adaptive", "hier"])
def test_smoke_training_reduces_pose_error(server, tmp_path, algo):
    run = tmp_path / algo
    out = _train(
        ["--algo", algo, "--server", server, "--run-dir", str(run), "--iterations", "48"]
        + ["--eval_every", "24"]
        + SMOKE
    )
    evals = [e["eval/pose_error"] for e in out["eval"]]
    print(algo, "eval pose error", evals)
    # The session config as the server filled it in: its defaults where the config left 0.
    session = json.loads((run / "session_config.json").read_text())
    assert (session["control_hz"], session["substeps"], session["global_window"]) == (30.0, 4, 10)
    assert session["reward"]["pose"] == 0.5
    assert [e["iteration"] for e in out["eval"]] == [0, 24, 48]
    assert evals[-1] < 0.85 * evals[0], f"{algo}: eval pose error {evals} did not fall"
    m = out["metrics"][-1]
    for key in ("ppo/approx_kl", "disc/loss", "disc/accuracy", "perf/collect_s", "reward/task"):
        assert np.isfinite(m[key]), key
    if algo == "adaptive":
        assert 0.1 <= m["adaptive/alpha"] <= 0.9
    if algo == "hier":
        assert m["hier/w_local"] + m["hier/w_global"] == pytest.approx(1.0)
    assert (run / "config.yaml").is_file() and (run / "git.txt").is_file()
    assert list((run / "tb").glob("events.*"))
    assert ckpt.latest(run).name == "ckpt_000048.pt"


def test_resume_reproduces_the_next_iteration(server, tmp_path):
    common = ["--algo", "hier", "--server", server, "--iterations", "2"] + SMOKE
    common += ["--eval_every", "0", "--checkpoint_every", "1"]
    a = _train(common + ["--run-dir", str(tmp_path / "a")])
    b = _train(
        common
        + ["--run-dir", str(tmp_path / "b")]
        + ["--resume", str(ckpt.checkpoint_path(tmp_path / "a", 1))]
    )
    ma, mb = a["metrics"][-1], b["metrics"][-1]
    assert ma["iteration"] == mb["iteration"] == 2 and len(b["metrics"]) == 1
    for key, value in ma.items():
        if key.startswith("perf/"):
            continue  # timings
        assert mb[key] == value, f"{key}: resumed {mb[key]!r} != uninterrupted {value!r}"
    sa = ckpt.load(ckpt.checkpoint_path(tmp_path / "a", 2))
    sb = ckpt.load(ckpt.checkpoint_path(tmp_path / "b", 2))
    for part in ("actor", "critic"):
        for k, v in sa["ppo"][part].items():
            torch.testing.assert_close(sb["ppo"][part][k], v, rtol=0, atol=0)
    for k, v in sa["disc"].items():
        torch.testing.assert_close(sb["disc"][k], v, rtol=0, atol=0)


@pytest.fixture(scope="module")
def walk_server():
    """A server of the three-clip `walk` dataset (walk, stealthy walk, zombie walk)."""
    manifest = REPO / "datasets" / "walk.yaml"
    with ServerProcess(DEFAULT_BINARY, extra_args=["--dataset", str(manifest)]) as proc:
        yield proc.address


def test_resume_with_failure_weighted_clips_reproduces_the_next_iteration(walk_server, tmp_path):
    """On the three-clip `walk` dataset with env.clip_reweight: every checkpoint closes a
    window and re-weights the clips of the next session, and a resumed run must re-weight
    exactly as the uninterrupted one (clips/weight/* and everything else equal)."""
    common = ["--algo", "amp", "--server", walk_server, "--iterations", "3"] + SMOKE
    common += ["--eval_every", "0", "--checkpoint_every", "1", "--dataset", "walk"]
    common += ["--set", "env.clip_reweight=0.5"]
    a = _train(common + ["--run-dir", str(tmp_path / "a")])
    b = _train(
        common
        + ["--run-dir", str(tmp_path / "b")]
        + ["--resume", str(ckpt.checkpoint_path(tmp_path / "a", 2))]
    )
    first, ma, mb = a["metrics"][0], a["metrics"][-1], b["metrics"][-1]
    names = [k for k in first if k.startswith("clips/weight/")]
    assert len(names) == 3
    # The first session starts on the dataset's (equal) weights; later ones are re-weighted.
    assert [first[k] for k in names] == pytest.approx([1 / 3] * 3)
    assert [ma[k] for k in names] != pytest.approx([1 / 3] * 3)
    assert sum(ma[k] for k in names) == pytest.approx(1.0)
    assert ma["iteration"] == mb["iteration"] == 3 and len(b["metrics"]) == 1
    for key, value in ma.items():
        if key.startswith("perf/"):
            continue
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(mb[key]), key
            continue
        assert mb[key] == value, f"{key}: resumed {mb[key]!r} != uninterrupted {value!r}"


def test_evaluation_tiles_every_clip_and_is_deterministic(walk_server):
    """Three looping clips (1.27, 4.0 and 1.68 s), episodes of L = 12 steps = 0.4 s and
    eval_envs = 7: clip c gets max(ceil(D_c / L), round(7 / 3), 1) = 4, 10 and 5 episodes at
    t_i = i D_c / n_c, which start where planned (the server's ref_time at the first step);
    the same checkpoint evaluates to the same bytes twice; the summary is the mean over clips
    with the dataset's weights."""
    from py_client.config import Config
    from py_client.evaluate import run_evaluation
    from py_client.learner_setup import build_learner, session_config
    from py_client.vec_env import RolloutVecEnv

    cfg = Config()
    cfg.env.dataset, cfg.eval_envs, cfg.eval_steps = "walk", 7, 12
    client = RolloutClient(walk_server)
    env = RolloutVecEnv(client, session_config(cfg, 1, True))
    durations = list(env.clip_durations)
    learner = build_learner(cfg, env)
    env.close()
    res = run_evaluation(client, cfg, learner.ppo, learner.obs_norm)
    assert res.clip_of_env.tolist() == [0] * 4 + [1] * 10 + [2] * 5
    want = [i * durations[c] / n for c, n in enumerate((4, 10, 5)) for i in range(n)]
    np.testing.assert_allclose(res.start_times, want, rtol=1e-12)
    assert res.clip_weights == pytest.approx([1 / 3] * 3)
    assert not np.isnan(res.pose_error).any()  # looping clips: every step counts
    again = run_evaluation(client, cfg, learner.ppo, learner.obs_norm)
    np.testing.assert_array_equal(again.pose_error, res.pose_error)
    # Episodes that start at different phases of a clip see different errors.
    assert len(set(res.pose_error[-1, :4].tolist())) > 1
    # The summary weights each clip's mean by the dataset weights the server echoes.
    per_clip = np.array([row["pose_error"] for row in res.per_clip()])
    w = np.asarray(res.clip_weights, np.float64)
    expected = float((w * per_clip).sum() / w.sum())
    assert res.summary()["pose_error"] == pytest.approx(expected, rel=1e-12)


def test_evaluate_and_plot_tools(server, tmp_path):
    from py_client.evaluate import main as evaluate_main
    from py_client.gltf_export import read_glb
    from py_client.plot import main as plot_main

    run = tmp_path / "run"
    _train(
        ["--algo", "amp", "--server", server, "--run-dir", str(run), "--iterations", "2"]
        + ["--eval_every", "1"]
        + SMOKE
    )
    out = tmp_path / "eval"
    assert evaluate_main([str(run), "--server", server, "--out", str(out), "--steps", "20"]) == 0
    report = json.loads((out / "eval_report.json").read_text())
    assert 0 <= report["success_rate"] <= 1 and report["pose_error"] > 0
    assert report["per_clip"] and report["per_clip"][0]["clip"] != "(unidentified)"
    doc, _ = read_glb(out / "rollout.glb")
    assert len(doc["animations"][0]["channels"]) > 10
    assert (out / "rollout.gif").stat().st_size > 10_000
    png = tmp_path / "p.png"
    assert plot_main([str(run), "--out", str(png)]) == 0 and png.stat().st_size > 1000
    assert plot_main([str(run), "--source", "eval", "--out", str(png)]) == 0


def test_server_process_stops_its_server():
    proc = ServerProcess(DEFAULT_BINARY)
    address = proc.start()
    child = proc.proc
    client = RolloutClient(address)
    assert client.server_info().version
    client.close()
    proc.stop()
    assert child.poll() is not None
