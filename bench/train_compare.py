"""Compare the three algorithms on equal terms: same dataset, seed(s) and wall-clock budget.

    .venv/bin/python bench/train_compare.py [--budget-s 1800] [--dataset walk]
        [--algos amp adaptive hier] [--seeds 0] [--out runs/bench] [--set KEY=VALUE ...]

Runs ``py_client/train.py`` once per (algorithm, seed), one after the other on this machine,
each with ``time_budget_s`` = the budget (iterations unbounded), and prints a Markdown table:
final evaluation pose error, best evaluation pose error, success rate, global error, iterations
and env steps reached, steps/s overall and for the collect phase, and the collect/learn split
of the wall time. It also writes <out>/pose_error.png (evaluation pose error against wall
time) and <out>/summary.json. docs/benchmarks.md records the numbers of a run on the
project's 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from py_client.plot import plot, read_jsonl

REPO = Path(__file__).resolve().parent.parent


def summarise(run: Path) -> dict:
    """The table row of one finished run."""
    metrics = read_jsonl(run / "metrics.jsonl")
    evals = read_jsonl(run / "eval.jsonl")
    collect = sum(m["perf/collect_s"] for m in metrics)
    learn = sum(m["perf/learn_s"] for m in metrics)
    # Iteration wall time (collection and learning overlap under collect.overlap); runs from
    # before perf/iteration_s have the sum of both.
    wall = sum(m.get("perf/iteration_s", m["perf/collect_s"] + m["perf/learn_s"]) for m in metrics)
    steps = metrics[-1]["global_step"] if metrics else 0
    last = evals[-1] if evals else {}
    return {
        "run": str(run),
        "iterations": metrics[-1]["iteration"] if metrics else 0,
        "env_steps": steps,
        "eval_pose_error": last.get("eval/pose_error"),
        "best_eval_pose_error": min((e["eval/pose_error"] for e in evals), default=None),
        "eval_global_error": last.get("eval/global_error"),
        "eval_success_rate": last.get("eval/success_rate"),
        "train_pose_error": float(np.mean([m["tracking/pose_error"] for m in metrics[-10:]]))
        if metrics
        else None,
        "steps_per_s": steps / wall if steps else None,
        "collect_steps_per_s": steps / collect if collect else None,
        "collect_fraction": collect / (collect + learn) if steps else None,
        "first_eval_below_0_05_s": next(
            (e["perf/wall_time_s"] for e in evals if e["eval/pose_error"] <= 0.05), None
        ),
        "collect_s": collect,
        "learn_s": learn,
    }


def table(rows: list[dict]) -> str:
    """The Markdown table of `rows`."""

    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    lines = [
        "| algo | seed | eval pose err (m) | best (m) | global err (m) | success | "
        "iterations | env steps | steps/s | collect steps/s | collect / learn | "
        "first eval <= 0.05 m (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['algo']} | {r['seed']} | {f(r['eval_pose_error'], '.4f')} | "
            f"{f(r['best_eval_pose_error'], '.4f')} | {f(r['eval_global_error'], '.3f')} | "
            f"{f(r['eval_success_rate'], '.2f')} | {r['iterations']} | {r['env_steps']} | "
            f"{f(r['steps_per_s'], '.0f')} | {f(r['collect_steps_per_s'], '.0f')} | "
            f"{f(r['collect_fraction'] and 100 * r['collect_fraction'], '.0f')}% / "
            f"{f(r['collect_fraction'] and 100 * (1 - r['collect_fraction']), '.0f')}% | "
            f"{f(r.get('first_eval_below_0_05_s'), '.0f')} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--budget-s", type=float, default=1800.0, help="wall-clock budget per run")
    p.add_argument("--dataset", default="walk")
    p.add_argument("--algos", nargs="+", default=["amp", "adaptive", "hier"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--out", type=Path, default=REPO / "runs" / "bench")
    p.add_argument("--server", default="", help="HOST:PORT of a running server")
    p.add_argument("--set", action="append", default=[], help="extra train.py overrides")
    args = p.parse_args(argv)

    rows = []
    for algo in args.algos:
        for seed in args.seeds:
            run = args.out / f"{algo}_s{seed}"
            cmd = [
                sys.executable,
                str(REPO / "py_client" / "train.py"),
                "--algo",
                algo,
                "--dataset",
                args.dataset,
                "--seed",
                str(seed),
                "--iterations",
                "100000000",
                "--time-budget",
                str(args.budget_s),
                "--run-dir",
                str(run),
                "--progress",
                "false",
            ]
            if args.server:
                cmd += ["--server", args.server]
            for item in args.set:
                cmd += ["--set", item]
            print(" ".join(cmd), flush=True)
            subprocess.run(cmd, check=True)
            rows.append({"algo": algo, "seed": seed, **summarise(run)})
            print(table(rows[-1:]), flush=True)
    runs = [Path(r["run"]) for r in rows]
    print(plot(runs, args.out / "pose_error.png", "eval/pose_error", "perf/wall_time_s", "eval"))
    (args.out / "summary.json").write_text(json.dumps(rows, indent=2))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
