"""Soak and concurrency of the server binary, bounded (about 30 s on 2 cores): many requests on
one session at once, 20 sessions at once, clients killed (SIGKILL) with their streams open or
mid-request, and SIGTERM under load (new work refused with UNAVAILABLE, a second SIGTERM ends the
drain). Every RPC has a deadline and every thread and process is joined with a timeout, so a
hang fails the test instead of stalling it.

What is tested elsewhere is not repeated: one SIGKILLed stream client, three independent
sessions and a SIGTERM without load (test_server_errors.py); Step + Step / Reset /
SampleReference pairs in process (crates/server/tests/grpc.rs).
"""

from __future__ import annotations

import collections
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import grpc
import numpy as np
import pytest
from test_server_support import (
    Server,
    create,
    pb,
    pb_grpc,
    random_actions,
    session_config,
    tensor,
    to_numpy,
)

OK = grpc.StatusCode.OK
NOT_FOUND = grpc.StatusCode.NOT_FOUND
UNAVAILABLE = grpc.StatusCode.UNAVAILABLE
#: What a request that races another one on the same session may get besides an answer.
RACE_CODES = {grpc.StatusCode.FAILED_PRECONDITION, grpc.StatusCode.ABORTED}
DEADLINE_S = 30
NU = 28


@pytest.fixture(scope="module")
def server():
    with Server("--max-sessions", "40", "--max-total-envs", "2048") as s:
        yield s


def join_all(threads, timeout_s: float) -> None:
    """Joins every thread within `timeout_s` in all; fails naming those still running."""
    end = time.monotonic() + timeout_s
    for t in threads:
        t.join(timeout=max(0.0, end - time.monotonic()))
    alive = [t.name for t in threads if t.is_alive()]
    assert not alive, f"still running after {timeout_s} s (a hang?): {alive}"


def step_req(sid: str, rng: np.random.Generator, n: int):
    return pb.StepRequest(session_id=sid, actions=tensor(random_actions(rng, n, NU)))


def test_concurrent_requests_on_one_session_get_an_answer_or_a_clean_refusal(server):
    """Four clients hammer one session with Step, Reset, SampleReference and StepStream at
    once: each request is answered, or refused with FAILED_PRECONDITION / ABORTED; none hangs;
    the session works afterwards, and so does another one."""
    stub = server.stub()
    n = 8
    sid = create(stub, session_config(n, seed=21, episode_length=50)).session_id
    other = create(stub, session_config(2, seed=22)).session_id
    for s in (sid, other):
        stub.Reset(pb.ResetRequest(session_id=s), timeout=DEADLINE_S)
    codes: collections.Counter = collections.Counter()
    bad: list[str] = []
    lock = threading.Lock()

    def client(k: int):
        rng = np.random.default_rng(k)
        with server.channel() as ch:
            st = pb_grpc.RolloutStub(ch)
            for r in range(12):
                kind = ("Step", "Reset", "SampleReference", "StepStream")[(k + r) % 4]
                try:
                    if kind == "Step":
                        resp = st.Step(step_req(sid, rng, n), timeout=DEADLINE_S)
                        assert np.all(np.isfinite(to_numpy(resp.observation)))
                    elif kind == "Reset":
                        st.Reset(pb.ResetRequest(session_id=sid), timeout=DEADLINE_S)
                    elif kind == "SampleReference":
                        req = pb.SampleReferenceRequest(session_id=sid, num_samples=256)
                        st.SampleReference(req, timeout=DEADLINE_S)
                    else:
                        reqs = [step_req(sid, rng, n) for _ in range(3)]
                        got = list(st.StepStream(iter(reqs), timeout=DEADLINE_S))
                        assert len(got) == 3
                    code = OK
                except grpc.RpcError as e:
                    code = e.code()
                    if code not in RACE_CODES:
                        with lock:
                            bad.append(f"client {k} round {r} {kind}: {code} {e.details()}")
                with lock:
                    codes[(kind, code)] += 1

    threads = [threading.Thread(target=client, args=(k,), name=f"client{k}") for k in range(4)]
    for t in threads:
        t.start()
    join_all(threads, 90)
    assert not bad, "\n".join(bad)
    assert sum(codes.values()) == 48, codes
    assert sum(v for (_, c), v in codes.items() if c == OK) > 0, codes
    # Both sessions still work.
    for s, m in ((sid, n), (other, 2)):
        rng = np.random.default_rng(0)
        stub.Reset(pb.ResetRequest(session_id=s), timeout=DEADLINE_S)
        resp = stub.Step(step_req(s, rng, m), timeout=DEADLINE_S)
        assert to_numpy(resp.observation).shape[0] == m
        stub.CloseSession(pb.CloseSessionRequest(session_id=s), timeout=DEADLINE_S)


