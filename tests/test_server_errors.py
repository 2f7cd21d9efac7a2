"""Bad input and faults: every bad request gets its status code and a message that says what was
wrong; disconnects free sessions; idle sessions expire; sessions are independent; SIGTERM
shuts down gracefully."""

from __future__ import annotations

import signal
import threading
import time

import grpc
import numpy as np
import pytest
from test_server_support import (
    Server,
    create,
    pb,
    random_actions,
    session_config,
    tensor,
    to_numpy,
)

INVALID = grpc.StatusCode.INVALID_ARGUMENT
NOT_FOUND = grpc.StatusCode.NOT_FOUND
PRECONDITION = grpc.StatusCode.FAILED_PRECONDITION
EXHAUSTED = grpc.StatusCode.RESOURCE_EXHAUSTED


@pytest.fixture(scope="module")
def server():
    with Server("--max-envs", "64", "--max-sessions", "4", "--max-total-envs", "100") as s:
        yield s


def expect(code, fragment: str, fn, *args, **kw):
    with pytest.raises(grpc.RpcError) as e:
        fn(*args, timeout=30, **kw)
    assert e.value.code() == code, e.value.details()
    assert fragment in e.value.details(), e.value.details()
    return e.value.details()


@pytest.fixture
def session(server):
    stub = server.stub()
    spec = create(stub, session_config(3, seed=1))
    yield stub, spec
    try:
        stub.CloseSession(pb.CloseSessionRequest(session_id=spec.session_id), timeout=10)
    except grpc.RpcError:
        pass


@pytest.mark.parametrize(
    ("cfg", "fragment"),
    [
        (dict(num_envs=0), "num_envs must be at least 1"),
        (dict(num_envs=2, control_hz=-5), "control_hz"),
        (dict(num_envs=2, control_hz=float("nan")), "control_hz"),
        (dict(num_envs=2, substeps=1000), "substeps"),
        (dict(num_envs=2, control_hz=1000, substeps=64), "physics rates"),
        (dict(num_envs=2, episode_length=10**8), "episode_length"),
        (dict(num_envs=2, rsi_start_at_zero_prob=-0.1), "rsi_start_at_zero_prob"),
        (dict(num_envs=2, reference_frames_in_obs=99), "reference_frames_in_obs"),
        (dict(num_envs=2, tracking_termination_m=-0.5), "tracking_termination_m"),
        (dict(num_envs=2, tracking_termination_m=float("nan")), "tracking_termination_m"),
        (dict(num_envs=2, clip_weights=[1.0, 2.0]), "has 2 values; dataset"),
        (dict(num_envs=2, clip_weights=[-1.0]), "clip_weights: weight 0 is -1"),
        (dict(num_envs=2, clip_weights=[float("nan")]), "clip_weights: weight 0 is NaN"),
        (dict(num_envs=2, clip_weights=[0.0]), "the weights sum to 0"),
        (dict(num_envs=2, global_window=1), "global_window"),
        (dict(num_envs=2, model="humanoid_x"), "humanoid_x"),
        (dict(num_envs=2, dataset="nope"), "nope"),
        (dict(num_envs=2, contact_allowed_bodies=["tail"]), "tail"),
        (dict(num_envs=2, reward=pb.RewardWeights(pose=-1)), "reward.pose"),
        (dict(num_envs=2, reward=pb.RewardWeights(root_scale=float("inf"))), "root_scale"),
    ],
)
def test_bad_config_is_invalid_argument(server, cfg, fragment):
    req = pb.CreateSessionRequest(config=pb.SessionConfig(**cfg))
    expect(INVALID, fragment, server.stub().CreateSession, req)


def test_too_many_envs_or_sessions_is_resource_exhausted(server):
    stub = server.stub()
    req = pb.CreateSessionRequest(config=session_config(65))
    expect(EXHAUSTED, "limit of 64", stub.CreateSession, req)
    # 4 sessions at most; 100 envs in all.
    specs = [create(stub, session_config(40)), create(stub, session_config(40))]
    expect(
        EXHAUSTED,
        "over its limit of 100",
        stub.CreateSession,
        req.__class__(config=session_config(30)),
    )
    specs += [create(stub, session_config(1)), create(stub, session_config(1))]
    expect(
        EXHAUSTED, "sessions", stub.CreateSession, pb.CreateSessionRequest(config=session_config(1))
    )
    for s in specs:
        stub.CloseSession(pb.CloseSessionRequest(session_id=s.session_id), timeout=10)
    create_ok = create(stub, session_config(1))
    stub.CloseSession(pb.CloseSessionRequest(session_id=create_ok.session_id), timeout=10)


def test_unknown_session_is_not_found(server):
    stub = server.stub()
    zeros = tensor(np.zeros((1, 28), np.float32))
    expect(NOT_FOUND, "ghost", stub.Step, pb.StepRequest(session_id="ghost", actions=zeros))
    expect(NOT_FOUND, "ghost", stub.Reset, pb.ResetRequest(session_id="ghost"))
    expect(NOT_FOUND, "ghost", stub.CloseSession, pb.CloseSessionRequest(session_id="ghost"))
    expect(
        NOT_FOUND,
        "ghost",
        stub.SampleReference,
        pb.SampleReferenceRequest(session_id="ghost", num_samples=1),
    )
    expect(INVALID, "session_id is empty", stub.Reset, pb.ResetRequest(session_id=""))


