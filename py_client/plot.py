"""Plot pose error against iteration for one or more runs, with bands over seeds, to PNG.

    python py_client/plot.py RUN_DIR [RUN_DIR ...] [--out plot.png]
        [--metric tracking/pose_error] [--x iteration|global_step|perf/wall_time_s]
        [--source metrics|eval] [--group algo|run]

Runs are grouped (default: by the algorithm in each run's config.yaml); a group's curve is
the mean over its runs (seeds) at the iterations they share, with a band of +-1 standard
deviation (min..max for 2 runs would be the same width). ``--source eval`` plots the periodic
deterministic evaluations (eval.jsonl, metric ``eval/pose_error``) instead of the training
rollouts (metrics.jsonl), with a marker on every evaluation.

On a dataset of several clips, the runs of a single group also get one thin line per clip
(the mean over the runs), from the per-clip keys beside the metric: ``clips/<name>/<clip>``
in metrics.jsonl for ``tracking/<name>`` (train.py logs them), ``<prefix>/clips/<name>/<clip>``
in eval.jsonl for ``<prefix>/<name>`` (``EvalResult.clip_scalars`` under ``eval/``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml


def read_jsonl(path: Path) -> list[dict]:
    """The records of a JSON-lines file ([] if missing)."""
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def run_label(run: Path, group: str) -> str:
    """The group label of a run: its algorithm (from config.yaml) or its folder name."""
    if group == "algo" and (run / "config.yaml").is_file():
        cfg = yaml.safe_load((run / "config.yaml").read_text()) or {}
        return str(cfg.get("algo", run.name))
    return run.name


def curves(runs: list[Path], metric: str, x: str, source: str, group: str) -> dict:
    """label -> (x values, mean, std, number of runs) over the runs of that label."""
    grouped: dict[str, list[dict[float, float]]] = defaultdict(list)
    for run in runs:
        records = read_jsonl(run / f"{source}.jsonl")
        series = {r[x]: r[metric] for r in records if r.get(metric) is not None and x in r}
        if series:
            grouped[run_label(run, group)].append(series)
    out = {}
    for label, series in grouped.items():
        if x == "iteration":
            common = sorted(set.intersection(*(set(s) for s in series)))
            ys = np.array([[s[k] for k in common] for s in series])
            xs = np.array(common, float)
        else:  # x differs between runs: interpolate onto the first run's grid
            xs = np.array(sorted(series[0]), float)
            ys = np.array([np.interp(xs, sorted(s), [s[k] for k in sorted(s)]) for s in series])
        out[label] = (xs, ys.mean(0), ys.std(0), len(series))
    return out


def clip_prefix(metric: str, source: str) -> str:
    """Key prefix of the per-clip values of `metric` (module docs): tracking/pose_error ->
    clips/pose_error/, eval/pose_error -> eval/clips/pose_error/, eval/walk_eval/pose_error
    -> eval/walk_eval/clips/pose_error/."""
    head, _, name = metric.rpartition("/")
    return f"clips/{name}/" if source == "metrics" or not head else f"{head}/clips/{name}/"


def clip_curves(runs: list[Path], metric: str, x: str, source: str) -> dict:
    """clip -> (x values, mean over the runs that have it) of `metric`'s per-clip values
    ({} when the records have none, or only one clip)."""
    prefix = clip_prefix(metric, source)
    per_clip: dict[str, list[dict[float, float]]] = defaultdict(list)
    for run in runs:
        series: dict[str, dict[float, float]] = defaultdict(dict)
        for r in read_jsonl(run / f"{source}.jsonl"):
            for key, value in r.items():
                if key.startswith(prefix) and x in r and value is not None:
                    if np.isfinite(value):
                        series[key[len(prefix) :]][r[x]] = value
        for clip, s in series.items():
            per_clip[clip].append(s)
    if len(per_clip) < 2:
        return {}
    out = {}
    for clip, series in sorted(per_clip.items()):
        common = sorted(set.intersection(*(set(s) for s in series)))
        if common:
            ys = np.array([[s[k] for k in common] for s in series])
            out[clip] = (np.array(common, float), ys.mean(0))
    return out


#: Per-clip lines are labelled in the legend up to this many clips (more: one entry for all).
MAX_CLIP_LABELS = 12


def figure(
    runs: list[Path],
    metric: str = "tracking/pose_error",
    x: str = "iteration",
    source: str = "metrics",
    group: str = "algo",
):
    """The matplotlib Figure of :func:`plot` (for tests and notebooks)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = curves(runs, metric, x, source, group)
    if not data:
        from py_client.cli import UserError

        raise UserError(
            f"no run among {[str(r) for r in runs]} has {metric!r} in {source}.jsonl"
            f" (choose it with --metric, --source metrics|eval)"
        )
    clips = clip_curves(runs, metric, x, source) if len(data) == 1 else {}
    fig, ax = plt.subplots(figsize=(7.5 if clips else 6.5, 4), dpi=110)
    for label, (xs, mean, std, n) in sorted(data.items()):
        # Evaluations are few and spaced: a marker on each (training rollouts: every iteration).
        marker = "o" if source == "eval" or len(xs) <= 60 else None
        name = f"{label} ({n} run{'s' * (n > 1)}{', dataset' if clips else ''})"
        (line,) = ax.plot(xs, mean, marker=marker, ms=3.5, lw=1.8, label=name, zorder=3)
        if n > 1:
            ax.fill_between(xs, mean - std, mean + std, color=line.get_color(), alpha=0.25)
    # tab20 without its first two blues, which the dataset's line (C0) uses.
    colours = list(plt.get_cmap("tab20").colors)[2:]
    for i, (clip, (xs, ys)) in enumerate(clips.items()):
        name = clip if len(clips) <= MAX_CLIP_LABELS else None
        if name is None and i == 0:
            name = f"{len(clips)} clips (one line each)"
        colour = colours[i % len(colours)]
        ax.plot(xs, ys, lw=0.9, alpha=0.8, color=colour, label=name or "_clip")
    ax.set_xlabel(x)
    ax.set_ylabel(f"{metric} (m)" if "error" in metric else metric)
    if "error" in metric:
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    if clips:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    else:
        ax.legend()
    ax.set_title(f"{metric} ({source})")
    fig.tight_layout()  # (it makes room for the per-clip legend right of the axes)
    return fig


