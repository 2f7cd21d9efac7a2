"""Training throughput of the collection paths, side by side in one run (issue #17 part 1).

Each variant is a short ``py_client/train.py`` run on the same commit, dataset and seed; the
variants run in turns (round 1: every variant, round 2: every variant, ...), so that a slow
spell of the machine hits all of them. Per variant it reports:

- wall time per 4096 transitions: the median over iterations of ``perf/iteration_s``
  scaled to 4096 transitions, leaving out each run's first ``--warmup`` iterations and the
  iterations that start a session (checkpoint boundaries);
- the ratio to the first variant (the plain path by default);
- both cores' utilisation over the timed iterations (``/proc/stat``, whole machine);
- the per-phase breakdown (``perf/time/*``, mean seconds per iteration): policy inference
  during collection, Step round trips, recording, reward, GAE, PPO epochs, discriminator
  steps (gradient penalty separately: its forward and first backward), reference sampling
  wait, normalisers, logging, checkpoints.

    .venv/bin/python bench/train_throughput.py [--dataset walk] [--iterations 40]
        [--rounds 2] [--variants plain,pipeline,overlap,both,both_auto] [--json OUT]

Variants (name: train.py flags):
  plain       the plain loop, 1 torch thread, the whole-minibatch penalty (the default
              before 2026-12-24)
  threads     the plain loop, torch_threads 0 (every CPU while the server idles)
  pipeline    collect.pipeline (2 groups), 1 thread
  overlap     collect.overlap, 1 thread (the whole-minibatch penalty)
  both        pipeline + overlap, 1 thread
  both_auto   pipeline + overlap, torch_threads 0 (CPUs - 1)
  no_gp       the plain loop with disc.grad_penalty 0 (timing only: what the penalty costs)
  overlap_no_gp  overlap with disc.grad_penalty 0 (timing only: the bound of any cheaper
              penalty on the overlapped path)
  overlap_gp256  overlap with the gradient penalty on 256 of each step's 1024 reference
              samples (disc.grad_penalty_samples)
  default     configs/default.yaml as it is (since 2026-12-24: overlap_gp256 with
              ppo.decoupled, the server on the CPUs the learner leaves)
  default_t2  the defaults with 2 torch threads (with OMP_WAIT_POLICY=PASSIVE
              set in the environment, idle OpenMP threads sleep instead of spinning)
  default_server_all  the defaults with the server on every CPU (as before 2026-12-24's
              second session: under overlap it now gets the CPUs the learner leaves)

needs target/release/server. Only meaningful on an otherwise idle machine: say what else ran.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from py_client.learner_setup import usable_cpus  # noqa: E402

#: The plain loop of before 2026-12-24: rollout, then update, the whole-minibatch penalty.
PLAIN = ["--collect.overlap", "false", "--disc.grad_penalty_samples", "0"]
OVERLAP = ["--collect.overlap", "true", "--disc.grad_penalty_samples", "0"]
PIPELINE = ["--collect.pipeline", "true"]
AUTO_THREADS = ["--torch_threads", "0"]
NO_PENALTY = ["--disc.grad_penalty", "0"]

VARIANTS = {
    "plain": PLAIN,
    "threads": PLAIN + AUTO_THREADS,
    "pipeline": PLAIN + PIPELINE,
    "overlap": OVERLAP,
    "both": OVERLAP + PIPELINE,
    "both_auto": OVERLAP + PIPELINE + AUTO_THREADS,
    "no_gp": PLAIN + NO_PENALTY,
    "overlap_no_gp": OVERLAP + NO_PENALTY,
    "overlap_gp256": ["--collect.overlap", "true", "--disc.grad_penalty_samples", "256"],
    "default": [],
    "default_t2": ["--torch_threads", "2"],
    "default_server_all": ["--env.server_threads", str(usable_cpus())],
}

#: Breakdown rows: (label, phase name); nested phases are indented in the label.
PHASES = [
    ("collect (its own wall time)", "collect"),
    ("  policy inference + normaliser", "collect/policy"),
    ("  Step round trips (waiting)", "collect/step"),
    ("  recording, bootstrap values", "collect/record"),
    ("waiting for the overlapped rollout", "collect/wait"),
    ("reward (discriminators)", "reward"),
    ("GAE", "gae"),
    ("PPO epochs", "ppo"),
    ("discriminator update", "disc"),
    ("  reference samples (waiting)", "disc/reference_wait"),
    ("  normalisers", "disc/normalizers"),
    ("  minibatch steps", "disc/steps"),
    ("    gradient penalty (forward + grad)", "disc/gradient_penalty"),
    ("logging", "log"),
    ("session re-creation", "session"),
    ("checkpoint", "checkpoint"),
]


def cpu_times() -> list[tuple[int, int]]:
    """(busy, total) jiffies per CPU from /proc/stat."""
    out = []
    for line in Path("/proc/stat").read_text().splitlines():
        if line.startswith("cpu") and line[3].isdigit():
            v = [int(x) for x in line.split()[1:]]
            idle = v[3] + v[4]  # idle + iowait
            out.append((sum(v) - idle, sum(v)))
    return out


def run_variant(name: str, args: argparse.Namespace, tmp: Path, round_: int) -> dict:
    """One train.py run of variant `name`; its timed iterations' numbers."""
    from py_client.train import main

    run = tmp / f"{name}_{round_}"
    flags = ["--algo", args.algo, "--iterations", str(args.iterations), "--seed", "0"]
    flags += ["--eval_every", "0", "--progress", "false", "--run-dir", str(run)]
    if args.dataset:
        flags += ["--dataset", args.dataset]
    flags += VARIANTS[name]
    before = cpu_times()
    assert main(flags) == 0, f"{name}: train.py failed"
    after = cpu_times()
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    timed = [
        r
        for r in rows[args.warmup :]
        if "perf/time/session_s" not in r  # a session started: not a steady iteration
    ]
    per_4096 = [r["perf/iteration_s"] * 4096 / (r["global_step"] / r["iteration"]) for r in timed]
    phases = {}
    for _, key in PHASES:
        col = f"perf/time/{key}_s"
        phases[key] = statistics.fmean(r.get(col, 0.0) for r in timed)
    # Utilisation over the whole run (start-up and warm-up included: a small share).
    util = [(b1 - b0) / max(t1 - t0, 1) for (b0, t0), (b1, t1) in zip(before, after, strict=True)]
    return {
        "variant": name,
        "round": round_,
        "wall_per_4096_s": statistics.median(per_4096),
        "iterations_timed": len(timed),
        "cpu_utilisation": util,
        "phases_s": phases,
        "collect_s": statistics.fmean(r["perf/collect_s"] for r in timed),
        "learn_s": statistics.fmean(r["perf/learn_s"] for r in timed),
    }


