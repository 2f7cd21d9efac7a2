"""The accuracy figures behind the physics tests, measured rather than asserted.

tests/test_physics.py checks each of these against its bound; this prints the values, so a
solver change can state how much margin it keeps (docs/benchmarks.md, "Physics steps"):
creep of a box resting on a slope in 2 s, the error of a sliding box's acceleration against
Coulomb's g (sin θ − μ cos θ), the ragdoll's pelvis height after 4 s against MuJoCo's and its
deepest ground penetration, and the PD-standing humanoid's largest pelvis drift in 10 s.

Needs target/release/sim-inspect (`cargo build --release -p sim`) and ../shared/data.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))

from conftest import AMP_HUMANOID  # noqa: E402
from test_physics import (  # noqa: E402
    mujoco_ground_penetration,
    ragdoll_model,
    rollout,
    slope_rollout,
)

STICK_CASES = [(10, 0.5), (20, 0.5), (25, 0.6), (15, 0.3)]
SLIDE_CASES = [(30, 0.3), (35, 0.5), (45, 0.6), (20, 0.1)]


def slopes(tmp: Path) -> None:
    for theta, mu in STICK_CASES:
        out, travel = slope_rollout(tmp, theta, mu, steps=240)
        print(
            f"stick θ={theta}° μ={mu}: crept {travel[-1] * 1e3:.4f} mm in 2 s, "
            f"final |q̇| {np.abs(out['qd'][-1]).max():.2e}"
        )
    for theta, mu in SLIDE_CASES:
        th = math.radians(theta)
        expected = 9.81 * (math.sin(th) - mu * math.cos(th))
        out, travel = slope_rollout(tmp, theta, mu, steps=120)
        acc = 2 * np.polyfit(out["time"][12:], travel[12:], 2)[0]
        print(
            f"slide θ={theta}° μ={mu}: a = {acc:.5f} m/s², Coulomb {expected:.5f} "
            f"({100 * (acc - expected) / expected:+.4f} %)"
        )


def ragdolls(tmp: Path) -> None:
    path = ragdoll_model(tmp)
    m = mujoco.MjModel.from_xml_path(str(path))
    for seed in (0, 1, 2):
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
        ours = out["q"][-1, 2]
        pen = mujoco_ground_penetration(path, out["q"], every=4)
        print(
            f"ragdoll seed {seed}: pelvis {ours:.4f} m, MuJoCo {d.qpos[2]:.4f} m "
            f"(Δ {1e3 * abs(ours - d.qpos[2]):.2f} mm), deepest penetration {1e3 * pen:.3f} mm, "
            f"final |q̇| {np.abs(out['qd'][-1]).max():.2e}, bad states {out['bad_state_count']}"
        )


def pd_standing() -> None:
    m = mujoco.MjModel.from_xml_path(str(AMP_HUMANOID))
    q0 = m.qpos0.copy()
    out = rollout(
        AMP_HUMANOID,
        q0=q0,
        qd0=[0] * m.nv,
        steps=1200,
        mode="pd",
        ctrl=[q0[7:].tolist()],
        record_every=4,
    )
    drift = np.abs(out["q"][:, 2] - q0[2]).max()
    print(f"PD standing 10 s: largest pelvis drift {1e3 * drift:.3f} mm")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        slopes(Path(tmp))
        ragdolls(Path(tmp))
    pd_standing()


if __name__ == "__main__":
    main()
