"""Rollout server end to end through grpcio: spec round trip, reset/step shapes and dtypes,
auto-reset, reference samples, queries, health, determinism across thread counts."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from test_server_support import (
    REPO_ROOT,
    SERVER_BINARY,
    Server,
    create,
    pb,
    random_actions,
    session_config,
    tensor,
    to_numpy,
)


@pytest.fixture(scope="module")
def server():
    with Server() as s:
        yield s


def test_server_info(server):
    info = server.stub().GetServerInfo(pb.GetServerInfoRequest(), timeout=10)
    assert info.version.startswith("rollout-server")
    assert list(info.models) == ["amp_humanoid"]
    assert list(info.datasets) == ["default_walk"]
    assert info.max_envs_per_session == 4096
    assert info.threads == 2
    assert info.max_message_bytes >= 64 << 20


def test_health_check_serving(server):
    # grpc.health.v1.Health/Check by hand: HealthCheckRequest{service=1:string}, response
    # HealthCheckResponse{status=1:enum}, SERVING = 1.
    with server.channel() as ch:
        check = ch.unary_unary("/grpc.health.v1.Health/Check")
        name = b"rollout.v1.Rollout"
        resp = check(b"\x0a" + bytes([len(name)]) + name, timeout=10)
        assert resp == b"\x08\x01"
        assert check(b"", timeout=10) == b"\x08\x01"


def test_spec_round_trip(server):
    stub = server.stub()
    cfg = session_config(3, seed=5, reference_frames_in_obs=2, global_window=6)
    spec = create(stub, cfg)
    try:
        assert spec.session_id and spec.num_envs == 3
        assert spec.control_dt == pytest.approx(1 / 30)
        assert spec.physics_dt == pytest.approx(1 / 120)
        obs, act = spec.observation, spec.action
        assert len(obs.column_names) == obs.shape[0]
        # Self part 84 (1 + 6 + 6 + 28 + 28 + 15) + 2 frames of 52.
        assert obs.shape[0] == 84 + 2 * 52
        assert obs.column_names[0] == "root_height"
        assert list(act.shape) == [28] and len(act.column_names) == 28
        assert list(spec.action_low) == [-1.0] * 28 and list(spec.action_high) == [1.0] * 28
        assert list(spec.reward_components.column_names) == [
            "pose",
            "velocity",
            "end_effector",
            "root",
        ]
        assert len(spec.local_features.column_names) == spec.local_features.shape[0] == 128
        assert spec.global_window == 6
        assert len(spec.global_features.column_names) == spec.global_features.shape[0]
        c = spec.config
        assert (c.control_hz, c.substeps, c.episode_length, c.seed) == (30.0, 4, 20, 5)
        assert list(c.contact_allowed_bodies) == ["right_foot", "left_foot"]
        assert c.reward.pose == pytest.approx(0.5)
        assert len(spec.body_names) == 15 and spec.body_names[0] == "pelvis"
        assert len(spec.clip_names) >= 1 and len(spec.clip_durations) == len(spec.clip_names)
        # The action map: target = mid + a * half covers each joint's range.
        mid, half = np.array(spec.action_target_mid), np.array(spec.action_target_half)
        assert np.all(half > 0)
        knee = list(act.column_names).index("right_knee")
        assert mid[knee] - half[knee] == pytest.approx(0.0)
        assert mid[knee] + half[knee] == pytest.approx(2.7925)
    finally:
        stub.CloseSession(pb.CloseSessionRequest(session_id=spec.session_id), timeout=10)


def test_reset_and_step_shapes_and_auto_reset(server):
    stub = server.stub()
    n = 6
    spec = create(stub, session_config(n, seed=1, episode_length=4))
    sid = spec.session_id
    od, ld = spec.observation.shape[0], spec.local_features.shape[0]
    gd = spec.global_features.shape[0]
    try:
        r = stub.Reset(pb.ResetRequest(session_id=sid), timeout=60)
        assert to_numpy(r.observation).shape == (n, od)
        assert to_numpy(r.observation).dtype == np.float32
        np.testing.assert_allclose(to_numpy(r.pose_error), 0.0, atol=1e-6)
        assert to_numpy(r.episode_step).tolist() == [0] * n
        rng = np.random.default_rng(0)
        for k in range(1, 9):
            s = stub.Step(
                pb.StepRequest(session_id=sid, actions=tensor(random_actions(rng, n, 28))),
                timeout=60,
            )
            assert s.step_count == k
            shapes = {
                "observation": (n, od),
                "reward": (n,),
                "reward_components": (n, 4),
                "terminated": (n,),
                "truncated": (n,),
                "pose_error": (n,),
                "global_error": (n,),
                "local_features": (n, 2, ld),
                "global_features": (n, gd),
                "final_observation": (n, od),
                "final_local_features": (n, 2, ld),
                "final_global_features": (n, gd),
                "physics_reset": (n,),
                "ref_clip": (n,),
                "ref_time": (n,),
                "episode_step": (n,),
            }
            for name, shape in shapes.items():
                assert to_numpy(getattr(s, name)).shape == shape, name
            term, trunc = to_numpy(s.terminated), to_numpy(s.truncated)
            assert not np.any(term & trunc)
            done = (term | trunc).astype(bool)
            steps = to_numpy(s.episode_step)
            # Done envs were reset: their rows describe the new episode's first state.
            assert np.all(steps[done] == 0) and np.all(steps[~done] > 0)
            assert np.all(np.isfinite(to_numpy(s.final_observation)[done]))
            assert np.all(to_numpy(s.final_observation)[~done] == 0)
            if k % 4 == 0:
                # Episode length 4: every env still running truncates now.
                assert np.all(done)
            # r^G = sum_i w_i r_i with the default weights.
            w = np.array([0.5, 0.1, 0.15, 0.25])
            comps = to_numpy(s.reward_components).astype(np.float64)
            np.testing.assert_allclose(to_numpy(s.reward), comps @ w, rtol=1e-5, atol=1e-6)
            assert np.all((comps > 0) & (comps <= 1))
    finally:
        stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=10)


def _tensor_fields() -> list[str]:
    """StepResponse's Tensor fields, in declaration order (from the proto descriptor)."""
    fields = pb.StepResponse.DESCRIPTOR.fields
    return [f.name for f in fields if f.message_type is pb.Tensor.DESCRIPTOR]


