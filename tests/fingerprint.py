"""Behaviour fingerprint of the product: what a refactor must leave bit for bit as it was.

Records SHA-256 digests of (1) every response of a fixed gRPC script against the real server
(Reset, 40 Steps with state, SampleReference, QueryReference, QueryDynamics; per response
field, so a difference names the field) and (2) a 3-iteration training run of each algorithm
(`train.py` through its `main`, 1 torch thread): the final checkpoint's tensors and every
metric except wall times. Record before a change and after it, on the same machine and build
flags, then compare:

    .venv/bin/python tests/fingerprint.py record /tmp/before.json
    ... change, rebuild ...
    .venv/bin/python tests/fingerprint.py record /tmp/after.json
    .venv/bin/python tests/fingerprint.py compare /tmp/before.json /tmp/after.json

The session spec is recorded too but compared separately (`spec` section): a change that adds
spec fields on purpose shows there and nowhere else. Not a test (pytest collects test_*.py
only): floating-point results depend on the CPU, so fingerprints are only comparable between
builds on one machine.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

#: Sizes of the scripted session: small enough to run in seconds, with resets and terminations.
NUM_ENVS = 12
STEPS = 40
EPISODE_LENGTH = 15
#: Per-metric keys that measure time, not behaviour.
TIMING_PREFIXES = ("perf/", "time/", "charts/sps")
TIMING_KEYS = {"wall_s", "time", "timestamp"}


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()


def _message_fields(msg) -> dict[str, str]:
    """One digest per set field of a protobuf message (tensors: dtype, shape and bytes)."""
    out = {}
    for field, value in msg.ListFields():
        out[field.name] = (
            _digest(value.SerializeToString())
            if hasattr(value, "SerializeToString")
            else _digest(repr(value).encode())
        )
    return out


def _accumulate(acc: dict[str, str], prefix: str, fields: dict[str, str]) -> None:
    for name, d in fields.items():
        key = f"{prefix}.{name}"
        acc[key] = _digest(acc.get(key, "").encode(), d.encode())


def record_rpc(address: str) -> tuple[dict[str, str], dict[str, str]]:
    import grpc

    from py_client.client import load_stubs

    pb2, pb2_grpc = load_stubs()
    channel = grpc.insecure_channel(
        address,
        options=[("grpc.max_receive_message_length", 1 << 30)],
    )
    stub = pb2_grpc.RolloutStub(channel)
    cfg = pb2.SessionConfig(
        num_envs=NUM_ENVS,
        seed=20261224,
        episode_length=EPISODE_LENGTH,
        enable_termination=True,
        tracking_termination_m=0.3,
        reference_frames_in_obs=2,
    )
    spec = stub.CreateSession(pb2.CreateSessionRequest(config=cfg)).spec
    sid = spec.session_id
    spec_fields = {k: v for k, v in _message_fields(spec).items() if k != "session_id"}
    acc: dict[str, str] = {}
    _accumulate(acc, "reset", _message_fields(stub.Reset(pb2.ResetRequest(session_id=sid))))
    action_dim = list(spec.action.shape)[0]
    rng = np.random.default_rng(5)
    for t in range(STEPS):
        a = rng.uniform(-1.0, 1.0, (NUM_ENVS, action_dim)).astype(np.float32)
        tensor = pb2.Tensor(dtype=pb2.DTYPE_FLOAT32, shape=list(a.shape), data=a.tobytes())
        req = pb2.StepRequest(session_id=sid, actions=tensor, return_state=t % 3 == 0)
        _accumulate(acc, "step", _message_fields(stub.Step(req)))
    partial = stub.Reset(pb2.ResetRequest(session_id=sid, env_ids=[1, 4], return_state=True))
    _accumulate(acc, "partial_reset", _message_fields(partial))
    for seed in (0, 0, 11):
        s = stub.SampleReference(
            pb2.SampleReferenceRequest(session_id=sid, num_samples=64, seed=seed)
        )
        _accumulate(acc, "sample_reference", _message_fields(s))
    q = stub.QueryReference(
        pb2.QueryReferenceRequest(session_id=sid, clip=0, times=[0.0, 0.37, 5.0])
    )
    _accumulate(acc, "query_reference", _message_fields(q))
    nq, nv = partial.q.shape[1], partial.qd.shape[1]
    qs = np.frombuffer(partial.q.data, np.float64).reshape(-1, nq)[:2].copy()
    qd = np.full((2, nv), 0.2)
    tau = np.full((2, nv), 0.5)

    def f64(x: np.ndarray):
        return pb2.Tensor(dtype=pb2.DTYPE_FLOAT64, shape=list(x.shape), data=x.tobytes())

    d = stub.QueryDynamics(pb2.QueryDynamicsRequest(q=f64(qs), qd=f64(qd), tau=f64(tau)))
    _accumulate(acc, "query_dynamics", _message_fields(d))
    stub.CloseSession(pb2.CloseSessionRequest(session_id=sid))
    channel.close()
    return acc, spec_fields


def _is_timing(key: str) -> bool:
    return key in TIMING_KEYS or key.startswith(TIMING_PREFIXES)


def record_training(address: str, algo: str) -> dict[str, str]:
    import torch

    from py_client import checkpoint as ckpt
    from py_client.train import main

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / algo
        args = ["--algo", algo, "--server", address, "--run-dir", str(run), "--iterations", "3"]
        args += ["--num-envs", "16", "--ppo.steps_per_iter", "8", "--ppo.minibatches", "2"]
        args += ["--disc.minibatch_size", "64", "--eval_envs", "4", "--eval_steps", "10"]
        args += ["--eval_every", "3", "--checkpoint_every", "2", "--progress", "false"]
        args += ["--torch_threads", "1", "--seed", "3"]
        assert main(args) == 0
        out = {}
        for name in ("metrics.jsonl", "eval.jsonl"):
            lines = [json.loads(x) for x in (run / name).read_text().splitlines()]
            kept = [{k: v for k, v in x.items() if not _is_timing(k)} for x in lines]
            out[name] = _digest(json.dumps(kept, sort_keys=True).encode())
        state = ckpt.load(ckpt.latest(run))
        tensors: list[bytes] = []

        def walk(prefix: str, obj) -> None:
            if isinstance(obj, torch.Tensor):
                tensors.append(prefix.encode() + obj.detach().cpu().contiguous().numpy().tobytes())
            elif isinstance(obj, dict):
                for k in sorted(obj, key=str):
                    if k not in ("config", "wall_s", "saved_at"):
                        walk(f"{prefix}/{k}", obj[k])
            elif isinstance(obj, (list, tuple)):
                for i, v in enumerate(obj):
                    walk(f"{prefix}/{i}", v)
            elif isinstance(obj, np.ndarray):
                tensors.append(prefix.encode() + obj.tobytes())

        walk("", state)
        out["checkpoint_tensors"] = _digest(*tensors)
        return out


def record(path: Path, algos: list[str]) -> None:
    from py_client.server_process import DEFAULT_BINARY, ServerProcess

    result: dict[str, dict] = {}
    with ServerProcess(DEFAULT_BINARY) as proc:
        result["rpc"], result["spec"] = record_rpc(proc.address)
        result["training"] = {algo: record_training(proc.address, algo) for algo in algos}
    path.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    n = len(result["rpc"]) + sum(len(v) for v in result["training"].values())
    print(f"{path}: {n} digests")


def compare(a_path: Path, b_path: Path) -> int:
    a, b = json.loads(a_path.read_text()), json.loads(b_path.read_text())
    bad = 0
    for section in ("rpc", "training", "spec"):
        flat_a = _flatten(a.get(section, {}))
        flat_b = _flatten(b.get(section, {}))
        for key in sorted(set(flat_a) | set(flat_b)):
            if flat_a.get(key) != flat_b.get(key):
                print(f"DIFFERS {section}: {key}")
                bad += section != "spec"
        print(f"{section}: {len(flat_a)} digests compared")
    print("identical" if bad == 0 else f"{bad} differences outside the spec")
    return 1 if bad else 0


def _flatten(d: dict, prefix: str = "") -> dict[str, str]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--algos", default="amp,adaptive,hier")
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = p.parse_args()
    if args.cmd == "record":
        record(args.out, [x for x in args.algos.split(",") if x])
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
