"""One learner's envs split across several rollout servers, stepped concurrently.

``MultiSession(clients, config, groups=G)`` has the interface of
:class:`py_client.client.Session` (``spec``, ``num_envs``, ``reset``, ``step``,
``sample_reference(_async)``, ``query_reference``, ``close``) over one session per block:

- the ``config.num_envs`` envs are split into G contiguous groups (the pipeline groups of
  py_client/collect.py; G = 1 by default), and each group into contiguous blocks, one per
  server, all of sizes as equal as possible (``split_envs``); block b = g * S + s is group g's
  part on server s (S servers), so with G = 1 the blocks are the servers;
- block b's session is created with ``SessionConfig.env_id_offset`` = the global index of its
  first env, so every env draws its episodes from the stream of its global index: 1 server ×
  128 envs and 2 servers × 64 envs give bit-identical rollouts (tests/test_multi_server.py),
  and so do 2 groups of 64 on one server (tests/test_pipelined_collection.py);
- ``step_group_async(g, actions)`` steps group g alone and returns a function that waits for
  its merged result: the pipelined collector steps one group while it computes another's
  actions;
- ``reset`` and ``step`` send one request to every server at once (gRPC futures, one call in
  flight per server) and concatenate the responses' arrays in env order;
- reference samples for the discriminators (``sample_reference``) and reference queries come
  from the first server's session: every server serves the same dataset, and samples drawn
  with a seed (what train.py asks for) depend only on (seed, request), so which server draws
  them does not matter (with seed 0, the session's own stream, they are block 0's).

Fault handling (``replace``): when a server stops answering (UNAVAILABLE or DEADLINE_EXCEEDED
on Reset/Step) and the session was given a ``replace`` callback (server index → a new
``RolloutClient``, e.g. a restarted :class:`~py_client.server_process.ServerProcess`), the
block's session is created again on the new server (same env block, a seed drawn for the
restart, so fresh episodes) and reset; the server's other blocks (other groups) move to the
new server when their own requests fail, without starting yet another server. The step that
failed returns, for that block's envs, the new episodes' first observations, reward 0,
``truncated`` True and as ``final_*`` rows the last observation and features the learner saw
for them: the learner bootstraps there, losing at most those envs' last transition (the action
that was never stepped). A reference request to a dead first server is answered by the next
server. A server found dead when the sessions are created (train.py re-seeds them at every
checkpoint boundary) is replaced first. Without ``replace`` the error propagates.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from py_client.client import RolloutClient, Session, StepResult, from_numpy, grpc, parse_step, pb

#: Status codes that mean "this server is gone", not "this request was wrong".
LOST_SERVER_CODES = (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)


def split_envs(num_envs: int, parts: int, what: str = "servers") -> list[tuple[int, int]]:
    """(offset, count) of `parts` contiguous blocks covering `num_envs` envs, sizes as equal as
    possible (the first ``num_envs % parts`` one larger). Every block holds at least one env."""
    if parts < 1:
        raise ValueError(f"split_envs: at least one of the {what}, got {parts}")
    if num_envs < parts:
        raise ValueError(f"{num_envs} envs cannot be split across {parts} {what} (>= 1 each)")
    base, extra = divmod(num_envs, parts)
    blocks, offset = [], 0
    for b in range(parts):
        n = base + (1 if b < extra else 0)
        blocks.append((offset, n))
        offset += n
    return blocks


def split_groups(num_envs: int, groups: int, servers: int) -> list[tuple[int, int]]:
    """The blocks of `groups` contiguous env groups each split across `servers`: block
    g * servers + s is group g's part on server s, as (global offset, count)."""
    blocks = []
    for g_offset, g_count in split_envs(num_envs, groups, "pipeline groups"):
        for offset, count in split_envs(g_count, servers):
            blocks.append((g_offset + offset, count))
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
        groups: int = 1,
    ):
        if config.start_clips or config.start_times:
            raise ValueError(
                "MultiSession: fixed starts (start_clips) need a single server and group"
            )
        if config.env_id_offset:
            raise ValueError("MultiSession: config.env_id_offset is set per block; leave it 0")
        # The caller's list itself (when a list), so that a replacement shows there too.
        self.clients = clients if isinstance(clients, list) else list(clients)
        self.config = config
        self.replace = replace
        n_servers = len(self.clients)
        self.blocks = split_groups(int(config.num_envs), groups, n_servers)
        #: The server (index into ``clients``) of every block.
        self.block_server = [b % n_servers for b in range(len(self.blocks))]
        #: (offset, count) of every pipeline group, and its blocks.
        self.groups = split_envs(int(config.num_envs), groups, "pipeline groups")
        self.group_blocks = [list(range(g * n_servers, (g + 1) * n_servers)) for g in range(groups)]
        # How often each server was replaced, and at which count each block's session was
        # made: a block whose server was already replaced moves to the new one.
        self._server_generation = [0] * n_servers
        self._block_generation = [0] * len(self.blocks)
        self.sessions: list[Session] = []
        try:
            for b in range(len(self.blocks)):
                try:
                    self.sessions.append(self._create(b))
                except grpc.RpcError as e:  # a server gone between sessions: replace it
                    if self.replace is None or e.code() not in LOST_SERVER_CODES:
                        raise
                    self._replace_server_of(b)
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
        server = self.block_server[b]
        self._block_generation[b] = self._server_generation[server]
        return self.clients[server].create_session(cfg)

    def _replace_server_of(self, b: int) -> None:
        """Replace block `b`'s server, unless another block already did since `b`'s session
        was made (then `b` just moves to that replacement)."""
        server = self.block_server[b]
        if self._block_generation[b] == self._server_generation[server]:
            # The owner of `replace` closes the old client.
            self.clients[server] = self.replace(server)
            self._server_generation[server] += 1

    def _moved(self, b: int) -> bool:
        """Whether block `b`'s server was replaced after `b`'s session was made."""
        return self._block_generation[b] != self._server_generation[self.block_server[b]]

    def _gather(
        self,
        send: Callable[[int], object],
        parse,
        stepping: bool,
        blocks: list[int] | None = None,
    ) -> Callable[[], StepResult]:
        """Sends request `send(b)` to every block of `blocks` (default all) at once; returns
        the function that waits for them and merges their results in env order."""
        blocks = list(range(len(self.sessions))) if blocks is None else blocks
        # A block whose server another block already replaced is not sent (its channel is
        # closed): it moves to the replacement like a block whose request failed.
        futures = [None if self._moved(b) else send(b) for b in blocks]

        def result() -> StepResult:
            results: list[StepResult] = []
            for b, fut in zip(blocks, futures, strict=True):
                if fut is None:
                    results.append(self._replace_block(b, stepping))
                else:
                    try:
                        results.append(parse(fut.result()))
                    except grpc.RpcError as e:
                        if self.replace is None or e.code() not in LOST_SERVER_CODES:
                            raise
                        results.append(self._replace_block(b, stepping))
                self._last[b] = results[-1]
            return _concat(results)

        return result

    def _replace_block(self, b: int, stepping: bool) -> StepResult:
        """Re-creates block `b` on a replacement server; its envs' result (module docstring)."""
        self.replacements += 1
        self._replace_server_of(b)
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

        return self._gather(send, self._parse, stepping=False)()

    def step(self, actions: np.ndarray, return_state: bool = False) -> StepResult:
        """One control step of every env; `actions` [num_envs, act_dim]."""
        return self._step_async(actions, 0, None, return_state)()

    def step_group_async(
        self, group: int, actions: np.ndarray, return_state: bool = False
    ) -> Callable[[], StepResult]:
        """One control step of pipeline group `group`'s envs alone (`actions` [its count,
        act_dim], in env order); returns the function that waits for its result."""
        return self._step_async(
            actions, self.groups[group][0], self.group_blocks[group], return_state
        )

    def _step_async(
        self, actions: np.ndarray, first: int, blocks: list[int] | None, return_state: bool
    ) -> Callable[[], StepResult]:
        """Steps `blocks` (default all) with `actions`, whose row 0 is global env `first`."""
        a = np.ascontiguousarray(actions, dtype="<f4")
        covered = range(len(self.blocks)) if blocks is None else blocks
        want = (sum(self.blocks[b][1] for b in covered), self.act_dim)
        if a.shape != want:
            raise ValueError(f"actions of shape {a.shape}, expected {want}")

        def send(b: int):
            o, n = self.blocks[b]
            o -= first
            s = self.sessions[b]
            req = pb.StepRequest(
                session_id=s.id, actions=from_numpy(a[o : o + n]), return_state=return_state
            )
            return s.client.stub.Step.future(req, timeout=s.client.timeout_s)

        return self._gather(send, self._parse, stepping=True, blocks=blocks)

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
