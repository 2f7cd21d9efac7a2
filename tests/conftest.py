"""Shared helpers for the Python cross-checks: paths, `sim-inspect`, and MuJoCo's reference.

MuJoCo (the version pinned in requirements.txt) is the reference simulator. The Rust crate
`sim` exposes its dynamics through the CLI

    target/release/sim-inspect dynamics MODEL.xml < in.json > out.json

with `in = {"q": [[nq]...], "qd": [[nv]...], "tau": [[nv]...]}` (a batch of states) and, per
state, the body poses, the joint-space mass matrix, the bias, passive and forward-dynamics
accelerations. `mujoco_reference` computes the same quantities with MuJoCo, and
`assert_dynamics_match` compares the two under the tolerances of the contract (below).

Nothing here skips: a missing shared data folder or an unbuilt binary FAILS the test that needs
it, with a message that says what to do.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import mujoco
import numpy as np
import pytest

# --------------------------------------------------------------------------------------------
# Paths
# --------------------------------------------------------------------------------------------

#: The repository root (the folder holding Cargo.toml).
REPO_ROOT = Path(__file__).resolve().parent.parent

#: The project's default humanoid.
AMP_HUMANOID = REPO_ROOT / "models" / "amp_humanoid.xml"

#: The Rust CLI under test, built by `cargo build --release -p sim`.
SIM_INSPECT = REPO_ROOT / "target" / "release" / "sim-inspect"

#: The public MJCF models of ../shared/data/mjcf that every dynamics cross-check runs on.
SHARED_MJCF_MODELS = (
    "mjcf/amp_humanoid_mimickit.xml",
    "mjcf/amp_humanoid_protomotions.xml",
    "mjcf/mujoco_humanoid.xml",
    "mjcf/dm_control_suite/humanoid_CMU.xml",
)


def shared_data_dir() -> Path:
    """The shared test data folder: $SHARED_DATA if set, else <repo>/../shared/data."""
    env = os.environ.get("SHARED_DATA")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data"


def require_shared_data() -> Path:
    """`shared_data_dir()`, or fail the calling test if it does not exist."""
    path = shared_data_dir()
    if not path.is_dir():
        pytest.fail(
            f"shared test data not found at {path}: put the public data set there "
            "(see DESIGN.md, 'Data') or point the SHARED_DATA environment variable at it",
            pytrace=False,
        )
    return path


def require_sim_inspect() -> Path:
    """The `sim-inspect` binary, or fail the calling test if it has not been built."""
    if not SIM_INSPECT.is_file():
        pytest.fail(
            f"{SIM_INSPECT} not found: build it with `cargo build --release -p sim` "
            "(or `make build`)",
            pytrace=False,
        )
    return SIM_INSPECT


@pytest.fixture
def shared_data() -> Path:
    """The shared test data folder (fails the test if missing)."""
    return require_shared_data()


@pytest.fixture
def sim_inspect() -> Path:
    """Path to the built `sim-inspect` binary (fails the test if missing)."""
    return require_sim_inspect()


# --------------------------------------------------------------------------------------------
# Random states
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_servers():
    """Addresses of two rollout servers of one physics thread each, for a test module."""
    from py_client.server_process import DEFAULT_BINARY, ServerProcess

    if not DEFAULT_BINARY.is_file():
        pytest.fail(f"{DEFAULT_BINARY} not found: build it with `make build`", pytrace=False)
    with (
        ServerProcess(DEFAULT_BINARY, threads=1) as a,
        ServerProcess(DEFAULT_BINARY, threads=1) as b,
    ):
        yield a.address, b.address


def random_unit_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """`n` uniformly distributed unit quaternions (w, x, y, z), shape (n, 4)."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def random_batch(m: mujoco.MjModel, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """A batch of `n` random states for model `m`: {"q": (n, nq), "qd": (n, nv), "tau": (n, nv)}.

    - hinge and slide joints: uniform within their range when limited, else N(0, 1);
    - free joints: position N(0, 1) per coordinate, orientation a uniform unit quaternion;
    - ball joints: a uniform unit quaternion;
    - qd ~ N(0, 1) and tau ~ N(0, 20) per degree of freedom.
    """
    q = np.empty((n, m.nq))
    for j in range(m.njnt):
        adr = m.jnt_qposadr[j]
        kind = m.jnt_type[j]
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            q[:, adr : adr + 3] = rng.normal(size=(n, 3))
            q[:, adr + 3 : adr + 7] = random_unit_quaternions(rng, n)
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            q[:, adr : adr + 4] = random_unit_quaternions(rng, n)
        elif m.jnt_limited[j]:
            lo, hi = m.jnt_range[j]
            q[:, adr] = rng.uniform(lo, hi, size=n)
        else:
            q[:, adr] = rng.normal(size=n)
    qd = rng.normal(0.0, 1.0, size=(n, m.nv))
    tau = rng.normal(0.0, 20.0, size=(n, m.nv))
    return {"q": q, "qd": qd, "tau": tau}


# --------------------------------------------------------------------------------------------
# MuJoCo's reference values
# --------------------------------------------------------------------------------------------

#: Everything the contract switches off: all constraints (joint limits, contacts, friction
#: loss, equality) and actuation. Gravity, springs and dampers stay on.
DISABLE_FLAGS = (
    mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    | mujoco.mjtDisableBit.mjDSBL_EQUALITY
    | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    | mujoco.mjtDisableBit.mjDSBL_LIMIT
    | mujoco.mjtDisableBit.mjDSBL_CONTACT
    | mujoco.mjtDisableBit.mjDSBL_ACTUATION
)


def load_reference_model(model_path: Path) -> mujoco.MjModel:
    """Load `model_path` with MuJoCo and switch off what the contract excludes."""
    m = mujoco.MjModel.from_xml_path(str(model_path))
    m.opt.disableflags |= int(DISABLE_FLAGS)
    return m


def body_names(m: mujoco.MjModel) -> list[str]:
    """Names of bodies 1..nbody-1 (the world body left out); "" for an unnamed body."""
    return [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or "" for i in range(1, m.nbody)]


def mujoco_reference(model_path: Path, batch: dict[str, np.ndarray]) -> dict:
    """MuJoCo's values for every state of `batch`, in the layout of `sim-inspect`'s output.

    Per state: qpos = q, qvel = qd, qfrc_applied = tau, then mj_forward with DISABLE_FLAGS.
    body_pos/body_quat = xpos/xquat of bodies 1.. (world left out), mass_matrix = mj_fullM of
    qM (armature included), bias = qfrc_bias, passive = qfrc_passive, qacc = qacc.
    """
    m = load_reference_model(model_path)
    d = mujoco.MjData(m)
    n = len(batch["q"])
    nb = m.nbody - 1
    out = {
        "nq": m.nq,
        "nv": m.nv,
        "nbody": nb,
        "body_names": body_names(m),
        "total_mass": float(np.sum(m.body_mass)),
        "body_pos": np.empty((n, nb, 3)),
        "body_quat": np.empty((n, nb, 4)),
        "mass_matrix": np.empty((n, m.nv, m.nv)),
        "bias": np.empty((n, m.nv)),
        "passive": np.empty((n, m.nv)),
        "qacc": np.empty((n, m.nv)),
    }
    for i in range(n):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = batch["q"][i]
        d.qvel[:] = batch["qd"][i]
        d.qfrc_applied[:] = batch["tau"][i]
        mujoco.mj_forward(m, d)
        assert d.nefc == 0, f"{model_path}: MuJoCo built {d.nefc} constraints despite the flags"
        out["body_pos"][i] = d.xpos[1:]
        out["body_quat"][i] = d.xquat[1:]
        # MuJoCo 4.x signature: mj_fullM(m, d, dst) reads d.qM (3.x took (m, dst, qM)).
        mujoco.mj_fullM(m, d, out["mass_matrix"][i])
        out["bias"][i] = d.qfrc_bias
        out["passive"][i] = d.qfrc_passive
        out["qacc"][i] = d.qacc
    return out


# --------------------------------------------------------------------------------------------
# sim-inspect
# --------------------------------------------------------------------------------------------

#: Wall-clock limit for one `sim-inspect` call (a whole batch), seconds.
SIM_INSPECT_TIMEOUT_S = 300


def batch_to_json(batch: dict[str, np.ndarray]) -> str:
    """The stdin document of `sim-inspect dynamics` (floats written exactly, by repr)."""
    return json.dumps({k: np.asarray(batch[k], dtype=float).tolist() for k in ("q", "qd", "tau")})


def run_sim_inspect_raw(
    binary: Path, args: list[str], stdin: str | bytes
) -> subprocess.CompletedProcess:
    """Run `binary *args` with `stdin`; return the finished process (bytes stdout/stderr)."""
    data = stdin.encode() if isinstance(stdin, str) else stdin
    return subprocess.run(
        [str(binary), *args],
        input=data,
        capture_output=True,
        timeout=SIM_INSPECT_TIMEOUT_S,
        check=False,
    )


#: Keys of sim-inspect's output that hold one array per state, and each entry's shape.
_PER_STATE_SHAPES = {
    "body_pos": lambda nb, nv: (nb, 3),
    "body_quat": lambda nb, nv: (nb, 4),
    "mass_matrix": lambda nb, nv: (nv, nv),
    "bias": lambda nb, nv: (nv,),
    "passive": lambda nb, nv: (nv,),
    "qacc": lambda nb, nv: (nv,),
}


def run_sim_inspect(binary: Path, model_path: Path, batch: dict[str, np.ndarray]) -> dict:
    """`sim-inspect dynamics model_path` on `batch`; the parsed output with numpy arrays.

    Fails the test (with sim-inspect's stderr) on a non-zero exit, unparsable output, a
    missing key or an array of the wrong shape.
    """
    proc = run_sim_inspect_raw(binary, ["dynamics", str(model_path)], batch_to_json(batch))
    if proc.returncode != 0:
        pytest.fail(
            f"sim-inspect dynamics {model_path} exited {proc.returncode}: "
            f"{proc.stderr.decode(errors='replace').strip()}",
            pytrace=False,
        )
    try:
        raw = json.loads(proc.stdout)
    except json.JSONDecodeError as e:
        pytest.fail(f"sim-inspect wrote invalid JSON for {model_path}: {e}", pytrace=False)
    missing = [
        k
        for k in ("nq", "nv", "nbody", "body_names", "total_mass", *_PER_STATE_SHAPES)
        if k not in raw
    ]
    if missing:
        pytest.fail(f"sim-inspect output for {model_path} lacks keys {missing}", pytrace=False)
    out = dict(raw)
    n = len(batch["q"])
    for key, shape_of in _PER_STATE_SHAPES.items():
        arr = np.asarray(raw[key], dtype=float)
        want = (n, *shape_of(int(raw["nbody"]), int(raw["nv"])))
        if arr.shape != want:
            pytest.fail(
                f"sim-inspect output {key!r} for {model_path} has shape {arr.shape}, "
                f"expected {want} (states, ...) with nbody={raw['nbody']}, nv={raw['nv']}",
                pytrace=False,
            )
        out[key] = arr
    return out


# --------------------------------------------------------------------------------------------
# Comparison under the contract's tolerances
# --------------------------------------------------------------------------------------------

#: Body positions (xpos): absolute, metres.
TOL_BODY_POS = 1e-9
#: Body orientations (xquat): absolute on the unit quaternion, compared up to sign.
TOL_BODY_QUAT = 1e-9
#: Total mass: relative to MuJoCo's total mass.
TOL_TOTAL_MASS_REL = 1e-9
#: Mass matrix: relative to max |entry| of MuJoCo's matrix, per state.
TOL_MASS_MATRIX_REL = 1e-9
#: qfrc_bias and qfrc_passive: absolute error <= tol * max(1, max |MuJoCo's vector|), per state.
TOL_BIAS = 1e-8
TOL_PASSIVE = 1e-8
#: qacc: absolute error <= tol * max(1, max |MuJoCo's qacc|), per state.
TOL_QACC = 1e-7


def _worst(err: np.ndarray) -> tuple[int, tuple[int, ...]]:
    """(state index, entry index) of the largest entry of `err` (shape (states, ...))."""
    idx = np.unravel_index(int(np.argmax(err)), err.shape)
    return int(idx[0]), tuple(int(i) for i in idx[1:])


def assert_dynamics_match(ours: dict, ref: dict, label: str) -> None:
    """Assert that sim-inspect's output `ours` matches MuJoCo's `ref` within the contract.

    Sizes and body names must be equal; then every quantity is checked over the whole batch
    and the message names the worst state and entry.
    """
    for key in ("nq", "nv", "nbody"):
        assert int(ours[key]) == ref[key], f"{label}: {key} = {ours[key]}, MuJoCo {ref[key]}"
    assert list(ours["body_names"]) == ref["body_names"], (
        f"{label}: body_names (MJCF order, world excluded) differ:\n"
        f"  ours   {ours['body_names']}\n  MuJoCo {ref['body_names']}"
    )
    mass_err = abs(float(ours["total_mass"]) - ref["total_mass"])
    assert mass_err <= TOL_TOTAL_MASS_REL * ref["total_mass"], (
        f"{label}: total_mass {ours['total_mass']!r}, MuJoCo {ref['total_mass']!r}"
    )
    names = ref["body_names"]
    for key in _PER_STATE_SHAPES:
        bad = ~np.isfinite(ours[key])
        if bad.any():
            s = int(np.argwhere(bad)[0][0])
            pytest.fail(f"{label}: {key} is not finite at state {s}", pytrace=False)

    err = np.linalg.norm(ours["body_pos"] - ref["body_pos"], axis=-1)
    if err.size and err.max() > TOL_BODY_POS:
        s, (b,) = _worst(err)
        pytest.fail(
            f"{label}: body_pos error {err.max():.3e} m > {TOL_BODY_POS:g} at state {s}, "
            f"body {names[b]!r}: ours {ours['body_pos'][s, b]}, MuJoCo {ref['body_pos'][s, b]}",
            pytrace=False,
        )

    dq = np.minimum(
        np.linalg.norm(ours["body_quat"] - ref["body_quat"], axis=-1),
        np.linalg.norm(ours["body_quat"] + ref["body_quat"], axis=-1),
    )
    if dq.size and dq.max() > TOL_BODY_QUAT:
        s, (b,) = _worst(dq)
        pytest.fail(
            f"{label}: body_quat error {dq.max():.3e} > {TOL_BODY_QUAT:g} (up to sign) at "
            f"state {s}, body {names[b]!r}: ours {ours['body_quat'][s, b]}, "
            f"MuJoCo {ref['body_quat'][s, b]}",
            pytrace=False,
        )

    _assert_close_scaled(
        label, "mass_matrix", ours, ref, TOL_MASS_MATRIX_REL, floor=0.0, unit="relative"
    )
    _assert_close_scaled(label, "bias", ours, ref, TOL_BIAS, floor=1.0)
    _assert_close_scaled(label, "passive", ours, ref, TOL_PASSIVE, floor=1.0)
    _assert_close_scaled(label, "qacc", ours, ref, TOL_QACC, floor=1.0)


def _assert_close_scaled(
    label: str, key: str, ours: dict, ref: dict, tol: float, floor: float, unit: str = ""
) -> None:
    """Per state: max |ours - ref| <= tol * max(floor, max |ref|) for quantity `key`."""
    a, b = ours[key], ref[key]
    if b.size == 0:
        return
    n = len(b)
    axes = tuple(range(1, b.ndim))
    scale = np.maximum(floor, np.abs(b).max(axis=axes))
    err = np.abs(a - b).reshape(n, -1).max(axis=1)
    ratio = err / np.where(scale > 0, scale, 1.0)
    s = int(np.argmax(ratio))
    if ratio[s] > tol:
        flat = int(np.argmax(np.abs(a[s] - b[s])))
        entry = np.unravel_index(flat, b[s].shape)
        pytest.fail(
            f"{label}: {key} error {err[s]:.3e} = {ratio[s]:.3e} x scale {scale[s]:.3e} "
            f"(scale = max(|MuJoCo|{', 1' if floor else ''})) > {tol:g} {unit} at state {s}, "
            f"entry {tuple(int(i) for i in entry)}: ours {a[s][entry]!r}, MuJoCo {b[s][entry]!r}",
            pytrace=False,
        )
