"""The command-line tools as a user meets them: `--resume` continues the run it is given,
wherever it runs from; a user's mistake ends in one line and exit status 2, not a traceback;
an unreachable server is said within seconds; `--help` of the tools; the README's
`cargo run -p server` command; no progress-bar flood in a log.

Budget: about 60 s on the project's 2-core machine (short train.py runs as subprocesses).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from py_client.server_process import DEFAULT_BINARY, ServerProcess

REPO = Path(__file__).resolve().parent.parent

PY = sys.executable
TRAIN = REPO / "py_client" / "train.py"
TINY = [
    "--num-envs",
    "8",
    "--ppo.steps_per_iter",
    "4",
    "--ppo.minibatches",
    "1",
    "--disc.minibatch_size",
    "32",
    "--eval_every",
    "0",
    "--checkpoint_every",
    "1",
    "--progress",
    "false",
    "--torch_threads",
    "1",
]


@pytest.fixture(scope="module")
def server():
    if not DEFAULT_BINARY.is_file():
        pytest.fail(f"{DEFAULT_BINARY} not found: build it with `make build`", pytrace=False)
    with ServerProcess(DEFAULT_BINARY) as proc:
        yield proc.address


def _run(args: list, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def _train(server: str, cwd: Path, *args) -> subprocess.CompletedProcess:
    return _run([PY, TRAIN, "--server", server, *TINY, *args], cwd)


def _iterations(run: Path) -> list[int]:
    return [json.loads(x)["iteration"] for x in (run / "metrics.jsonl").read_text().splitlines()]


def _one_line_error(out: subprocess.CompletedProcess, tool: str, *needles: str) -> None:
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr, out.stderr
    lines = [x for x in out.stderr.splitlines() if x.startswith(f"{tool}: error:")]
    assert len(lines) == 1, out.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


# --------------------------------------------------------------------------------------------
# --resume continues the run it is given
# --------------------------------------------------------------------------------------------


def test_resume_continues_the_given_run_from_anywhere_and_refuses_another_runs_folder(
    server, tmp_path
):
    original = tmp_path / "runs" / "main"
    started = _train(
        server, tmp_path, "--algo", "amp", "--iterations", "1", "--run-dir", "runs/main"
    )
    assert started.returncode == 0, started.stderr[-2000:]
    stored = json.loads(started.stdout.splitlines()[-1])["run_dir"]
    assert Path(stored) == original.resolve()  # absolute, not relative to the working dir
    # A copy, resumed from a third directory: the copy continues, the original does not.
    copy = tmp_path / "moved" / "copy"
    shutil.copytree(original, copy)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = _train(server, elsewhere, "--resume", copy, "--iterations", "2")
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"run directory: {copy.resolve()}" in out.stderr
    assert _iterations(copy) == [1, 2] and _iterations(original) == [1]
    assert not (elsewhere / "runs").exists()
    # A relative path, from the copy's parent directory; a checkpoint file works too.
    out = _train(
        server, copy.parent, "--resume", "copy/checkpoints/ckpt_000002.pt", "--iterations", "3"
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert _iterations(copy) == [1, 2, 3] and _iterations(original) == [1]
    # --run-dir naming a folder that holds another run: refused, nothing written.
    before = (copy / "metrics.jsonl").read_text()
    out = _train(server, elsewhere, "--resume", original, "--iterations", "2", "--run-dir", copy)
    _one_line_error(out, "train.py", "already holds another run", str(copy))
    assert (copy / "metrics.jsonl").read_text() == before
    # --run-dir naming an empty folder: the run continues there (a branch of the original).
    branch = tmp_path / "branch"
    out = _train(server, elsewhere, "--resume", original, "--iterations", "2", "--run-dir", branch)
    assert out.returncode == 0, out.stderr[-2000:]
    assert _iterations(branch) == [2] and _iterations(original) == [1]


# --------------------------------------------------------------------------------------------
# Mistakes end in one line
# --------------------------------------------------------------------------------------------


def test_an_unreachable_server_is_said_within_seconds(tmp_path):
    runs = REPO / "runs"
    before = set(runs.iterdir()) if runs.is_dir() else set()
    t0 = time.monotonic()
    out = _run([PY, TRAIN, "--server", "127.0.0.1:9", "--iterations", "1"], tmp_path, 60)
    assert time.monotonic() - t0 < 25
    _one_line_error(out, "train.py", "no rollout server answering at 127.0.0.1:9")
    # Nothing is written for a run that could not start.
    after = set(runs.iterdir()) if runs.is_dir() else set()
    assert after == before, sorted(after - before)


def test_config_mistakes_are_one_line(tmp_path):
    out = _run([PY, TRAIN, "--set", "ppo.gamma=abc", "--iterations", "1"], tmp_path, 60)
    _one_line_error(out, "train.py", "ppo.gamma")
    out = _run([PY, TRAIN, "--set", "ppo.nonsense=1"], tmp_path, 60)
    _one_line_error(out, "train.py", "unknown config field 'ppo.nonsense'")
    out = _run([PY, TRAIN, "--resume", tmp_path / "nothing"], tmp_path, 60)
    _one_line_error(out, "train.py", "nothing")


def test_plot_of_a_missing_or_empty_run_says_so(tmp_path):
    plot = REPO / "py_client" / "plot.py"
    out = _run([PY, plot, "/nonexistent/run"], tmp_path, 60)
    assert out.returncode == 2 and "run directory /nonexistent/run does not exist" in out.stderr
    (tmp_path / "empty").mkdir()
    out = _run([PY, plot, tmp_path / "empty"], tmp_path, 60)
    assert out.returncode == 2 and "is not a run directory" in out.stderr
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.jsonl").write_text(json.dumps({"iteration": 1, "x": 1.0}) + "\n")
    out = _run([PY, plot, run], tmp_path, 60)
    _one_line_error(out, "plot.py", "'tracking/pose_error'", "--metric")


# --------------------------------------------------------------------------------------------
# Help and the README's commands
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "tool, needles",
    [
        ("sim-inspect", ("dynamics", "rollout", '"mass_matrix"', '"record_every"', "example")),
        ("motion-inspect", ("features", "metrics", "clip DATASET", '"pose_error"', "example")),
        ("retarget", ("--skeleton", "--map", "OUT.npz", "keypoint_mpjpe_m", "example")),
        ("export-clip", ("IN.npz", "OUT.glb", "policy_pelvis", "OUT.bvh", "example")),
    ],
)
def test_tool_help_explains_inputs_and_outputs_and_exits_0(tool, needles, tmp_path):
    for flag in ("--help", "-h"):
        out = _run([REPO / "target" / "release" / tool, flag], tmp_path, 30)
        assert out.returncode == 0, out.stderr
        for needle in needles:
            assert needle in out.stdout, (tool, needle)


@pytest.mark.parametrize("script", ["train.py", "evaluate.py", "plot.py", "study.py"])
def test_the_scripts_run_by_path_from_any_folder(script, tmp_path):
    """`python py_client/<script>`, as the README says, from a folder outside the checkout:
    the scripts import py_client as the installed package (make venv), no sys.path edit."""
    out = _run([PY, REPO / "py_client" / script, "--help"], tmp_path, 120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: {script}"), out.stdout[:200]


def test_cargo_run_p_server_runs_the_server(tmp_path):
    cargo = shutil.which("cargo")
    assert cargo, "cargo is not on PATH"
    out = _run([cargo, "run", "--release", "-q", "-p", "server", "--", "--help"], REPO, 600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "gRPC rollout server" in out.stdout and "--dataset" in out.stdout


def test_progress_bar_in_a_log_is_not_redrawn_every_iteration(server, tmp_path):
    args = [*TINY[:-4], "--torch_threads", "1", "--progress", "true"]
    args += ["--algo", "amp", "--iterations", "6"]
    out = _run([PY, TRAIN, "--server", server, *args, "--run-dir", tmp_path / "r"], tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    bar = out.stderr.replace("\r", "\n").splitlines()
    redraws = [x for x in bar if x.startswith("amp:")]
    assert 1 <= len(redraws) <= 3, redraws  # start and end, not 6 redraws


def test_evaluate_refuses_a_negative_count(tmp_path):
    evaluate = REPO / "py_client" / "evaluate.py"
    out = _run([PY, evaluate, tmp_path / "run", "--envs", "-3"], tmp_path, 60)
    _one_line_error(out, "evaluate.py", "--envs must be a count >= 1", "-3")
    out = _run([PY, evaluate, tmp_path / "no_such_run"], tmp_path, 60)
    _one_line_error(out, "evaluate.py", "no_such_run")


def test_evaluations_log_every_clip_and_plot_draws_them(tmp_path):
    run = tmp_path / "walk"
    args = ["--algo", "amp", "--dataset", "walk", "--iterations", "1", "--eval_every", "1"]
    args += ["--eval_envs", "3", "--eval_steps", "5", "--run-dir", run]
    out = _run([PY, TRAIN, *TINY, *args], tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = [json.loads(x) for x in (run / "eval.jsonl").read_text().splitlines()]
    clips = ("humanoid3d_walk", "humanoid3d_stealthy_walk", "humanoid3d_zombie_walk")
    for row in rows:
        for clip in clips:
            assert 0 < row[f"eval/clips/pose_error/{clip}"] < 2, (clip, row)
    plot = REPO / "py_client" / "plot.py"
    out = _run([PY, plot, run, "--source", "eval", "--out", tmp_path / "p.png"], tmp_path, 120)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "p.png").stat().st_size > 5_000


def test_a_tool_started_by_the_study_runner_ends_with_it(tmp_path):
    """die_with_parent_env: the child sets PR_SET_PDEATHSIG itself (no preexec_fn in the
    threaded runner); killing the parent outright ends the child."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    pid_file = tmp_path / "child.pid"
    child = (
        "import os, sys, time; from py_client.server_process import die_with_parent_from_env; "
        f"die_with_parent_from_env(); open({str(pid_file)!r}, 'w').write(str(os.getpid())); "
        "time.sleep(60)"
    )
    parent = (
        "import subprocess, sys, time; from py_client.server_process import die_with_parent_env; "
        f"subprocess.Popen([sys.executable, '-c', {child!r}], env=die_with_parent_env()); "
        "time.sleep(60)"
    )
    proc = subprocess.Popen([PY, "-c", parent], cwd=REPO)
    try:
        deadline = time.monotonic() + 30
        while not pid_file.is_file() or not pid_file.read_text():
            assert time.monotonic() < deadline, "the child did not start"
            time.sleep(0.05)
        child_pid = int(pid_file.read_text())
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + 10
        while True:
            try:
                status = Path(f"/proc/{child_pid}/status").read_text()
            except FileNotFoundError:
                break  # gone
            if "zombie" in status:
                break  # ended, not reaped yet
            assert time.monotonic() < deadline, "the child outlived its killed parent"
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
