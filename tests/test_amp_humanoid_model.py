"""Facts of the project's default humanoid, models/amp_humanoid.xml, checked with MuJoCo alone.

The published numbers (DeepMimic humanoid3d, MimicKit humanoid.xml; AMP_REFERENCE.md section 9)
are restated here as the test's expectations: sizes, body order, offsets, masses, joint axes and
ranges, armature, PD actuators, time step, and that the feet rest on the ground at q = 0.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import AMP_HUMANOID

BODIES = (
    "pelvis",
    "torso",
    "head",
    "right_upper_arm",
    "right_lower_arm",
    "right_hand",
    "left_upper_arm",
    "left_lower_arm",
    "left_hand",
    "right_thigh",
    "right_shin",
    "right_foot",
    "left_thigh",
    "left_shin",
    "left_foot",
)

#: DeepMimic humanoid3d body masses, kg.
MASSES = {
    "pelvis": 6.0,
    "torso": 14.0,
    "head": 2.0,
    "right_upper_arm": 1.5,
    "right_lower_arm": 1.0,
    "right_hand": 0.5,
    "left_upper_arm": 1.5,
    "left_lower_arm": 1.0,
    "left_hand": 0.5,
    "right_thigh": 4.5,
    "right_shin": 3.0,
    "right_foot": 1.0,
    "left_thigh": 4.5,
    "left_shin": 3.0,
    "left_foot": 1.0,
}

#: DeepMimic attach offsets mapped to Z up, (x, y, z)_dm -> (x, -z, y); metres, parent frame.
OFFSETS = {
    "torso": (0, 0, 0.236151),
    "head": (0, 0, 0.223894),
    "right_upper_arm": (-0.02405, -0.18311, 0.2435),
    "right_lower_arm": (0, 0, -0.274788),
    "right_hand": (0, 0, -0.258947),
    "left_upper_arm": (-0.02405, 0.18311, 0.2435),
    "left_lower_arm": (0, 0, -0.274788),
    "left_hand": (0, 0, -0.258947),
    "right_thigh": (0, -0.084887, 0),
    "right_shin": (0, 0, -0.421546),
    "right_foot": (0, 0, -0.40987),
    "left_thigh": (0, 0.084887, 0),
    "left_shin": (0, 0, -0.421546),
    "left_foot": (0, 0, -0.40987),
}

#: DeepMimic PD gains and torque limits per joint kind, and MimicKit's armature:
#: kind -> (kp N m/rad, kv N m s/rad, torque limit N m, armature kg m^2).
GAINS = {
    "abdomen": (1000, 100, 200, 0.02),
    "neck": (100, 10, 50, 0.01),
    "shoulder": (400, 40, 100, 0.02),
    "elbow": (300, 30, 60, 0.01),
    "hip": (500, 50, 200, 0.02),
    "knee": (500, 50, 150, 0.02),
    "ankle": (400, 40, 90, 0.01),
}

#: (body, joint kind, joint names in order): hinge triples are x, y, z; elbows and knees y.
GROUPS = (
    ("torso", "abdomen", ("abdomen_x", "abdomen_y", "abdomen_z")),
    ("head", "neck", ("neck_x", "neck_y", "neck_z")),
    ("right_upper_arm", "shoulder", ("right_shoulder_x", "right_shoulder_y", "right_shoulder_z")),
    ("right_lower_arm", "elbow", ("right_elbow",)),
    ("left_upper_arm", "shoulder", ("left_shoulder_x", "left_shoulder_y", "left_shoulder_z")),
    ("left_lower_arm", "elbow", ("left_elbow",)),
    ("right_thigh", "hip", ("right_hip_x", "right_hip_y", "right_hip_z")),
    ("right_shin", "knee", ("right_knee",)),
    ("right_foot", "ankle", ("right_ankle_x", "right_ankle_y", "right_ankle_z")),
    ("left_thigh", "hip", ("left_hip_x", "left_hip_y", "left_hip_z")),
    ("left_shin", "knee", ("left_knee",)),
    ("left_foot", "ankle", ("left_ankle_x", "left_ankle_y", "left_ankle_z")),
)

#: Joint ranges (rad). MimicKit's table for the trunk and legs; arms-down ranges for the arms.
RANGES = {
    "abdomen_x": (-1.0472, 1.0472),
    "abdomen_y": (-1.0472, 1.5708),
    "abdomen_z": (-1.2217, 1.2217),
    "neck_x": (-0.8727, 0.8727),
    "neck_y": (-0.6981, 1.0472),
    "neck_z": (-0.7854, 0.7854),
    "right_shoulder_x": (-3.1416, 0.7854),
    "right_shoulder_y": (-3.1416, 1.0472),
    "right_shoulder_z": (-1.5708, 1.5708),
    "right_elbow": (-2.7925, 0.0),
    "left_shoulder_x": (-0.7854, 3.1416),
    "left_shoulder_y": (-3.1416, 1.0472),
    "left_shoulder_z": (-1.5708, 1.5708),
    "left_elbow": (-2.7925, 0.0),
    "right_hip_x": (-1.0472, 0.5236),
    "right_hip_y": (-2.4435, 1.0472),
    "right_hip_z": (-1.0472, 1.0472),
    "right_knee": (0.0, 2.7925),
    "right_ankle_x": (-0.5236, 0.5236),
    "right_ankle_y": (-0.9599, 0.9599),
    "right_ankle_z": (-0.6981, 0.6981),
    "left_hip_x": (-0.5236, 1.0472),
    "left_hip_y": (-2.4435, 1.0472),
    "left_hip_z": (-1.0472, 1.0472),
    "left_knee": (0.0, 2.7925),
    "left_ankle_x": (-0.5236, 0.5236),
    "left_ankle_y": (-0.9599, 0.9599),
    "left_ankle_z": (-0.6981, 0.6981),
}

AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(AMP_HUMANOID))


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, obj, i)


def test_sizes(model):
    assert (model.nq, model.nv, model.nu, model.nbody) == (35, 34, 28, 16)
    assert model.njnt == 29
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert _name(model, mujoco.mjtObj.mjOBJ_JOINT, 0) == "root"
    assert all(t == mujoco.mjtJoint.mjJNT_HINGE for t in model.jnt_type[1:])


def test_body_order_and_masses(model):
    names = tuple(_name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, model.nbody))
    assert names == BODIES
    for i, name in enumerate(BODIES, start=1):
        assert model.body_mass[i] == pytest.approx(MASSES[name], abs=1e-12), name
    assert float(np.sum(model.body_mass)) == pytest.approx(45.0, abs=1e-12)


def test_body_offsets(model):
    for name, offset in OFFSETS.items():
        np.testing.assert_allclose(model.body(name).pos, offset, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(model.body(name).quat, (1, 0, 0, 0), atol=0, err_msg=name)


def test_joints_axes_ranges_armature(model):
    assert set(RANGES) == {model.joint(j).name for j in range(1, model.njnt)}
    for body, kind, joints in GROUPS:
        armature = GAINS[kind][3]
        bid = model.body(body).id
        assert model.body_jntnum[bid] == len(joints), body
        for k, jname in enumerate(joints):
            j = model.joint(jname)
            assert j.bodyid[0] == bid and j.id == model.body_jntadr[bid] + k, jname
            axis = AXES[jname[-1]] if len(joints) == 3 else AXES["y"]
            np.testing.assert_allclose(j.axis, axis, atol=0, err_msg=jname)
            np.testing.assert_allclose(j.pos, 0, atol=0, err_msg=jname)
            assert j.limited[0] == 1, jname
            np.testing.assert_allclose(j.range, RANGES[jname], atol=1e-12, err_msg=jname)
            assert model.dof_armature[j.dofadr[0]] == pytest.approx(armature), jname
    for hand in ("right_hand", "left_hand"):
        assert model.body_jntnum[model.body(hand).id] == 0
    # No joint springs or dampers: the PD lives in the actuators.
    assert np.all(model.jnt_stiffness == 0)
    assert np.all(model.dof_damping == 0)


def test_position_actuators(model):
    joint_of = {jname: GAINS[kind][:3] for _body, kind, joints in GROUPS for jname in joints}
    for a in range(model.nu):
        act = model.actuator(a)
        jid = model.actuator_trnid[a, 0]
        jname = model.joint(jid).name
        assert jid == a + 1, f"actuator {a} drives joint {jname}, expected joint order"
        assert act.name == jname
        assert model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
        assert model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        assert model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        kp, kv, limit = joint_of[jname]
        assert model.actuator_gear[a, 0] == 1
        assert model.actuator_gainprm[a, 0] == kp, jname
        np.testing.assert_array_equal(model.actuator_biasprm[a, :3], (0, -kp, -kv), err_msg=jname)
        assert model.actuator_ctrllimited[a] == 1 and model.actuator_forcelimited[a] == 1
        np.testing.assert_array_equal(model.actuator_forcerange[a], (-limit, limit))
        np.testing.assert_array_equal(model.actuator_ctrlrange[a], model.jnt_range[jid])


def test_options_and_contacts(model):
    assert model.opt.timestep == pytest.approx(1 / 120, abs=1e-11)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_array_equal(model.opt.gravity, (0, 0, -9.81))
    assert np.all(model.geom_friction[:, 0] == 1.0)
    floor = model.geom("floor")
    assert floor.type[0] == mujoco.mjtGeom.mjGEOM_PLANE and floor.bodyid[0] == 0


def _lowest_point(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> float:
    """Lowest world z of geom `g` (sphere, capsule or box) in the current pose."""
    size, pos, rot = m.geom_size[g], d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)
    kind = m.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return pos[2] - size[0]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return pos[2] - abs(rot[2, 2]) * size[1] - size[0]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return pos[2] - float(np.abs(rot[2]) @ size[:3])
    raise AssertionError(f"unexpected geom type {kind}")


def test_feet_on_the_ground_at_zero_pose(model):
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    lowest = {
        model.geom(g).name: _lowest_point(model, d, g)
        for g in range(model.ngeom)
        if model.geom_bodyid[g] != 0
    }
    for foot in ("right_foot", "left_foot"):
        assert abs(lowest[foot]) < 1e-3, f"{foot} bottom at z = {lowest[foot]:.6f} m"
    others = {k: v for k, v in lowest.items() if k not in ("right_foot", "left_foot")}
    assert min(others.values()) > 0.05, f"a non-foot geom is near the ground: {others}"


def test_stands_still_under_zero_targets(model):
    """With PD targets 0 the humanoid stays up for 2 s (implicitfast keeps the PD stable)."""
    d = mujoco.MjData(model)
    z0 = d.qpos[2]
    for _ in range(240):
        mujoco.mj_step(model, d)
    assert np.all(np.isfinite(d.qpos))
    assert abs(d.qpos[2] - z0) < 0.01, f"pelvis moved from {z0} to {d.qpos[2]}"
    assert np.abs(d.qvel).max() < 0.1
