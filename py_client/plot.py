"""Plot pose error against iteration for one or more runs, with bands over seeds, to PNG.

    python py_client/plot.py RUN_DIR [RUN_DIR ...] [--out plot.png]
        [--metric tracking/pose_error] [--x iteration|global_step|perf/wall_time_s]
        [--source metrics|eval] [--group algo|run]

Runs are grouped (default: by the algorithm in each run's config.yaml); a group's curve is
the mean over its runs (seeds) at the iterations they share, with a band of +-1 standard
deviation (min..max for 2 runs would be the same width). ``--source eval`` plots the periodic
deterministic evaluations (eval.jsonl, metric ``eval/pose_error``) instead of the training
rollouts (metrics.jsonl).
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


def plot(
    runs: list[Path],
    out: Path,
    metric: str = "tracking/pose_error",
    x: str = "iteration",
    source: str = "metrics",
    group: str = "algo",
) -> Path:
    """Write the figure to `out` (PNG) and return its path."""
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
    fig, ax = plt.subplots(figsize=(6.5, 4), dpi=110)
    for label, (xs, mean, std, n) in sorted(data.items()):
        (line,) = ax.plot(xs, mean, label=f"{label} ({n} run{'s' * (n > 1)})")
        if n > 1:
            ax.fill_between(xs, mean - std, mean + std, color=line.get_color(), alpha=0.25)
    ax.set_xlabel(x)
    ax.set_ylabel(f"{metric} (m)" if "error" in metric else metric)
    if "error" in metric:
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(f"{metric} ({source})")
    fig.tight_layout()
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
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from py_client import cli

    sys.exit(cli.run(main))
