"""Run the AMP study (configs/study.yaml) as Ray Tune trials, resumably, and write its report.

    python py_client/study.py [--spec configs/study.yaml] [--name NAME] [--address ADDR]
        [--phases pilot,grid,residual_off] [--configs baseline,alg1] [--seeds N]
        [--iterations N] [--set KEY=VALUE ...] [--cpus-per-trial N] [--stop-by WHEN]
        [--report-only] [--publish]

Each trial is one ``train.py`` run (its own server process, its own run directory under
``runs/study/<name>/runs/<phase>__<config>_s<seed>/``). The study resumes at two levels, so a
grid can be completed over several invocations, days apart:

- Ray Tune's experiments (``runs/study/<name>/tune/<group>_<hash>``: the pilot, the grid seed
  by seed, each ablation, run in that order) are restored with ``Tuner.restore`` when they
  exist (finished trials are not started again), and
- each trial resumes its own run from the run's last checkpoint (``train.py --resume``), or,
  when its run has finished (``done.json``), returns the recorded result at once.

Ray runs locally by default (``ray.init`` on this machine's cores, no dashboard); with
``--address`` it joins a cluster (every node needs this checkout, built, at the same path, and
``runs/study`` on a shared filesystem). A trial asks for ``--cpus-per-trial`` cores (default
2: on this 2-core machine one trial at a time); its server gets as many physics threads.

``--stop-by`` (a clock time ``HH:MM``, an ISO date-time, or ``+MINUTES``) starts no trial that
would not finish by then, judged from the seconds per iteration of the study's finished runs
(same algorithm and dataset where there are some), so a session with an end time stops between
trials instead of losing a trial's progress with its run directory.

Outputs in ``runs/study/<name>/``: ``spec.yaml`` (the study as run), ``results.csv`` (one row
per finished run), the figures (``fig5_*.png``, ``fig7.png``, ``pilot.png``, ``alpha.png``,
``residual.png``) and ``report.md`` (py_client/study_report.py). ``--publish`` also copies the
figures to docs/img/ and the report into docs/study.md (between its markers), and archives
the finished runs in ``results/study/<name>/`` (in git, without checkpoints;
py_client/study_archive.py), from which a fresh checkout restores them instead of running them
again.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml

from py_client.constants import REPO_ROOT

DEFAULT_SPEC = REPO_ROOT / "configs" / "study.yaml"
STUDY_ROOT = REPO_ROOT / "runs" / "study"
ARCHIVE_ROOT = REPO_ROOT / "results" / "study"


# --------------------------------------------------------------------------------------------
# The study's trials
# --------------------------------------------------------------------------------------------


@dataclass
class Trial:
    """One train.py run of the study."""

    phase: str  # pilot | grid | an ablation's name
    config: str  # the config's name in the spec
    seed: int
    algo: str
    dataset: str
    iterations: int
    overrides: dict = field(default_factory=dict)  # train.py --set KEY=VALUE

    @property
    def name(self) -> str:
        return f"{self.phase}__{self.config}_s{self.seed}"


def load_spec(path: Path) -> dict:
    """The study spec (configs/study.yaml's format), checked."""
    spec = yaml.safe_load(Path(path).read_text())
    if not isinstance(spec, dict):
        raise ValueError(f"{path}: a study spec must be a mapping")
    for key in ("name", "seeds", "iterations", "eval_dataset", "configs"):
        if key not in spec:
            raise ValueError(f"{path}: missing key {key!r}")
    for name, c in spec["configs"].items():
        if not isinstance(c, dict) or "algo" not in c or "dataset" not in c:
            raise ValueError(f"{path}: config {name!r} needs algo and dataset")
    for key in ("reference",):
        if spec.get(key) and spec[key] not in spec["configs"]:
            raise ValueError(f"{path}: {key} names unknown config {spec[key]!r}")
    for phase, a in (spec.get("ablations") or {}).items():
        if phase in ("pilot", "grid"):
            raise ValueError(f"{path}: an ablation may not be called {phase!r}")
        if a.get("config") not in spec["configs"]:
            raise ValueError(f"{path}: ablation {phase!r} names unknown config {a.get('config')!r}")
    return spec


def trials_of(spec: dict) -> list[Trial]:
    """Every trial, in running order: pilot, grid (seed by seed), ablations."""
    configs = spec["configs"]
    common = dict(spec.get("common") or {})
    common["eval_datasets"] = [spec["eval_dataset"]]

    def make(phase: str, name: str, seed: int, iterations: int, extra: dict | None) -> Trial:
        c = configs[name]
        overrides = {**common, **(c.get("set") or {}), **(extra or {})}
        return Trial(phase, name, int(seed), c["algo"], c["dataset"], int(iterations), overrides)

    out: list[Trial] = []
    pilot = spec.get("pilot") or {}
    for name in pilot.get("configs", []):
        for seed in pilot.get("seeds", [0]):
            out.append(make("pilot", name, seed, spec["iterations"] * pilot["budget_factor"], None))
    for seed in spec["seeds"]:
        for name in configs:
            out.append(make("grid", name, seed, spec["iterations"], None))
    for phase, a in (spec.get("ablations") or {}).items():
        for seed in a.get("seeds", spec["seeds"]):
            out.append(make(phase, a["config"], seed, spec["iterations"], a.get("set")))
    return out


def apply_cli(spec: dict, args: argparse.Namespace) -> dict:
    """The spec with the command line's restrictions and overrides applied."""
    spec = copy.deepcopy(spec)
    if args.name:
        spec["name"] = args.name
    if args.iterations:
        spec["iterations"] = args.iterations
    if args.seeds:
        spec["seeds"] = list(spec["seeds"])[: args.seeds]
        for a in (spec.get("ablations") or {}).values():
            a["seeds"] = [s for s in a.get("seeds", spec["seeds"]) if s in spec["seeds"]]
        if spec.get("pilot"):
            spec["pilot"]["seeds"] = list(spec["pilot"].get("seeds", [0]))[: args.seeds]
    if args.configs:
        keep = args.configs.split(",")
        unknown = [c for c in keep if c not in spec["configs"]]
        if unknown:
            raise SystemExit(f"--configs: unknown {unknown}; known: {list(spec['configs'])}")
        spec["configs"] = {k: v for k, v in spec["configs"].items() if k in keep}
        if spec.get("pilot"):
            spec["pilot"]["configs"] = [c for c in spec["pilot"]["configs"] if c in keep]
        spec["ablations"] = {
            k: v for k, v in (spec.get("ablations") or {}).items() if v["config"] in keep
        }
    if args.phases:
        phases = args.phases.split(",")
        known = ["pilot", "grid", *(spec.get("ablations") or {})]
        unknown = [p for p in phases if p not in known]
        if unknown:
            raise SystemExit(f"--phases: unknown {unknown}; known: {known}")
        if "pilot" not in phases:
            spec["pilot"] = {}
        if "grid" not in phases:
            spec["_skip_grid"] = True
        spec["ablations"] = {k: v for k, v in (spec.get("ablations") or {}).items() if k in phases}
    for item in args.set:
        key, _, value = item.partition("=")
        spec.setdefault("common", {})[key] = yaml.safe_load(value)
    return spec


def selected_trials(spec: dict) -> list[Trial]:
    trials = trials_of(spec)
    if spec.get("_skip_grid"):
        trials = [t for t in trials if t.phase != "grid"]
    return trials


# --------------------------------------------------------------------------------------------
# One trial: a resumable train.py run
# --------------------------------------------------------------------------------------------


def _set_args(overrides: dict) -> list[str]:
    out = []
    for key, value in overrides.items():
        out += ["--set", f"{key}={json.dumps(value)}"]
    return out


def train_command(trial: Trial, run_dir: Path, cpus: int) -> list[str]:
    """train.py's command line: a resume when the run has a checkpoint, else a fresh start."""
    from py_client import checkpoint as ckpt

    train = [sys.executable, str(REPO_ROOT / "py_client" / "train.py")]
    if ckpt.latest(run_dir) is not None:
        return [*train, "--resume", str(run_dir), "--iterations", str(trial.iterations)]
    overrides = {"env.server_threads": cpus, **trial.overrides}
    return [
        *train,
        "--algo",
        trial.algo,
        "--dataset",
        trial.dataset,
        "--seed",
        str(trial.seed),
        "--iterations",
        str(trial.iterations),
        "--run-dir",
        str(run_dir),
        *_set_args(overrides),
    ]


#: environment variable carrying --stop-by (epoch seconds) to the trials, in Ray's workers too
STOP_BY_ENV = "AMP_STUDY_STOP_BY"
#: seconds assumed for a trial's final evaluations when no finished run has measured them
FINAL_EVAL_SECONDS_DEFAULT = 120.0
#: a trial is started only if its estimate times this still ends before the deadline
ESTIMATE_MARGIN = 1.1


class TrialDeferred(RuntimeError):
    """A trial not started because it would not finish before --stop-by."""


def parse_stop_by(text: str, now: float | None = None) -> float:
    """--stop-by as epoch seconds: ``+MINUTES``, ``HH:MM`` (the next such local time) or an
    ISO date-time (local time unless it names a zone)."""
    import datetime as dt

    now = time.time() if now is None else now
    text = text.strip()
    if text.startswith("+"):
        return now + 60.0 * float(text[1:])
    if len(text) <= 5 and ":" in text:
        hours, minutes = (int(x) for x in text.split(":"))
        base = dt.datetime.fromtimestamp(now)
        when = base.replace(hour=hours, minute=minutes, second=0, microsecond=0)
        if when.timestamp() <= now:
            when += dt.timedelta(days=1)
        return when.timestamp()
    return dt.datetime.fromisoformat(text).timestamp()


def seconds_per_iteration(study_dir: Path, trial: Trial) -> tuple[float, float] | None:
    """(training seconds per iteration, final-evaluation seconds) measured on the study's
    finished runs: the median over runs of the same algorithm and dataset, else over all
    finished runs; None when no run has finished."""
    import statistics

    rows = []
    for done in (study_dir / "runs").glob("*/done.json"):
        r = json.loads(done.read_text())
        if r.get("iterations") and r.get("wall_s") == r.get("wall_s"):  # not NaN
            rows.append(r)
    if not rows:
        return None
    same = [r for r in rows if r.get("algo") == trial.algo and r.get("dataset") == trial.dataset]
    use = same or rows
    rate = statistics.median(r["wall_s"] / r["iterations"] for r in use)
    evals = [r["final_eval_seconds"] for r in use if "final_eval_seconds" in r]
    return rate, statistics.median(evals) if evals else FINAL_EVAL_SECONDS_DEFAULT


def check_deadline(trial: Trial, study_dir: Path, done_iterations: int) -> None:
    """Raise TrialDeferred when --stop-by is set and `trial` (with `done_iterations` already
    run) would not finish before it."""
    stop_by = os.environ.get(STOP_BY_ENV)
    if not stop_by:
        return
    measured = seconds_per_iteration(study_dir, trial)
    if measured is None:
        return  # nothing to judge by: start it
    rate, final_eval = measured
    need = ESTIMATE_MARGIN * (rate * max(trial.iterations - done_iterations, 0) + final_eval)
    left = float(stop_by) - time.time()
    if need > left:
        raise TrialDeferred(
            f"trial {trial.name} deferred: it needs about {need / 60:.0f} min "
            f"({trial.iterations - done_iterations} iterations at {rate:.2f} s + final "
            f"evaluations), and --stop-by is {max(left, 0) / 60:.0f} min away"
        )


def run_trial(trial: Trial, study_dir: Path, cpus: int, report=None) -> dict:
    """Run (or resume, or skip) one trial; returns its summary row (study_report.summarize).
    `report(dict)` is called with each new evaluation while train.py runs."""
    from py_client import checkpoint as ckpt
    from py_client.server_process import die_with_parent_env
    from py_client.study_report import read_jsonl, summarize_run

    run_dir = study_dir / "runs" / trial.name
    done = run_dir / "done.json"
    stored = run_dir / "trial.json"
    if stored.is_file():
        before = json.loads(stored.read_text())
        now = asdict(trial)
        if {k: v for k, v in before.items() if k != "iterations"} != {
            k: v for k, v in now.items() if k != "iterations"
        }:
            raise ValueError(
                f"{run_dir} holds a run of another trial spec ({before}); this study asks for "
                f"{now}: use another study --name, or remove that run directory"
            )
        if before["iterations"] > trial.iterations:
            raise ValueError(
                f"{run_dir} ran {before['iterations']} iterations, more than this study's "
                f"{trial.iterations}: use another study --name"
            )
    if done.is_file():
        result = json.loads(done.read_text())
        if result["iterations"] >= trial.iterations:
            if not (run_dir / "final_eval").is_dir():  # finished before final evaluations
                final_evaluations(trial, run_dir)
            return {**result, "skipped": True}
        check_deadline(trial, study_dir, result["iterations"])
        done.unlink()  # a larger budget: the finished run continues from its checkpoint
    if run_dir.exists() and ckpt.latest(run_dir) is None:
        shutil.rmtree(run_dir)  # a start that died before its first checkpoint: start again
    latest = ckpt.latest(run_dir) if run_dir.exists() else None
    check_deadline(trial, study_dir, checkpoint_iteration(latest) if latest else 0)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "trial.json").write_text(json.dumps(asdict(trial), indent=2))
    cmd = train_command(trial, run_dir, cpus)
    state_path = run_dir / "trial_state.json"
    state = json.loads(state_path.read_text()) if state_path.is_file() else {"starts": []}
    started = time.time()
    state["starts"].append({"time": time.strftime("%Y-%m-%dT%H:%M:%S"), "command": cmd})
    state_path.write_text(json.dumps(state, indent=2))
    seen = len(read_jsonl(run_dir / "eval.jsonl"))
    with open(run_dir / "train.log", "a") as log:
        proc = subprocess.Popen(
            cmd,
            cwd=REPO_ROOT,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=die_with_parent_env(),
        )
        try:
            while proc.poll() is None:
                time.sleep(2.0)
                rows = read_jsonl(run_dir / "eval.jsonl")
                for row in rows[seen:]:
                    if report is not None:
                        report({k.replace("/", "_"): v for k, v in row.items()})
                seen = max(seen, len(rows))
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(30)
    state["starts"][-1]["seconds"] = time.time() - started
    state["starts"][-1]["returncode"] = proc.returncode
    state_path.write_text(json.dumps(state, indent=2))
    if proc.returncode != 0:
        tail = (run_dir / "train.log").read_text().splitlines()[-15:]
        raise RuntimeError(
            f"trial {trial.name}: train.py exited with {proc.returncode}; "
            f"log {run_dir / 'train.log'}:\n" + "\n".join(tail)
        )
    eval_started = time.time()
    final_evaluations(trial, run_dir)
    summary = summarize_run(run_dir, trial_spec=asdict(trial))
    summary["trial_seconds"] = sum(s.get("seconds", 0.0) for s in state["starts"])
    summary["final_eval_seconds"] = time.time() - eval_started
    tmp = done.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(done)
    return summary


