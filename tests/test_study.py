"""The study runner (py_client/study.py) and what it stands on: the statistics against an
independent computation, the study's datasets as the server loads them (clip counts,
durations, weights, and the reason of every clip left out, checked), and a smoke study of
2 configs x 1 seed x 2 iterations through local Ray that writes results.csv, the figures and
report.md, and resumes without re-running what finished.

Budget: about 3-4 minutes on the project's 2-core machine (Ray's start-up is ~10 s per
invocation; the dataset test retargets the CMU clips once, ~30 s).
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import require_shared_data

from py_client.server_process import DEFAULT_BINARY, ServerProcess
from py_client.stats import end_slope, first_reach, mean_ci, welch

REPO = Path(__file__).resolve().parent.parent

RETARGET = REPO / "target" / "release" / "retarget"


# --------------------------------------------------------------------------------------------
# Statistics, against an independent computation
# --------------------------------------------------------------------------------------------


def _t_cdf(x: float, df: float) -> float:
    """Student-t CDF by trapezoidal integration (NumPy only, no SciPy). With t = sqrt(df)
    tan(phi) the density (1 + t^2/df)^(-(df+1)/2) dt becomes cos(phi)^(df-1) dphi on
    (-pi/2, pi/2): bounded and smooth, so no tail is cut off."""
    full = np.linspace(-math.pi / 2, math.pi / 2, 400_001)
    part = np.linspace(-math.pi / 2, math.atan(x / math.sqrt(df)), 400_001)
    return float(
        np.trapezoid(np.cos(part) ** (df - 1), part) / np.trapezoid(np.cos(full) ** (df - 1), full)
    )


def _t_quantile(p: float, df: float) -> float:
    lo, hi = 0.0, 50.0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _t_cdf(mid, df) < p else (lo, mid)
    return (lo + hi) / 2


def test_mean_ci_matches_an_independent_t_interval():
    x = [0.071, 0.064, 0.089]
    ci = mean_ci(x)
    s = math.sqrt(sum((v - np.mean(x)) ** 2 for v in x) / 2)
    assert ci.mean == pytest.approx(np.mean(x))
    assert ci.half_width == pytest.approx(_t_quantile(0.975, 2) * s / math.sqrt(3), rel=1e-4)
    assert _t_quantile(0.975, 2) == pytest.approx(4.3027, abs=1e-3)  # the textbook table value
    assert mean_ci([0.05]).n == 1 and math.isnan(mean_ci([0.05]).half_width)
    assert mean_ci([0.05, math.nan, 0.07]).n == 2
    assert mean_ci([]).n == 0


def test_welch_matches_an_independent_computation():
    x = np.array([0.052, 0.061, 0.047])
    y = np.array([0.071, 0.064, 0.089, 0.080])
    r = welch(x, y)
    va, vb = x.var(ddof=1) / 3, y.var(ddof=1) / 4
    se = math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 3)
    t = (x.mean() - y.mean()) / se
    assert r.diff == pytest.approx(x.mean() - y.mean())
    assert r.df == pytest.approx(df)
    assert r.t == pytest.approx(t)
    assert r.p == pytest.approx(2 * (1 - _t_cdf(abs(t), df)), rel=1e-4)
    assert r.half_width == pytest.approx(_t_quantile(0.975, df) * se, rel=1e-4)
    # symmetric, and no test with one run on a side
    assert welch(y, x).p == pytest.approx(r.p) and welch(y, x).diff == pytest.approx(-r.diff)
    assert math.isnan(welch([0.1], y).p) and welch([0.1], y).diff == pytest.approx(0.1 - y.mean())


def test_first_reach_and_end_slope():
    steps = [0, 100, 200, 300, 400]
    assert first_reach(steps, [0.4, 0.2, 0.04, 0.06, 0.03], 0.05) == 200
    assert math.isnan(first_reach(steps, [0.4, 0.2, 0.1, 0.06, 0.07], 0.05))
    s = np.arange(0, 1001, 50.0)
    assert end_slope(s, 0.3 - 2e-4 * s) == pytest.approx(-2e-4)
    assert end_slope(s, np.where(s > 700, 0.1, 0.5 - 5e-4 * s), 0.25) == pytest.approx(0.0)


# --------------------------------------------------------------------------------------------
# The study's datasets
# --------------------------------------------------------------------------------------------


def _clip_seconds(path: Path) -> float:
    frames = json.loads(path.read_text())["Frames"]
    return sum(f[0] for f in frames[:-1])


def _expand(value: str, shared: Path) -> Path:
    return Path(value.replace("${SHARED_DATA}", str(shared)))


@pytest.fixture(scope="module")
def study_datasets(tmp_path_factory):
    from py_client.client import RolloutClient, pb

    shared = require_shared_data()
    names = ["general", "basic", "walk_eval"]
    args = []
    for n in names:
        args += ["--dataset", str(REPO / "datasets" / f"{n}.yaml")]
    with ServerProcess(DEFAULT_BINARY, extra_args=args) as proc:
        client = RolloutClient(proc.address)
        info = client.server_info()
        specs = {}
        for n in names:
            session = client.create_session(pb.SessionConfig(dataset=n, num_envs=1))
            specs[n] = session.spec
            session.close()
        client.close()
    return shared, list(info.datasets), specs


def test_study_datasets_load_with_their_clips_durations_and_weights(study_datasets):
    shared, served, specs = study_datasets
    assert served == ["general", "basic", "walk_eval"]
    counts = {n: len(s.clip_names) for n, s in specs.items()}
    assert counts == {"general": 31, "basic": 10, "walk_eval": 5}
    for name, spec in specs.items():
        manifest = yaml.safe_load((REPO / "datasets" / f"{name}.yaml").read_text())
        entries = manifest["clips"]
        assert len(entries) == len(spec.clip_names)
        w = np.array([e.get("weight", 1.0) for e in entries])
        np.testing.assert_allclose(spec.config.clip_weights, w / w.sum(), rtol=1e-9)
        for e, d in zip(entries, spec.clip_durations, strict=True):
            path = _expand(e["file"], shared)
            assert path.is_file(), path
            if path.suffix == ".txt":  # DeepMimic: the frames' durations add up
                assert d == pytest.approx(_clip_seconds(path), abs=0.05), path.name
            else:  # CMU at 120 Hz, resampled: frames / 120 within a frame or two
                assert 1.0 < d < 30.0, path.name
    # general: one seventh of the weight per motion category; the long walks a minority
    manifest = yaml.safe_load((REPO / "datasets" / "general.yaml").read_text())
    by_cat: dict[str, float] = {}
    long_share = 0.0
    total = sum(e["weight"] for e in manifest["clips"])
    for e in manifest["clips"]:
        by_cat[e["category"]] = by_cat.get(e["category"], 0.0) + e["weight"] / total
        if "/long/" in e["file"]:
            long_share += e["weight"] / total
    assert sorted(by_cat) == sorted(
        ["walk", "run", "jump", "dance", "strike", "acrobatics", "floor"]
    )
    np.testing.assert_allclose(list(by_cat.values()), 1 / 7, rtol=1e-4)
    assert long_share < 0.1
    # walk_eval's clips are in both training datasets
    for name in ("general", "basic"):
        assert set(specs["walk_eval"].clip_names) <= set(specs[name].clip_names)


def _retarget_report(entry: dict, shared: Path, tmp: Path, options: dict) -> dict:
    """The retarget CLI's report of a manifest entry, with the manifest's `retarget:` options
    (given to the CLI as a mapping file's [options])."""
    src = _expand(entry["file"], shared)
    cmd = [str(RETARGET), str(src), "--model", str(REPO / "models" / "amp_humanoid.xml")]
    if "skeleton" in entry:
        cmd += ["--skeleton", str(_expand(entry["skeleton"], shared))]
    if options:
        toml = {k: str(v).lower() if isinstance(v, bool) else v for k, v in options.items()}
        lines = [f"{k} = {v}" for k, v in toml.items()]
        map_file = tmp / "options.toml"
        map_file.write_text("[options]\n" + "\n".join(lines) + "\n")
        cmd += ["--map", str(map_file)]
    report = tmp / (src.stem + ".json")
    cmd += ["--out", str(tmp / (src.stem + ".npz")), "--report", str(report)]
    subprocess.run(cmd, check=True, capture_output=True)
    return json.loads(report.read_text())


def test_every_clip_left_out_of_general_has_a_reason_that_holds(study_datasets, tmp_path):
    """A duplicate's kept copy is in the dataset; a 'not clean' retarget really exceeds the
    manifest's limits, and every CMU clip kept really stays within them."""
    shared, _, specs = study_datasets
    manifest = yaml.safe_load((REPO / "datasets" / "general.yaml").read_text())
    kept = {e["file"] for e in manifest["clips"]}
    excluded = manifest["excluded"]
    # The reasons were measured with the retarget the dataset uses (its `retarget:` options).
    options = manifest.get("retarget", {})
    assert options == {"temporal": False}
    assert len(excluded) == 7
    for e in excluded:
        assert e["reason"].strip(), e
        assert _expand(e["file"], shared).is_file(), e["file"]
        assert e["file"] not in kept
        if "same capture" in e["reason"]:
            other = e["reason"].split(" as ")[1].split(",")[0]
            assert any(k.endswith(other) for k in kept), (other, e["file"])
        else:
            assert "not clean" in e["reason"]
            r = _retarget_report(e, shared, tmp_path, options)
            assert r["max_hinge_step_rad"] > 1.0 or r["keypoint_max_m"] > 0.30, (e["file"], r)
    for e in manifest["clips"]:
        if e["file"].endswith((".bvh", ".amc")):
            r = _retarget_report(e, shared, tmp_path, options)
            assert r["max_hinge_step_rad"] <= 1.0, (e["file"], r["max_hinge_step_rad"])
            assert r["keypoint_mpjpe_m"] <= 0.035 and r["keypoint_max_m"] <= 0.30, e["file"]
            assert r["joint_limit_violations"] == 0


# --------------------------------------------------------------------------------------------
# The runner through local Ray
# --------------------------------------------------------------------------------------------

SMOKE_COMMON = {
    "env.num_envs": 16,
    "ppo.steps_per_iter": 8,
    "ppo.minibatches": 2,
    "disc.minibatch_size": 64,
    "eval_every": 1,
    "eval_envs": 2,
    "eval_steps": 10,
    "checkpoint_every": 1,
    "progress": False,
    "torch_threads": 1,
}


def _smoke_spec(tmp: Path) -> Path:
    spec = {
        "name": "smoke",
        "seeds": [0],
        "iterations": 2,
        "eval_dataset": "walk",
        "threshold_m": 0.05,
        "common": SMOKE_COMMON,
        "configs": {
            "baseline": {"algo": "amp", "dataset": "walk", "paper": "Fig. 5a"},
            "alg1_fixed": {
                "algo": "adaptive",
                "dataset": "walk",
                "set": {"adaptive.rule": "normalized"},
            },
        },
        "reference": "baseline",
        "dataset_reference": {"walk": "baseline"},
    }
    path = tmp / "study.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def _study(spec: Path, root: Path, *args: str) -> str:
    """Runs study.py to its end; returns its standard output."""
    cmd = [sys.executable, str(REPO / "py_client" / "study.py"), "--spec", str(spec)]
    cmd += ["--root", str(root), *args]
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out.stdout


def test_smoke_study_through_ray_writes_results_and_resumes(tmp_path):
    spec = _smoke_spec(tmp_path)
    root = tmp_path / "studies"
    _study(spec, root)
    study = root / "smoke"
    rows = list(csv.DictReader(open(study / "results.csv")))
    assert sorted(r["config"] for r in rows) == ["alg1_fixed", "baseline"]
    for r in rows:
        assert int(r["samples"]) == 2 * 16 * 8 and int(r["iterations"]) == 2
        assert 0 < float(r["eval_pose_error_final"]) < 1
        assert 0 < float(r["own_pose_error_final"]) < 1
    assert rows[[r["config"] for r in rows].index("alg1_fixed")]["alpha_end"] != "nan"
    for fig in ("fig5.png", "fig7.png", "alpha.png"):
        assert (study / fig).stat().st_size > 5_000, fig
    report = (study / "report.md").read_text()
    assert "2 of 2 runs finished" in report and "alg1_fixed" in report
    # the per-clip table of the final checkpoints (evaluate.py), one row per clip of `walk`
    final = json.loads(
        (
            study / "runs" / "grid__baseline_s0" / "final_eval" / "walk" / "eval_report.json"
        ).read_text()
    )
    assert [c["clip"] for c in final["per_clip"]] == [
        "humanoid3d_walk",
        "humanoid3d_stealthy_walk",
        "humanoid3d_zombie_walk",
    ]
    assert "| humanoid3d_stealthy_walk | " in report
    done = {p: p.stat().st_mtime_ns for p in (study / "runs").glob("*/done.json")}
    metrics = {p: p.read_text() for p in (study / "runs").glob("*/metrics.jsonl")}
    assert len(done) == 2
    # A second invocation restores the Tune experiment and re-runs nothing.
    _study(spec, root)
    assert {p: p.stat().st_mtime_ns for p in done} == done
    assert {p: p.read_text() for p in metrics} == metrics
    for state in (study / "runs").glob("*/trial_state.json"):
        assert len(json.loads(state.read_text())["starts"]) == 1
    # --stop-by: a larger budget that would not fit before the deadline starts nothing.
    out = _study(spec, root, "--iterations", "4", "--stop-by", "+0")
    assert out.count("deferred: it needs about") >= 2 and "(--stop-by)" in out
    assert {p: p.stat().st_mtime_ns for p in done} == done
    # --publish: the report between the markers of docs/study.md, figures and CSV beside it
    from py_client.study_report import BEGIN, END, publish

    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "study.md").write_text(f"# Study\n\nhand-written\n\n{BEGIN}\nold\n{END}\n\nmore\n")
    publish(study, docs)
    text = (docs / "study.md").read_text()
    assert "hand-written" in text and "more" in text and "old" not in text
    assert "2 of 2 runs finished" in text and "](img/study_fig5.png)" in text
    assert (docs / "img" / "study_fig5.png").is_file()
    assert (docs / "study_results.csv").read_text() == (study / "results.csv").read_text()
    # The archive (in git) brings the finished runs back to a checkout without them.
    from py_client import study_archive

    archive = tmp_path / "archive"
    assert study_archive.archive(study, archive) == 2
    slim = (archive / "grid__baseline_s0" / "metrics.jsonl").read_text().splitlines()
    assert len(slim) == 2 and "tracking/pose_error" in json.loads(slim[0])
    fresh = tmp_path / "fresh"
    assert study_archive.restore(fresh, archive) == 2
    assert study_archive.restore(fresh, archive) == 0  # existing runs are left alone
    from py_client.study import Trial, run_trial

    over = {**SMOKE_COMMON, "eval_datasets": ["walk"]}
    trial = Trial("grid", "baseline", 0, "amp", "walk", 2, over)
    assert run_trial(trial, fresh, cpus=2)["skipped"] is True  # not run again


