"""Learning curves of two training setups side by side, per sample and per second (issue #17).

    .venv/bin/python bench/learning_curves.py --a RUN [RUN ...] --b RUN [RUN ...]
        [--labels plain new] [--out FIG.png] [--steps 1e6 2e6 ...] [--json OUT.json]

Each RUN is a ``py_client/train.py`` run directory (``metrics.jsonl``, ``eval.jsonl``), one per
seed, e.g. the runs of ``bench/train_compare.py``. Prints a Markdown table:

- per setup and seed: the evaluation pose error at the same env-step counts (the evaluation
  nearest each count, at most one evaluation interval away), and at the end;
- the median wall time per iteration and the env steps per second of wall time (evaluations
  included), and the wall time of the first evaluation at or under ``--threshold``;

and draws the mean over seeds (each seed thin) against env steps and against wall time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from py_client.plot import read_jsonl  # noqa: E402


def load(run: Path) -> dict:
    """One run's evaluations and timing."""
    metrics = read_jsonl(run / "metrics.jsonl")
    evals = read_jsonl(run / "eval.jsonl")
    if not evals:
        raise SystemExit(f"{run}: no evaluations in eval.jsonl")
    return {
        "run": str(run),
        "steps": [e["global_step"] for e in evals],
        "wall": [e["perf/wall_time_s"] for e in evals],
        "error": [e["eval/pose_error"] for e in evals],
        "iteration_s": statistics.median(
            m.get("perf/iteration_s", m["perf/collect_s"] + m["perf/learn_s"]) for m in metrics
        ),
        "env_steps": metrics[-1]["global_step"],
        "wall_s": evals[-1]["perf/wall_time_s"],
    }


def error_at(run: dict, step: float) -> float | None:
    """The evaluation nearest `step` env steps, if one is within an evaluation interval."""
    steps = run["steps"]
    gap = max((b - a for a, b in zip(steps, steps[1:], strict=False)), default=0)
    i = min(range(len(run["steps"])), key=lambda k: abs(run["steps"][k] - step))
    return run["error"][i] if abs(run["steps"][i] - step) <= gap else None


def first_below(run: dict, threshold: float) -> float | None:
    """Wall time (s) of the first evaluation at or under `threshold`."""
    return next((w for w, e in zip(run["wall"], run["error"], strict=True) if e <= threshold), None)


def fmt(v: float | None, spec: str = ".3f") -> str:
    return "–" if v is None else format(v, spec)


def table(setups: dict[str, list[dict]], steps: list[float], threshold: float) -> str:
    head = (
        ["setup", "run"]
        + [f"{s / 1e6:g} M" for s in steps]
        + [
            "end (m)",
            "env steps",
            "median s / iteration",
            "env steps / s",
            f"first eval ≤ {threshold} m (s)",
        ]
    )
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, runs in setups.items():
        for r in runs:
            cells = [label, Path(r["run"]).parent.name]
            cells += [fmt(error_at(r, s)) for s in steps]
            cells += [
                fmt(r["error"][-1]),
                f"{r['env_steps']:,}",
                f"{r['iteration_s']:.3f}",
                f"{r['env_steps'] / r['wall_s']:.0f}",
                fmt(first_below(r, threshold), ".0f"),
            ]
            rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def figure(setups: dict[str, list[dict]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=110, sharey=True)
    for k, (label, runs) in enumerate(setups.items()):
        colour = f"C{k}"
        for r in runs:
            axes[0].plot(r["steps"], r["error"], color=colour, lw=0.8, alpha=0.45)
            axes[1].plot(r["wall"], r["error"], color=colour, lw=0.8, alpha=0.45)
        # Mean over seeds at the evaluation steps all of them reached (same schedule).
        n = min(len(r["steps"]) for r in runs)
        steps = runs[0]["steps"][:n]
        mean = [statistics.mean(r["error"][i] for r in runs) for i in range(n)]
        wall = [statistics.mean(r["wall"][i] for r in runs) for i in range(n)]
        name = f"{label} ({len(runs)} seeds)"
        axes[0].plot(steps, mean, color=colour, lw=2, label=name)
        axes[1].plot(wall, mean, color=colour, lw=2, label=name)
    for ax, x in zip(axes, ["env steps", "training wall time (s)"], strict=True):
        ax.set_xlabel(x)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("evaluation pose error (m)")
    axes[0].legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--a", type=Path, nargs="+", required=True, help="run directories, setup A")
    p.add_argument("--b", type=Path, nargs="+", required=True, help="run directories, setup B")
    p.add_argument("--labels", nargs=2, default=["A", "B"])
    p.add_argument("--steps", type=float, nargs="+", default=[1e6, 2e6, 3e6, 4e6, 5e6, 6e6])
    p.add_argument("--threshold", type=float, default=0.05)
    p.add_argument("--out", type=Path, default=None, help="figure (PNG)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    setups = {
        args.labels[0]: [load(r) for r in args.a],
        args.labels[1]: [load(r) for r in args.b],
    }
    print(table(setups, args.steps, args.threshold))
    if args.out:
        figure(setups, args.out)
        print(f"figure: {args.out}")
    if args.json:
        args.json.write_text(json.dumps(setups, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
