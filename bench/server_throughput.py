"""Rollout-server throughput, all in one run on this machine:

1. env steps/s through gRPC from Python (random actions in [-1, 1], lock-step: one request in
   flight, as a learner that needs each observation before its next action), for 64, 256,
   1024 and 4096 envs, over the bidirectional StepStream and the unary Step;
2. in-process batch stepping in Rust for the same counts (`server-bench`: the session's Step
   with the same response tensors, no gRPC), so overhead = 1 - gRPC / in-process;
3. peers: gymnasium's Humanoid-v5 vector env (SyncVectorEnv on one core; AsyncVectorEnv with
   2 worker processes) and envpool's MuJoCo Humanoid-v5 (2 threads).

Env steps cover different simulated times (Humanoid-v5: frame_skip 5 x 3 ms = 15 ms; ours:
1/30 s), so everything is also given in simulated seconds per wall-clock second.

    .venv/bin/python bench/server_throughput.py [--seconds 5] [--threads 2] [--envs 64,256]

needs target/release/server and target/release/server-bench (`cargo build --release -p server`)
and, for the peers, `pip install -r requirements-bench.txt` (a missing peer is reported, not
fatal). Prints a Markdown table (docs/benchmarks.md, "## Server") and, with --json, the raw
numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import queue
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))

from test_server_support import Server, pb, tensor, to_numpy  # noqa: E402

OUR_DT = 1.0 / 30.0
HUMANOID_V5_DT = 5 * 0.003


def server_step_ms(server: Server, sid: str, first: int, last: int) -> float:
    """Total time (ms) the server spent inside Step for steps first..last of session `sid`:
    decoding the actions, the physics and building the response tensors (its debug log)."""
    pat = re.compile(rf"session={re.escape(sid)} envs=\d+ step=(\d+) physics_ms=([0-9.]+)")
    total = 0.0
    for m in pat.finditer(server.log()):
        if first <= int(m.group(1)) <= last:
            total += float(m.group(2))
    return total


def grpc_rate(server: Server, n: int, seconds: float, streaming: bool) -> dict:
    """Env steps/s of one session of `n` envs through gRPC, lock-step."""
    stub = server.stub()
    cfg = pb.SessionConfig(num_envs=n, seed=1, enable_termination=True)
    spec = stub.CreateSession(pb.CreateSessionRequest(config=cfg), timeout=600).spec
    sid = spec.session_id
    nu = spec.action.shape[0]
    rng = np.random.default_rng(0)
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=600)

    def request():
        a = rng.uniform(-1.0, 1.0, size=(n, nu)).astype(np.float32)
        return pb.StepRequest(session_id=sid, actions=tensor(a))

    def consume(resp):
        # What a learner does with a response: views of the tensors it needs.
        for t in (resp.observation, resp.reward, resp.terminated, resp.local_features):
            to_numpy(t)

    steps = 0
    if streaming:
        q: queue.Queue = queue.Queue()

        def gen():
            while True:
                item = q.get()
                if item is None:
                    return
                yield item

        responses = stub.StepStream(gen(), timeout=3600)
        for _ in range(2):  # warm-up
            q.put(request())
            consume(next(responses))
        start = time.perf_counter()
        while steps < 3 or time.perf_counter() - start < seconds:
            q.put(request())
            consume(next(responses))
            steps += 1
        wall = time.perf_counter() - start
        q.put(None)
        for _ in responses:
            pass
    else:
        for _ in range(2):
            consume(stub.Step(request(), timeout=600))
        start = time.perf_counter()
        while steps < 3 or time.perf_counter() - start < seconds:
            consume(stub.Step(request(), timeout=600))
            steps += 1
        wall = time.perf_counter() - start
    stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=60)
    time.sleep(0.2)  # let the log reach the file
    inside = server_step_ms(server, sid, 3, 2 + steps) / 1e3
    return {
        "envs": n,
        "steps": steps,
        "wall_s": wall,
        "env_steps_per_s": steps * n / wall,
        # The same steps, timed inside the server: overhead of everything outside Step.
        "server_s": inside,
        "overhead_same_steps": 1.0 - inside / wall if inside > 0 else float("nan"),
    }


def in_process(binary: Path, envs: list[int], seconds: float, threads: int) -> dict[int, dict]:
    cmd = [
        str(binary),
        "--envs",
        ",".join(map(str, envs)),
        "--seconds",
        str(seconds),
        "--threads",
        str(threads),
    ]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return {r["envs"]: r for r in rows}


def gymnasium_rates(seconds: float) -> dict:
    try:
        import gymnasium as gym
    except ImportError as e:
        return {"error": f"gymnasium not installed ({e})"}
    out = {"version": gym.__version__}
    for mode, n in (("sync", 64), ("async", 2)):
        env = gym.make_vec("Humanoid-v5", num_envs=n, vectorization_mode=mode)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        low, high = env.single_action_space.low, env.single_action_space.high
        for _ in range(3):
            env.step(rng.uniform(low, high, size=(n, len(low))).astype(np.float32))
        steps = 0
        start = time.perf_counter()
        while steps < 3 or time.perf_counter() - start < seconds:
            env.step(rng.uniform(low, high, size=(n, len(low))).astype(np.float32))
            steps += 1
        wall = time.perf_counter() - start
        env.close()
        out[mode] = {"envs": n, "env_steps_per_s": steps * n / wall}
    return out


def envpool_rates(envs: list[int], seconds: float, threads: int) -> dict:
    try:
        import envpool
    except ImportError as e:
        return {"error": f"envpool not installed ({e})"}
    out = {"version": envpool.__version__, "rows": {}}
    for n in envs:
        env = envpool.make_gymnasium("Humanoid-v5", num_envs=n, batch_size=n, num_threads=threads)
        env.reset()
        nu = env.action_space.shape[0]
        rng = np.random.default_rng(0)
        steps = 0
        start = time.perf_counter()
        while steps < 3 or time.perf_counter() - start < seconds:
            env.step(rng.uniform(-0.4, 0.4, size=(n, nu)).astype(np.float32))
            steps += 1
        wall = time.perf_counter() - start
        env.close()
        out["rows"][n] = {"envs": n, "env_steps_per_s": steps * n / wall}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--envs", default="64,256,1024,4096")
    ap.add_argument("--seconds", type=float, default=5.0, help="per measurement")
    ap.add_argument("--threads", type=int, default=2, help="server and envpool threads")
    ap.add_argument(
        "--server",
        default=os.environ.get("ROLLOUT_SERVER_BINARY", str(REPO / "target/release/server")),
    )
    ap.add_argument("--bench", default=None, help="server-bench binary (default: beside --server)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds, medians kept")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--json", action="store_true", help="also print the raw numbers")
    args = ap.parse_args()
    envs = [int(x) for x in args.envs.split(",")]
    server_bin = Path(args.server)
    bench_bin = Path(args.bench) if args.bench else server_bin.with_name("server-bench")
    os.environ["ROLLOUT_SERVER_BINARY"] = str(server_bin)

    results: dict = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "threads": args.threads,
        "rounds": args.rounds,
        "load_before": os.getloadavg()[0],
    }
    # For each env count, in-process, gRPC stream and gRPC unary run back to back, round after
    # round, and each reports its median, so that a change in the machine's load during the run
    # hits all three alike.
    runs: dict = {"in_process": {}, "grpc_stream": {}, "grpc_unary": {}}
    with Server("--log-level", "debug", threads=args.threads) as srv:
        for _ in range(args.rounds):
            for n in envs:
                row = in_process(bench_bin, [n], args.seconds, args.threads)[n]
                runs["in_process"].setdefault(n, []).append(row)
                runs["grpc_stream"].setdefault(n, []).append(grpc_rate(srv, n, args.seconds, True))
                runs["grpc_unary"].setdefault(n, []).append(grpc_rate(srv, n, args.seconds, False))
    for kind, per_n in runs.items():
        results[kind] = {
            n: {
                "envs": n,
                "env_steps_per_s": float(np.median([r["env_steps_per_s"] for r in rows])),
                "all": [r["env_steps_per_s"] for r in rows],
                "overhead_same_steps": float(
                    np.median([r.get("overhead_same_steps", np.nan) for r in rows])
                ),
            }
            for n, rows in per_n.items()
        }
    if not args.no_peers:
        results["gymnasium"] = gymnasium_rates(args.seconds)
        results["envpool"] = envpool_rates(envs, args.seconds, args.threads)

    results["load_after"] = os.getloadavg()[0]
    print(markdown(results, envs))
    if args.json:
        print(json.dumps(results, indent=1, default=str))
    return 0


def markdown(r: dict, envs: list[int]) -> str:
    lines = [
        f"Machine: {r['machine']}; server and envpool with {r['threads']} threads; "
        f"medians of {r['rounds']} alternating rounds; 1-minute load average "
        f"{r['load_before']:.1f} before, {r['load_after']:.1f} after.",
        "",
        "| envs | gRPC stream steps/s | gRPC unary steps/s | in-process steps/s | "
        "overhead 1 - stream / in-process | overhead, same steps timed in the server | "
        "sim s / wall s (stream) |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    best = 0.0
    for n in envs:
        s = r["grpc_stream"][n]["env_steps_per_s"]
        u = r["grpc_unary"][n]["env_steps_per_s"]
        p = r["in_process"][n]["env_steps_per_s"]
        best = max(best, s * OUR_DT)
        same = r["grpc_stream"][n]["overhead_same_steps"]
        lines.append(
            f"| {n} | {s:,.0f} | {u:,.0f} | {p:,.0f} | {100 * (1 - s / p):.1f}% | "
            f"{100 * same:.1f}% | {s * OUR_DT:,.1f} |"
        )
    g = r.get("gymnasium", {})
    e = r.get("envpool", {})
    if g or e:
        lines += [
            "",
            "| peer | envs | env steps/s | sim s / wall s |",
            "|---|---:|---:|---:|",
        ]
    if "sync" in g:
        for mode, label in (
            ("sync", "SyncVectorEnv, 1 core"),
            ("async", "AsyncVectorEnv, 2 procs"),
        ):
            rate = g[mode]["env_steps_per_s"]
            lines.append(
                f"| gymnasium {g['version']} Humanoid-v5 ({label}) | {g[mode]['envs']} | "
                f"{rate:,.0f} | {rate * HUMANOID_V5_DT:,.1f} |"
            )
    elif "error" in g:
        lines.append(f"| gymnasium | - | {g['error']} | - |")
    if "rows" in e:
        for n, row in e["rows"].items():
            rate = row["env_steps_per_s"]
            lines.append(
                f"| envpool {e['version']} Humanoid-v5 ({r['threads']} threads) | {n} | "
                f"{rate:,.0f} | {rate * HUMANOID_V5_DT:,.1f} |"
            )
    elif "error" in e:
        lines.append(f"| envpool | - | {e['error']} | - |")
    if "sync" in g:
        one = g["sync"]["env_steps_per_s"] * HUMANOID_V5_DT
        two = max(2 * one, g["async"]["env_steps_per_s"] * HUMANOID_V5_DT)
        lines += [
            "",
            f"Best gRPC simulated seconds per second: {best:,.1f}; that is "
            f"{best / one:.1f}x gymnasium on one core and {best / two:.1f}x gymnasium's best on "
            f"2 cores (the larger of 2 x its one-core rate and its 2-process async rate).",
        ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
