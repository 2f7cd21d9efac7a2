"""Physics of `sim-inspect rollout`: contacts, friction, limits, PD actuation and integration.

MuJoCo 4.0.1 is the reference where it is exact for the same equations (contacts off: the Euler
integrator; PD tracking without contacts; a ragdoll's resting pose). Where MuJoCo is not exact
(its soft contacts creep and penetrate by design), the test checks the physics itself: resting
heights from the geometry, Coulomb's law on slopes, energy of an undamped chain. MuJoCo also
serves as an independent collision oracle for penetration depths of our states.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import AMP_HUMANOID, require_shared_data, require_sim_inspect, run_sim_inspect_raw

DT_CONTROL = 1.0 / 120.0


def rollout(model: Path, tmp_path: Path | None = None, xml: str | None = None, **inp) -> dict:
    """Run `sim-inspect rollout` on `model` (or on `xml` written to tmp_path); numpy outputs."""
    binary = require_sim_inspect()
    if xml is not None:
        assert tmp_path is not None
        model = tmp_path / "model.xml"
        model.write_text(xml)
    defaults = dict(dt=DT_CONTROL, mode="torque", ctrl=[[]], contacts=True, record_every=1)
    defaults.update(inp)
    for key in ("q0", "qd0"):
        defaults[key] = np.asarray(defaults[key], dtype=float).tolist()
    proc = run_sim_inspect_raw(binary, ["rollout", str(model)], json.dumps(defaults))
    assert proc.returncode == 0, proc.stderr.decode()
    out = json.loads(proc.stdout)
    for key in ("time", "q", "qd", "ncon"):
        out[key] = np.asarray(out[key])
    return out


def free_body_xml(geom: str, floor: str = "", extra_body: str = "") -> str:
    """A world with a ground plane and one free body holding `geom`."""
    return f"""<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="10 10 0.1" {floor}/>
    <body name="obj" pos="0 0 1"><freejoint/>{geom}</body>
    {extra_body}
  </worldbody>
</mujoco>"""


def quat_axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def mujoco_ground_penetration(model_path: Path, qs: np.ndarray, every: int = 1) -> float:
    """Deepest ground penetration (m) MuJoCo's collision finds in our states."""
    m = mujoco.MjModel.from_xml_path(str(model_path))
    d = mujoco.MjData(m)
    deepest = 0.0
    for q in qs[::every]:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        for c in d.contact[: d.ncon]:
            if m.geom_bodyid[c.geom1] == 0 or m.geom_bodyid[c.geom2] == 0:
                deepest = max(deepest, -c.dist)
    return deepest


# --------------------------------------------------------------------------------------------
# Drops at 1/120 s
# --------------------------------------------------------------------------------------------

#: Resting height tolerance for primitives (m), from the issue.
REST_TOL = 2e-3


def test_sphere_drop_rests_at_its_radius(tmp_path):
    out = rollout(
        None,
        tmp_path,
        free_body_xml('<geom type="sphere" size="0.1"/>'),
        q0=[0, 0, 0.8, 1, 0, 0, 0],
        qd0=[0] * 6,
        steps=360,
    )
    z = out["q"][:, 2]
    assert abs(z[-1] - 0.1) < REST_TOL
    assert 0.1 - z.min() < REST_TOL, f"penetration {0.1 - z.min():.4f} m during the drop"
    assert np.abs(out["qd"][-1]).max() < 1e-2


def test_sphere_thrown_sideways_rolls_without_slipping(tmp_path):
    r = 0.1
    out = rollout(
        None,
        tmp_path,
        free_body_xml(f'<geom type="sphere" size="{r}"/>'),
        q0=[0, 0, r, 1, 0, 0, 0],
        qd0=[2.0, 0, 0, 0, 0, 0],
        steps=240,
    )
    vx, wy = out["qd"][-1, 0], out["qd"][-1, 4]
    # Rolling: v = ω r; a solid sphere keeps 5/7 of its initial speed.
    assert abs(vx - wy * r) < 1e-6
    assert abs(vx - 2.0 * 5 / 7) < 1e-3
    assert abs(out["q"][-1, 2] - r) < REST_TOL


