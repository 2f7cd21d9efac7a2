"""Rust dynamics against MuJoCo on randomly generated MJCF trees (tests/mjcf_gen.py).

Each of the N_CROSS_CHECK_MODELS seeded models (joint types, orientations, inertial forms,
default classes: see mjcf_gen) is written to a temporary file and checked like the real
humanoids: 200 random states in one sim-inspect batch, every quantity within the contract's
tolerances.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import assert_dynamics_match, mujoco_reference, random_batch, run_sim_inspect
from mjcf_gen import N_CROSS_CHECK_MODELS, generate

N_STATES = 200


@pytest.mark.parametrize("seed", range(N_CROSS_CHECK_MODELS))
def test_random_model_matches_mujoco(seed, sim_inspect, tmp_path):
    gen = generate(seed)
    path = tmp_path / f"random_{seed}.xml"
    path.write_text(gen.xml)
    m = mujoco.MjModel.from_xml_path(str(path))
    batch = random_batch(m, N_STATES, np.random.default_rng(1000 + seed))
    ours = run_sim_inspect(sim_inspect, path, batch)
    ref = mujoco_reference(path, batch)
    label = f"random model {seed} (features: {', '.join(sorted(gen.features))})\n{gen.xml}\n"
    assert_dynamics_match(ours, ref, label)
