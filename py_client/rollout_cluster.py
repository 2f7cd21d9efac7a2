"""Several rollout servers for one learner: started here (``LocalServers``) or placed by Ray
(``RolloutCluster``), health-checked, replaced when one dies, stopped at exit.

Both have the same small interface, which train.py uses:

- ``start()`` → the servers' addresses (HOST:PORT), once every one answers GetServerInfo;
- ``clients`` — one :class:`~py_client.client.RolloutClient` per server, in block order;
- ``replace(b)`` → a client of a new server that takes the place of server `b` (the old one
  is stopped if it still runs); what :class:`~py_client.multi_session.MultiSession` calls when
  a server stops answering;
- ``stop()`` — every server stopped (also at exit: context manager, atexit; a
  ServerProcess's server dies with the process that started it).

``LocalServers(n, ...)`` starts `n` :class:`~py_client.server_process.ServerProcess` children
on loopback. ``RolloutCluster(n, ...)`` starts each server inside a Ray actor that reserves
``num_cpus`` CPUs (default: the server's physics threads, at least 1), so Ray spreads the
servers over the cluster's nodes: on one machine a local Ray instance of its own
(``ray_address`` = ''; never the instance of another program on the machine), on a cluster
``ray_address`` = the head's HOST:PORT (or 'auto'). On a cluster the servers bind every
interface of their node and are addressed by the node's IP; the server binary and the dataset
manifests (and the mocap files they name) must exist on every node at the same path (a shared
filesystem, or the same checkout on every node; see README.md).
"""

from __future__ import annotations

import atexit
import contextlib
import tempfile
from pathlib import Path

from py_client.client import RolloutClient
from py_client.server_process import DEFAULT_BINARY, ServerProcess


class LocalServers:
    """`n` servers on this machine's loopback, as ServerProcess children."""

    def __init__(
        self,
        n: int,
        binary: str | Path = DEFAULT_BINARY,
        threads: int = 0,
        extra_args: list[str] | None = None,
    ):
        if n < 1:
            raise ValueError(f"LocalServers: at least one server, got {n}")
        self.n = n
        self.binary, self.threads, self.extra_args = binary, threads, list(extra_args or [])
        self.procs: list[ServerProcess] = []
        self.clients: list[RolloutClient] = []
        #: Servers started to replace dead ones so far.
        self.replaced = 0

    def _start_one(self) -> tuple[ServerProcess, RolloutClient]:
        proc = ServerProcess(self.binary, threads=self.threads, extra_args=self.extra_args)
        address = proc.start()
        client = RolloutClient(address)
        client.wait_ready(30.0)
        return proc, client

    def start(self) -> list[str]:
        try:
            for _ in range(self.n):
                proc, client = self._start_one()
                self.procs.append(proc)
                self.clients.append(client)
        except BaseException:
            self.stop()
            raise
        return [c.address for c in self.clients]

    def pids(self) -> list[int]:
        """The servers' process ids (for tests that kill one)."""
        return [p.proc.pid if p.proc is not None else -1 for p in self.procs]

    def replace(self, b: int) -> RolloutClient:
        self.procs[b].stop(grace_s=1.0)
        self.clients[b].close()
        self.procs[b], self.clients[b] = self._start_one()
        self.replaced += 1
        return self.clients[b]

    def stop(self) -> None:
        for c in self.clients:
            c.close()
        for p in self.procs:
            p.stop()
        self.clients, self.procs = [], []

    def __enter__(self) -> LocalServers:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class _ServerActor:
    """Body of the Ray actor: one ServerProcess on the actor's node."""

    def __init__(self, binary: str, threads: int, extra_args: list[str], public: bool):
        import ray

        self.public = public
        self.node_ip = ray.util.get_node_ip_address()
        self.proc = ServerProcess(
            binary,
            threads=threads,
            extra_args=extra_args,
            bind_host="0.0.0.0" if public else "127.0.0.1",
        )

    def start(self) -> str:
        address = self.proc.start()
        port = address.rsplit(":", 1)[1]
        return f"{self.node_ip}:{port}" if self.public else f"127.0.0.1:{port}"

    def pid(self) -> int:
        return self.proc.proc.pid if self.proc.proc is not None else -1

    def node_id(self) -> str:
        import ray

        return ray.get_runtime_context().get_node_id()

    def stop(self) -> None:
        self.proc.stop()