def checkpoint_iteration(path: Path) -> int:
    """The iteration of a checkpoint file named ckpt_<iteration>.pt."""
    return int(Path(path).stem.split("_")[-1])


def final_evaluations(trial: Trial, run_dir: Path) -> None:
    """Per-clip tables of the final checkpoint (evaluate.py) on the evaluation dataset and on
    the run's own dataset: run_dir/final_eval/<dataset>/eval_report.json."""
    from py_client.server_process import die_with_parent_env

    datasets = dict.fromkeys([*trial.overrides.get("eval_datasets", []), trial.dataset])
    evaluate = [sys.executable, str(REPO_ROOT / "py_client" / "evaluate.py"), str(run_dir)]
    with open(run_dir / "train.log", "a") as log:
        for ds in datasets:
            out = run_dir / "final_eval" / ds
            cmd = [*evaluate, "--dataset", ds, "--out", str(out), "--no-gif", "--no-glb"]
            subprocess.run(
                cmd,
                cwd=REPO_ROOT,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                check=True,
                env=die_with_parent_env(),
            )


def tune_trainable(config: dict) -> None:
    """Ray Tune's function trainable: one trial from its param space entry."""
    from ray import tune

    trial = Trial(**config["trial"])
    summary = run_trial(trial, Path(config["study_dir"]), int(config["cpus"]), report=tune.report)
    tune.report({k: v for k, v in summary.items() if isinstance(v, (int, float, str, bool))})


