"""One learner's envs split across several rollout servers, stepped concurrently.

``MultiSession(clients, config)`` has the interface of :class:`py_client.client.Session`
(``spec``, ``num_envs``, ``reset``, ``step``, ``sample_reference(_async)``,
``query_reference``, ``close``) over one session per server:

- the ``config.num_envs`` envs are split into contiguous blocks, one per server, of sizes as
  equal as possible (the first ``num_envs % len(clients)`` blocks one env larger);
- block b's session is created with ``SessionConfig.env_id_offset`` = the global index of its
  first env, so every env draws its episodes from the stream of its global index: 1 server ×
  128 envs and 2 servers × 64 envs give bit-identical rollouts (tests/test_multi_server.py);
- ``reset`` and ``step`` send one request to every server at once (gRPC futures, one call in
  flight per server) and concatenate the responses' arrays in env order;
- reference samples for the discriminators (``sample_reference``) and reference queries come
  from the first server's session: every server serves the same dataset, and samples drawn
  with a seed (what train.py asks for) depend only on (seed, request), so which server draws
  them does not matter (with seed 0, the session's own stream, they are block 0's).

Fault handling (``replace``): when a server stops answering (UNAVAILABLE or DEADLINE_EXCEEDED
on Reset/Step) and the session was given a ``replace`` callback (block index → a new
``RolloutClient``, e.g. a restarted :class:`~py_client.server_process.ServerProcess`), the
block's session is created again on the new server (same env block, a seed drawn for the
restart, so fresh episodes) and reset. The step that failed returns, for that block's envs,
the new episodes' first observations, reward 0, ``truncated`` True and as ``final_*`` rows the
last observation and features the learner saw for them: the learner bootstraps there, losing
at most those envs' last transition (the action that was never stepped). A reference request
to a dead first server is answered by the next server. A server found dead when
the sessions are created (train.py re-seeds them at every checkpoint boundary) is replaced
first. Without ``replace`` the error propagates.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from py_client.client import RolloutClient, Session, StepResult, from_numpy, grpc, parse_step, pb

#: Status codes that mean "this server is gone", not "this request was wrong".
LOST_SERVER_CODES = (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)


def split_envs(num_envs: int, parts: int) -> list[tuple[int, int]]:
    """(offset, count) of `parts` contiguous blocks covering `num_envs` envs, sizes as equal as
    possible (the first ``num_envs % parts`` one larger). Every block holds at least one env."""
    if parts < 1:
        raise ValueError(f"split_envs: at least one server, got {parts}")
    if num_envs < parts:
        raise ValueError(f"{num_envs} envs cannot be split across {parts} servers (>= 1 each)")
    base, extra = divmod(num_envs, parts)
    blocks, offset = [], 0
    for b in range(parts):
        n = base + (1 if b < extra else 0)
        blocks.append((offset, n))
        offset += n
    return blocks


def _concat(results: list[StepResult]) -> StepResult:
    """The blocks' results as one, arrays concatenated along the env axis."""
    arrays = {}
    for name in results[0].arrays:
        parts = [r.arrays[name] for r in results]
        if all(
            p.ndim and p.shape[0] == r.observation.shape[0]
            for p, r in zip(parts, results, strict=True)
        ):
            arrays[name] = np.concatenate(parts)
        else:  # an output the server did not send (empty): empty for the whole batch too
            arrays[name] = parts[0]
    return StepResult(arrays, results[0].step_count)


