"""Evaluate a checkpoint: pose-error table, .glb export and a GIF beside the reference.

    python py_client/evaluate.py RUN_DIR_OR_CHECKPOINT [--server HOST:PORT] [--envs N]
        [--steps T] [--out DIR] [--no-gif] [--no-glb]

Evaluation protocol (also used by train.py every ``eval_every`` iterations): a separate
session of ``eval_envs`` envs whose clips start at t = 0 (``rsi_start_at_zero_prob`` = 1),
without early termination, runs the DETERMINISTIC policy (the Gaussian's mean) for
``eval_steps`` control steps. Reported, in metres (DESIGN.md):

- pose error: the server's e_pose = mean over joints of the root-relative position error,
  averaged over steps and envs (and per clip);
- global error: mean global body position error, averaged likewise;
- success rate: fraction of envs whose global error stays <= 0.5 m at every step.

The rendering shows the simulated character and the reference side by side, each drawn in its
own heading frame with its root above the origin (the step response carries no world root
position or heading of the simulated body, only the heading-free observation), so it compares
poses, not drift. Body positions come from QueryDynamics of the joint positions rebuilt from
the observation (sim) and of the reference's q (QueryReference).
"""

from __future__ import annotations

import argparse
import json
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from py_client.client import RolloutClient, as_torch, pb  # noqa: E402
from py_client.config import REPO_ROOT, Config  # noqa: E402

SUCCESS_THRESHOLD_M = 0.5


@dataclass
class EvalResult:
    """Per-step, per-env errors of one evaluation (arrays [T, N], metres)."""

    pose_error: np.ndarray
    global_error: np.ndarray
    clip_of_env: np.ndarray  # [N] clip index (-1 = unknown)
    clip_names: list[str]
    control_dt: float
    observations: np.ndarray | None = None  # [T+1, N, obs_dim] when recorded
    obs_names: list[str] = field(default_factory=list)

    def success(self) -> np.ndarray:
        """[N] bool: the global error stayed <= 0.5 m throughout."""
        return self.global_error.max(0) <= SUCCESS_THRESHOLD_M

    def summary(self) -> dict[str, float]:
        return {
            "pose_error": float(self.pose_error.mean()),
            "global_error": float(self.global_error.mean()),
            "success_rate": float(self.success().mean()),
            "pose_error_max": float(self.pose_error.max()),
        }

    def per_clip(self) -> list[dict]:
        """One row per clip seen: name, envs, pose error, global error, success rate."""
        rows = []
        succ = self.success()
        for c in sorted(set(self.clip_of_env.tolist())):
            m = self.clip_of_env == c
            name = self.clip_names[c] if 0 <= c < len(self.clip_names) else "(unidentified)"
            rows.append(
                {
                    "clip": name,
                    "envs": int(m.sum()),
                    "pose_error": float(self.pose_error[:, m].mean()),
                    "global_error": float(self.global_error[:, m].mean()),
                    "success_rate": float(succ[m].mean()),
                }
            )
        return rows


def _identify_clips(session, obs: np.ndarray, names: list[str], dt: float) -> np.ndarray:
    """Clip index of each env at t = 0, matched through the first reference frame's joint
    positions in the observation (columns ref1_q_*) against QueryReference at t = dt."""
    n = obs.shape[0]
    cols = [i for i, c in enumerate(names) if c.startswith("ref1_q_")]
    try:
        clip_names = list(session.query_reference(0, [0.0]).clip_names)
    except Exception:  # noqa: BLE001 - tools tolerate an older server
        return np.full(n, -1), []
    if len(clip_names) <= 1:
        return np.zeros(n, np.int64), clip_names
    if not cols:
        return np.full(n, -1), clip_names
    from py_client.client import to_numpy

    dists = []
    for c in range(len(clip_names)):
        q = to_numpy(session.query_reference(c, [dt]).q)[0, 7:]
        dists.append(np.abs(obs[:, cols] - q[None, : len(cols)]).mean(1))
    return np.argmin(np.stack(dists, 1), 1), clip_names


@torch.no_grad()
def run_evaluation(
    client: RolloutClient, cfg: Config, ppo, obs_norm, record: bool = False, seed: int = 0
) -> EvalResult:
    """Run the deterministic policy on a fresh evaluation session (see the module docs)."""
    from py_client.train import derived_seed, session_config
    from py_client.vec_env import RolloutVecEnv

    env = RolloutVecEnv(client, session_config(cfg, derived_seed(cfg.seed, seed, 7), True))
    try:
        names = list(env.spec.observation.column_names)
        obs, _ = env.reset()
        clip_of_env, clip_names = _identify_clips(env.session, obs, names, env.control_dt)
        pose, glob, frames = [], [], [np.array(obs)] if record else []
        for _ in range(cfg.eval_steps):
            x = obs_norm(as_torch(obs).float())
            action = ppo.actor(x)
            obs, _, term, trunc, info = env.step(action.numpy())
            # At the last step (truncation) the true final observation is in final_obs.
            shown = np.where((term | trunc)[:, None], info["final_obs"], obs)
            pose.append(np.array(info["pose_error"]))
            glob.append(np.array(info["global_error"]))
            if record:
                frames.append(np.array(shown))
    finally:
        env.close()
    return EvalResult(
        pose_error=np.stack(pose),
        global_error=np.stack(glob),
        clip_of_env=np.asarray(clip_of_env),
        clip_names=clip_names,
        control_dt=env.control_dt,
        observations=np.stack(frames) if record else None,
        obs_names=names,
    )


