"""The server's observations, rewards, pose error and AMP features against NumPy twins
computed from the states it returns (``return_state``), with MuJoCo 4.0.1 (the reference
simulator) for forward kinematics.

Twins (independent re-implementations of the documented layouts):
- local features Φ_L, global features Φ_H (here of the reset window, reference frames
  t0 − (k−1)·dt … t0), pose error and global mean error: the motion crate's NumPy twins in
  tests/test_features_metrics_numpy.py;
- observation: crates/server/src/observation.rs module docs (below);
- tracking reward components: crates/server/src/reward.rs module docs (below).

Float32 outputs are compared with rtol 2e-5 / atol 2e-5 (float32 rounding of O(1) values).
Rows of envs that were done in a step are skipped: their state is the new episode's, while the
reward and errors belong to the final state of the old one.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import test_features_metrics_numpy as twins
from conftest import AMP_HUMANOID
from test_server_support import Server, create, pb, random_actions, session_config, tensor
from test_server_support import to_numpy as T

RTOL = ATOL = 2e-5
KEY_BODIES = ["head", "right_hand", "left_hand", "right_foot", "left_foot"]
WEIGHTS = np.array([0.5, 0.1, 0.15, 0.25])
SCALES = np.array([0.25, 0.01, 10.0, 5.0])


# --------------------------------------------------------------------------------------------
# Quaternion helpers (w, x, y, z)
# --------------------------------------------------------------------------------------------


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def qconj(a):
    return np.array([a[0], -a[1], -a[2], -a[3]])


def rotmat(q):
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


def heading(q):
    x = rotmat(q)[:, 0]
    return np.arctan2(x[1], x[0])


def rz(psi):
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_quat(psi):
    return np.array([np.cos(psi / 2), 0.0, 0.0, np.sin(psi / 2)])


def tan_norm(q):
    r = rotmat(q)
    return np.concatenate([r[:, 0], r[:, 2]])


def quat_angle(a, b):
    return 2.0 * np.arccos(min(1.0, abs(float(np.dot(a, b)))))


# --------------------------------------------------------------------------------------------
# Kinematics with MuJoCo
# --------------------------------------------------------------------------------------------


class Kin:
    def __init__(self):
        self.m = mujoco.MjModel.from_xml_path(str(AMP_HUMANOID))
        self.d = mujoco.MjData(self.m)
        self.names = [mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(16)]
        self.key = [self.names.index(n) for n in KEY_BODIES]
        self.joint_bodies = [b for b in range(2, self.m.nbody) if self.m.body_jntnum[b] > 0]

    def fk(self, q):
        self.d.qpos[:] = q
        mujoco.mj_kinematics(self.m, self.d)
        return self.d.xpos.copy(), self.d.xquat.copy()

    def observation_self(self, q, qd):
        xpos, xquat = self.fk(q)
        p, qr = xpos[1], xquat[1]
        psi = heading(qr)
        h = rz(-psi)
        w = rotmat(qr) @ qd[3:6]
        key = [h @ (xpos[k] - p) for k in self.key]
        return np.concatenate(
            [[p[2]], tan_norm(qmul(yaw_quat(-psi), qr)), h @ qd[:3], h @ w, q[7:], qd[6:], *key]
        )

    def observation_frame(self, q, q_ref):
        """One reference target frame relative to the character at q."""
        xpos, xquat = self.fk(q)
        p, psi = xpos[1].copy(), heading(xquat[1])
        h = rz(-psi)
        rpos, rquat = self.fk(q_ref)
        key = [h @ (rpos[k] - p) for k in self.key]
        return np.concatenate(
            [h @ (rpos[1] - p), tan_norm(qmul(yaw_quat(-psi), rquat[1])), q_ref[7:], *key]
        )

    def reward_components(self, q, qd, q_ref, qd_ref):
        xs, qs = self.fk(q)
        xr, qref = self.fk(q_ref)
        pose = 0.0
        for b in range(2, self.m.nbody):
            parent = self.m.body_parentid[b]
            ls = qmul(qconj(qs[parent]), qs[b])
            lr = qmul(qconj(qref[parent]), qref[b])
            pose += quat_angle(ls, lr) ** 2
        vel = float(np.sum((qd[6:] - qd_ref[6:]) ** 2))
        ee = sum(float(np.sum(((xs[k] - xs[1]) - (xr[k] - xr[1])) ** 2)) for k in self.key)
        th = quat_angle(qs[1], qref[1])
        dv = qd[:3] - qd_ref[:3]
        dw = rotmat(qs[1]) @ qd[3:6] - rotmat(qref[1]) @ qd_ref[3:6]
        root = float(np.sum((xs[1] - xr[1]) ** 2) + 0.1 * th**2 + 0.01 * dv @ dv + 0.001 * dw @ dw)
        return np.exp(-SCALES * np.array([pose, vel, ee, root]))


# --------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rollout():
    """A session with 2 reference frames in the observation and a 5-frame window: its spec,
    the Reset response and 12 Step responses with states, and reference queries."""
    kin = Kin()
    feats = twins.Kinematics()
    with Server() as s:
        stub = s.stub()
        spec = create(
            stub,
            session_config(
                6, seed=21, episode_length=8, reference_frames_in_obs=2, global_window=5
            ),
        )
        sid = spec.session_id
        reset = stub.Reset(pb.ResetRequest(session_id=sid, return_state=True), timeout=60)
        rng = np.random.default_rng(3)
        steps = []
        for _ in range(12):
            a = tensor(0.3 * random_actions(rng, 6, 28))
            req = pb.StepRequest(session_id=sid, actions=a, return_state=True)
            steps.append(stub.Step(req, timeout=60))

        def query(clip, times):
            req = pb.QueryReferenceRequest(session_id=sid, clip=int(clip), times=list(times))
            return stub.QueryReference(req, timeout=60)

        # Gather every reference query the tests need while the server runs.
        refs = {}
        for resp in [reset, *steps]:
            clips, times = T(resp.ref_clip), T(resp.ref_time)
            for i in range(6):
                for f in range(3):
                    t = float(times[i] + f * spec.control_dt)
                    refs[(int(clips[i]), t)] = query(clips[i], [t])
        window_refs = []
        for i in range(6):
            t0 = float(T(reset.ref_time)[i])
            ts = [t0 - (4 - j) * spec.control_dt for j in range(5)]
            window_refs.append(query(T(reset.ref_clip)[i], ts))
        yield dict(
            kin=kin,
            feats=feats,
            spec=spec,
            reset=reset,
            steps=steps,
            refs=refs,
            windows=window_refs,
        )


def _rows(resp, done_ok: bool):
    done = (T(resp.terminated) | T(resp.truncated)).astype(bool)
    return [i for i in range(len(done)) if done_ok or not done[i]]


def test_states_are_the_sim_and_its_reference(rollout):
    kin, refs = rollout["kin"], rollout["refs"]
    for resp in [rollout["reset"], *rollout["steps"]]:
        q, bp, rbp = T(resp.q), T(resp.body_pos), T(resp.ref_body_pos)
        clips, times = T(resp.ref_clip), T(resp.ref_time)
        for i in range(len(q)):
            np.testing.assert_allclose(bp[i], kin.fk(q[i])[0][1:], atol=1e-12)
            ref = refs[(int(clips[i]), float(times[i]))]
            np.testing.assert_allclose(rbp[i], T(ref.body_pos)[0], atol=1e-12)


def test_pose_and_global_error_match_the_twins(rollout):
    for resp in [rollout["reset"], *rollout["steps"]]:
        bp, rbp = T(resp.body_pos), T(resp.ref_body_pos)
        pe, ge = T(resp.pose_error), T(resp.global_error)
        for i in _rows(resp, done_ok=resp is rollout["reset"]):
            pe_twin = twins.pose_error(bp[i], rbp[i])
            assert pe[i] == pytest.approx(pe_twin, rel=RTOL, abs=ATOL)
            ge_twin = twins.global_mean_error(bp[i], rbp[i])
            assert ge[i] == pytest.approx(ge_twin, rel=RTOL, abs=ATOL)
    # Some steps must actually have a non-zero error for this to mean anything.
    assert max(float(np.max(T(s.pose_error))) for s in rollout["steps"]) > 1e-3


def test_local_features_match_the_twin(rollout):
    kin = rollout["feats"]
    for resp in [rollout["reset"], *rollout["steps"]]:
        q, qd, phi = T(resp.q), T(resp.qd), T(resp.local_features)
        for i in range(len(q)):
            # Φ_L(s_{t+1}) is the current state's, also for envs that were just reset.
            np.testing.assert_allclose(
                phi[i, 1], kin.local_features(q[i], qd[i]), rtol=RTOL, atol=ATOL
            )
    # Φ_L(s_t) of a step is Φ_L(s_{t+1}) of the step before, where the env went on.
    steps = rollout["steps"]
    for prev, cur in zip(steps, steps[1:], strict=False):
        for i in _rows(cur, done_ok=False):
            np.testing.assert_array_equal(T(cur.local_features)[i, 0], T(prev.local_features)[i, 1])


def test_reference_queries_match_the_local_feature_twin(rollout):
    kin = rollout["feats"]
    for ref in list(rollout["refs"].values())[:20]:
        np.testing.assert_allclose(
            T(ref.local_features)[0],
            kin.local_features(T(ref.q)[0], T(ref.qd)[0]),
            rtol=RTOL,
            atol=ATOL,
        )


def test_reset_window_is_reference_frames_and_matches_the_global_twin(rollout):
    kin, reset, spec = rollout["feats"], rollout["reset"], rollout["spec"]
    g = T(reset.global_features)
    for i, ref in enumerate(rollout["windows"]):
        q, qd = T(ref.q), T(ref.qd)
        window = [kin.summary(q[j], qd[j]) for j in range(5)]
        np.testing.assert_allclose(
            g[i], twins.global_features(window, spec.control_dt), rtol=RTOL, atol=ATOL
        )
        # Φ_L(s_{t−1}) at a reset is the reference's at t0 − dt.
        np.testing.assert_allclose(
            T(reset.local_features)[i, 0], T(ref.local_features)[3], rtol=RTOL, atol=ATOL
        )


def test_observation_matches_the_twin(rollout):
    kin, refs, spec = rollout["kin"], rollout["refs"], rollout["spec"]
    dt = spec.control_dt
    for resp in [rollout["reset"], *rollout["steps"]]:
        q, qd, obs = T(resp.q), T(resp.qd), T(resp.observation)
        clips, times = T(resp.ref_clip), T(resp.ref_time)
        for i in range(len(q)):
            parts = [kin.observation_self(q[i], qd[i])]
            for f in (1, 2):
                ref = refs[(int(clips[i]), float(times[i] + f * dt))]
                parts.append(kin.observation_frame(q[i], T(ref.q)[0]))
            np.testing.assert_allclose(obs[i], np.concatenate(parts), rtol=RTOL, atol=ATOL)


def test_reward_components_match_the_twin(rollout):
    kin, refs = rollout["kin"], rollout["refs"]
    checked = 0
    for resp in rollout["steps"]:
        q, qd = T(resp.q), T(resp.qd)
        clips, times = T(resp.ref_clip), T(resp.ref_time)
        comps, reward = T(resp.reward_components), T(resp.reward)
        for i in _rows(resp, done_ok=False):
            ref = refs[(int(clips[i]), float(times[i]))]
            twin = kin.reward_components(q[i], qd[i], T(ref.q)[0], T(ref.qd)[0])
            np.testing.assert_allclose(comps[i], twin, rtol=1e-4, atol=1e-5)
            assert reward[i] == pytest.approx(float(WEIGHTS @ twin), rel=1e-4, abs=1e-5)
            checked += 1
    assert checked > 20


def test_tracking_termination_matches_the_max_body_error_twin():
    """Two sessions with the same seed and actions, one with tracking termination at 0.12 m:
    until an env's first episode ends they step the same states, so the env must terminate
    in the first session exactly at the step where the second one's state has
    max_b |x_b - x̂_b| > 0.12 m (the NumPy twin), unless it fell or truncated there anyway."""
    limit, n, steps = 0.12, 8, 15
    with Server() as s:
        stub = s.stub()
        sids = []
        for m in (limit, 0.0):
            cfg = session_config(n, seed=4, episode_length=40, tracking_termination_m=m)
            spec = create(stub, cfg)
            assert spec.config.tracking_termination_m == m
            stub.Reset(pb.ResetRequest(session_id=spec.session_id), timeout=60)
            sids.append(spec.session_id)
        rng = np.random.default_rng(8)
        running = np.ones(n, dtype=bool)
        triggered = 0
        for _ in range(steps):
            a = tensor(0.5 * random_actions(rng, n, 28))
            with_tt, without = (
                stub.Step(pb.StepRequest(session_id=sid, actions=a, return_state=True), timeout=60)
                for sid in sids
            )
            done_tt = T(with_tt.terminated).astype(bool)
            done_free = (T(without.terminated) | T(without.truncated)).astype(bool)
            bp, rbp = T(without.body_pos), T(without.ref_body_pos)
            for i in np.flatnonzero(running):
                if done_free[i]:
                    # Ended without tracking termination too (fall or truncation): the two
                    # sessions part here.
                    running[i] = False
                    continue
                off_track = twins.global_max_error(bp[i], rbp[i]) > limit
                assert bool(done_tt[i]) == off_track, f"env {i}"
                if off_track:
                    triggered += 1
                    running[i] = False
                else:
                    np.testing.assert_array_equal(T(with_tt.body_pos)[i], bp[i])
    assert triggered >= 2, "too few tracking terminations for the test to mean anything"