def test_a_trial_resumes_its_run_from_the_last_checkpoint(tmp_path):
    """An interrupted trial (a checkpoint, no done.json) continues with train.py --resume and
    ends with the whole budget; a start that died before any checkpoint starts afresh."""
    from py_client.study import Trial, run_trial, train_command

    common = {**SMOKE_COMMON, "eval_datasets": ["walk"]}
    trial = Trial("grid", "baseline", 0, "amp", "walk", 1, common)
    study = tmp_path / "s"
    first = run_trial(trial, study, cpus=2)
    assert first["iterations"] == 1
    run = study / "runs" / trial.name
    (run / "done.json").unlink()  # as if it had been stopped after its checkpoint
    longer = Trial("grid", "baseline", 0, "amp", "walk", 3, common)
    assert "--resume" in train_command(longer, run, 2)
    second = run_trial(longer, study, cpus=2)
    assert second["iterations"] == 3 and second["samples"] == 3 * 16 * 8
    starts = json.loads((run / "trial_state.json").read_text())["starts"]
    assert len(starts) == 2 and "--resume" in starts[1]["command"]
    iterations = [json.loads(x)["iteration"] for x in (run / "metrics.jsonl").open()]
    assert iterations == [1, 2, 3]
    # Finished: skipped. A larger budget continues it; another spec in its folder is refused.
    assert run_trial(longer, study, cpus=2)["skipped"] is True
    other = Trial("grid", "baseline", 0, "amp", "walk", 3, {**common, "ppo.gamma": 0.9})
    with pytest.raises(ValueError, match="another trial spec"):
        run_trial(other, study, cpus=2)
    shorter = Trial("grid", "baseline", 0, "amp", "walk", 2, common)
    with pytest.raises(ValueError, match="more than this study"):
        run_trial(shorter, study, cpus=2)


