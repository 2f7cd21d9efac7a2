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

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))

from test_physics import (  # noqa: E402
    mujoco_ground_penetration,
    pd_standing_rollout,
    ragdoll_drop,
    slide_cases,
    sliding_acceleration,
    slope_rollout,
    stick_cases,
)


def slopes(tmp: Path) -> None:
    for theta, mu in stick_cases():
        out, travel = slope_rollout(tmp, theta, mu, steps=240)
        print(
            f"stick θ={theta}° μ={mu}: crept {travel[-1] * 1e3:.4f} mm in 2 s, "
            f"final |q̇| {np.abs(out['qd'][-1]).max():.2e}"
        )
    for theta, mu in slide_cases():
        th = math.radians(theta)
        expected = 9.81 * (math.sin(th) - mu * math.cos(th))
        out, travel = slope_rollout(tmp, theta, mu, steps=120)
        acc = sliding_acceleration(out, travel)
        print(
            f"slide θ={theta}° μ={mu}: a = {acc:.5f} m/s², Coulomb {expected:.5f} "
            f"({100 * (acc - expected) / expected:+.4f} %)"
        )


def ragdolls(tmp: Path) -> None:
    for seed in (0, 1, 2):
        out, path, theirs = ragdoll_drop(tmp, seed)
        ours = out["q"][-1, 2]
        pen = mujoco_ground_penetration(path, out["q"], every=4)
        print(
            f"ragdoll seed {seed}: pelvis {ours:.4f} m, MuJoCo {theirs:.4f} m "
            f"(Δ {1e3 * abs(ours - theirs):.2f} mm), deepest penetration {1e3 * pen:.3f} mm, "
            f"final |q̇| {np.abs(out['qd'][-1]).max():.2e}, bad states {out['bad_state_count']}"
        )


def pd_standing() -> None:
    out, q0 = pd_standing_rollout()
    drift = np.abs(out["q"][:, 2] - q0[2]).max()
    print(f"PD standing 10 s: largest pelvis drift {1e3 * drift:.3f} mm")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        slopes(Path(tmp))
        ragdolls(Path(tmp))
    pd_standing()


if __name__ == "__main__":
    main()
