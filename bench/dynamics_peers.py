#!/usr/bin/env python3
"""Per-call cost of rigid-body dynamics in MuJoCo and Pinocchio, beside our Rust numbers.

Usage (from the repository root, in the project venv with requirements-bench.txt installed):

    .venv/bin/python bench/dynamics_peers.py [--with-mimickit] [--json out.json]

What is timed, on models/amp_humanoid.xml (and, with --with-mimickit, the MimicKit AMP
humanoid from the shared data), one call at a time from Python, single thread:

| row            | MuJoCo (mujoco Python bindings)              | Pinocchio (`pin`)              |
|----------------|----------------------------------------------|--------------------------------|
| fk             | mj_kinematics                                | forwardKinematics(q)           |
| rnea           | mj_rne(flg_acc=1): M(q) qacc + C(q, qd)      | rnea(q, v, a)                  |
| rnea+kin       | mj_kinematics + mj_comPos + mj_comVel + rne  | (same as rnea)                 |
| crba           | mj_crb (after mj_kinematics + mj_comPos)     | crba(q)                        |
| crba+kin       | mj_kinematics + mj_comPos + mj_crb           | (same as crba)                 |
| crba_cholesky  | mj_crb + mj_factorM + mj_solveM              | crba + cholesky.decompose+solve|
| aba            | mj_fwdPosition + mj_fwdVelocity +            | aba(q, v, tau)                 |
|                | mj_fwdActuation + mj_fwdAcceleration         |                                |
| forward        | mj_forward (one call)                        | -                              |

MuJoCo runs with every constraint (limits, contacts, friction loss, equality) and actuation
disabled, so its "aba" row is its smooth (unconstrained) forward dynamics: it computes
qacc_smooth = M^-1 (tau + passive - bias) by CRB and an L'DL factorisation (MuJoCo has no ABA)
and also does the rest of those stages' work (geom and site poses, subtree COMs, tendons,
transmissions). MuJoCo's stages read what earlier stages wrote, so mj_crb/mj_rne run on data
prepared outside the timed region (rne after mj_fwdPosition + mj_fwdVelocity): those rows are
the bare algorithms. Pinocchio's rnea and crba compute the kinematics they need themselves, so
compare them with the "+kin" rows, where MuJoCo runs the stages that produce its inputs too.

Each number is the mean over `--states` random states x `--calls` back-to-back calls, median of
`--repeats` runs, minus the Python call overhead: the same loop around a no-op call of the same
arity, i.e. the same call on an empty model (world body only, nv = 0): mj_kinematics(empty) for
every (m, d) call, mj_rne / mj_solveM on the empty model for those, and for Pinocchio the same
function on an empty pin.Model(). Raw numbers and overheads are printed too.

Our Rust numbers come from criterion (`cargo bench -p sim --bench dynamics`), read from
target/criterion/dynamics/<bench>/.../new/estimates.json (median); they are left blank if absent.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
from criterion_results import read_criterion
from peer_timing import Timing, time_per_call

REPO_ROOT = Path(__file__).resolve().parent.parent
AMP_HUMANOID = REPO_ROOT / "models" / "amp_humanoid.xml"
OPS = (
    "fk",
    "rnea",
    "rnea+kin",
    "crba",
    "crba+kin",
    "crba_cholesky",
    "aba",
    "forward",
)

DISABLE = (
    mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    | mujoco.mjtDisableBit.mjDSBL_EQUALITY
    | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    | mujoco.mjtDisableBit.mjDSBL_LIMIT
    | mujoco.mjtDisableBit.mjDSBL_CONTACT
    | mujoco.mjtDisableBit.mjDSBL_ACTUATION
)


def shared_data_dir() -> Path:
    env = os.environ.get("SHARED_DATA")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data"


# ---- states ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class State:
    """One random state in MuJoCo coordinates: q (nq), qd, tau and qdd (nv)."""

    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    qdd: np.ndarray


def random_states(m: mujoco.MjModel, n: int, seed: int) -> list[State]:
    """Hinges/slides uniform in their range (N(0,1) if unlimited), free/ball joints: random
    position N(0,1) and unit quaternion; qd, qdd ~ N(0,1); tau ~ N(0,20)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = np.empty(m.nq)
        for j in range(m.njnt):
            a = m.jnt_qposadr[j]
            kind = m.jnt_type[j]
            if kind == mujoco.mjtJoint.mjJNT_FREE:
                q[a : a + 3] = rng.normal(size=3)
                quat = rng.normal(size=4)
                q[a + 3 : a + 7] = quat / np.linalg.norm(quat)
            elif kind == mujoco.mjtJoint.mjJNT_BALL:
                quat = rng.normal(size=4)
                q[a : a + 4] = quat / np.linalg.norm(quat)
            elif m.jnt_limited[j]:
                q[a] = rng.uniform(*m.jnt_range[j])
            else:
                q[a] = rng.normal()
        out.append(
            State(q, rng.normal(size=m.nv), rng.normal(0, 20, size=m.nv), rng.normal(size=m.nv))
        )
    return out