# --------------------------------------------------------------------------------------------
# Poses for rendering
# --------------------------------------------------------------------------------------------


def quat_from_tan_norm(tan: np.ndarray, norm: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotations R with R x = tan, R z = norm ([..., 3])."""
    x = tan / np.linalg.norm(tan, axis=-1, keepdims=True)
    z = norm - (norm * x).sum(-1, keepdims=True) * x
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    m = np.stack([x, y, z], axis=-1)  # columns
    return matrix_to_quat(m)


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] -> quaternions (w, x, y, z), w >= 0."""
    m = np.asarray(m, np.float64)
    w = np.sqrt(np.maximum(0.0, 1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2])) / 2
    x = np.sqrt(np.maximum(0.0, 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2])) / 2
    y = np.sqrt(np.maximum(0.0, 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2])) / 2
    z = np.sqrt(np.maximum(0.0, 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2])) / 2
    x = np.copysign(x, m[..., 2, 1] - m[..., 1, 2])
    y = np.copysign(y, m[..., 0, 2] - m[..., 2, 0])
    z = np.copysign(z, m[..., 1, 0] - m[..., 0, 1])
    q = np.stack([w, x, y, z], -1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) [..., 4] -> rotation matrices [..., 3, 3]."""
    w, x, y, z = np.moveaxis(np.asarray(q, np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def sim_q_from_obs(obs: np.ndarray, names: list[str]) -> np.ndarray:
    """Heading-free q [n, nq] (root xy = 0) rebuilt from observations [n, obs_dim]."""
    col = {c: i for i, c in enumerate(names)}
    tan = obs[:, [col[f"root_rot_tan_{a}"] for a in "xyz"]]
    nrm = obs[:, [col[f"root_rot_norm_{a}"] for a in "xyz"]]
    joints = obs[:, [i for i, c in enumerate(names) if c.startswith("q_")]]
    n = obs.shape[0]
    root = np.zeros((n, 3))
    root[:, 2] = obs[:, col["root_height"]]
    return np.concatenate([root, quat_from_tan_norm(tan, nrm), joints], 1).astype(np.float64)


def heading_free_q(q: np.ndarray) -> np.ndarray:
    """q with root xy set to 0 and the root heading (about +z) removed."""
    q = np.array(q, np.float64)
    r = quat_to_matrix(q[:, 3:7])
    h = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    c, s = np.cos(-h), np.sin(-h)
    rz = np.zeros_like(r)
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1
    q[:, 3:7] = matrix_to_quat(rz @ r)
    q[:, :2] = 0
    return q


def body_positions(client: RolloutClient, model: str, q: np.ndarray) -> np.ndarray:
    """World positions [n, nbody, 3] of states q via QueryDynamics."""
    from py_client.client import from_numpy, to_numpy

    n, nq = q.shape
    nv = nq - 1  # a free root (7 -> 6) and 1-dof joints
    zeros = np.zeros((n, nv))
    req = pb.QueryDynamicsRequest(
        model=model, q=from_numpy(q), qd=from_numpy(zeros), tau=from_numpy(zeros)
    )
    return np.array(to_numpy(client.stub.QueryDynamics(req, timeout=120).body_pos))


def skeleton_parents(model: str) -> list[int]:
    """Parent index of each non-world body (-1 for the root) from the MJCF of `model`
    (models/<model>.xml, or models/amp_humanoid.xml for the default); [] if not found."""
    path = REPO_ROOT / "models" / f"{model or 'amp_humanoid'}.xml"
    if not path.is_file():
        return []
    root = ET.parse(path).getroot().find("worldbody")
    parents: list[int] = []

    def walk(elem, parent: int) -> None:
        for child in elem.findall("body"):
            parents.append(parent)
            walk(child, len(parents) - 1)

    walk(root, -1)
    return parents


def render_gif(path: Path, sim: np.ndarray, ref: np.ndarray, parents: list[int], dt: float):
    """Stick figures of `sim` and `ref` body positions [T, B, 3], side by side, to a GIF."""
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stride = max(1, len(sim) // 120)
    offset = np.array([0.0, 0.8, 0.0])
    frames = []
    fig = plt.figure(figsize=(5, 4), dpi=80)
    ax = fig.add_subplot(111, projection="3d")
    for t in range(0, len(sim), stride):
        ax.cla()
        for pos, colour, label, shift in (
            (sim[t], "tab:blue", "policy", -offset),
            (ref[t], "tab:orange", "reference", offset),
        ):
            p = pos + shift
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=colour, s=8, label=label)
            for b, par in enumerate(parents[: len(p)]):
                if par >= 0:
                    ax.plot(*zip(p[par], p[b], strict=True), c=colour, lw=2)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1.4, 1.4)
        ax.set_zlim(0, 1.8)
        ax.set_box_aspect((2, 2.8, 1.8))
        ax.view_init(elev=10, azim=0)
        ax.set_title(f"t = {t * dt:.2f} s")
        ax.legend(loc="upper left", fontsize=7)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    imageio.mimsave(path, frames, duration=stride * dt, loop=0)
    return path


def export_rollout(
    client: RolloutClient, cfg: Config, result: EvalResult, out: Path, gif: bool, glb: bool
) -> dict[str, str]:
    """Write env 0's rollout (sim and reference) as rollout.glb and rollout.gif in `out`."""
    from py_client.client import to_numpy
    from py_client.gltf_export import write_glb
    from py_client.train import derived_seed, session_config
    from py_client.vec_env import RolloutVecEnv

    obs = result.observations[:, 0]
    t_count = len(obs)
    sim_q = sim_q_from_obs(obs, result.obs_names)
    clip = int(max(result.clip_of_env[0], 0))
    times = (np.arange(t_count) * result.control_dt).tolist()
    env = RolloutVecEnv(client, session_config(cfg, derived_seed(cfg.seed, 0, 7), True))
    try:
        ref_q = np.array(to_numpy(env.session.query_reference(clip, times).q))
    finally:
        env.close()
    sim_pos = body_positions(client, cfg.env.model, sim_q)
    ref_pos = body_positions(client, cfg.env.model, heading_free_q(ref_q))
    written = {}
    if glb:
        side = np.array([0.0, 0.8, 0.0])
        written["glb"] = str(
            write_glb(
                out / "rollout.glb",
                np.asarray(times),
                {"policy": sim_pos - side, "reference": ref_pos + side},
            )
        )
    if gif:
        parents = skeleton_parents(cfg.env.model)
        written["gif"] = str(
            render_gif(out / "rollout.gif", sim_pos, ref_pos, parents, result.control_dt)
        )
    return written


