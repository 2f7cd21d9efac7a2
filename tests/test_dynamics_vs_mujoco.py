"""Rust dynamics (`sim-inspect dynamics`) against MuJoCo on real humanoid models.

For the project's models/amp_humanoid.xml and every public MJCF humanoid in
../shared/data/mjcf, 200 seeded random states (see conftest.random_batch) go to sim-inspect in
one batch and to MuJoCo; body poses, total mass, mass matrix, bias, passive forces and the
unconstrained forward-dynamics accelerations must agree within the contract's tolerances
(conftest.TOL_*).
"""

from __future__ import annotations

import zlib

import mujoco
import numpy as np
import pytest
from conftest import (
    AMP_HUMANOID,
    SHARED_MJCF_MODELS,
    assert_dynamics_match,
    mujoco_reference,
    random_batch,
    require_shared_data,
    run_sim_inspect,
)

N_STATES = 200

MODELS = ("models/amp_humanoid.xml", *(f"shared:{p}" for p in SHARED_MJCF_MODELS))


def resolve(name: str):
    """A MODELS entry as a path: project models are under the repo, shared ones in SHARED_DATA."""
    if name.startswith("shared:"):
        path = require_shared_data() / name.removeprefix("shared:")
        if not path.is_file():
            pytest.fail(f"shared model {path} is missing from the shared data set", pytrace=False)
        return path
    return AMP_HUMANOID


@pytest.mark.parametrize("name", MODELS)
def test_dynamics_match_mujoco(name, sim_inspect):
    path = resolve(name)
    m = mujoco.MjModel.from_xml_path(str(path))
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    batch = random_batch(m, N_STATES, rng)
    ours = run_sim_inspect(sim_inspect, path, batch)
    ref = mujoco_reference(path, batch)
    assert_dynamics_match(ours, ref, name)
