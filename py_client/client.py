"""gRPC session wrapper of the rollout service, with zero-copy NumPy views of its tensors.

The Python stubs are generated from proto/ into py_client/_gen/ by the build step, ``make
stubs`` (``python py_client/gen_proto.py``); no copy of them is kept in the tree, and importing
this module never runs protoc: where they are missing or older than the .proto file,
``load_stubs`` raises :class:`StubsMissing`, which names that command.

Tensors (proto ``Tensor``: dtype, shape, little-endian row-major bytes) become NumPy arrays
with ``np.frombuffer`` on the message's bytes: no copy, read-only. This module, vec_env.py and
server_process.py (the client library) do not import PyTorch; ``py_client.tensor_views.as_torch``
wraps such an array as a tensor sharing its memory, for the learner.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import grpc
import numpy as np

from py_client.constants import REPO_ROOT

PROTO_ROOT = REPO_ROOT / "proto"
PROTO_FILE = PROTO_ROOT / "rollout" / "v1" / "rollout.proto"
GEN_DIR = Path(__file__).resolve().parent / "_gen"

#: The command that generates the stubs (the build step; `make stubs` runs it).
GEN_COMMAND = "make stubs (or: python py_client/gen_proto.py)"

#: Default gRPC message limit (both directions), bytes: 1 GiB, for large batches.
MAX_MESSAGE_BYTES = 1 << 30


class StubsMissing(ImportError):
    """The generated gRPC stubs are missing, or older than the .proto file they come from."""


def _generated_files(gen_dir: Path) -> list[Path]:
    return [
        gen_dir / "rollout" / "v1" / "rollout_pb2.py",
        gen_dir / "rollout" / "v1" / "rollout_pb2_grpc.py",
    ]


def check_stubs(gen_dir: Path = GEN_DIR, proto_file: Path = PROTO_FILE) -> None:
    """Raise :class:`StubsMissing` (naming the command that generates them) where the stubs in
    `gen_dir` are missing or older than `proto_file` (not checked where there is no proto)."""
    files = _generated_files(gen_dir)
    missing = [f for f in files if not f.is_file()]
    if missing:
        raise StubsMissing(
            f"the gRPC stubs are not generated ({missing[0]} is missing): run {GEN_COMMAND}"
        )
    if proto_file.is_file() and min(f.stat().st_mtime for f in files) < proto_file.stat().st_mtime:
        raise StubsMissing(
            f"the gRPC stubs in {gen_dir} are older than {proto_file}: run {GEN_COMMAND}"
        )


def load_stubs() -> tuple[ModuleType, ModuleType]:
    """(rollout_pb2, rollout_pb2_grpc); :class:`StubsMissing` if missing or stale."""
    check_stubs()
    # protoc's Python code imports its own modules by the .proto's package path
    # (``from rollout.v1 import rollout_pb2``), so py_client/_gen is a root on sys.path.
    if str(GEN_DIR) not in sys.path:
        sys.path.insert(0, str(GEN_DIR))
    pb2 = importlib.import_module("rollout.v1.rollout_pb2")
    pb2_grpc = importlib.import_module("rollout.v1.rollout_pb2_grpc")
    return pb2, pb2_grpc


pb, pb_grpc = load_stubs()

_DTYPES = {
    pb.DTYPE_FLOAT32: np.dtype("<f4"),
    pb.DTYPE_FLOAT64: np.dtype("<f8"),
    pb.DTYPE_INT32: np.dtype("<i4"),
    pb.DTYPE_INT64: np.dtype("<i8"),
    pb.DTYPE_UINT8: np.dtype("u1"),
}
_CODES = {v: k for k, v in _DTYPES.items()}


def to_numpy(t) -> np.ndarray:
    """A read-only NumPy view of proto Tensor `t` (no copy of its bytes)."""
    if t.dtype not in _DTYPES:
        raise ValueError(f"tensor with unsupported dtype {t.dtype}")
    dtype = _DTYPES[t.dtype]
    shape = tuple(int(s) for s in t.shape)
    want = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if len(t.data) != want:
        raise ValueError(f"tensor of shape {shape} {dtype} holds {len(t.data)} bytes, not {want}")
    return np.frombuffer(t.data, dtype=dtype).reshape(shape)


def from_numpy(a: np.ndarray):
    """A proto Tensor holding `a` (as little-endian bytes; booleans as uint8; one copy)."""
    a = np.asarray(a)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    little = a.dtype.newbyteorder("<")
    code = next((c for c, dt in _DTYPES.items() if dt == little), None)
    if code is None:
        raise ValueError(f"no proto dtype for {a.dtype}")
    data = np.ascontiguousarray(a, dtype=_DTYPES[code]).tobytes()
    return pb.Tensor(dtype=code, shape=list(a.shape), data=data)


class StepResult:
    """NumPy views (read-only, zero-copy) of one StepResponse, one attribute per output that
    the session's spec lists (``SessionSpec.outputs``), named after its StepResponse field:
    ``r.observation`` [N, obs_dim], ``r.reward`` [N], ``r.terminated`` [N], ``r.q`` [N, nq],
    ... (the proto gives each one's shape, dtype, units and when it is sent), and
    ``step_count`` (the session's control steps). uint8 outputs are flags, viewed as bool. An
    output the response leaves out (those sent only with return_state, without it) is an empty
    array of its dtype. ``arrays`` holds them all by name, in the spec's order."""

    def __init__(self, arrays: dict[str, np.ndarray], step_count: int):
        self.arrays = arrays
        self.step_count = step_count

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(f"StepResult has no output {name!r} (it has {list(arrays)})")

    def replace(self, **arrays: np.ndarray) -> StepResult:
        """A copy with the outputs named in `arrays` replaced (the views themselves shared)."""
        unknown = set(arrays) - set(self.arrays)
        if unknown:
            raise ValueError(f"StepResult.replace: no output {sorted(unknown)}")
        return StepResult({**self.arrays, **arrays}, self.step_count)


def parse_step(msg, outputs) -> StepResult:
    """StepResult views of StepResponse `msg`, one per entry of `outputs` (the session spec's
    ``outputs``: each names the response field it reads, and gives its dtype)."""
    arrays = {}
    for out in outputs:
        name = out.name
        if msg.HasField(name) and len(getattr(msg, name).shape):
            a = to_numpy(getattr(msg, name))
        else:  # not sent (e.g. the state without return_state)
            a = np.zeros((0,), _DTYPES[out.dtype])
        arrays[name] = a.view(np.bool_) if out.dtype == pb.DTYPE_UINT8 else a
    return StepResult(arrays, int(msg.step_count))


def connect(address: str, max_message_bytes: int = MAX_MESSAGE_BYTES) -> grpc.Channel:
    """An insecure channel to `address` (HOST:PORT) with large message limits."""
    opts = [
        ("grpc.max_send_message_length", max_message_bytes),
        ("grpc.max_receive_message_length", max_message_bytes),
    ]
    return grpc.insecure_channel(address, options=opts)


class RolloutClient:
    """The service's RPCs on one channel (plain calls, messages in and out)."""

    def __init__(self, address: str, timeout_s: float = 600.0):
        self.address = address
        self.channel = connect(address)
        self.stub = pb_grpc.RolloutStub(self.channel)
        self.timeout_s = timeout_s

    def wait_ready(self, timeout_s: float = 5.0) -> None:
        """Block until the channel is connected; ServerUnavailable after `timeout_s`."""
        from py_client.cli import ServerUnavailable

        try:
            grpc.channel_ready_future(self.channel).result(timeout=timeout_s)
        except grpc.FutureTimeoutError:
            raise ServerUnavailable(
                f"no rollout server answering at {self.address} (waited {timeout_s:g} s); "
                "start one with `cargo run --release -p server`, or leave out --server to "
                "have one started"
            ) from None

    def server_info(self):
        return self.stub.GetServerInfo(pb.GetServerInfoRequest(), timeout=self.timeout_s)

    def create_session(self, config) -> Session:
        """A Session for SessionConfig `config`."""
        resp = self.stub.CreateSession(
            pb.CreateSessionRequest(config=config), timeout=self.timeout_s
        )
        return Session(self, resp.spec)

    def query_dynamics(self, model: str, q: np.ndarray, qd: np.ndarray | None = None):
        """Body positions (and dynamics) of states q [n, nq]; returns the response message."""
        q = np.asarray(q, np.float64)
        req = pb.QueryDynamicsRequest(model=model, q=from_numpy(q))
        if qd is not None:
            req.qd.CopyFrom(from_numpy(np.asarray(qd, np.float64)))
        return self.stub.QueryDynamics(req, timeout=self.timeout_s)

    def close(self) -> None:
        self.channel.close()


class Session:
    """One server session: its spec, and reset/step returning zero-copy StepResult views."""

    def __init__(self, client: RolloutClient, spec):
        self.client = client
        self.spec = spec
        self.id = spec.session_id
        self.num_envs = int(spec.num_envs)
        self.obs_dim = int(np.prod(spec.observation.shape))
        self.act_dim = int(np.prod(spec.action.shape))
        self.local_dim = int(np.prod(spec.local_features.shape)) if spec.local_features.shape else 0
        self.global_dim = (
            int(np.prod(spec.global_features.shape)) if spec.global_features.shape else 0
        )
        #: What the responses hold (SessionSpec.outputs), the list parse_step reads them by.
        self.outputs = list(spec.outputs)
        if not self.outputs:
            raise ValueError(
                f"the server at {client.address} announced no outputs in its session spec "
                "(SessionSpec.outputs): it is older than this client"
            )
        self.closed = False

    def reset(self, env_ids: list[int] | None = None, return_state: bool = False) -> StepResult:
        """Reset all envs (or `env_ids`) with reference state initialisation; with
        `return_state` the result also holds q, qd, body_pos and ref_body_pos."""
        req = pb.ResetRequest(
            session_id=self.id, env_ids=list(env_ids or []), return_state=return_state
        )
        return parse_step(self.client.stub.Reset(req, timeout=self.client.timeout_s), self.outputs)

    def step(self, actions: np.ndarray, return_state: bool = False) -> StepResult:
        """One control step; `actions` [num_envs, act_dim] in [-1, 1] (sent as float32).
        With `return_state` the result also holds q, qd, body_pos and ref_body_pos."""
        return self.step_async(actions, return_state)()

    def step_async(
        self, actions: np.ndarray, return_state: bool = False
    ) -> Callable[[], StepResult]:
        """:meth:`step` sent now; returns a function that waits for its result, so that the
        caller computes (e.g. another env group's actions) while the server steps."""
        a = np.ascontiguousarray(actions, dtype="<f4")
        if a.shape != (self.num_envs, self.act_dim):
            want = (self.num_envs, self.act_dim)
            raise ValueError(f"actions of shape {a.shape}, expected {want}")
        req = pb.StepRequest(session_id=self.id, actions=from_numpy(a), return_state=return_state)
        future = self.client.stub.Step.future(req, timeout=self.client.timeout_s)
        return lambda: parse_step(future.result(), self.outputs)

    def sample_reference(
        self, n: int, seed: int = 0, local_only: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(local_pairs [n, 2, local_dim], global_windows [n, global_dim]) reference samples;
        global_windows is None with `local_only` (the server then skips the k-frame windows).

        `seed` != 0 makes the draw a function of the seed alone (0 = session stream)."""
        return self.sample_reference_async(n, seed, local_only)()

    def sample_reference_async(
        self, n: int, seed: int = 0, local_only: bool = False
    ) -> Callable[[], tuple[np.ndarray, np.ndarray | None]]:
        """Sends the request of :meth:`sample_reference` now and returns a function that waits
        for its result, so that the server draws the samples while the caller computes."""
        req = pb.SampleReferenceRequest(
            session_id=self.id, num_samples=n, seed=seed, local_only=local_only
        )
        future = self.client.stub.SampleReference.future(req, timeout=self.client.timeout_s)

        def result() -> tuple[np.ndarray, np.ndarray | None]:
            resp = future.result()
            windows = to_numpy(resp.global_windows) if resp.HasField("global_windows") else None
            return to_numpy(resp.local_pairs), windows

        return result

    def query_reference(self, clip: int, times: list[float]):
        """The reference of clip `clip` at `times` (s): the QueryReferenceResponse message."""
        req = pb.QueryReferenceRequest(session_id=self.id, clip=clip, times=list(times))
        return self.client.stub.QueryReference(req, timeout=self.client.timeout_s)

    def close(self) -> None:
        """Close the session on the server (idempotent; errors of a gone server ignored)."""
        if self.closed:
            return
        self.closed = True
        try:
            self.client.stub.CloseSession(pb.CloseSessionRequest(session_id=self.id), timeout=10)
        except grpc.RpcError:
            pass
