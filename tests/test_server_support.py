"""Helpers of the rollout-server end-to-end tests (tests/test_server_*.py).

``Server`` starts the built binary target/release/server on 127.0.0.1 port 0 with
``--port-file``, waits until GetServerInfo answers, and always stops it (SIGTERM, then SIGKILL).
Tensors go through ``to_numpy`` / ``tensor``; the stubs are the build step's
(``make stubs``), loaded as py_client.client does.
Nothing here skips: an unbuilt binary fails the test with what to do.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from pathlib import Path

import grpc
import numpy as np
import pytest

# The stubs of the build step (`make stubs`): py_client.client raises a clear error where they
# are missing or stale.
from py_client.client import pb, pb_grpc

REPO_ROOT = Path(__file__).resolve().parent.parent
#: The binary under test; $ROLLOUT_SERVER_BINARY overrides the default build output.
SERVER_BINARY = Path(
    os.environ.get("ROLLOUT_SERVER_BINARY", str(REPO_ROOT / "target" / "release" / "server"))
)
MAX_MESSAGE = 512 << 20

_DTYPES = {
    pb.DTYPE_FLOAT32: np.float32,
    pb.DTYPE_FLOAT64: np.float64,
    pb.DTYPE_INT32: np.int32,
    pb.DTYPE_INT64: np.int64,
    pb.DTYPE_UINT8: np.uint8,
}
_CODES = {np.dtype(v): k for k, v in _DTYPES.items()}


def to_numpy(t) -> np.ndarray:
    """A wire tensor as a NumPy array (little-endian, row-major)."""
    dt = np.dtype(_DTYPES[t.dtype]).newbyteorder("<")
    return np.frombuffer(t.data, dtype=dt).reshape(tuple(t.shape))


def tensor(a: np.ndarray):
    """A NumPy array as a wire tensor."""
    a = np.ascontiguousarray(a)
    le = a.astype(a.dtype.newbyteorder("<"), copy=False)
    return pb.Tensor(dtype=_CODES[np.dtype(a.dtype.type)], shape=list(a.shape), data=le.tobytes())


class Server:
    """The server binary on a free loopback port; a context manager that always stops it."""

    def __init__(self, *args: str, threads: int = 2):
        self.args = ["--threads", str(threads), *args]
        self.proc: subprocess.Popen | None = None
        self.address = ""
        self._tmp = tempfile.TemporaryDirectory(prefix="rollout-server-test-")
        self.log_path = Path(self._tmp.name) / "server.log"

    def __enter__(self) -> Server:
        if not SERVER_BINARY.is_file():
            pytest.fail(
                f"{SERVER_BINARY} is missing: build it with `cargo build --release -p server`"
            )
        port_file = Path(self._tmp.name) / "port"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in stop)
        self.proc = subprocess.Popen(
            [
                str(SERVER_BINARY),
                "--addr",
                "127.0.0.1:0",
                "--port-file",
                str(port_file),
                "--no-ansi",
                *self.args,
            ],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 60
        while not (port_file.is_file() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                pytest.fail(f"server did not start:\n{self.log()}")
            time.sleep(0.02)
        self.address = port_file.read_text().strip()
        for _ in range(200):
            try:
                with self.channel() as ch:
                    pb_grpc.RolloutStub(ch).GetServerInfo(pb.GetServerInfoRequest(), timeout=2)
                return self
            except grpc.RpcError:
                time.sleep(0.05)
        self.stop()
        pytest.fail(f"server at {self.address} does not answer:\n{self.log()}")

    def __exit__(self, *exc) -> None:
        self.stop()

    def channel(self) -> grpc.Channel:
        return grpc.insecure_channel(
            self.address,
            options=[
                ("grpc.max_receive_message_length", MAX_MESSAGE),
                ("grpc.max_send_message_length", MAX_MESSAGE),
            ],
        )

    def stub(self):
        self._channel = getattr(self, "_channel", None) or self.channel()
        return pb_grpc.RolloutStub(self._channel)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.is_file() else ""

    def stop(self, grace_s: float = 10.0) -> int | None:
        """SIGTERM, then SIGKILL after `grace_s`; returns the exit code. Idempotent."""
        ch = getattr(self, "_channel", None)
        if ch is not None:
            ch.close()
            self._channel = None
        proc, self.proc = self.proc, None
        code = None
        if proc is not None:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=grace_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=grace_s)
            code = proc.returncode
        if getattr(self, "_log", None) is not None:
            self._log.close()
            self._log = None
        return code


def session_config(num_envs: int, seed: int = 0, **kw):
    """A session config with termination on and short episodes unless told otherwise."""
    args = {"num_envs": num_envs, "seed": seed, "enable_termination": True, "episode_length": 20}
    args.update(kw)
    return pb.SessionConfig(**args)


def create(stub, cfg):
    return stub.CreateSession(pb.CreateSessionRequest(config=cfg), timeout=60).spec


def random_actions(rng: np.random.Generator, n: int, nu: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, size=(n, nu)).astype(np.float32)


def test_tensor_round_trip():
    a = np.arange(12, dtype=np.float32).reshape(3, 4) - 5.5
    np.testing.assert_array_equal(to_numpy(tensor(a)), a)
    b = np.array([[1, 0, 1]], dtype=np.uint8)
    np.testing.assert_array_equal(to_numpy(tensor(b)), b)