# --------------------------------------------------------------------------------------------
# The study through Ray Tune
# --------------------------------------------------------------------------------------------


def experiment_name(label: str, trials: list[Trial]) -> str:
    """Tune experiment of this exact trial list: a changed grid is a new experiment (the
    trials it shares with an old one still skip or resume through their run directories)."""
    key = json.dumps([asdict(t) for t in trials], sort_keys=True)
    return f"{label}_" + hashlib.sha1(key.encode()).hexdigest()[:10]


def trial_groups(trials: list[Trial]) -> list[tuple[str, list[Trial]]]:
    """The trials as Tune experiments run one after another: the pilot, the grid seed by seed,
    each ablation. (Tune does not keep the order of one experiment's pending trials when it is
    restored, so the order that matters is kept between experiments.)"""
    groups: dict[str, list[Trial]] = {}
    for t in trials:
        label = f"grid_s{t.seed}" if t.phase == "grid" else t.phase
        groups.setdefault(label, []).append(t)
    return list(groups.items())


def run_experiment(
    tune, label: str, trials: list[Trial], study_dir: Path, cpus: int
) -> tuple[int, int, list[str]]:
    """Run (or restore and finish) one Tune experiment of `trials`; returns (failed trials,
    trials neither finished nor failed: the experiment was interrupted, the messages of the
    trials deferred by --stop-by)."""
    storage = (study_dir / "tune").resolve()
    name = experiment_name(label, trials)
    path = storage / name
    trainable = tune.with_resources(tune_trainable, {"cpu": cpus})
    if tune.Tuner.can_restore(str(path)):
        print(f"study: restoring {path}", file=sys.stderr)
        tuner = tune.Tuner.restore(
            str(path), trainable, resume_unfinished=True, resume_errored=True
        )
    else:
        params = {
            "trial": tune.grid_search([asdict(t) for t in trials]),
            "study_dir": str(study_dir.resolve()),
            "cpus": cpus,
        }
        tuner = tune.Tuner(
            trainable,
            param_space=params,
            run_config=tune.RunConfig(
                name=name,
                storage_path=str(storage),
                verbose=1,
                failure_config=tune.FailureConfig(max_failures=1),
            ),
        )
    try:
        results = tuner.fit()
    except RuntimeError as e:  # Tune itself gave up (e.g. a worker killed by Ray)
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"study: Tune stopped in {label}: {first}", file=sys.stderr)
        return 0, len(trials), []
    errors = [r for r in results if r.error is not None]
    deferred = [r for r in errors if TrialDeferred.__name__ in str(r.error)]
    errors = [r for r in errors if r not in deferred]
    for r in errors:
        print(f"study: a trial of {label} failed: {r.error}", file=sys.stderr)
    failed = {Trial(**r.config["trial"]).name for r in errors + deferred if r.config}
    finished = {t.name for t in trials if (study_dir / "runs" / t.name / "done.json").is_file()}
    messages = [deferred_message(r.error) for r in deferred]
    return len(errors), len({t.name for t in trials} - finished - failed), messages


