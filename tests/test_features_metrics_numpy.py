"""Independent NumPy implementations of the motion crate's features and metrics, against Rust.

The Rust side is `target/release/motion-inspect` (crates/motion/src/bin/motion-inspect.rs):
`clip` gives reference states of real clips (the `walk` dataset built from DeepMimic clips, and
the generated default walk), `features` gives Φ_L, Φ_H and body poses, `metrics` the tracking
metrics. Here the same quantities are computed from scratch with NumPy, with MuJoCo's forward
kinematics (not ours) for the body poses, on those clips perturbed with noise:

- local features Φ_L (crates/motion/src/features.rs, module docs): root height, heading-free
  root rotation as tangent/normal, root linear and angular velocity in the heading frame, each
  jointed body's rotation relative to its parent as tangent/normal, joint velocities, key body
  positions relative to the root in the heading frame;
- global features Φ_H over windows of k consecutive states;
- pose error (DESIGN.md), global mean and max body position error, root position error, joint
  rotation error, success.

Tolerance: 1e-9 absolute on every value (features are O(1), positions in metres).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import AMP_HUMANOID, REPO_ROOT, require_shared_data, run_sim_inspect_raw

#: The CLI under test (override with $MOTION_INSPECT).
MOTION_INSPECT = Path(
    os.environ.get("MOTION_INSPECT", REPO_ROOT / "target" / "release" / "motion-inspect")
)

#: Absolute tolerance of every comparison.
TOL = 1e-9

#: Key bodies of the features, in order.
KEY_BODIES = ("head", "right_hand", "left_hand", "right_foot", "left_foot")

#: The clips checked: the `walk` dataset (DeepMimic clips converted onto the model) and the
#: generated default walk.
CLIPS = ("humanoid3d_walk", "humanoid3d_stealthy_walk", "humanoid3d_zombie_walk", "default_walk")

#: Policy time step and window length of the global features.
DT = 1.0 / 30.0
WINDOW = 10


@pytest.fixture(scope="module")
def motion_inspect() -> Path:
    if not MOTION_INSPECT.is_file():
        pytest.fail(
            f"{MOTION_INSPECT} not found: build it with `cargo build --release -p motion` "
            "(or `make build`)",
            pytrace=False,
        )
    return MOTION_INSPECT


def run_json(binary: Path, args: list[str], payload: dict | None = None) -> dict:
    """Run motion-inspect; fail the test with its stderr on a non-zero exit."""
    stdin = json.dumps(payload) if payload is not None else ""
    proc = run_sim_inspect_raw(binary, args, stdin)
    if proc.returncode != 0:
        pytest.fail(
            f"motion-inspect {' '.join(args)} exited {proc.returncode}: "
            f"{proc.stderr.decode(errors='replace').strip()}",
            pytrace=False,
        )
    return json.loads(proc.stdout)


# --------------------------------------------------------------------------------------------
# Quaternions (w, x, y, z), written out independently of the Rust code
# --------------------------------------------------------------------------------------------


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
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


def qconj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def qmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def tan_norm(q: np.ndarray) -> np.ndarray:
    """[R x, R z]: the first and third columns of R."""
    r = qmat(q)
    return np.concatenate([r[:, 0], r[:, 2]])


def heading(q: np.ndarray) -> float:
    r = qmat(q)
    return float(np.arctan2(r[1, 0], r[0, 0]))


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_quat(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def geodesic(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation between unit quaternions a and b (rad)."""
    d = abs(float(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)))
    # 2·acos(|<a,b>|), written with atan2 so that small angles keep full precision.
    return 2.0 * float(np.arctan2(np.sqrt(max(0.0, 1.0 - d * d)), d))


# --------------------------------------------------------------------------------------------
# Features and metrics in NumPy, from MuJoCo's kinematics
# --------------------------------------------------------------------------------------------