class RolloutCluster:
    """`n` servers placed by Ray, each in an actor reserving `num_cpus` CPUs (module doc)."""

    def __init__(
        self,
        n: int,
        binary: str | Path = DEFAULT_BINARY,
        threads: int = 0,
        extra_args: list[str] | None = None,
        ray_address: str = "",
        num_cpus: float = 0,
    ):
        if n < 1:
            raise ValueError(f"RolloutCluster: at least one server, got {n}")
        self.n = n
        self.binary = str(Path(binary).resolve()) if Path(binary).exists() else str(binary)
        self.threads, self.extra_args = threads, list(extra_args or [])
        self.ray_address = ray_address
        self.num_cpus = num_cpus or max(1, threads)
        self.actors: list = []
        self.clients: list[RolloutClient] = []
        self.replaced = 0
        self._own_ray = False
        self._temp_dir: tempfile.TemporaryDirectory | None = None
        self._actor_cls = None

    def _init_ray(self) -> None:
        import ray

        if ray.is_initialized():
            return
        if self.ray_address:
            ray.init(address=self.ray_address, log_to_driver=False)
        else:
            # A Ray instance of our own ("local"), in its own temp dir: never the instance of
            # another program on this machine (e.g. a study's Tune run).
            self._temp_dir = tempfile.TemporaryDirectory(prefix="rollout-ray-")
            ray.init(
                address="local",
                num_cpus=max(int(self.num_cpus * self.n), 1),
                include_dashboard=False,
                object_store_memory=80 * 1024 * 1024,
                log_to_driver=False,
                _temp_dir=self._temp_dir.name,
            )
        self._own_ray = True
        atexit.register(self.stop)

    def _start_one(self):
        import ray

        if self._actor_cls is None:
            self._actor_cls = ray.remote(_ServerActor)
        public = bool(self.ray_address)
        actor = self._actor_cls.options(num_cpus=self.num_cpus).remote(
            self.binary, self.threads, self.extra_args, public
        )
        address = ray.get(actor.start.remote())
        client = RolloutClient(address)
        client.wait_ready(30.0)
        client.server_info()  # the health check: the service answers
        return actor, client

    def start(self) -> list[str]:
        self._init_ray()
        try:
            for _ in range(self.n):
                actor, client = self._start_one()
                self.actors.append(actor)
                self.clients.append(client)
        except BaseException:
            self.stop()
            raise
        return [c.address for c in self.clients]

    def pids(self) -> list[int]:
        """The server processes' ids (on their nodes)."""
        import ray

        return ray.get([a.pid.remote() for a in self.actors])

    def node_ids(self) -> list[str]:
        """The Ray node each server runs on."""
        import ray

        return ray.get([a.node_id.remote() for a in self.actors])

    def _kill(self, actor) -> None:
        import ray

        with contextlib.suppress(Exception):
            ray.get(actor.stop.remote(), timeout=10)
        with contextlib.suppress(Exception):
            ray.kill(actor)

    def replace(self, b: int) -> RolloutClient:
        self.clients[b].close()
        self._kill(self.actors[b])
        self.actors[b], self.clients[b] = self._start_one()
        self.replaced += 1
        return self.clients[b]

    def stop(self) -> None:
        for c in self.clients:
            c.close()
        for a in self.actors:
            self._kill(a)
        self.clients, self.actors = [], []
        if self._own_ray:
            import ray

            self._own_ray = False
            with contextlib.suppress(Exception):
                ray.shutdown()
        if self._temp_dir is not None:
            with contextlib.suppress(OSError):
                self._temp_dir.cleanup()
            self._temp_dir = None

    def __enter__(self) -> RolloutCluster:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
