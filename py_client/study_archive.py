"""The finished runs of a study, kept in git: what the report needs, without checkpoints.

``runs/study/<name>/`` is not in git (checkpoints are ~37 MB each), so a fresh checkout would
start a study over. ``archive`` copies each finished run's results into
``results/study/<name>/<trial>/`` (done.json, trial.json, trial_state.json, eval.jsonl, the
per-clip final evaluations, and metrics.jsonl cut to the columns the report reads, about
0.3 MB per 1000 iterations); ``restore`` puts them back into the run directories of a study
that lacks them, so its finished runs are not run again and the report has them.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

#: metrics.jsonl columns kept in the archive (the report's figures and tables use these).
METRIC_KEYS = (
    "iteration",
    "global_step",
    "perf/wall_time_s",
    "tracking/pose_error",
    "tracking/success_rate",
    "episode/length",  # before 2026-12-23; charts/episodic_length since
    "charts/episodic_length",
    "charts/episodic_return",
    "reward/total",
    "adaptive/alpha",
    "adaptive/pose_loss",
    "adaptive/disc_loss",
    "adaptive/pose_ratio",
    "adaptive/disc_ratio",
    "hier/w_local",
    "hier/w_global",
)
FILES = ("done.json", "trial.json", "trial_state.json", "eval.jsonl")


def archive(study_dir: Path, dest: Path) -> int:
    """Copy every finished run of `study_dir` into `dest`; returns how many are archived."""
    n = 0
    for done in sorted((study_dir / "runs").glob("*/done.json")):
        run = done.parent
        out = dest / run.name
        out.mkdir(parents=True, exist_ok=True)
        for name in FILES:
            if (run / name).is_file():
                shutil.copyfile(run / name, out / name)
        with open(run / "metrics.jsonl") as src, open(out / "metrics.jsonl", "w") as dst:
            for line in src:
                if line.strip():
                    row = json.loads(line)
                    dst.write(json.dumps({k: row[k] for k in METRIC_KEYS if k in row}) + "\n")
        for report in run.glob("final_eval/*/eval_report.json"):
            target = out / report.relative_to(run)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(report, target)
        n += 1
    return n


def restore(study_dir: Path, src: Path) -> int:
    """Put archived finished runs back where the study has no such run yet; returns how many.
    A run directory that exists (finished or not) is left as it is."""
    n = 0
    for done in sorted(src.glob("*/done.json")):
        run = study_dir / "runs" / done.parent.name
        if run.exists():
            continue
        shutil.copytree(done.parent, run)
        summary = json.loads((run / "done.json").read_text())
        summary["run_dir"] = str(run)
        (run / "done.json").write_text(json.dumps(summary, indent=2))
        n += 1
    return n