class Kinematics:
    """MuJoCo forward kinematics of the default humanoid."""

    def __init__(self) -> None:
        self.m = mujoco.MjModel.from_xml_path(str(AMP_HUMANOID))
        self.d = mujoco.MjData(self.m)
        name = lambda i: mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_BODY, i)  # noqa: E731
        self.names = [name(i) for i in range(self.m.nbody)]
        self.root = self.names.index("pelvis")
        self.keys = [self.names.index(n) for n in KEY_BODIES]
        #: Non-root bodies with joints, in id order (fixed hands excluded).
        self.jointed = [
            b for b in range(1, self.m.nbody) if b != self.root and self.m.body_jntnum[b] > 0
        ]

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World body positions and quaternions, world body included."""
        self.d.qpos[:] = q
        mujoco.mj_kinematics(self.m, self.d)
        return self.d.xpos.copy(), self.d.xquat.copy()

    def local_features(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        xpos, xquat = self.poses(q)
        p, r = xpos[self.root], xquat[self.root]
        psi = heading(r)
        to_heading = rot_z(-psi)
        out = [np.array([p[2]])]
        out.append(tan_norm(qmul(yaw_quat(-psi), r)))
        # Free joint: qvel[0:3] world linear velocity, qvel[3:6] angular velocity in the body frame.
        out.append(to_heading @ qd[0:3])
        out.append(to_heading @ (qmat(r) @ qd[3:6]))
        for b in self.jointed:
            parent = self.m.body_parentid[b]
            out.append(tan_norm(qmul(qconj(xquat[parent]), xquat[b])))
        out.append(qd[6:])
        for k in self.keys:
            out.append(to_heading @ (xpos[k] - p))
        return np.concatenate(out)

    def summary(self, q: np.ndarray, qd: np.ndarray) -> dict:
        xpos, xquat = self.poses(q)
        return {
            "p": xpos[self.root].copy(),
            "psi": heading(xquat[self.root]),
            "keys": xpos[self.keys].copy(),
            "v": qd[0:3].copy(),
        }

    def local_rotations(self, q: np.ndarray) -> np.ndarray:
        """Each body's rotation relative to its parent (the root's relative to the world)."""
        _, xquat = self.poses(q)
        parents = self.m.body_parentid
        return np.array([qmul(qconj(xquat[parents[b]]), xquat[b]) for b in range(1, self.m.nbody)])


def global_features(window: list[dict], dt: float) -> np.ndarray:
    """Φ_H of consecutive frame summaries (oldest first)."""
    p0, psi0 = window[0]["p"], window[0]["psi"]
    h0 = rot_z(-psi0)
    k = len(window)
    out = []
    for f in window[1:]:
        out.append(h0 @ (f["p"] - p0))
    for f in window[1:]:
        d = f["psi"] - psi0
        out.append(np.array([np.cos(d), np.sin(d)]))
    for f in window:
        for key in f["keys"]:
            out.append(h0 @ (key - p0))
    span = (k - 1) * dt
    out.append(h0 @ (window[-1]["p"] - p0) / span)
    out.append(np.array([np.mean([np.linalg.norm(f["v"]) for f in window])]))
    keys = np.array([f["keys"] for f in window])  # (k, n_keys, 3)
    path = np.linalg.norm(np.diff(keys, axis=0), axis=2).sum(axis=0)
    out.append(path / span)
    return np.concatenate(out)


def pose_error(x: np.ndarray, xr: np.ndarray) -> float:
    """DESIGN.md: (1/N) Σ_j ‖(x_j − x_root) − (x̂_j − x̂_root)‖, N = all bodies, row 0 = root."""
    return float(np.mean(np.linalg.norm((x - x[0]) - (xr - xr[0]), axis=1)))


def global_mean_error(x: np.ndarray, xr: np.ndarray) -> float:
    return float(np.mean(np.linalg.norm(x - xr, axis=1)))


def global_max_error(x: np.ndarray, xr: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(x - xr, axis=1)))


def root_position_error(x: np.ndarray, xr: np.ndarray) -> float:
    return float(np.linalg.norm(x[0] - xr[0]))


def joint_rotation_error(qs: np.ndarray, qr: np.ndarray) -> float:
    return float(np.mean([geodesic(a, b) for a, b in zip(qs, qr, strict=True)]))


# --------------------------------------------------------------------------------------------
# Real clips, perturbed
# --------------------------------------------------------------------------------------------


def clip_states(binary: Path, dataset: str) -> list[dict]:
    return run_json(binary, ["clip", dataset, str(AMP_HUMANOID), "30"])["clips"]


def perturb(q: np.ndarray, qd: np.ndarray, rng: np.random.Generator) -> tuple:
    """Noise on every coordinate; the root also turned about z and moved."""
    q = q.copy()
    qd = qd.copy()
    q[7:] += rng.normal(0.0, 0.1, size=q.size - 7)
    q[0:3] += rng.normal(0.0, 0.05, size=3)
    small = rng.normal(0.0, 0.1, size=3)
    angle = np.linalg.norm(small)
    dq = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * small / angle])
    q[3:7] = qmul(yaw_quat(rng.uniform(-np.pi, np.pi)), qmul(q[3:7], dq))
    qd += rng.normal(0.0, 0.5, size=qd.size)
    return q, qd


@pytest.fixture(scope="module")
def states(motion_inspect) -> dict:
    """Reference and perturbed states of every clip of `walk` and of the default walk."""
    require_shared_data()
    rng = np.random.default_rng(20240611)
    clips = clip_states(motion_inspect, str(REPO_ROOT / "datasets" / "walk.yaml"))
    clips += clip_states(motion_inspect, "default")
    names = [c["name"] for c in clips]
    assert tuple(names) == CLIPS, names
    out = {}
    for c in clips:
        q_ref = np.array(c["q"])[:24]
        qd_ref = np.array(c["qd"])[:24]
        pert = [perturb(q, qd, rng) for q, qd in zip(q_ref, qd_ref, strict=True)]
        out[c["name"]] = {
            "q_ref": q_ref,
            "qd_ref": qd_ref,
            "q": np.array([p[0] for p in pert]),
            "qd": np.array([p[1] for p in pert]),
        }
    return out


def test_clip_command_gives_states_at_the_control_rate(motion_inspect):
    (c,) = clip_states(motion_inspect, "default")
    assert c["looping"] and c["fps"] == 30.0
    q = np.array(c["q"])
    assert q.shape == (int(np.floor(c["duration"] * 30 + 1e-9)) + 1, 35)
    speed = (q[-1, 0] - q[0, 0]) / ((len(q) - 1) / 30)
    assert 1.1 <= speed <= 1.4, speed


@pytest.mark.parametrize("clip", CLIPS)
def test_local_and_global_features_match_numpy(motion_inspect, states, clip):
    s = states[clip]
    kin = Kinematics()
    payload = {"q": s["q"].tolist(), "qd": s["qd"].tolist(), "window": WINDOW, "dt": DT}
    ours = run_json(motion_inspect, ["features", str(AMP_HUMANOID)], payload)
    assert ours["key_bodies"] == list(KEY_BODIES) and ours["root_body"] == "pelvis"
    local = np.array(ours["local"])
    assert local.shape == (len(s["q"]), len(ours["local_names"])) == (len(s["q"]), 128)
    # Body poses: ours vs MuJoCo's (the features below are built on MuJoCo's).
    for i, q in enumerate(s["q"]):
        xpos, xquat = kin.poses(q)
        assert np.abs(np.array(ours["body_pos"][i]) - xpos[1:]).max() <= TOL
        dq = np.minimum(
            np.abs(np.array(ours["body_quat"][i]) - xquat[1:]).max(axis=1),
            np.abs(np.array(ours["body_quat"][i]) + xquat[1:]).max(axis=1),
        )
        assert dq.max() <= TOL
    expected = np.array([kin.local_features(q, qd) for q, qd in zip(s["q"], s["qd"], strict=True)])
    err = np.abs(local - expected)
    worst = np.unravel_index(int(np.argmax(err)), err.shape)
    assert err.max() <= TOL, (
        f"{clip}: local feature {ours['local_names'][worst[1]]!r} at state {worst[0]}: "
        f"Rust {local[worst]!r}, NumPy {expected[worst]!r}"
    )
    summaries = [kin.summary(q, qd) for q, qd in zip(s["q"], s["qd"], strict=True)]
    expected_g = np.array(
        [global_features(summaries[i : i + WINDOW], DT) for i in range(len(summaries) - WINDOW + 1)]
    )
    glob = np.array(ours["global"])
    assert glob.shape == expected_g.shape == (len(summaries) - WINDOW + 1, 204)
    err = np.abs(glob - expected_g)
    worst = np.unravel_index(int(np.argmax(err)), err.shape)
    assert err.max() <= TOL, (
        f"{clip}: global feature {ours['global_names'][worst[1]]!r} in window {worst[0]}: "
        f"Rust {glob[worst]!r}, NumPy {expected_g[worst]!r}"
    )


@pytest.mark.parametrize("clip", CLIPS)
def test_metrics_match_numpy(motion_inspect, states, clip):
    s = states[clip]
    kin = Kinematics()
    sim_pos = np.array([kin.poses(q)[0][1:] for q in s["q"]])
    ref_pos = np.array([kin.poses(q)[0][1:] for q in s["q_ref"]])
    sim_rot = np.array([kin.local_rotations(q) for q in s["q"]])
    ref_rot = np.array([kin.local_rotations(q) for q in s["q_ref"]])
    payload = {
        "sim": sim_pos.tolist(),
        "ref": ref_pos.tolist(),
        "sim_quat": sim_rot.tolist(),
        "ref_quat": ref_rot.tolist(),
    }
    ours = run_json(motion_inspect, ["metrics"], payload)
    for name, fn, a, b in [
        ("pose_error", pose_error, sim_pos, ref_pos),
        ("global_mean_error", global_mean_error, sim_pos, ref_pos),
        ("global_max_error", global_max_error, sim_pos, ref_pos),
        ("root_position_error", root_position_error, sim_pos, ref_pos),
        ("joint_rotation_error", joint_rotation_error, sim_rot, ref_rot),
    ]:
        expected = np.array([fn(x, y) for x, y in zip(a, b, strict=True)])
        got = np.array(ours[name])
        assert got.shape == expected.shape
        assert np.abs(got - expected).max() <= TOL, f"{clip}: {name}: {got} vs {expected}"
        assert expected.max() > 0.01, f"{clip}: {name} is degenerate: the noise did nothing"
    gm = np.array(ours["global_mean_error"])
    assert ours["success"] == bool(np.all(gm <= 0.5))


def test_metrics_success_threshold(motion_inspect):
    x = np.zeros((3, 15, 3))
    far = x.copy()
    far[2] += np.array([0.0, 0.0, 0.5000001])
    ok = run_json(motion_inspect, ["metrics"], {"sim": x.tolist(), "ref": x.tolist()})
    assert ok["success"] and ok["pose_error"] == [0.0, 0.0, 0.0]
    bad = run_json(motion_inspect, ["metrics"], {"sim": far.tolist(), "ref": x.tolist()})
    assert not bad["success"]
    # A uniform shift: zero pose error, global errors equal to the shift.
    assert bad["pose_error"][2] == pytest.approx(0.0, abs=1e-15)
    assert bad["global_max_error"][2] == pytest.approx(0.5000001, abs=1e-15)


@pytest.mark.parametrize(
    ("what", "args", "stdin"),
    [
        ("no subcommand", [], ""),
        ("unknown subcommand", ["frobnicate"], ""),
        ("q row too short", ["features", str(AMP_HUMANOID)], '{"q": [[0.0]], "qd": [[0.0]]}'),
        ("malformed JSON", ["metrics"], '{"sim": [[[0, 0'),
        ("NaN", ["metrics"], '{"sim": [[[NaN, 0, 0]]], "ref": [[[0, 0, 0]]]}'),
        ("step count mismatch", ["metrics"], '{"sim": [[[0, 0, 0]]], "ref": []}'),
        ("missing model", ["features", "/nonexistent/model.xml"], '{"q": [], "qd": []}'),
        ("bad dataset", ["clip", "/nonexistent/data.yaml", str(AMP_HUMANOID)], ""),
        ("bad rate", ["clip", "default", str(AMP_HUMANOID), "fast"], ""),
    ],
)
def test_bad_input_is_rejected(motion_inspect, what, args, stdin):
    proc = run_sim_inspect_raw(motion_inspect, args, stdin)
    err = proc.stderr.decode(errors="replace").strip()
    assert proc.returncode == 2, f"{what}: exit {proc.returncode} (stderr {err!r})"
    assert err and "\n" not in err, f"{what}: stderr {err!r}"