def active_sessions(stub) -> int:
    return stub.GetServerInfo(pb.GetServerInfoRequest(), timeout=DEADLINE_S).active_sessions


def wait_for_sessions(stub, want: int, timeout_s: float = 15.0) -> None:
    end = time.monotonic() + timeout_s
    while (got := active_sessions(stub)) != want:
        assert time.monotonic() < end, f"{got} sessions open after {timeout_s} s, expected {want}"
        time.sleep(0.05)


def test_twenty_sessions_at_once(server):
    """20 clients, each on its own connection and session, step at the same time (unary and
    streamed) and close; every one gets all its answers, and all sessions are gone after."""
    stub = server.stub()
    before = active_sessions(stub)
    counts: dict[int, list[int]] = {}
    errors: list[str] = []

    def client(k: int):
        rng = np.random.default_rng(100 + k)
        try:
            with server.channel() as ch:
                st = pb_grpc.RolloutStub(ch)
                sid = create(st, session_config(4, seed=k, episode_length=30)).session_id
                st.Reset(pb.ResetRequest(session_id=sid), timeout=DEADLINE_S)
                seen = [st.Step(step_req(sid, rng, 4), timeout=DEADLINE_S).step_count]
                reqs = [step_req(sid, rng, 4) for _ in range(4)]
                seen += [r.step_count for r in st.StepStream(iter(reqs), timeout=DEADLINE_S)]
                st.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=DEADLINE_S)
                counts[k] = seen
        except grpc.RpcError as e:
            errors.append(f"client {k}: {e.code()} {e.details()}")

    threads = [threading.Thread(target=client, args=(k,), name=f"session{k}") for k in range(20)]
    for t in threads:
        t.start()
    join_all(threads, 120)
    assert not errors, "\n".join(errors)
    assert counts == {k: [1, 2, 3, 4, 5] for k in range(20)}
    wait_for_sessions(stub, before)


_CLIENT = """
import sys, time
sys.path.insert(0, {tests!r})
import numpy as np
import grpc
from test_server_support import pb, pb_grpc, tensor, session_config
stub = pb_grpc.RolloutStub(grpc.insecure_channel({address!r}))
sid = stub.CreateSession(pb.CreateSessionRequest(config=session_config(16)), timeout=60)
sid = sid.spec.session_id
stub.Reset(pb.ResetRequest(session_id=sid), timeout=60)
print(sid, flush=True)
a = tensor(np.zeros((16, 28), np.float32))
def forever():
    while True:
        yield pb.StepRequest(session_id=sid, actions=a)
        time.sleep(0.005)
if {stream!r}:
    for r in stub.StepStream(forever()):
        print(r.step_count, flush=True)
else:
    while True:
        stub.Step(pb.StepRequest(session_id=sid, actions=a), timeout=60)
        print(0, flush=True)
"""


def test_killed_clients_do_not_disturb_the_others(server):
    """Six client processes step their own sessions (four streaming, two unary) and are
    SIGKILLed at different points while this process keeps stepping its own session: its steps
    go on, the streams' sessions are freed, and the server stays healthy."""
    stub = server.stub()
    mine = create(stub, session_config(4, seed=3)).session_id
    stub.Reset(pb.ResetRequest(session_id=mine), timeout=DEADLINE_S)
    base = active_sessions(stub)
    tests_dir = str(Path(__file__).parent)
    procs = []
    try:
        for k in range(6):
            code = _CLIENT.format(tests=tests_dir, address=server.address, stream=k < 4)
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, bufsize=1
                )
            )
        sids = []
        for k, p in enumerate(procs):
            sids.append(p.stdout.readline().strip())
            assert sids[-1], f"client {k} did not start"
        stop = threading.Event()
        my_steps = []
        my_errors = []

        def keep_stepping():
            rng = np.random.default_rng(3)
            while not stop.is_set():
                try:
                    my_steps.append(stub.Step(step_req(mine, rng, 4), timeout=DEADLINE_S))
                except grpc.RpcError as e:
                    my_errors.append(f"{e.code()} {e.details()}")
                    return

        t = threading.Thread(target=keep_stepping, name="mine")
        t.start()
        # Kill each after a different number of its steps: 1, 2, ... (mid-stream or mid-call).
        for k, p in enumerate(procs):
            for _ in range(k + 1):
                assert p.stdout.readline(), f"client {k} stopped on its own"
            p.send_signal(signal.SIGKILL)
            p.wait(timeout=10)
        stop.set()
        join_all([t], 60)
        assert not my_errors, my_errors
        assert len(my_steps) > 0
        # The streaming clients' sessions end with their streams; the unary ones' stay until
        # their idle timeout (300 s), and are closed here.
        wait_for_sessions(stub, base + 6 - 4)
        for sid in sids[:4]:
            with pytest.raises(grpc.RpcError) as e:
                stub.Reset(pb.ResetRequest(session_id=sid), timeout=DEADLINE_S)
            assert e.value.code() == NOT_FOUND, e.value.details()
        for sid in sids[4:]:
            stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=DEADLINE_S)
        rng = np.random.default_rng(4)
        assert stub.Step(step_req(mine, rng, 4), timeout=DEADLINE_S).step_count > 0
        stub.CloseSession(pb.CloseSessionRequest(session_id=mine), timeout=DEADLINE_S)
        assert server.proc.poll() is None, server.log()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)