def test_step_before_reset_is_failed_precondition(session):
    stub, spec = session
    a = tensor(np.zeros((3, 28), np.float32))
    expect(PRECONDITION, "reset", stub.Step, pb.StepRequest(session_id=spec.session_id, actions=a))
    # A partial reset of a never-reset session is refused too.
    req = pb.ResetRequest(session_id=spec.session_id, env_ids=[0])
    expect(PRECONDITION, "never reset", stub.Reset, req)


def test_bad_actions_are_invalid_argument(session):
    stub, spec = session
    sid = spec.session_id
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=30)

    def step(t):
        return pb.StepRequest(session_id=sid, actions=t)

    msg = expect(INVALID, "shape", stub.Step, step(tensor(np.zeros((3, 27), np.float32))))
    assert "[3, 27]" in msg and "[3, 28]" in msg
    expect(INVALID, "shape", stub.Step, step(tensor(np.zeros((2, 28), np.float32))))
    expect(INVALID, "shape", stub.Step, step(tensor(np.zeros((3 * 28,), np.float32))))
    expect(INVALID, "float32 or float64", stub.Step, step(tensor(np.zeros((3, 28), np.int32))))
    bad_bytes = pb.Tensor(dtype=pb.DTYPE_FLOAT32, shape=[3, 28], data=b"\0" * 10)
    expect(INVALID, "data bytes", stub.Step, step(bad_bytes))
    expect(INVALID, "dtype", stub.Step, step(pb.Tensor(dtype=42, shape=[3, 28], data=b"")))
    expect(INVALID, "actions is missing", stub.Step, pb.StepRequest(session_id=sid))
    for bad in (np.nan, np.inf, -np.inf):
        a = np.zeros((3, 28), np.float32)
        a[2, 5] = bad
        expect(INVALID, "row 2, column 5", stub.Step, step(tensor(a)))
    a = np.zeros((3, 28), np.float64)
    a[0, 0] = np.nan
    expect(INVALID, "non-finite", stub.Step, step(tensor(a)))
    # Out-of-range but finite actions are clipped to [-1, 1], not rejected.
    stub.Step(step(tensor(np.full((3, 28), 5.0, np.float32))), timeout=30)
    # Bad reset ids and sampling sizes.
    expect(INVALID, "env_ids", stub.Reset, pb.ResetRequest(session_id=sid, env_ids=[3]))
    req = pb.SampleReferenceRequest(session_id=sid, num_samples=0)
    expect(INVALID, "num_samples", stub.SampleReference, req)
    req = pb.SampleReferenceRequest(session_id=sid, num_samples=10**7)
    expect(EXHAUSTED, "num_samples", stub.SampleReference, req)
    req = pb.QueryReferenceRequest(session_id=sid, clip=999, times=[0.0])
    expect(INVALID, "clip 999", stub.QueryReference, req)
    req = pb.QueryReferenceRequest(session_id=sid, clip=0, times=[float("nan")])
    expect(INVALID, "times[0]", stub.QueryReference, req)
    q = tensor(np.zeros((2, 34)))
    expect(INVALID, "q has shape", stub.QueryDynamics, pb.QueryDynamicsRequest(q=q))
    # After all that the session still steps.
    s = stub.Step(step(tensor(np.zeros((3, 28), np.float32))), timeout=30)
    assert s.step_count == 2


def test_a_bad_stream_request_ends_the_stream_with_its_status(session):
    stub, spec = session
    sid = spec.session_id
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=30)
    good = pb.StepRequest(session_id=sid, actions=tensor(np.zeros((3, 28), np.float32)))
    bad = pb.StepRequest(session_id=sid, actions=tensor(np.zeros((3, 2), np.float32)))
    responses = stub.StepStream(iter([good, good, bad, good]), timeout=30)
    got = []
    with pytest.raises(grpc.RpcError) as e:
        for r in responses:
            got.append(r.step_count)
    assert got == [1, 2]
    assert e.value.code() == INVALID
    # The session survives a bad request.
    assert stub.Step(good, timeout=30).step_count == 3


def test_stream_one_response_per_request_in_order(session):
    stub, spec = session
    sid = spec.session_id
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=30)
    rng = np.random.default_rng(2)
    reqs = [
        pb.StepRequest(session_id=sid, actions=tensor(random_actions(rng, 3, 28)))
        for _ in range(12)
    ]
    counts = [r.step_count for r in stub.StepStream(iter(reqs), timeout=60)]
    assert counts == list(range(1, 13))


_STREAM_CLIENT = """
import sys, threading
sys.path.insert(0, {tests!r})
import numpy as np
from test_server_support import pb, pb_grpc, tensor, Server
import grpc
ch = grpc.insecure_channel({address!r})
blocker = threading.Event()
def gen():
    yield pb.StepRequest(session_id={sid!r}, actions=tensor(np.zeros((2, 28), np.float32)))
    blocker.wait()  # never ends its stream
responses = pb_grpc.RolloutStub(ch).StepStream(gen())
print(next(responses).step_count, flush=True)
blocker.wait()
"""