def test_stop_by_parses_and_defers_what_would_not_finish(tmp_path, monkeypatch):
    import datetime as dt

    from py_client.study import (
        STOP_BY_ENV,
        Trial,
        TrialDeferred,
        check_deadline,
        parse_stop_by,
    )

    now = dt.datetime(2026, 12, 23, 22, 30).timestamp()
    assert parse_stop_by("+90", now) == now + 5400
    assert parse_stop_by("23:45", now) == dt.datetime(2026, 12, 23, 23, 45).timestamp()
    assert parse_stop_by("01:00", now) == dt.datetime(2026, 12, 24, 1, 0).timestamp()
    assert parse_stop_by("2026-12-24T00:10", now) == dt.datetime(2026, 12, 24, 0, 10).timestamp()
    with pytest.raises(ValueError):
        parse_stop_by("soon", now)
    study = tmp_path / "s"
    trial = Trial("grid", "alg1", 0, "adaptive", "general", 1000)

    def finished(name, algo, dataset, iterations, wall_s, final_eval_s):
        run = study / "runs" / name
        run.mkdir(parents=True)
        row = {"algo": algo, "dataset": dataset, "iterations": iterations, "wall_s": wall_s}
        (run / "done.json").write_text(json.dumps({**row, "final_eval_seconds": final_eval_s}))

    monkeypatch.setenv(STOP_BY_ENV, repr(time.time() + 1000))
    check_deadline(trial, study, 0)  # no finished run to judge by: it starts
    finished("a", "amp", "general", 3000, 3000.0, 60.0)  # 1.0 s per iteration
    with pytest.raises(TrialDeferred, match="1000 iterations at 1.00 s"):
        check_deadline(trial, study, 0)  # 1.1 * (1000 + 60) s > 1000 s
    check_deadline(trial, study, 200)  # 1.1 * (800 + 60) s < 1000 s
    finished("b", "adaptive", "general", 1000, 500.0, 60.0)  # same algorithm and dataset
    check_deadline(trial, study, 0)  # 1.1 * (500 + 60) s
    monkeypatch.delenv(STOP_BY_ENV)
    finished("c", "adaptive", "general", 10, 1e6, 60.0)
    check_deadline(trial, study, 0)  # no --stop-by: never deferred