def test_spec_outputs_are_the_step_response_tensors_and_describe_them(server):
    """SessionSpec.outputs lists exactly StepResponse's Tensor fields, and each response tensor
    has the listed dtype and per-env shape, sent as its presence says."""
    stub = server.stub()
    n = 3
    spec = create(stub, session_config(n, seed=4))
    sid = spec.session_id
    try:
        assert [o.name for o in spec.outputs] == _tensor_fields()
        by_name = {o.name: o for o in spec.outputs}
        assert by_name["q"].presence == pb.OUTPUT_PRESENCE_WITH_STATE
        assert by_name["final_observation"].presence == pb.OUTPUT_PRESENCE_DONE_ROWS
        assert by_name["observation"].presence == pb.OUTPUT_PRESENCE_ALWAYS
        assert list(by_name["body_pos"].shape) == [len(spec.body_names), 3]
        rng = np.random.default_rng(0)
        for with_state in (False, True):
            r = stub.Reset(pb.ResetRequest(session_id=sid, return_state=with_state), timeout=60)
            req = pb.StepRequest(
                session_id=sid,
                actions=tensor(random_actions(rng, n, 28)),
                return_state=with_state,
            )
            for msg in (r, stub.Step(req, timeout=60)):
                for o in spec.outputs:
                    sent = o.presence != pb.OUTPUT_PRESENCE_WITH_STATE or with_state
                    assert msg.HasField(o.name) == sent, o.name
                    if sent:
                        t = getattr(msg, o.name)
                        assert t.dtype == o.dtype, o.name
                        assert list(t.shape) == [n, *o.shape], o.name
    finally:
        stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=10)


def test_partial_reset(server):
    stub = server.stub()
    spec = create(stub, session_config(4, seed=2))
    sid = spec.session_id
    stub.Reset(pb.ResetRequest(session_id=sid), timeout=60)
    rng = np.random.default_rng(1)
    for _ in range(3):
        stub.Step(pb.StepRequest(session_id=sid, actions=tensor(random_actions(rng, 4, 28))))
    r = stub.Reset(pb.ResetRequest(session_id=sid, env_ids=[1, 3]), timeout=60)
    steps = to_numpy(r.episode_step)
    assert steps[1] == 0 and steps[3] == 0 and steps[0] > 0 and steps[2] > 0
    stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=10)