#: Concurrent long SampleReference requests in flight when SIGTERM comes.
LONG_REQUESTS = 4


def test_sigterm_under_load_refuses_new_work_and_a_second_sigterm_ends_the_drain():
    """Three clients step continuously and a long SampleReference is in flight when SIGTERM
    comes: new work is refused with UNAVAILABLE at once, the stepping clients stop with
    UNAVAILABLE (never hang), and a second SIGTERM ends the drain that waits for the long
    request, well before it would finish."""
    srv = Server("--shutdown-timeout", "120")
    with srv:
        stub = srv.stub()
        sids = [create(stub, session_config(64, seed=k)).session_id for k in range(3)]
        for s in sids:
            stub.Reset(pb.ResetRequest(session_id=s), timeout=DEADLINE_S)
        long_sid = create(stub, session_config(2, seed=9, global_window=64)).session_id
        outcomes: dict[str, object] = {}
        steps = collections.Counter()
        started = threading.Event()

        def loader(sid: str):
            rng = np.random.default_rng(0)
            with srv.channel() as ch:
                st = pb_grpc.RolloutStub(ch)
                while True:
                    try:
                        st.Step(step_req(sid, rng, 64), timeout=DEADLINE_S)
                        steps[sid] += 1
                        started.set()
                    except grpc.RpcError as e:
                        outcomes[sid] = e.code()
                        return

        def long_request(name: str):
            with srv.channel() as ch:
                req = pb.SampleReferenceRequest(session_id=long_sid, num_samples=20000)
                try:
                    pb_grpc.RolloutStub(ch).SampleReference(req, timeout=120)
                    outcomes[name] = OK
                except grpc.RpcError as e:
                    outcomes[name] = e.code()

        # Several long requests at once, so that the drain outlasts the checks below on an
        # idle machine too (one alone took about 10 s beside other work, 1-2 s without).
        longs = [f"long{k}" for k in range(LONG_REQUESTS)]
        threads = [threading.Thread(target=loader, args=(s,), name=s[:8]) for s in sids]
        threads += [threading.Thread(target=long_request, args=(n,), name=n) for n in longs]
        for t in threads:
            t.start()
        assert started.wait(DEADLINE_S)
        time.sleep(0.3)
        srv.proc.send_signal(signal.SIGTERM)
        time.sleep(0.05)
        t0 = time.monotonic()
        with pytest.raises(grpc.RpcError) as e:
            create(stub, session_config(1))
        assert e.value.code() == UNAVAILABLE, e.value.details()
        assert time.monotonic() - t0 < 5.0
        join_all(threads[:3], 30)
        assert all(outcomes[s] == UNAVAILABLE for s in sids), outcomes
        assert min(steps[s] for s in sids) > 0, steps
        # The long requests keep the drain going; a second SIGTERM ends it.
        assert srv.proc.poll() is None, f"the drain ended before the long requests:\n{srv.log()}"
        assert not all(n in outcomes for n in longs), outcomes
        srv.proc.send_signal(signal.SIGTERM)
        t1 = time.monotonic()
        srv.proc.wait(timeout=10)
        assert time.monotonic() - t1 < 5.0
        join_all(threads[3:], 30)
        log = srv.log()
        assert srv.proc.returncode == 0, log
        assert "shutdown requested" in log and "a second signal: stopping now" in log, log
        assert any(outcomes[n] != OK for n in longs), outcomes