def format_table(result: EvalResult) -> str:
    """The evaluation as a fixed-width text table (overall row, then one row per clip)."""
    s = result.summary()
    lines = [
        f"{'clip':<28} {'envs':>5} {'pose err (m)':>13} {'global err (m)':>15} {'success':>8}",
        f"{'(all)':<28} {len(result.clip_of_env):>5} {s['pose_error']:>13.4f} "
        f"{s['global_error']:>15.4f} {s['success_rate']:>8.2f}",
    ]
    for row in result.per_clip():
        lines.append(
            f"{row['clip'][:28]:<28} {row['envs']:>5} {row['pose_error']:>13.4f} "
            f"{row['global_error']:>15.4f} {row['success_rate']:>8.2f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from py_client import checkpoint as ckpt
    from py_client.config import from_dict
    from py_client.train import build_learner, connect_server, restore, session_config
    from py_client.vec_env import RolloutVecEnv

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("checkpoint", type=Path, help="checkpoint file or run directory")
    p.add_argument("--server", default="", help="HOST:PORT of a running server")
    p.add_argument("--envs", type=int, default=0, help="evaluation envs (0 = config eval_envs)")
    p.add_argument("--steps", type=int, default=0, help="control steps (0 = config eval_steps)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default <run>/eval)")
    p.add_argument("--no-gif", action="store_true", help="skip the GIF")
    p.add_argument("--no-glb", action="store_true", help="skip the .glb export")
    args = p.parse_args(argv)

    state = ckpt.load(args.checkpoint)
    cfg = from_dict(state["config"])
    cfg.server = args.server or ""
    if args.envs:
        cfg.eval_envs = args.envs
    if args.steps:
        cfg.eval_steps = args.steps
    out = args.out or ckpt.run_dir_of(args.checkpoint) / "eval"
    out.mkdir(parents=True, exist_ok=True)
    client, proc = connect_server(cfg)
    try:
        env = RolloutVecEnv(client, session_config(cfg, 1, True))
        learner = build_learner(cfg, env)
        env.close()
        restore(learner, state)
        record = not (args.no_gif and args.no_glb)
        result = run_evaluation(client, cfg, learner.ppo, learner.obs_norm, record=record)
        print(f"checkpoint {state['path']} (iteration {state['iteration']})")
        print(format_table(result))
        report = {
            "checkpoint": state["path"],
            "iteration": state["iteration"],
            **result.summary(),
            "per_clip": result.per_clip(),
        }
        if record:
            report["files"] = export_rollout(
                client, cfg, result, out, not args.no_gif, not args.no_glb
            )
            for kind, path in report["files"].items():
                print(f"{kind}: {path}")
        (out / "eval_report.json").write_text(json.dumps(report, indent=2))
    finally:
        client.close()
        if proc is not None:
            proc.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
