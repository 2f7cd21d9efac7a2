"""conftest.assert_dynamics_match must catch what it is there to catch (MuJoCo alone).

MuJoCo's own values pass; a quaternion with flipped sign passes; a perturbation just above each
tolerance, a NaN, a wrong size or a wrong body name fails.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest
from conftest import (
    AMP_HUMANOID,
    TOL_BIAS,
    TOL_BODY_POS,
    TOL_MASS_MATRIX_REL,
    TOL_PASSIVE,
    TOL_QACC,
    assert_dynamics_match,
    mujoco_reference,
    random_batch,
)


@pytest.fixture(scope="module")
def ref():
    m = mujoco.MjModel.from_xml_path(str(AMP_HUMANOID))
    return mujoco_reference(AMP_HUMANOID, random_batch(m, 4, np.random.default_rng(1)))


def _fails(ours, ref) -> bool:
    try:
        assert_dynamics_match(ours, ref, "perturbed")
    except (AssertionError, pytest.fail.Exception):
        return True
    return False


def test_identical_values_pass(ref):
    assert not _fails(copy.deepcopy(ref), ref)


def test_quaternion_sign_is_ignored(ref):
    ours = copy.deepcopy(ref)
    ours["body_quat"][1, 3] *= -1
    assert not _fails(ours, ref)


@pytest.mark.parametrize(
    ("key", "tol", "relative_to"),
    [
        ("body_pos", TOL_BODY_POS, None),
        ("mass_matrix", TOL_MASS_MATRIX_REL, "max"),
        ("bias", TOL_BIAS, "max1"),
        ("passive", TOL_PASSIVE, "max1"),
        ("qacc", TOL_QACC, "max1"),
    ],
)
def test_error_above_tolerance_fails(ref, key, tol, relative_to):
    scale = 1.0
    if relative_to == "max":
        scale = np.abs(ref[key][2]).max()
    elif relative_to == "max1":
        scale = max(1.0, np.abs(ref[key][2]).max())
    ours = copy.deepcopy(ref)
    ours[key][2].flat[5] += 0.5 * tol * scale
    assert not _fails(ours, ref), f"{key}: half the tolerance must pass"
    ours[key][2].flat[5] += 1.0 * tol * scale
    assert _fails(ours, ref), f"{key}: 1.5 x the tolerance must fail"


@pytest.mark.parametrize("key", ["body_pos", "body_quat", "mass_matrix", "qacc"])
def test_nan_fails(ref, key):
    ours = copy.deepcopy(ref)
    ours[key][0].flat[0] = np.nan
    assert _fails(ours, ref)


def test_wrong_sizes_and_names_fail(ref):
    for key, value in (("nv", ref["nv"] + 1), ("nbody", ref["nbody"] + 1)):
        ours = copy.deepcopy(ref)
        ours[key] = value
        assert _fails(ours, ref), key
    ours = copy.deepcopy(ref)
    ours["body_names"] = ["world", *ref["body_names"][:-1]]
    assert _fails(ours, ref)
    ours = copy.deepcopy(ref)
    ours["total_mass"] = ref["total_mass"] * (1 + 1e-8)
    assert _fails(ours, ref)
