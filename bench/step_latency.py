"""Round-trip time of one unary Step through gRPC from Python, against the session's size.

Small sessions are what evaluation uses (a few envs per clip); their steps are bound by
latency, not by physics. Lock-step, zero actions, one request in flight, after a Reset and 5
warm-up steps; prints a Markdown table of milliseconds per step (median and 90th percentile).

    .venv/bin/python bench/step_latency.py [--envs 1,5,16,48,128] [--steps 60] [--threads 2]

needs target/release/server (`cargo build --release -p server`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))

from test_server_support import Server, create, pb, session_config, tensor  # noqa: E402


def step_times(stub, n: int, steps: int) -> np.ndarray:
    """Seconds per Step of a fresh `n`-env session."""
    spec = create(stub, session_config(n, seed=1, episode_length=10_000))
    sid = spec.session_id
    nu = spec.action.shape[0]
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=60)
    req = pb.StepRequest(session_id=sid, actions=tensor(np.zeros((n, nu), np.float32)))
    for _ in range(5):
        stub.Step(req, timeout=60)
    out = []
    for _ in range(steps):
        t = time.perf_counter()
        stub.Step(req, timeout=60)
        out.append(time.perf_counter() - t)
    stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=10)
    return np.array(out)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--envs", default="1,5,16,48,128")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    sizes = [int(x) for x in args.envs.split(",")]
    with Server(threads=args.threads) as s:
        stub = s.stub()
        rows = [(n, step_times(stub, n, args.steps)) for n in sizes]
    print(f"Step round trip, {args.threads} physics threads, {args.steps} steps per size")
    print("\n| envs | median (ms) | p90 (ms) | env steps/s |")
    print("|---:|---:|---:|---:|")
    for n, t in rows:
        med = float(np.median(t))
        print(f"| {n} | {1e3 * med:.2f} | {1e3 * np.quantile(t, 0.9):.2f} | {n / med:,.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