def combine(results: list[dict], names: list[str]) -> dict[str, dict]:
    """Per variant: the median of its rounds' medians, mean utilisation and phases."""
    out = {}
    for name in names:
        rs = [r for r in results if r["variant"] == name]
        out[name] = {
            "wall_per_4096_s": statistics.median(r["wall_per_4096_s"] for r in rs),
            "rounds": [r["wall_per_4096_s"] for r in rs],
            "cpu_utilisation": [
                statistics.fmean(r["cpu_utilisation"][c] for r in rs)
                for c in range(len(rs[0]["cpu_utilisation"]))
            ],
            "phases_s": {
                k: statistics.fmean(r["phases_s"][k] for r in rs) for k in rs[0]["phases_s"]
            },
            "collect_s": statistics.fmean(r["collect_s"] for r in rs),
            "learn_s": statistics.fmean(r["learn_s"] for r in rs),
        }
    return out


def tables(summary: dict[str, dict], names: list[str]) -> str:
    base = summary[names[0]]["wall_per_4096_s"]
    lines = [
        "| variant | flags | wall per 4096 transitions (s) | rounds | ratio | CPU utilisation |",
        "|---|---|---:|---|---:|---|",
    ]
    for n in names:
        s = summary[n]
        flags = " ".join(VARIANTS[n]) or "(defaults)"
        rounds = ", ".join(f"{x:.3f}" for x in s["rounds"])
        util = " / ".join(f"{100 * u:.0f} %" for u in s["cpu_utilisation"])
        lines.append(
            f"| {n} | `{flags}` | {s['wall_per_4096_s']:.3f} | {rounds} | "
            f"{s['wall_per_4096_s'] / base:.2f} | {util} |"
        )
    lines += ["", "| phase (mean s per iteration) | " + " | ".join(names) + " |"]
    lines.append("|---|" + "---:|" * len(names))
    for label, key in PHASES:
        cells = " | ".join(f"{summary[n]['phases_s'][key]:.3f}" for n in names)
        lines.append(f"| {label.replace('  ', '&nbsp;&nbsp;')} | {cells} |")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--dataset", default="walk")
    p.add_argument("--algo", default="hier")
    p.add_argument("--iterations", type=int, default=40)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument(
        "--variants", default="plain,threads,pipeline,overlap,both,both_auto,no_gp,default"
    )
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    names = args.variants.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        p.error(f"unknown variants {unknown}; choose from {sorted(VARIANTS)}")
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-train-") as tmp:
        for round_ in range(args.rounds):
            for name in names:
                r = run_variant(name, args, Path(tmp), round_)
                results.append(r)
                print(json.dumps({k: r[k] for k in ("variant", "round", "wall_per_4096_s")}))
    summary = combine(results, names)
    print(
        f"\n{args.algo} on {args.dataset}, {args.iterations} iterations per run, first "
        f"{args.warmup} left out, {args.rounds} rounds\n"
    )
    print(tables(summary, names))
    if args.json:
        args.json.write_text(json.dumps({"results": results, "summary": summary}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