# ---- MuJoCo -----------------------------------------------------------------------------------


@dataclass
class Row:
    """One library's timing of one operation."""

    what: str
    raw: Timing
    overhead: Timing

    @property
    def net_us(self) -> float:
        return self.raw.median_us - self.overhead.median_us

    def to_json(self) -> dict:
        return {
            "what": self.what,
            "net_us": self.net_us,
            "raw_us": self.raw.median_us,
            "overhead_us": self.overhead.median_us,
            "raw_repeats_us": list(self.raw.repeats_us),
            "overhead_repeats_us": list(self.overhead.repeats_us),
        }


def bench_mujoco(path: Path, states: list[State], calls: int, repeats: int) -> dict[str, Row]:
    m = mujoco.MjModel.from_xml_path(str(path))
    m.opt.disableflags |= int(DISABLE)
    d = mujoco.MjData(m)
    em = mujoco.MjModel.from_xml_string("<mujoco/>")
    ed = mujoco.MjData(em)
    res, x, y = np.zeros(m.nv), np.zeros((1, m.nv)), np.zeros((1, m.nv))
    e0, ex, ey = np.zeros(0), np.zeros((1, 0)), np.zeros((1, 0))
    kin, com, cvel, crb, fac, solve, rne = (
        mujoco.mj_kinematics,
        mujoco.mj_comPos,
        mujoco.mj_comVel,
        mujoco.mj_crb,
        mujoco.mj_factorM,
        mujoco.mj_solveM,
        mujoco.mj_rne,
    )
    fpos, fvel, fact, facc, fwd = (
        mujoco.mj_fwdPosition,
        mujoco.mj_fwdVelocity,
        mujoco.mj_fwdActuation,
        mujoco.mj_fwdAcceleration,
        mujoco.mj_forward,
    )

    def load(s: State) -> None:
        d.qpos[:] = s.q
        d.qvel[:] = s.qd
        d.qfrc_applied[:] = s.tau
        y[0] = s.tau

    # Setups: state in, callable to time out. Each op's no-op mirrors its call structure.
    def fk(s):
        load(s)
        return lambda: kin(m, d)

    def fk0(s):
        return lambda: kin(em, ed)

    def crba(s):
        load(s)
        kin(m, d)
        com(m, d)
        return lambda: crb(m, d)

    def crba_chol(s):
        crba(s)

        def f():
            crb(m, d)
            fac(m, d)
            solve(m, d, x, y)

        return f

    def crba_chol0(s):
        def f():
            kin(em, ed)
            kin(em, ed)
            solve(em, ed, ex, ey)

        return f

    def rnea(s):
        load(s)
        fpos(m, d)
        fvel(m, d)
        d.qacc[:] = s.qdd
        return lambda: rne(m, d, 1, res)

    def rnea0(s):
        return lambda: rne(em, ed, 1, e0)

    def rnea_kin(s):
        rnea(s)

        def f():
            kin(m, d)
            com(m, d)
            cvel(m, d)
            rne(m, d, 1, res)

        return f

    def rnea_kin0(s):
        def f():
            kin(em, ed)
            kin(em, ed)
            kin(em, ed)
            rne(em, ed, 1, e0)

        return f

    def crba_kin(s):
        load(s)

        def f():
            kin(m, d)
            com(m, d)
            crb(m, d)

        return f

    def crba_kin0(s):
        def f():
            kin(em, ed)
            kin(em, ed)
            kin(em, ed)

        return f

    def smooth(s):
        load(s)

        def f():
            fpos(m, d)
            fvel(m, d)
            fact(m, d)
            facc(m, d)

        return f

    def smooth0(s):
        def f():
            kin(em, ed)
            kin(em, ed)
            kin(em, ed)
            kin(em, ed)

        return f

    def forward(s):
        load(s)
        return lambda: fwd(m, d)

    table = {
        "fk": ("mj_kinematics", fk, fk0),
        "rnea": ("mj_rne(flg_acc=1)", rnea, rnea0),
        "rnea+kin": ("mj_kinematics + mj_comPos + mj_comVel + mj_rne", rnea_kin, rnea_kin0),
        "crba": ("mj_crb", crba, fk0),
        "crba+kin": ("mj_kinematics + mj_comPos + mj_crb", crba_kin, crba_kin0),
        "crba_cholesky": ("mj_crb + mj_factorM + mj_solveM", crba_chol, crba_chol0),
        "aba": ("mj_fwdPosition+Velocity+Actuation+Acceleration", smooth, smooth0),
        "forward": ("mj_forward", forward, fk0),
    }
    return {
        op: Row(
            what,
            time_per_call(states, s, calls, repeats),
            time_per_call(states, s0, calls, repeats),
        )
        for op, (what, s, s0) in table.items()
    }