class MultiSession:
    """Sessions on several servers acting as one (see the module docstring)."""

    def __init__(
        self,
        clients: list[RolloutClient],
        config,
        replace: Callable[[int], RolloutClient] | None = None,
    ):
        if config.start_clips or config.start_times:
            raise ValueError("MultiSession: fixed starts (start_clips) need a single server")
        if config.env_id_offset:
            raise ValueError("MultiSession: config.env_id_offset is set per server; leave it 0")
        # The caller's list itself (when a list), so that a replacement shows there too.
        self.clients = clients if isinstance(clients, list) else list(clients)
        self.config = config
        self.replace = replace
        self.blocks = split_envs(int(config.num_envs), len(self.clients))
        self.sessions: list[Session] = []
        try:
            for b in range(len(self.clients)):
                try:
                    self.sessions.append(self._create(b))
                except grpc.RpcError as e:  # a server gone between sessions: replace it
                    if self.replace is None or e.code() not in LOST_SERVER_CODES:
                        raise
                    self.clients[b] = self.replace(b)
                    self.sessions.append(self._create(b))
        except BaseException:
            self.close()
            raise
        first = self.sessions[0]
        self.spec = pb.SessionSpec()
        self.spec.CopyFrom(first.spec)
        self.spec.num_envs = int(config.num_envs)
        self.spec.config.num_envs = int(config.num_envs)
        self.spec.config.env_id_offset = 0
        self.id = ",".join(s.id for s in self.sessions)
        self.num_envs = int(config.num_envs)
        self.obs_dim, self.act_dim = first.obs_dim, first.act_dim
        self.local_dim, self.global_dim = first.local_dim, first.global_dim
        self.outputs = first.outputs
        self.closed = False
        #: Servers replaced so far (each replacement also picks the restarted block's seed).
        self.replacements = 0
        self._last: list[StepResult | None] = [None] * len(self.sessions)

    def _create(self, b: int, seed: int | None = None) -> Session:
        offset, n = self.blocks[b]
        cfg = pb.SessionConfig()
        cfg.CopyFrom(self.config)
        cfg.num_envs, cfg.env_id_offset = n, offset
        if seed is not None:
            cfg.seed = seed
        return self.clients[b].create_session(cfg)

    def _gather(self, send: Callable[[int], object], parse, stepping: bool) -> StepResult:
        """Sends request `send(b)` to every block at once; the merged results."""
        futures = [send(b) for b in range(len(self.sessions))]
        results: list[StepResult] = []
        for b, fut in enumerate(futures):
            try:
                results.append(parse(fut.result()))
            except grpc.RpcError as e:
                if self.replace is None or e.code() not in LOST_SERVER_CODES:
                    raise
                results.append(self._replace_block(b, stepping))
        self._last = results
        return _concat(results)

    def _replace_block(self, b: int, stepping: bool) -> StepResult:
        """Re-creates block `b` on a replacement server; its envs' result (module docstring)."""
        self.replacements += 1
        self.clients[b] = self.replace(b)  # the owner of `replace` closes the old client
        seed = int(
            np.random.SeedSequence(
                [self.config.seed & 0xFFFFFFFF, b, self.replacements]
            ).generate_state(2, np.uint64)[0]
        )
        self.sessions[b].closed = True  # its server is gone: nothing to close
        self.sessions[b] = self._create(b, seed=seed or 1)
        fresh = self.sessions[b].reset()
        prev = self._last[b]
        if prev is None or not stepping:  # a failed reset: the fresh reset is its answer
            return fresh
        n = self.blocks[b][1]
        return fresh.replace(
            reward=np.zeros(n, np.float32),
            reward_components=np.zeros_like(prev.reward_components),
            terminated=np.zeros(n, np.bool_),
            truncated=np.ones(n, np.bool_),
            final_observation=prev.observation,
            final_local_features=prev.local_features,
            final_global_features=prev.global_features,
            pose_error=prev.pose_error,
            global_error=prev.global_error,
        )

    def _parse(self, msg) -> StepResult:
        """A response message parsed by the spec's outputs (a block's kept result as it is)."""
        return msg if isinstance(msg, StepResult) else parse_step(msg, self.outputs)

    def reset(self, env_ids: list[int] | None = None, return_state: bool = False) -> StepResult:
        """Reset all envs (or the global indices `env_ids`) on every server."""
        per_block: list[list[int] | None] = [None] * len(self.sessions)
        if env_ids:
            per_block = [[] for _ in self.sessions]
            for g in env_ids:
                g = int(g)
                if not 0 <= g < self.num_envs:
                    raise ValueError(f"env id {g} outside [0, {self.num_envs})")
                b = next(i for i, (o, n) in enumerate(self.blocks) if o <= g < o + n)
                per_block[b].append(g - self.blocks[b][0])

        def send(b: int):
            ids = per_block[b]
            if ids == []:  # nothing of this block to reset (an empty list would reset all)
                if self._last[b] is None:
                    raise ValueError("MultiSession.reset: reset every env once before env_ids")
                return _Done(self._last[b])
            req = pb.ResetRequest(
                session_id=self.sessions[b].id, env_ids=ids or [], return_state=return_state
            )
            s = self.sessions[b]
            return s.client.stub.Reset.future(req, timeout=s.client.timeout_s)

        return self._gather(send, self._parse, stepping=False)

    def step(self, actions: np.ndarray, return_state: bool = False) -> StepResult:
        """One control step of every env; `actions` [num_envs, act_dim]."""
        a = np.ascontiguousarray(actions, dtype="<f4")
        if a.shape != (self.num_envs, self.act_dim):
            want = (self.num_envs, self.act_dim)
            raise ValueError(f"actions of shape {a.shape}, expected {want}")

        def send(b: int):
            o, n = self.blocks[b]
            s = self.sessions[b]
            req = pb.StepRequest(
                session_id=s.id, actions=from_numpy(a[o : o + n]), return_state=return_state
            )
            return s.client.stub.Step.future(req, timeout=s.client.timeout_s)

        return self._gather(send, self._parse, stepping=True)

    def sample_reference(self, n: int, seed: int = 0, local_only: bool = False):
        """Reference samples from the first server's session (module docstring)."""
        return self.sample_reference_async(n, seed, local_only)()

    def sample_reference_async(self, n: int, seed: int = 0, local_only: bool = False):
        """Sent to the first server now; where that server is gone, the result is drawn from
        the next one (with `seed` != 0 the samples are a function of the seed alone, so any
        server gives the same; the dead server itself is replaced at the next reset or step)."""
        pending = self.sessions[0].sample_reference_async(n, seed, local_only)

        def result():
            try:
                return pending()
            except grpc.RpcError as e:
                if self.replace is None or e.code() not in LOST_SERVER_CODES:
                    raise
                for s in self.sessions[1:]:
                    try:
                        return s.sample_reference(n, seed, local_only)
                    except grpc.RpcError as e2:
                        if e2.code() not in LOST_SERVER_CODES:
                            raise
                raise

        return result

    def query_reference(self, clip: int, times: list[float]):
        return self.sessions[0].query_reference(clip, times)

    def close(self) -> None:
        """Close every server's session (idempotent)."""
        for s in self.sessions:
            s.close()
        self.closed = True


class _Done:
    """A finished 'future' (a block that a partial reset leaves alone)."""

    def __init__(self, result: StepResult):
        self._result = result

    def result(self) -> StepResult:
        return self._result