def test_the_study_runs_pilot_then_grid_seed_by_seed_then_ablations():
    from py_client.study import load_spec, trial_groups, trials_of

    spec = load_spec(REPO / "configs" / "study.yaml")
    trials = trials_of(spec)
    assert len(trials) == 2 + 7 * 3 + 2
    groups = trial_groups(trials)
    assert [g for g, _ in groups] == ["pilot", "grid_s0", "grid_s1", "grid_s2", "residual_off"]
    assert [t.iterations for t in groups[0][1]] == [3 * spec["iterations"]] * 2
    assert {t.dataset for t in groups[0][1]} == {"general", "basic"}
    assert all(len(g) == 7 for _, g in groups[1:4])
    for t in trials:
        assert t.overrides["eval_datasets"] == ["walk_eval"]
    fixed = [t for t in trials if t.config == "alg1_fixed"]
    assert all(t.overrides["adaptive.rule"] == "normalized" for t in fixed)
    off = groups[-1][1]
    assert [t.overrides["ppo.residual_actions"] for t in off] == [False, False]
    assert [t.seed for t in off] == [0, 1] and {t.config for t in off} == {"baseline_basic"}


def test_an_interrupted_study_stops_and_starts_no_later_group(tmp_path):
    """SIGINT during the first group (grid seed 0) ends the study: Tune stops that
    experiment, and the runner does not go on to seed 1's."""
    import signal

    spec_path = _smoke_spec(tmp_path)
    spec = yaml.safe_load(spec_path.read_text())
    spec.update(seeds=[0, 1], iterations=200)
    spec["configs"] = {"baseline": spec["configs"]["baseline"]}
    spec_path.write_text(yaml.safe_dump(spec))
    root = tmp_path / "studies"
    cmd = [sys.executable, str(REPO / "py_client" / "study.py"), "--spec", str(spec_path)]
    proc = subprocess.Popen(
        [*cmd, "--root", str(root)], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    first = root / "smoke" / "runs" / "grid__baseline_s0" / "metrics.jsonl"
    try:
        deadline = time.monotonic() + 300
        while not first.is_file() and time.monotonic() < deadline:
            assert proc.poll() is None, "the study ended before its first run started"
            time.sleep(0.5)
        assert first.is_file()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (root / "smoke" / "runs" / "grid__baseline_s0" / "done.json").exists()
    assert not (root / "smoke" / "runs" / "grid__baseline_s1").exists()