def test_reference_samples_have_the_spec_shapes(server):
    stub = server.stub()
    spec = create(stub, session_config(2, seed=3, global_window=5))
    sid = spec.session_id
    ld, gd = spec.local_features.shape[0], spec.global_features.shape[0]
    r = stub.SampleReference(pb.SampleReferenceRequest(session_id=sid, num_samples=32), timeout=60)
    pairs, windows = to_numpy(r.local_pairs), to_numpy(r.global_windows)
    assert pairs.shape == (32, 2, ld) and windows.shape == (32, gd)
    assert np.all(np.isfinite(pairs)) and np.all(np.isfinite(windows))
    # Seeded draws repeat; the session's own stream advances.
    a = stub.SampleReference(pb.SampleReferenceRequest(session_id=sid, num_samples=8, seed=9))
    b = stub.SampleReference(pb.SampleReferenceRequest(session_id=sid, num_samples=8, seed=9))
    assert a.local_pairs.data == b.local_pairs.data
    c = stub.SampleReference(pb.SampleReferenceRequest(session_id=sid, num_samples=8))
    d = stub.SampleReference(pb.SampleReferenceRequest(session_id=sid, num_samples=8))
    assert c.local_pairs.data != d.local_pairs.data
    # Root height of reference frames is a standing character's.
    root_h = pairs[:, :, 0]
    assert np.all((root_h > 0.5) & (root_h < 1.2))
    stub.CloseSession(pb.CloseSessionRequest(session_id=sid), timeout=10)


def test_query_dynamics_matches_mujoco(server):
    from conftest import AMP_HUMANOID, mujoco_reference

    rng = np.random.default_rng(4)
    n = 3
    ref0 = mujoco_reference(AMP_HUMANOID, {"q": np.zeros((0, 35))})
    nq, nv = ref0["nq"], ref0["nv"]
    q = np.zeros((n, nq))
    q[:, 2] = 0.9
    q[:, 3] = 1.0
    q[:, 7:] = rng.uniform(-0.3, 0.3, size=(n, nq - 7))
    qd = rng.normal(size=(n, nv))
    tau = rng.normal(size=(n, nv))
    r = server.stub().QueryDynamics(
        pb.QueryDynamicsRequest(q=tensor(q), qd=tensor(qd), tau=tensor(tau)), timeout=60
    )
    mm, bias, qacc = to_numpy(r.mass_matrix), to_numpy(r.bias), to_numpy(r.qacc)
    assert mm.shape == (n, nv, nv) and to_numpy(r.body_pos).shape == (n, 15, 3)
    ref = mujoco_reference(AMP_HUMANOID, {"q": q, "qd": qd, "tau": tau})
    np.testing.assert_allclose(mm, ref["mass_matrix"], atol=1e-9)
    np.testing.assert_allclose(bias, ref["bias"], atol=1e-8)
    np.testing.assert_allclose(to_numpy(r.body_pos), ref["body_pos"], atol=1e-12)
    # Unconstrained qacc = M^-1 (tau + passive - bias); the model has no passive forces.
    np.testing.assert_allclose(ref["passive"], 0.0, atol=1e-12)
    expected = np.linalg.solve(mm, (tau - bias)[..., None])[..., 0]
    np.testing.assert_allclose(qacc, expected, rtol=1e-7, atol=1e-7)


def test_query_reference(server):
    stub = server.stub()
    spec = create(stub, session_config(1))
    r = stub.QueryReference(
        pb.QueryReferenceRequest(session_id=spec.session_id, clip=0, times=[0.0, 0.1, 0.5]),
        timeout=60,
    )
    assert to_numpy(r.q).shape == (3, 35) and to_numpy(r.qd).shape == (3, 34)
    assert to_numpy(r.body_pos).shape == (3, 15, 3)
    assert to_numpy(r.local_features).shape == (3, spec.local_features.shape[0])
    assert list(r.clip_names) == list(spec.clip_names)
    stub.CloseSession(pb.CloseSessionRequest(session_id=spec.session_id), timeout=10)