def test_disconnect_mid_stream_frees_the_session(server):
    """A client process that dies with its stream open (SIGKILL) frees the session."""
    import subprocess
    import sys
    from pathlib import Path

    stub = server.stub()
    spec = create(stub, session_config(2, seed=4))
    sid = spec.session_id
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=30)
    code = _STREAM_CLIENT.format(tests=str(Path(__file__).parent), address=server.address, sid=sid)
    client = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert client.stdout.readline().strip() == "1"
        client.kill()
        client.wait(timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                stub.Reset(pb.ResetRequest(session_id=sid), timeout=10)
            except grpc.RpcError as e:
                assert e.code() == NOT_FOUND
                return
            time.sleep(0.05)
        pytest.fail(f"the session outlived its stream's disconnect:\n{server.log()}")
    finally:
        if client.poll() is None:
            client.kill()
            client.wait(timeout=10)


def pb_stream(channel):
    from test_server_support import pb_grpc

    return pb_grpc.RolloutStub(channel).StepStream


def test_concurrent_sessions_are_independent(server):
    """Three clients step their own sessions at once; each gets exactly what it gets alone."""

    def run(seed: int, out: dict):
        with server.channel() as ch:
            from test_server_support import pb_grpc

            stub = pb_grpc.RolloutStub(ch)
            spec = create(stub, session_config(4, seed=seed, episode_length=5))
            sid = spec.session_id
            rng = np.random.default_rng(seed)
            data = [stub.Reset(pb.ResetRequest(session_id=sid)).observation.data]
            for _ in range(6):
                a = tensor(random_actions(rng, 4, 28))
                data.append(stub.Step(pb.StepRequest(session_id=sid, actions=a)).observation.data)
            stub.CloseSession(pb.CloseSessionRequest(session_id=sid))
            out[seed] = data

    together: dict = {}
    threads = [threading.Thread(target=run, args=(s, together)) for s in (1, 2, 3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    alone: dict = {}
    for s in (1, 2, 3):
        run(s, alone)
    assert together == alone
    assert together[1] != together[2]


def test_idle_sessions_expire():
    with Server("--idle-timeout", "0.5") as s:
        stub = s.stub()
        spec = create(stub, session_config(1))
        info = stub.GetServerInfo(pb.GetServerInfoRequest(), timeout=10)
        assert info.idle_timeout_s == pytest.approx(0.5)
        time.sleep(1.5)
        expect(NOT_FOUND, "idle", stub.Reset, pb.ResetRequest(session_id=spec.session_id))


def test_physics_reset_tensor_is_reported(server):
    """No normal step makes the physics go bad, so this checks the flag is there and zero."""
    stub = server.stub()
    spec = create(stub, session_config(2))
    sid = spec.session_id
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=30)
    a = tensor(np.ones((2, 28), np.float32))
    s = stub.Step(pb.StepRequest(session_id=sid, actions=a), timeout=30)
    assert to_numpy(s.physics_reset).tolist() == [0, 0]
    stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=10)


def test_sigterm_shuts_down_gracefully():
    srv = Server()
    with srv:
        stub = srv.stub()
        spec = create(stub, session_config(2))
        stub.Reset(pb.ResetRequest(session_id=spec.session_id), timeout=30)
        srv.proc.send_signal(signal.SIGTERM)
        srv.proc.wait(timeout=20)
        assert srv.proc.returncode == 0, srv.log()
        log = srv.log()
        assert "NOT_SERVING" in log and "server stopped" in log


def test_extreme_but_finite_values_do_not_bring_the_server_down(server):
    stub = server.stub()
    q = np.full((2, 35), 1e300)
    q[1] = 0.0  # a zero quaternion too
    # Their dynamics are not finite (the 1e300 quaternion gives a NaN mass matrix): refused,
    # naming the state.
    req = pb.QueryDynamicsRequest(q=tensor(q), qd=tensor(np.full((2, 34), -1e300)))
    expect(INVALID, "state 0: mass_matrix is not finite", stub.QueryDynamics, req)
    spec = create(stub, session_config(2))
    sid = spec.session_id
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=30)
    a = tensor(np.full((2, 28), 3e38, np.float32))
    for _ in range(3):
        s = stub.Step(pb.StepRequest(session_id=sid, actions=a), timeout=30)
        assert np.all(np.isfinite(to_numpy(s.observation)))
    stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=10)
    assert stub.GetServerInfo(pb.GetServerInfoRequest(), timeout=10).version


def test_a_session_whose_responses_exceed_the_message_limit_is_refused():
    with Server("--max-message-mib", "1") as s:
        stub = s.stub()
        spec = create(stub, session_config(64))
        assert 0 < spec.max_message_bytes <= 1 << 20
        req = pb.CreateSessionRequest(config=session_config(512))
        expect(EXHAUSTED, "message limit", stub.CreateSession, req)