def deferred_message(error: BaseException) -> str:
    """The TrialDeferred line out of the error Tune reports for a deferred trial."""
    for line in str(error).splitlines():
        if "deferred:" in line:
            return line.split(f"{TrialDeferred.__name__}: ")[-1].strip()
    return str(error).strip().splitlines()[-1]


def run_study(
    spec: dict, study_dir: Path, address: str, cpus: int, stop_by: float | None = None
) -> None:
    import ray
    from ray import tune

    trials = selected_trials(spec)
    if not trials:
        raise SystemExit("no trials selected")
    os.environ.setdefault("RAY_CHDIR_TO_TRIAL_DIR", "0")
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    # Ray starts its workers at nice 15, so any other process (a build, a test) would take the
    # cores from the trials; a trial is this machine's main job.
    os.environ.setdefault("RAY_worker_niceness", "0")
    if not address:
        # Ray's memory monitor kills a Ray worker (here: the running trial) when the machine
        # runs low on memory, whoever uses it; without it the kernel's OOM killer picks the
        # process that uses the most (a trial holds well under 1 GB).
        os.environ.setdefault("RAY_memory_monitor_refresh_ms", "0")
    # Ray's workers import py_client as the installed package (make venv installs it), on a
    # cluster's nodes too; env_vars carries what the trials read from the environment.
    env_vars: dict[str, str] = {}
    if stop_by is not None:
        os.environ[STOP_BY_ENV] = env_vars[STOP_BY_ENV] = repr(stop_by)
    else:
        os.environ.pop(STOP_BY_ENV, None)
    if address:
        ray.init(
            address=address,
            runtime_env={"env_vars": env_vars},
            include_dashboard=False,
        )
    else:
        # "local": a new instance, never a cluster that `ray start` (or a test) left
        # recorded on this machine.
        ray.init(
            address="local",
            num_cpus=os.cpu_count() or 1,
            include_dashboard=False,
            log_to_driver=False,
        )
    try:
        failures = 0
        for label, group in trial_groups(trials):
            failed, unfinished, deferred = run_experiment(tune, label, group, study_dir, cpus)
            failures += failed
            if deferred:  # --stop-by: what is left waits for the next invocation
                for message in deferred:
                    print(f"study: {message}")
                print(f"study: stopped in {label} (--stop-by); run the study again to continue")
                break
            if unfinished:  # interrupted (Ctrl-C / SIGINT): the later groups wait too
                print(f"study: stopped in {label}; run the study again to continue")
                break
        if failures:
            print(f"study: {failures} trial(s) failed; run the study again to retry them")
    finally:
        ray.shutdown()