def test_tilted_capsule_comes_to_rest_flat(tmp_path):
    r, half = 0.05, 0.2
    q0 = np.concatenate([[0, 0, 0.5], quat_axis_angle([1, 0.3, 0], 0.4)])
    out = rollout(
        None,
        tmp_path,
        free_body_xml(f'<geom type="capsule" size="{r} {half}"/>'),
        q0=q0,
        qd0=[0] * 6,
        steps=600,
    )
    q = out["q"][-1]
    axis = mujoco_quat_rotate(q[3:7], [0, 0, 1])
    assert abs(axis[2]) < 1e-3, f"capsule axis {axis} is not horizontal"
    assert abs(q[2] - r) < REST_TOL
    assert np.abs(out["qd"][-1]).max() < 1e-2


def test_box_on_an_edge_falls_onto_a_face(tmp_path):
    h = 0.1
    q0 = np.concatenate(
        [[0, 0, h * math.sqrt(2) + 0.01], quat_axis_angle([1, 0, 0], math.pi / 4 - 0.1)]
    )
    out = rollout(
        None,
        tmp_path,
        free_body_xml(f'<geom type="box" size="{h} {h} {h}"/>'),
        q0=q0,
        qd0=[0] * 6,
        steps=480,
    )
    q = out["q"][-1]
    up = mujoco_quat_rotate(q[3:7], [0, 0, 1])
    assert max(abs(up)) > 1 - 1e-4, "the box does not rest on a face"
    assert abs(q[2] - h) < REST_TOL
    assert np.abs(out["qd"][-1]).max() < 1e-2


def mujoco_quat_rotate(quat, v):
    res = np.zeros(3)
    mujoco.mju_rotVecQuat(res, np.asarray(v, dtype=float), np.asarray(quat, dtype=float))
    return res


# --------------------------------------------------------------------------------------------
# Slopes: Coulomb stick and slide
# --------------------------------------------------------------------------------------------


def slope_rollout(tmp_path, theta_deg: float, mu: float, steps: int = 240) -> tuple:
    th = math.radians(theta_deg)
    xml = f"""<mujoco><worldbody>
  <geom type="plane" size="10 10 .1" euler="0 {theta_deg} 0" friction="{mu}"/>
  <body pos="0 0 1"><freejoint/><geom type="box" size="0.1 0.15 0.05" friction="{mu}"/></body>
</worldbody></mujoco>"""
    normal = np.array([math.sin(th), 0, math.cos(th)])
    p0 = normal * 0.05
    q0 = np.concatenate([p0, quat_axis_angle([0, 1, 0], th)])
    out = rollout(None, tmp_path, xml, q0=q0, qd0=[0] * 6, steps=steps)
    travel = np.linalg.norm(out["q"][:, :3] - p0, axis=1)
    return out, travel


def sliding_acceleration(out: dict, travel: np.ndarray) -> float:
    """Acceleration (m/s²) along the slope: a quadratic fit to the travel after 0.1 s."""
    return 2 * np.polyfit(out["time"][12:], travel[12:], 2)[0]


def stick_cases() -> list[tuple[float, float]]:
    """(slope °, μ) with tan θ < μ."""
    return [(10, 0.5), (20, 0.5), (25, 0.6), (15, 0.3)]


def slide_cases() -> list[tuple[float, float]]:
    """(slope °, μ) with tan θ > μ."""
    return [(30, 0.3), (35, 0.5), (45, 0.6), (20, 0.1)]


@pytest.mark.parametrize("theta,mu", stick_cases())
def test_box_sticks_on_a_slope_below_the_friction_angle(tmp_path, theta, mu):
    assert math.tan(math.radians(theta)) < mu
    out, travel = slope_rollout(tmp_path, theta, mu, steps=240)
    assert travel[-1] < 1e-3, f"crept {travel[-1] * 1e3:.3f} mm in 2 s"
    assert np.abs(out["qd"][-1]).max() < 1e-2


@pytest.mark.parametrize("theta,mu", slide_cases())
def test_box_slides_down_a_slope_at_coulomb_acceleration(tmp_path, theta, mu):
    th = math.radians(theta)
    expected = 9.81 * (math.sin(th) - mu * math.cos(th))
    assert expected > 0
    out, travel = slope_rollout(tmp_path, theta, mu, steps=120)
    acc = sliding_acceleration(out, travel)
    assert abs(acc - expected) / expected < 0.05, f"a = {acc:.4f}, Coulomb gives {expected:.4f}"