def plot(
    runs: list[Path],
    out: Path,
    metric: str = "tracking/pose_error",
    x: str = "iteration",
    source: str = "metrics",
    group: str = "algo",
) -> Path:
    """Write the figure to `out` (PNG) and return its path."""
    fig = figure(runs, metric, x, source, group)
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", type=Path, nargs="+", help="run directories")
    p.add_argument(
        "--out", type=Path, default=None, help="PNG (default <first run>/pose_error.png)"
    )
    p.add_argument("--metric", default=None, help="default tracking/pose_error (eval/pose_error)")
    p.add_argument("--x", default="iteration", help="iteration | global_step | perf/wall_time_s")
    p.add_argument("--source", choices=("metrics", "eval"), default="metrics")
    p.add_argument("--group", choices=("algo", "run"), default="algo")
    args = p.parse_args(argv)
    for run in args.runs:
        if not run.is_dir():
            p.error(f"run directory {run} does not exist")
        if not (run / "metrics.jsonl").is_file() and not (run / "eval.jsonl").is_file():
            p.error(f"{run} is not a run directory (no metrics.jsonl or eval.jsonl in it)")
    metric = args.metric or ("eval/pose_error" if args.source == "eval" else "tracking/pose_error")
    out = args.out or args.runs[0] / "pose_error.png"
    print(plot(args.runs, out, metric, args.x, args.source, args.group))
    return 0


if __name__ == "__main__":
    from py_client import cli

    sys.exit(cli.run(main))