def study_stop_by(text: str) -> float:
    """--stop-by parsed, or a usage error."""
    try:
        return parse_stop_by(text)
    except ValueError as e:
        raise SystemExit(
            f"--stop-by {text!r}: {e} (use HH:MM, an ISO date-time or +MINUTES)"
        ) from None


def main(argv: list[str] | None = None) -> int:
    from py_client import study_archive, study_report

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--spec", type=Path, default=DEFAULT_SPEC, help="study spec (YAML)")
    p.add_argument("--name", default="", help="study name (default: the spec's)")
    p.add_argument("--root", type=Path, default=STUDY_ROOT, help="folder of the studies")
    p.add_argument("--address", default="", help="Ray cluster address ('' = local Ray)")
    p.add_argument("--phases", default="", help="comma list of pilot, grid, ablation names")
    p.add_argument("--configs", default="", help="comma list of configs (default: all)")
    p.add_argument("--seeds", type=int, default=0, help="only the first N seeds")
    p.add_argument("--iterations", type=int, default=0, help="override the budget")
    p.add_argument("--set", action="append", default=[], help="train.py override for all runs")
    p.add_argument("--cpus-per-trial", type=int, default=2, help="cores one trial asks Ray for")
    p.add_argument(
        "--stop-by",
        default="",
        help="start no trial that would not finish by then: HH:MM, ISO date-time or +MINUTES",
    )
    p.add_argument("--report-only", action="store_true", help="only write the report")
    p.add_argument(
        "--publish",
        action="store_true",
        help="also write docs/study.md, docs/img and the finished runs to --archive",
    )
    p.add_argument(
        "--archive", type=Path, default=ARCHIVE_ROOT, help="folder of the archived runs (in git)"
    )
    args = p.parse_args(argv)

    spec = apply_cli(load_spec(args.spec), args)
    study_dir = args.root / spec["name"]
    study_dir.mkdir(parents=True, exist_ok=True)
    restored = study_archive.restore(study_dir, args.archive / spec["name"])
    if restored:
        print(f"study: {restored} finished run(s) restored from {args.archive}", file=sys.stderr)
    spec_path = study_dir / "spec.yaml"
    stored = {k: v for k, v in spec.items() if not k.startswith("_")}
    if not args.report_only:
        spec_path.write_text(yaml.safe_dump(stored, sort_keys=False))
        stop_by = study_stop_by(args.stop_by) if args.stop_by else None
        run_study(spec, study_dir, args.address, args.cpus_per_trial, stop_by)
    trials = selected_trials(spec)
    report = study_report.write_report(study_dir, spec, trials)
    print(f"study: {report}", file=sys.stderr)
    if args.publish:
        study_report.publish(study_dir, REPO_ROOT / "docs")
        n = study_archive.archive(study_dir, args.archive / spec["name"])
        print(f"study: {n} finished run(s) archived in {args.archive}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