# --------------------------------------------------------------------------------------------
# Integration against MuJoCo and energy
# --------------------------------------------------------------------------------------------


def test_contacts_off_passive_humanoid_matches_mujoco_euler():
    """Damped, sprung humanoid under gravity, no constraints, 0.5 s at dt = 1e-4."""
    path = require_shared_data() / "mjcf" / "amp_humanoid_mimickit.xml"
    m = mujoco.MjModel.from_xml_path(str(path))
    m.opt.timestep = 1e-4
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(3):
        q0 = m.qpos0.copy()
        lo, hi = m.jnt_range[1:, 0], m.jnt_range[1:, 1]
        q0[7:] = rng.uniform(0.5 * lo, 0.5 * hi)
        qd0 = rng.normal(size=m.nv)
        steps = 5000
        out = rollout(
            path,
            q0=q0,
            qd0=qd0,
            dt=1e-4,
            steps=steps,
            contacts=False,
            ctrl=[[0.0] * m.nu],
            record_every=500,
            integrator="mujoco_euler",
        )
        mujoco.mj_resetData(m, d)
        d.qpos[:] = q0
        d.qvel[:] = qd0
        for k in range(steps):
            mujoco.mj_step(m, d)
            if (k + 1) % 500 == 0:
                ours = out["q"][(k + 1) // 500 - 1]
                err = np.abs(ours - d.qpos)
                # Quaternion sign is irrelevant.
                qerr = min(
                    np.abs(ours[3:7] - d.qpos[3:7]).max(), np.abs(ours[3:7] + d.qpos[3:7]).max()
                )
                worst = max(worst, max(np.delete(err, range(3, 7)).max(), qerr))
    assert worst < 1e-4, f"max |q − q_mujoco| = {worst:.2e}"


def test_undamped_pendulum_chain_conserves_energy(tmp_path):
    links = (
        "".join(
            '<body pos="0 0 -0.3"><joint type="hinge" axis="0 1 0"/>'
            '<geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03"/>'
            for _ in range(3)
        )
        + "</body>" * 3
    )
    xml = f"""<mujoco><option timestep="0.001"/><worldbody>
  <body pos="0 0 2"><joint type="hinge" axis="0 1 0"/>
    <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03"/>{links}
  </body></worldbody></mujoco>"""
    path = tmp_path / "chain.xml"
    path.write_text(xml)
    q0 = [1.2, -0.5, 0.8, 0.3]
    out = rollout(
        path, q0=q0, qd0=[0, 0, 0, 0], dt=1e-3, steps=5000, contacts=False, record_every=10
    )
    m = mujoco.MjModel.from_xml_path(str(path))
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    energies, kinetic = [], []
    for q, qd in zip(
        np.vstack([[q0], out["q"]]), np.vstack([[np.zeros(4)], out["qd"]]), strict=True
    ):
        d.qpos[:] = q
        d.qvel[:] = qd
        mujoco.mj_forward(m, d)
        energies.append(d.energy[0] + d.energy[1])
        kinetic.append(d.energy[1])
    drift = max(abs(e - energies[0]) for e in energies)
    assert drift < 0.06 * max(kinetic), f"drift {drift:.4f} J vs peak KE {max(kinetic):.4f} J"


# --------------------------------------------------------------------------------------------
# Humanoids
# --------------------------------------------------------------------------------------------


def ragdoll_model(tmp_path: Path) -> Path:
    """The shared AMP humanoid with its joint springs removed, on a ground plane."""
    src = (require_shared_data() / "mjcf" / "amp_humanoid_mimickit.xml").read_text()
    src = re.sub(r'stiffness="[^"]*"', "", src)
    src = src.replace(
        "<worldbody>", '<worldbody><geom name="floor" type="plane" size="20 20 .1"/>', 1
    )
    path = tmp_path / "ragdoll.xml"
    path.write_text(src)
    return path


def ragdoll_drop(tmp_path: Path, seed: int) -> tuple[dict, Path, float]:
    """Our 4 s of the ragdoll dropped from standing with seeded random velocities, the model
    path, and MuJoCo's pelvis height after the same 4 s (dt = 2 ms)."""
    path = ragdoll_model(tmp_path)
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    q0 = m.qpos0.copy()
    q0[2] = 0.95
    qd0 = rng.normal(scale=0.3, size=m.nv)
    out = rollout(path, q0=q0, qd0=qd0, steps=480, ctrl=[[0.0] * m.nu])
    d.qpos[:] = q0
    d.qvel[:] = qd0
    m.opt.timestep = 0.002
    for _ in range(2000):
        mujoco.mj_step(m, d)
    return out, path, float(d.qpos[2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ragdoll_lies_down_like_mujoco(tmp_path, seed):
    out, path, theirs = ragdoll_drop(tmp_path, seed)
    assert out["bad_state_count"] == 0
    ours = out["q"][-1, 2]
    assert ours < 0.3, "the ragdoll did not fall"
    assert abs(ours - theirs) < 0.03, f"pelvis at {ours:.4f} m, MuJoCo {theirs:.4f} m"
    assert np.abs(out["qd"][-1]).max() < 0.5, "still moving after 4 s"
    assert mujoco_ground_penetration(path, out["q"], every=4) < 0.01


def pd_standing_rollout() -> tuple[dict, np.ndarray]:
    """10 s of the default humanoid holding its standing pose on its PD servos, and q0."""
    m = mujoco.MjModel.from_xml_path(str(AMP_HUMANOID))
    q0 = m.qpos0.copy()
    # 30 Hz control with 4 substeps of 1/120 s: the held targets are the standing pose.
    out = rollout(
        AMP_HUMANOID,
        q0=q0,
        qd0=[0] * m.nv,
        steps=1200,
        mode="pd",
        ctrl=[q0[7:].tolist()],
        record_every=4,
    )
    return out, q0


def test_pd_humanoid_stands_for_ten_seconds():
    out, q0 = pd_standing_rollout()
    assert out["bad_state_count"] == 0
    assert np.abs(out["q"][:, 2] - q0[2]).max() < 0.02


def pd_tracking_error(dt: float, integrator: str) -> float:
    """Max joint difference (rad) to MuJoCo's position actuators over 1 s of sinusoidal
    targets, free-floating under gravity, no constraints."""
    m = mujoco.MjModel.from_xml_path(str(AMP_HUMANOID))
    m.opt.timestep = dt
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    d = mujoco.MjData(m)
    steps = int(round(1.0 / dt))
    t = np.arange(1, steps + 1) * dt
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    phase = np.linspace(0, 2 * math.pi, m.nu, endpoint=False)
    ctrl = mid + 0.3 * half * np.sin(2 * math.pi * t[:, None] + phase)
    out = rollout(
        AMP_HUMANOID,
        q0=m.qpos0,
        qd0=[0] * m.nv,
        dt=dt,
        steps=steps,
        mode="pd",
        ctrl=ctrl.tolist(),
        contacts=False,
        integrator=integrator,
    )
    worst = 0.0
    for k in range(steps):
        d.ctrl[:] = ctrl[k]
        mujoco.mj_step(m, d)
        worst = max(worst, np.abs(out["q"][k, 7:] - d.qpos[7:]).max())
    return worst


def test_pd_tracking_without_contacts_matches_mujoco_position_actuators():
    """MuJoCo's scheme (kv implicit, kp explicit; the model uses implicitfast): 1e-3 rad."""
    err = pd_tracking_error(1e-3, "mujoco_euler")
    assert err < 1e-3, f"joint trajectories differ by {err:.2e} rad"


def test_stable_pd_converges_to_mujoco_at_first_order():
    """The default scheme (kp implicit too) differs from MuJoCo's by O(h): halving h halves it."""
    e1 = pd_tracking_error(1e-3, "implicit_pd")
    e2 = pd_tracking_error(5e-4, "implicit_pd")
    assert e2 < 0.6 * e1, f"error {e1:.2e} at 1 ms, {e2:.2e} at 0.5 ms"
    assert e1 < 1e-2
