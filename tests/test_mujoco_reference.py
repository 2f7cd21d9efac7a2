"""The MuJoCo side of the cross-checks, checked with MuJoCo alone (no Rust needed).

If these fail, a cross-check failure would say nothing about the Rust code: the state sampler
must respect ranges and unit quaternions, the disable flags must really remove every constraint
and the actuation, and the reference values must satisfy M qacc = tau + passive - bias.
"""

from __future__ import annotations

import zlib

import mujoco
import numpy as np
import pytest
from conftest import (
    AMP_HUMANOID,
    SHARED_MJCF_MODELS,
    load_reference_model,
    mujoco_reference,
    random_batch,
    require_shared_data,
)
from mjcf_gen import generate

MODELS = ("models/amp_humanoid.xml", *(f"shared:{p}" for p in SHARED_MJCF_MODELS))


def _path(name: str, tmp_path):
    if name.startswith("shared:"):
        return require_shared_data() / name.removeprefix("shared:")
    if name.startswith("random:"):
        path = tmp_path / "random.xml"
        path.write_text(generate(int(name.removeprefix("random:"))).xml)
        return path
    return AMP_HUMANOID


@pytest.mark.parametrize("name", [*MODELS, "random:3", "random:11"])
def test_reference_is_consistent(name, tmp_path):
    path = _path(name, tmp_path)
    m = load_reference_model(path)
    batch = random_batch(m, 50, np.random.default_rng(zlib.crc32(name.encode())))

    # The sampler: unit quaternions, hinge/slide values inside their limits.
    for j in range(m.njnt):
        adr = m.jnt_qposadr[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            np.testing.assert_allclose(np.linalg.norm(batch["q"][:, adr + 3 : adr + 7], axis=1), 1)
        elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            np.testing.assert_allclose(np.linalg.norm(batch["q"][:, adr : adr + 4], axis=1), 1)
        elif m.jnt_limited[j]:
            lo, hi = m.jnt_range[j]
            assert np.all((batch["q"][:, adr] >= lo) & (batch["q"][:, adr] <= hi))

    ref = mujoco_reference(path, batch)  # asserts that no constraint row was built
    assert ref["nbody"] == m.nbody - 1 == len(ref["body_names"])
    for i in range(len(batch["q"])):
        mass = ref["mass_matrix"][i]
        np.testing.assert_allclose(mass, mass.T, rtol=0, atol=1e-14 * np.abs(mass).max())
        force = batch["tau"][i] + ref["passive"][i] - ref["bias"][i]
        np.testing.assert_allclose(
            mass @ ref["qacc"][i], force, rtol=0, atol=1e-10 * max(1.0, np.abs(force).max())
        )
    norms = np.linalg.norm(ref["body_quat"], axis=-1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-12)


def test_flags_remove_actuation_limits_and_friction_loss():
    """A state far outside the joint limits, with controls set: qacc is the smooth one."""
    m = load_reference_model(AMP_HUMANOID)
    d = mujoco.MjData(m)
    d.qpos[7:] = m.jnt_range[1:, 1] + 1.0  # every hinge 1 rad beyond its upper limit
    d.qpos[2] = 0.2  # feet deep in the floor
    d.ctrl[:] = 0.5
    mujoco.mj_forward(m, d)
    assert d.nefc == 0 and d.ncon == 0
    np.testing.assert_array_equal(d.qfrc_actuator, 0)
    np.testing.assert_allclose(d.qacc, d.qacc_smooth, rtol=0, atol=0)


def test_passive_forces_are_included():
    """The MimicKit humanoid has joint springs (stiffness 1000): passive is not zero."""
    path = require_shared_data() / "mjcf/amp_humanoid_mimickit.xml"
    m = load_reference_model(path)
    batch = random_batch(m, 3, np.random.default_rng(0))
    ref = mujoco_reference(path, batch)
    assert np.abs(ref["passive"]).max() > 1.0
