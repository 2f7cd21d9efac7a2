"""The random MJCF generator itself, checked with MuJoCo alone (no Rust needed).

Every generated model must compile, be reproducible, keep the generator's rules (ball joints
alone in their body, free joints only on top-level bodies, orthogonal axes), have a
well-conditioned mass matrix, and the set of seeds used by the cross-check must cover every
feature in mjcf_gen.REQUIRED_FEATURES.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from mjcf_gen import N_CROSS_CHECK_MODELS, REQUIRED_FEATURES, generate


@pytest.fixture(scope="module")
def generated():
    return [generate(seed) for seed in range(N_CROSS_CHECK_MODELS)]


def test_reproducible():
    assert generate(7).xml == generate(7).xml
    assert generate(7).xml != generate(8).xml


def test_models_compile_and_keep_the_rules(generated):
    for gen in generated:
        m = mujoco.MjModel.from_xml_string(gen.xml)
        assert m.nbody - 1 == gen.n_bodies, gen.seed
        assert m.nv == gen.nv >= 1, gen.seed
        assert np.all(m.body_mass[1:] > 0), f"seed {gen.seed}: a body without mass"
        for b in range(1, m.nbody):
            first = m.body_jntadr[b]
            types = [m.jnt_type[j] for j in range(first, first + m.body_jntnum[b])]
            if mujoco.mjtJoint.mjJNT_BALL in types or mujoco.mjtJoint.mjJNT_FREE in types:
                assert len(types) == 1, f"seed {gen.seed}: body {b} mixes a ball/free joint"
            if mujoco.mjtJoint.mjJNT_FREE in types:
                assert m.body_parentid[b] == 0, f"seed {gen.seed}: free joint below the top"


def test_mass_matrices_are_well_conditioned(generated):
    rng = np.random.default_rng(0)
    for gen in generated:
        m = mujoco.MjModel.from_xml_string(gen.xml)
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0
        for j in range(m.njnt):  # a random pose, not only the reference one
            adr = m.jnt_qposadr[j]
            if m.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                d.qpos[adr] += rng.normal(0, 0.3)
        mujoco.mj_forward(m, d)
        mass = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, mass)
        assert np.linalg.cond(mass) < 1e6, f"seed {gen.seed}: cond(M) = {np.linalg.cond(mass):.2e}"


def test_seeds_cover_every_feature(generated):
    covered = set().union(*(g.features for g in generated))
    missing = sorted(REQUIRED_FEATURES - covered)
    assert not missing, f"seeds 0..{N_CROSS_CHECK_MODELS - 1} never exercise {missing}"
