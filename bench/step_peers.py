"""Physics steps per second, ours vs MuJoCo, in one run (issue: contacts benchmark).

Scenario: the default humanoid (models/amp_humanoid.xml) falls from its standing pose with
small random joint velocities and lies on the ground, dt = 1/120 s, ground contacts on, no
actuation (MuJoCo: actuation disabled; ours: torque mode with zero controls). A second scenario
holds the standing pose with the PD servos ("pd").

- ours: target/release/sim-bench (Rust, rayon batch), 1 and 2 threads, 4 physics steps per
  batch call with the controls held (`--substeps 4`), as the server steps a 30 Hz control
  over 120 Hz physics; the threads meet once per call (MuJoCo's rollout never does);
- MuJoCo single thread: mj_step in a Python loop (minus the measured per-call overhead of a
  no-op MuJoCo call) and mujoco.rollout with 1 and 2 threads (C loop, no Python overhead).

Each number is the best of `--repeats` interleaved rounds (this machine is shared and its
speed drifts from run to run). Within a round MuJoCo's mj_step loop, ours on 1 thread and
MuJoCo's rollout on 1 thread run back to back, then ours and the rollout on 2 threads, so the
median over the rounds of each round's own ratio ("paired": ours against the rollout, and on
1 thread also against mj_step) is a second estimate that slow phases of the machine, which
hit both members of a pair alike, move less than they move a ratio of two bests taken minutes
apart. Prints a markdown table; `--json PATH` also writes the numbers.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

REPO = Path(__file__).resolve().parent.parent
MODEL = REPO / "models" / "amp_humanoid.xml"
SIM_BENCH = REPO / "target" / "release" / "sim-bench"
DT = 1.0 / 120.0


def ours(envs: int, threads: int, steps: int, mode: str) -> dict:
    out = subprocess.run(
        [
            str(SIM_BENCH),
            str(MODEL),
            "--envs",
            str(envs),
            "--threads",
            str(threads),
            "--steps",
            str(steps),
            "--mode",
            mode,
            "--substeps",
            "4",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout)


def mujoco_model(mode: str) -> mujoco.MjModel:
    m = mujoco.MjModel.from_xml_path(str(MODEL))
    m.opt.timestep = DT
    if mode == "torque":
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION
    return m


def initial_states(m: mujoco.MjModel, n: int, seed: int = 0) -> np.ndarray:
    """Full physics states (time, qpos, qvel, act) at qpos0 with small random velocities."""
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(m)
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    states = np.zeros((n, size))
    for i in range(n):
        mujoco.mj_resetData(m, d)
        d.qvel[:] = 0.6 * (rng.random(m.nv) - 0.5)
        mujoco.mj_getState(m, d, states[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return states


def mujoco_python_loop(mode: str, steps: int, episodes: int) -> float:
    """Steps/s of mj_step called from Python, call overhead of a no-op MuJoCo call removed."""
    m = mujoco_model(mode)
    d = mujoco.MjData(m)
    states = initial_states(m, episodes)
    ctrl = m.qpos0[7:] if mode == "pd" else np.zeros(m.nu)
    total = 0.0
    for s in states:
        mujoco.mj_setState(m, d, s, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        d.ctrl[:] = ctrl
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(m, d)
        total += time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(steps * episodes):
        mujoco.mju_zero(d.qfrc_applied[:1])
    overhead = time.perf_counter() - t0
    return steps * episodes / max(total - overhead, 1e-9)


def mujoco_rollout(mode: str, steps: int, envs: int, threads: int) -> float:
    m = mujoco_model(mode)
    datas = [mujoco.MjData(m) for _ in range(threads)]
    states = initial_states(m, envs)
    ctrl = np.tile(m.qpos0[7:] if mode == "pd" else np.zeros(m.nu), (envs, steps, 1))
    with rollout.Rollout(nthread=threads) as r:
        r.rollout([m] * envs, datas, states, ctrl)  # warm-up
        t0 = time.perf_counter()
        r.rollout([m] * envs, datas, states, ctrl)
        dt = time.perf_counter() - t0
    return steps * envs / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=480, help="steps per episode (4 s)")
    ap.add_argument("--envs", type=int, default=64, help="envs of the batch measurements")
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="rounds; each number is the best of its rounds, the five measurements of a "
        "scenario interleaved within a round (the machine's speed drifts between runs)",
    )
    args = ap.parse_args()
    rows = []
    for mode in ("torque", "pd"):
        label = "falling and lying (no actuation)" if mode == "torque" else "standing on PD servos"
        best = dict(o1=0.0, o2=0.0, py=0.0, r1=0.0, r2=0.0)
        paired_1t, paired_2t, paired_py = [], [], []
        for _ in range(args.repeats):
            round_ = dict(
                py=mujoco_python_loop(mode, args.steps, 8),
                o1=ours(args.envs, 1, args.steps, mode)["steps_per_second"],
                r1=mujoco_rollout(mode, args.steps, args.envs, 1),
                o2=ours(args.envs, 2, args.steps, mode)["steps_per_second"],
                r2=mujoco_rollout(mode, args.steps, args.envs, 2),
            )
            best = {k: max(best[k], round_[k]) for k in best}
            paired_py.append(round_["o1"] / round_["py"])
            paired_1t.append(round_["o1"] / round_["r1"])
            paired_2t.append(round_["o2"] / round_["r2"])
        o1, o2, py, r1, r2 = (best[k] for k in ("o1", "o2", "py", "r1", "r2"))
        rows.append(
            dict(
                scenario=label,
                ours_1t=o1,
                ours_2t=o2,
                mujoco_mj_step=py,
                mujoco_rollout_1t=r1,
                mujoco_rollout_2t=r2,
                paired_ratios_mj_step=paired_py,
                paired_ratios_1t=paired_1t,
                paired_ratios_2t=paired_2t,
            )
        )
    print(f"machine: {platform.processor() or platform.machine()}, {MODEL.name}, dt = 1/120 s")
    print(
        "| scenario | ours 1 thread | MuJoCo mj_step | paired vs mj_step "
        "| MuJoCo rollout 1 thread | ratio 1t | paired 1t "
        "| ours 2 threads | MuJoCo rollout 2 threads | ratio 2t | paired 2t |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        pp = r["paired_ratios_mj_step"]
        p1 = r["paired_ratios_1t"]
        p2 = r["paired_ratios_2t"]
        print(
            f"| {r['scenario']} | {r['ours_1t']:,.0f} | {r['mujoco_mj_step']:,.0f} | "
            f"{statistics.median(pp):.2f} ({min(pp):.2f}–{max(pp):.2f}) | "
            f"{r['mujoco_rollout_1t']:,.0f} | {r['ours_1t'] / r['mujoco_rollout_1t']:.2f} | "
            f"{statistics.median(p1):.2f} ({min(p1):.2f}–{max(p1):.2f}) | "
            f"{r['ours_2t']:,.0f} | {r['mujoco_rollout_2t']:,.0f} | "
            f"{r['ours_2t'] / r['mujoco_rollout_2t']:.2f} | "
            f"{statistics.median(p2):.2f} ({min(p2):.2f}–{max(p2):.2f}) |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