def _rollout(threads: int) -> list[bytes]:
    out = []
    with Server(threads=threads) as s:
        stub = s.stub()
        spec = create(stub, session_config(7, seed=11, episode_length=6))
        sid = spec.session_id
        out.append(stub.Reset(pb.ResetRequest(session_id=sid)).SerializeToString())
        rng = np.random.default_rng(5)
        for _ in range(10):
            a = tensor(random_actions(rng, 7, 28))
            out.append(stub.Step(pb.StepRequest(session_id=sid, actions=a)).SerializeToString())
        req = pb.SampleReferenceRequest(session_id=sid, num_samples=20)
        out.append(stub.SampleReference(req).SerializeToString())
    return out


def test_same_seed_identical_bytes_across_thread_counts():
    one, two = _rollout(1), _rollout(2)
    assert len(one) == len(two)
    for k, (a, b) in enumerate(zip(one, two, strict=True)):
        assert a == b, f"message {k} differs between 1 and 2 threads"


def test_model_and_dataset_flags():
    model = REPO_ROOT / "models" / "amp_humanoid.xml"
    manifest = REPO_ROOT / "datasets" / "default.yaml"
    with Server("--model", str(model), "--dataset", str(manifest)) as s:
        info = s.stub().GetServerInfo(pb.GetServerInfoRequest(), timeout=10)
        assert list(info.models) == ["amp_humanoid"] and list(info.datasets) == ["default"]
        spec = create(s.stub(), session_config(2, dataset="default"))
        assert spec.config.dataset == "default" and len(spec.clip_names) == 1


def test_clip_weights_choose_where_episodes_start_and_nothing_else():
    """SessionConfig.clip_weights: episodes start on clips in proportion to the weights
    (zero = never); the spec echoes the normalised weights (the dataset's when unset); and
    reference samples for the discriminators keep the dataset's weights."""
    manifest = REPO_ROOT / "datasets" / "walk.yaml"
    n, steps = 48, 20
    with Server("--dataset", str(manifest)) as s:
        stub = s.stub()

        def episode_clips(weights):
            cfg = session_config(
                n, seed=5, episode_length=1, enable_termination=False, clip_weights=weights
            )
            spec = create(stub, cfg)
            sid = spec.session_id
            r = stub.Reset(pb.ResetRequest(session_id=sid), timeout=60)
            clips = [to_numpy(r.ref_clip)]
            zeros = tensor(np.zeros((n, 28), np.float32))
            for _ in range(steps):  # every step truncates and starts a new episode
                r = stub.Step(pb.StepRequest(session_id=sid, actions=zeros), timeout=60)
                clips.append(to_numpy(r.ref_clip))
            return spec, np.concatenate(clips)

        default_spec, _ = episode_clips([])
        assert len(default_spec.clip_names) == 3
        np.testing.assert_allclose(default_spec.config.clip_weights, [1 / 3] * 3, rtol=1e-15)

        only_zombie, clips = episode_clips([0.0, 0.0, 2.0])
        assert list(only_zombie.config.clip_weights) == [0.0, 0.0, 1.0]
        assert set(clips.tolist()) == {2}

        spec, clips = episode_clips([1.0, 0.0, 3.0])
        assert list(spec.config.clip_weights) == [0.25, 0.0, 0.75]
        counts = np.bincount(clips, minlength=3)
        share = counts[2] / counts.sum()
        sigma = np.sqrt(0.75 * 0.25 / counts.sum())
        assert counts[1] == 0 and abs(share - 0.75) < 4 * sigma, counts

        # The discriminators' reference distribution is the dataset's in both sessions.
        def samples(spec):
            req = pb.SampleReferenceRequest(session_id=spec.session_id, num_samples=64, seed=9)
            return stub.SampleReference(req, timeout=60).local_pairs.data

        assert samples(only_zombie) == samples(default_spec)


def test_a_bad_dataset_manifest_stops_the_server_with_a_message(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("clips:\n  - file: nowhere.txt\n")
    proc = subprocess.run(
        [str(SERVER_BINARY), "--addr", "127.0.0.1:0", "--dataset", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0
    assert "broken.yaml" in proc.stderr
