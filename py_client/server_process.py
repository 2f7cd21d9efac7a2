"""Start the project's rollout server on a free loopback port, wait until it answers, stop it.

``ServerProcess`` launches ``target/release/server`` (built by ``cargo build --release
--workspace``) as ``server --addr 127.0.0.1:0 --port-file FILE --no-ansi [--threads N]``: the
server binds a port the OS picks (no race with other processes) and writes HOST:PORT to FILE
once listening. It then polls GetServerInfo until the service answers, and stops the process
(SIGTERM, then SIGKILL after a grace period) when ``stop`` is called, at interpreter exit
(atexit), on SIGTERM/SIGHUP, and, through PR_SET_PDEATHSIG on Linux, even when the Python
process is killed outright.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from py_client.constants import REPO_ROOT

DEFAULT_BINARY = REPO_ROOT / "target" / "release" / "server"

#: How long a start-up may take before it is abandoned, s (a server that retargets a dataset
#: of CMU clips on load takes tens of seconds on a busy 2-core machine).
STARTUP_TIMEOUT_S = 180.0


def _load_prctl():
    """libc's prctl, resolved here in the parent: loading a library (dlopen) between fork and
    exec in a process with other threads (gRPC's) can crash the child before it runs."""
    try:
        return ctypes.CDLL("libc.so.6", use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl() if sys.platform.startswith("linux") else None


#: Environment of a child Python tool (train.py, evaluate.py) that should end with its parent:
#: the parent's pid, read by :func:`die_with_parent_from_env` in the child.
DIE_WITH_PARENT_ENV = "PY_CLIENT_DIE_WITH_PARENT_PID"


def die_with_parent_env() -> dict[str, str]:
    """The environment for a child Python tool that ends when this process does (SIGTERM):
    the child sets PR_SET_PDEATHSIG itself, so no Python runs between fork and exec here (a
    ``preexec_fn`` in a process with threads can deadlock the child)."""
    return {**os.environ, DIE_WITH_PARENT_ENV: str(os.getpid())}


def die_with_parent_from_env() -> None:
    """In a child started with :func:`die_with_parent_env`: ask for SIGTERM when the parent
    dies, and end now if it already has (it died before the request)."""
    parent = os.environ.pop(DIE_WITH_PARENT_ENV, "")
    if not parent or _PRCTL is None:
        return
    _PRCTL(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if os.getppid() != int(parent):
        os.kill(os.getpid(), signal.SIGTERM)


class ServerProcess:
    """A server child process on 127.0.0.1:<free port>. Use as a context manager or call
    ``start`` / ``stop``. ``address`` is the HOST:PORT to connect to."""

    _live: list[ServerProcess] = []
    _handlers_installed = False

    def __init__(
        self,
        binary: str | Path = DEFAULT_BINARY,
        threads: int = 0,
        extra_args: list[str] | None = None,
        startup_timeout_s: float = STARTUP_TIMEOUT_S,
        bind_host: str = "127.0.0.1",
    ):
        """`threads`: physics threads (0 = the server's default, all cores); `bind_host`:
        the interface to listen on (loopback; "0.0.0.0" for the other nodes of a cluster)."""
        self.binary = Path(binary)
        if not self.binary.is_absolute():
            self.binary = REPO_ROOT / self.binary
        self.threads = threads
        self.extra_args = list(extra_args or [])
        self.startup_timeout_s = startup_timeout_s
        self.bind_host = bind_host
        self.proc: subprocess.Popen | None = None
        self.address = ""
        self.log_path: Path | None = None
        self._port_file: Path | None = None

    def start(self) -> str:
        """Launch the server and wait until GetServerInfo answers; returns the address."""
        if not self.binary.is_file():
            raise FileNotFoundError(
                f"server binary {self.binary} not found: build it with "
                "`cargo build --release --workspace` (or `make build`), or pass --server HOST:PORT"
            )
        fd, log = tempfile.mkstemp(prefix="rollout-server-", suffix=".log")
        self.log_path = Path(log)
        self._port_file = self.log_path.with_suffix(".addr")
        args = ["--addr", f"{self.bind_host}:0", "--port-file", str(self._port_file), "--no-ansi"]
        if self.threads:
            args += ["--threads", str(self.threads)]
        self.proc = subprocess.Popen(
            [str(self.binary), *args, *self.extra_args],
            stdout=fd,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            # The server sets PR_SET_PDEATHSIG itself (no Python between fork and exec).
            env={
                **os.environ,
                "ROLLOUT_SERVER_DIE_WITH_PARENT": "1",
                "ROLLOUT_SERVER_PARENT_PID": str(os.getpid()),
            },
        )
        os.close(fd)
        ServerProcess._live.append(self)
        self._install_handlers()
        self._wait_ready()
        return self.address

    def _wait_ready(self) -> None:
        from py_client.client import RolloutClient, grpc

        deadline = time.monotonic() + self.startup_timeout_s
        while not (self._port_file.is_file() and self._port_file.read_text().strip()):
            self._check_alive()
            if time.monotonic() > deadline:
                self.stop()
                raise TimeoutError(f"server did not start listening:\n{self.log_tail()}")
            time.sleep(0.05)
        self.address = self._port_file.read_text().strip()
        client = RolloutClient(self.address, timeout_s=2.0)
        try:
            while True:
                self._check_alive()
                try:
                    client.server_info()
                    return
                except grpc.RpcError:
                    if time.monotonic() > deadline:
                        self.stop()
                        raise TimeoutError(
                            f"server at {self.address} did not answer within "
                            f"{self.startup_timeout_s:.0f} s:\n{self.log_tail()}"
                        ) from None
                    time.sleep(0.1)
        finally:
            client.close()

    def _check_alive(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            code = None if self.proc is None else self.proc.returncode
            raise RuntimeError(f"server exited with code {code} at start-up:\n{self.log_tail()}")

    def log_tail(self, n: int = 40) -> str:
        """The last `n` lines of the server's output."""
        if not self.log_path or not self.log_path.is_file():
            return ""
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])

    def stop(self, grace_s: float = 5.0) -> None:
        """Stop the server: SIGTERM, then SIGKILL after `grace_s` seconds. Idempotent."""
        proc, self.proc = self.proc, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self in ServerProcess._live:
            ServerProcess._live.remove(self)
        if self.log_path is not None:
            for path in (self.log_path, self._port_file or self.log_path):
                with contextlib.suppress(OSError):
                    path.unlink()
            self.log_path = None

    def __enter__(self) -> ServerProcess:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @classmethod
    def _stop_all(cls) -> None:
        for s in list(cls._live):
            s.stop()

    @classmethod
    def _install_handlers(cls) -> None:
        if cls._handlers_installed:
            return
        cls._handlers_installed = True
        atexit.register(cls._stop_all)

        def handler(signum, frame):
            cls._stop_all()
            raise SystemExit(128 + signum)

        for sig in (signal.SIGTERM, signal.SIGHUP):
            with contextlib.suppress(ValueError, OSError):  # not the main thread
                if signal.getsignal(sig) in (signal.SIG_DFL, None):
                    signal.signal(sig, handler)
        # SIGINT raises KeyboardInterrupt, which unwinds to `with`/atexit: nothing to add.
