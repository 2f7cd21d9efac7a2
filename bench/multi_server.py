"""Several rollout servers per learner on loopback, at equal total physics threads:

1. collection: env steps/s of one learner's ``--envs`` envs split across 1, 2 and 4 servers
   (``py_client/multi_session.py``: one request in flight per server, all servers stepped
   concurrently; random actions in [-1, 1]), each server with ``--threads`` / N physics
   threads, so every case uses the same total threads; scaling efficiency = rate(N) / rate(1);
2. training: ``--iterations`` train.py iterations (``--algo``, ``--envs`` envs) on the same
   servers (``env.local_servers`` = N, ``env.server_threads`` = threads / N), the first left
   out as warm-up: collection env steps/s as train.py measures it (with the policy in the
   loop) and the learner's share of iteration time, learn_s / (collect_s + learn_s).

    .venv/bin/python bench/multi_server.py [--envs 256] [--threads 4] [--servers 1,2,4]
        [--seconds 5] [--iterations 6] [--algo hier] [--json OUT.json]

needs target/release/server (`cargo build --release -p server`). Prints a Markdown table
(docs/benchmarks.md, "### Several servers per learner"). Timings are only meaningful on an
otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from py_client.config import Config
from py_client.learner_setup import session_config
from py_client.multi_session import MultiSession
from py_client.rollout_cluster import LocalServers

REPO = Path(__file__).resolve().parent.parent


def collection_rate(n_servers: int, threads: int, envs: int, seconds: float) -> float:
    """Env steps/s of `envs` envs split across `n_servers` servers of `threads` threads."""
    cfg = Config()
    cfg.env.num_envs = envs
    with LocalServers(n_servers, threads=threads) as servers:
        config = session_config(cfg, seed=1)
        if n_servers == 1:
            s = servers.clients[0].create_session(config)
        else:
            s = MultiSession(servers.clients, config)
        try:
            rng = np.random.default_rng(0)
            actions = [rng.uniform(-1, 1, (envs, s.act_dim)).astype(np.float32) for _ in range(8)]
            s.reset()
            for k in range(3):  # warm-up
                s.step(actions[k % 8])
            steps, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                s.step(actions[steps % 8])
                steps += 1
            return steps * envs / (time.perf_counter() - t0)
        finally:
            s.close()


def training_share(
    n_servers: int, threads: int, envs: int, iterations: int, algo: str
) -> tuple[float, float]:
    """(collection env steps/s, learner share) of a short train.py run on `n_servers`."""
    from py_client.train import main

    with tempfile.TemporaryDirectory(prefix="bench-multi-") as tmp:
        run = Path(tmp) / "run"
        args = ["--algo", algo, "--num-envs", str(envs), "--iterations", str(iterations)]
        args += ["--eval_every", "0", "--progress", "false", "--run-dir", str(run)]
        args += ["--env.server_threads", str(threads)]
        args += ["--env.local_servers", str(n_servers if n_servers > 1 else 0)]
        assert main(args) == 0
        rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    rows = rows[1:] or rows  # the first iteration is warm-up
    collect = sum(r["perf/collect_s"] for r in rows)
    learn = sum(r["perf/learn_s"] for r in rows)
    steps = sum(r["perf/collect_steps_per_s"] * r["perf/collect_s"] for r in rows)
    return steps / collect, learn / (collect + learn)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--threads", type=int, default=4, help="total physics threads")
    p.add_argument("--servers", default="1,2,4")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--iterations", type=int, default=6, help="train.py iterations; 0 = skip")
    p.add_argument("--algo", default="hier")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    counts = [int(x) for x in args.servers.split(",")]
    rows = []
    for n in counts:
        threads = max(1, args.threads // n)
        rate = collection_rate(n, threads, args.envs, args.seconds)
        row = {"servers": n, "threads_each": threads, "collect_steps_per_s": rate}
        if args.iterations:
            train_rate, share = training_share(n, threads, args.envs, args.iterations, args.algo)
            row.update(train_collect_steps_per_s=train_rate, learner_share=share)
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    base = rows[0]["collect_steps_per_s"]  # the first count given (1 server by default)
    print(f"{args.envs} envs, {args.threads} physics threads in all, loopback\n")
    print(
        "| servers | threads each | collection env steps/s | scaling efficiency |"
        " training collection env steps/s | learner share |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        r["efficiency"] = r["collect_steps_per_s"] / base  # equal total threads
        train = f"{r['train_collect_steps_per_s']:.0f}" if "learner_share" in r else "-"
        share = f"{100 * r['learner_share']:.0f} %" if "learner_share" in r else "-"
        print(
            f"| {r['servers']} | {r['threads_each']} | {r['collect_steps_per_s']:.0f} | "
            f"{100 * r['efficiency']:.0f} % | {train} | {share} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