# ---- Pinocchio --------------------------------------------------------------------------------


def to_pinocchio_q(m: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """MuJoCo qpos -> Pinocchio q: quaternions (w, x, y, z) -> (x, y, z, w), rest unchanged."""
    out = q.copy()
    for j in range(m.njnt):
        a = m.jnt_qposadr[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            out[a + 3 : a + 7] = np.roll(q[a + 3 : a + 7], -1)
        elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            out[a : a + 4] = np.roll(q[a : a + 4], -1)
    return out


@dataclass
class PinResult:
    rows: dict[str, Row] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    sanity: dict = field(default_factory=dict)


def bench_pinocchio(path: Path, states: list[State], calls: int, repeats: int) -> PinResult:
    import pinocchio as pin

    result = PinResult()
    mj = mujoco.MjModel.from_xml_path(str(path))
    pm = pin.buildModelFromMJCF(str(path))
    pd = pm.createData()
    if (pm.nq, pm.nv) != (mj.nq, mj.nv):
        result.notes.append(f"Pinocchio nq/nv {pm.nq}/{pm.nv} != MuJoCo {mj.nq}/{mj.nv}")
        return result
    em = pin.Model()
    ed = em.createData()
    z = np.zeros(0)
    pstates = [(to_pinocchio_q(mj, s.q), s.qd, s.tau, s.qdd) for s in states]
    result.sanity = _pinocchio_sanity(pin, mj, pm, pd, states[0])

    # crba: use the faster of Pinocchio's two conventions (it only changes internal frames).
    conv_timings = {}
    for conv in (pin.Convention.LOCAL, pin.Convention.WORLD):
        conv_timings[conv] = time_per_call(
            pstates[:20], lambda s, c=conv: lambda: pin.crba(pm, pd, s[0], c), calls, 3
        ).median_us
    conv = min(conv_timings, key=conv_timings.get)
    result.notes.append(
        "Pinocchio crba convention "
        + ", ".join(f"{c.name} {t:.2f} us" for c, t in conv_timings.items())
        + f": using {conv.name}"
    )
    fk_, rnea_, crba_, aba_ = pin.forwardKinematics, pin.rnea, pin.crba, pin.aba
    dec, sol = pin.cholesky.decompose, pin.cholesky.solve

    def chol(s):
        q, tau = s[0], s[2]

        def f():
            crba_(pm, pd, q, conv)
            dec(pm, pd)
            sol(pm, pd, tau)

        return f

    def chol0(s):
        def f():
            crba_(em, ed, z, conv)
            dec(em, ed)
            sol(em, ed, z)

        return f

    table = {
        "fk": (
            "forwardKinematics(q)",
            lambda s: lambda: fk_(pm, pd, s[0]),
            lambda s: lambda: fk_(em, ed, z),
        ),
        "rnea": (
            "rnea(q, v, a)",
            lambda s: lambda: rnea_(pm, pd, s[0], s[1], s[3]),
            lambda s: lambda: rnea_(em, ed, z, z, z),
        ),
        "crba": (
            f"crba(q, {conv.name})",
            lambda s: lambda: crba_(pm, pd, s[0], conv),
            lambda s: lambda: crba_(em, ed, z, conv),
        ),
        "crba_cholesky": ("crba + cholesky.decompose + cholesky.solve", chol, chol0),
        "aba": (
            "aba(q, v, tau)",
            lambda s: lambda: aba_(pm, pd, s[0], s[1], s[2]),
            lambda s: lambda: aba_(em, ed, z, z, z),
        ),
    }
    for op, (what, setup, setup0) in table.items():
        result.rows[op] = Row(
            what,
            time_per_call(pstates, setup, calls, repeats),
            time_per_call(pstates, setup0, calls, repeats),
        )
    return result


def _pinocchio_sanity(pin, mj, pm, pd, s: State) -> dict:
    """Is it the same model? Total mass and the joint-joint block of M (which does not depend
    on how the free joint's velocity is parametrised) against MuJoCo at one state."""
    m = mj
    d = mujoco.MjData(m)
    d.qpos[:] = s.q
    mujoco.mj_forward(m, d)
    mass_mj = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, mass_mj)
    pin.crba(pm, pd, to_pinocchio_q(m, s.q))
    upper = np.triu(pd.M)
    mass_pin = upper + np.triu(upper, 1).T
    k = 6 if m.nv and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE else 0
    block = np.abs(mass_pin[k:, k:] - mass_mj[k:, k:]).max() / np.abs(mass_mj).max()
    total_pin = float(sum(inertia.mass for inertia in pm.inertias))
    return {
        "total_mass_pinocchio": total_pin,
        "total_mass_mujoco": float(np.sum(m.body_mass)),
        "joint_block_of_M_max_rel_diff": float(block),
    }


# ---- report -----------------------------------------------------------------------------------


def _cell(row: Row | None) -> str:
    return f"{row.net_us:.2f}" if row else "-"


def markdown(report: dict) -> str:
    lines = []
    v = report["versions"]
    lines.append(
        f"Machine: {report['machine']['cpu']} ({report['machine']['cores']} cores), "
        f"Python {v['python']}, MuJoCo {v['mujoco']}, Pinocchio {v.get('pinocchio', '-')}, "
        f"numpy {v['numpy']}. {report['settings']}"
    )
    for name, mrep in report["models"].items():
        lines += [
            "",
            f"### {name} (nq {mrep['nq']}, nv {mrep['nv']}): µs per call, "
            "net of Python call overhead",
            "",
            "| operation | MuJoCo | Pinocchio | ours (criterion) |",
            "|---|---:|---:|---:|",
        ]
        for op in OPS:
            mjr = mrep["mujoco"].get(op)
            pnr = mrep["pinocchio"].get(op.removesuffix("+kin"))
            ours = mrep["ours_us"].get(op.removesuffix("+kin"))
            lines.append(
                f"| {op} | {_cell(mjr)} | {_cell(pnr)} | "
                f"{f'{ours:.2f}' if ours is not None else '-'} |"
            )
        lines += ["", "Raw and overhead (µs): what exactly is called", ""]
        lines += [
            "| operation | library | call | raw | overhead | net |",
            "|---|---|---|---:|---:|---:|",
        ]
        for op in OPS:
            for lib in ("mujoco", "pinocchio"):
                r = mrep[lib].get(op)
                if r:
                    lines.append(
                        f"| {op} | {lib} | {r.what} | {r.raw.median_us:.2f} | "
                        f"{r.overhead.median_us:.2f} | {r.net_us:.2f} |"
                    )
        if mrep["notes"]:
            lines.append("")
        lines += [f"- {note}" for note in mrep["notes"]]
    return "\n".join(lines)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--with-mimickit", action="store_true", help="also the MimicKit humanoid")
    ap.add_argument("--states", type=int, default=200, help="random states per measurement")
    ap.add_argument("--calls", type=int, default=20, help="back-to-back calls per state")
    ap.add_argument("--repeats", type=int, default=7, help="measurements; the median is kept")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--criterion", type=Path, default=REPO_ROOT / "target" / "criterion")
    ap.add_argument("--json", type=Path, help="also write the results as JSON here")
    ap.add_argument("--no-pinocchio", action="store_true")
    args = ap.parse_args(argv)

    models = [("amp_humanoid", AMP_HUMANOID)]
    if args.with_mimickit:
        path = shared_data_dir() / "mjcf" / "amp_humanoid_mimickit.xml"
        if not path.is_file():
            print(f"error: {path} not found (set SHARED_DATA)", file=sys.stderr)
            return 2
        models.append(("amp_humanoid_mimickit", path))

    versions = {
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
    }
    have_pin = False
    if not args.no_pinocchio:
        try:
            import pinocchio

            versions["pinocchio"] = pinocchio.__version__
            have_pin = True
        except ImportError:
            print("note: pinocchio not installed (pip install -r requirements-bench.txt)")

    report = {
        "machine": {"cpu": _cpu_name(), "cores": os.cpu_count()},
        "versions": versions,
        "settings": f"{args.states} states x {args.calls} calls, median of {args.repeats}.",
        "models": {},
    }
    for name, path in models:
        m = mujoco.MjModel.from_xml_path(str(path))
        states = random_states(m, args.states, args.seed)
        print(f"timing {name} ...", file=sys.stderr)
        mrep = {
            "nq": m.nq,
            "nv": m.nv,
            "mujoco": bench_mujoco(path, states, args.calls, args.repeats),
            "pinocchio": {},
            "notes": [],
            "ours_us": read_criterion(args.criterion, name),
        }
        if have_pin:
            try:
                pr = bench_pinocchio(path, states, args.calls, args.repeats)
            except Exception as e:  # Pinocchio's MJCF parser may reject a model
                mrep["notes"].append(f"Pinocchio failed on {path.name}: {e}")
            else:
                mrep["pinocchio"] = pr.rows
                mrep["notes"] += pr.notes
                if pr.sanity:
                    mrep["notes"].append(
                        "Pinocchio vs MuJoCo, same state: total mass "
                        f"{pr.sanity['total_mass_pinocchio']:.6f} vs "
                        f"{pr.sanity['total_mass_mujoco']:.6f} kg; joint block of M max rel. "
                        f"diff {pr.sanity['joint_block_of_M_max_rel_diff']:.1e}"
                    )
                    mrep["sanity"] = pr.sanity
        if not mrep["ours_us"]:
            mrep["notes"].append(f"no criterion results under {args.criterion}/dynamics")
        report["models"][name] = mrep

    print(markdown(report))
    if args.json:
        serial = json.loads(
            json.dumps(report, default=lambda o: o.to_json() if isinstance(o, Row) else str(o))
        )
        args.json.write_text(json.dumps(serial, indent=2) + "\n")
        print(f"\nwrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
