"""Evaluate a checkpoint: pose-error table, and the policy beside its reference as .glb, MP4
and GIF.

    python py_client/evaluate.py RUN_DIR_OR_CHECKPOINT [--dataset NAME] [--server HOST:PORT]
        [--envs N] [--steps T] [--out DIR] [--no-gif] [--no-glb]

Evaluation protocol (also used by train.py every ``eval_every`` iterations, on the training
dataset and on each of ``eval_datasets``): one session whose envs start at fixed points
(``SessionConfig.start_clips`` / ``start_times``) that tile every clip of the dataset, without
early termination, runs the DETERMINISTIC policy (the Gaussian's mean) for ``eval_steps``
control steps (L = eval_steps / control_hz seconds). Clip c of duration D_c gets

    n_c = max(ceil(D_c / L), round(eval_envs * w_c), 1)

episodes (w_c the dataset's normalised weight), so a 66 s walk is covered end to end and not
only its first L seconds: a looping clip's episodes start at t_i = i D_c / n_c, a
non-looping clip's at t_i = i (D_c - L) / (n_c - 1) (one episode at 0 when D_c <= L), and the
steps past the end of a non-looping clip (where the reference stands still) are not counted. Any
dataset the server serves can be evaluated (``--dataset``), including clips the policy never
saw. Reported, in metres (DESIGN.md):

- pose error: the server's e_pose = mean over joints of the root-relative position error,
  averaged over the counted steps and the episodes of each clip, then over clips with the
  dataset's weights;
- global error: mean global body position error, averaged likewise;
- success rate: fraction of episodes whose global error stays <= 0.5 m at every counted step,
  per clip, averaged over clips likewise.

Per-clip rows use the clip index the server reports for each env (StepResponse.ref_clip).
The export records env 0 with ``return_state``: its simulated state ``q`` (MuJoCo ``qpos``)
and body positions, and its reference at the same clip times (QueryReference ``q``,
StepResponse.ref_body_pos), written (``export_rollout``) as

- rollout.glb: policy and reference as two skinned characters (armature with rotations, a
  mesh along the bones; ``target/release/export-clip``, py_client/gltf_export.py), the
  reference 1.2 m to the policy's left;
- rollout.mp4 (every control step, at the control rate) and rollout.gif (every second step,
  real time): MuJoCo's renderer on the model's MJCF, policy and reference side by side in one
  scene, a following camera, clip name, time and pose error on the frame
  (py_client/render.py).

Where MuJoCo cannot render (no EGL or OSMesa), one line says so and rollout.gif is the
matplotlib stick-figure figure instead (no MP4); without the exporter, rollout.glb holds the
body positions only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from py_client import checkpoint as ckpt
from py_client.client import RolloutClient, to_numpy
from py_client.config import Config, from_dict
from py_client.constants import REPO_ROOT, SUCCESS_THRESHOLD_M
from py_client.learner_setup import (
    build_learner,
    connect_server,
    derived_seed,
    reference_action,
    restore,
    session_config,
)
from py_client.tensor_views import as_torch
from py_client.vec_env import RolloutVecEnv


def episode_starts(
    durations: list[float],
    loops: list[bool],
    weights: list[float],
    eval_envs: int,
    episode_s: float,
) -> tuple[list[int], list[float]]:
    """(clip, start time in s) of every evaluation episode: n_c = max(ceil(D_c / L),
    round(eval_envs * w_c), 1) per clip of positive weight, spread over the clip (see the
    module docs)."""
    w = np.asarray(weights if weights else [1.0] * len(durations), np.float64)
    w = w / w.sum()
    clips: list[int] = []
    times: list[float] = []
    for c, (d, loop) in enumerate(zip(durations, loops, strict=True)):
        if w[c] <= 0.0:
            continue
        n = max(math.ceil(d / episode_s - 1e-9), round(eval_envs * w[c]), 1)
        if loop:
            ts = [i * d / n for i in range(n)]
        else:  # (a clip no longer than an episode: one episode, identical ones would agree)
            span = max(0.0, d - episode_s)
            ts = [i * span / (n - 1) for i in range(n)] if n > 1 and span > 0 else [0.0]
        clips += [c] * len(ts)
        times += ts
    return clips, times


@dataclass
class EvalResult:
    """Per-step, per-env errors of one evaluation (arrays [T, N], metres; NaN = a step past
    the end of a non-looping clip, not counted)."""

    pose_error: np.ndarray
    global_error: np.ndarray
    clip_of_env: np.ndarray  # [N] clip index (-1 = unknown)
    clip_names: list[str]
    control_dt: float
    clip_weights: list[float] = field(default_factory=list)  # dataset weights ([] = equal)
    start_times: np.ndarray | None = None  # [N] clip time where each episode started, s
    dataset: str = ""
    body_pos: np.ndarray | None = None  # [T, nbody, 3] env 0, world, m (when recorded)
    ref_body_pos: np.ndarray | None = None  # [T, nbody, 3] env 0's reference
    body_names: list[str] = field(default_factory=list)
    q: np.ndarray | None = None  # [T, nq] env 0's MuJoCo qpos (when recorded)
    ref_q: np.ndarray | None = None  # [T, nq] its reference at the same clip times
    recorded_pose_error: np.ndarray | None = None  # [T] env 0's pose error at those states, m

    def success(self) -> np.ndarray:
        """[N] bool: the global error stayed <= 0.5 m throughout (the counted steps)."""
        return np.nanmax(self.global_error, 0) <= SUCCESS_THRESHOLD_M

    def env_means(self) -> dict[str, np.ndarray]:
        """[N] float64 per env: pose and global error averaged over the counted steps,
        success."""
        return {
            "pose_error": np.nanmean(self.pose_error.astype(np.float64), 0),
            "global_error": np.nanmean(self.global_error.astype(np.float64), 0),
            "success_rate": self.success().astype(np.float64),
        }

    def _by_clip(self, per_env: np.ndarray) -> dict[int, float]:
        """Mean of `per_env` [N] over the envs of each clip seen, by clip index."""
        clips = self.clip_of_env
        return {c: float(per_env[clips == c].mean()) for c in sorted(set(clips.tolist()))}

    def clip_mean(self, per_env: np.ndarray) -> float:
        """Mean of `per_env` [N] over each clip's envs, then over the clips present with
        their dataset weights (all envs equally where clips are unknown)."""
        clips = self.clip_of_env
        if clips.size == 0 or (clips < 0).any() or not self.clip_weights:
            return float(per_env.mean(dtype=np.float64))
        means = self._by_clip(per_env)
        w = np.array([self.clip_weights[c] for c in means], np.float64)
        return float((w * np.array(list(means.values()))).sum() / w.sum())

    def summary(self) -> dict[str, float]:
        # The server's errors are float32; every mean accumulates in float64 (`env_means`), so
        # the summary and `per_clip` agree to rounding.
        out = {key: self.clip_mean(values) for key, values in self.env_means().items()}
        out["pose_error_max"] = float(np.nanmax(self.pose_error))
        return out

    def per_clip(self) -> list[dict]:
        """One row per clip seen: name, episodes, pose error, global error, success rate."""
        means = {key: self._by_clip(values) for key, values in self.env_means().items()}
        rows = []
        for c in means["pose_error"]:
            name = self.clip_names[c] if 0 <= c < len(self.clip_names) else "(unidentified)"
            row = {"clip": name, "envs": int((self.clip_of_env == c).sum())}
            row.update({key: by_clip[c] for key, by_clip in means.items()})
            rows.append(row)
        return rows

    def clip_scalars(self) -> dict[str, float]:
        """Per clip, on a dataset of several: ``clips/<metric>/<clip>`` (pose_error,
        global_error, success_rate), the keys of training's per-clip scalars; logged under
        ``eval/`` they are the per-clip lines of ``plot.py --source eval``. {} for one clip."""
        if len(self.clip_names) < 2:
            return {}
        return {
            f"clips/{key}/{row['clip']}": row[key]
            for row in self.per_clip()
            for key in ("pose_error", "global_error", "success_rate")
        }


@torch.no_grad()
def run_evaluation(
    client: RolloutClient,
    cfg: Config,
    ppo,
    obs_norm,
    record: bool = False,
    seed: int = 0,
    dataset: str | None = None,
) -> EvalResult:
    """Run the deterministic policy on one evaluation session whose episodes tile every clip
    of `dataset` (None = the training dataset ``cfg.env.dataset``; see the module docs)."""
    config = session_config(cfg, derived_seed(cfg.seed, seed, 7), True)
    if dataset is not None:
        config.dataset = dataset
    # A one-env probe session tells the clips, their durations, loops and weights.
    config.num_envs = 1
    probe = RolloutVecEnv(client, config, writable=False)
    spec = probe.session_spec
    probe.close()
    durations = list(spec.clip_durations)
    loops = list(spec.clip_loops) or [True] * len(durations)
    weights = list(spec.config.clip_weights)
    episode_s = cfg.eval_steps / spec.config.control_hz
    clips, times = episode_starts(durations, loops, weights, cfg.eval_envs, episode_s)
    config.num_envs = len(clips)
    config.start_clips.extend(clips)
    config.start_times.extend(times)
    env = RolloutVecEnv(client, config, writable=False)
    res = _evaluate_session(env, cfg, ppo, obs_norm, record, weights, durations, loops, times)
    res.dataset = spec.config.dataset
    return res


def _evaluate_session(
    env,
    cfg: Config,
    ppo,
    obs_norm,
    record: bool,
    clip_weights: list[float],
    durations: list[float],
    loops: list[bool],
    start_times: list[float],
) -> EvalResult:
    """Run one evaluation session for ``eval_steps`` steps, then close it."""
    env.return_state = record
    ref_action = reference_action(cfg, env)
    try:
        obs, info = env.reset()
        clip_of_env = np.array(info["ref_clip"], np.int64)
        if clip_of_env.size != env.num_envs:
            clip_of_env = np.full(env.num_envs, -1)
        # Steps past the end of a non-looping clip are not counted (NaN): after step k the
        # clip time is t0 + (k + 1) dt (ref_time, except at the last step, where the env is
        # truncated and ref_time is already the next episode's).
        end = np.array([math.inf if loops[c] else durations[c] for c in clip_of_env])
        t0 = np.asarray(start_times, np.float64)
        pose, glob, sim_pos, ref_pos = [], [], [], []
        sim_q, ref_times, rec_err = [], [], []
        for k in range(cfg.eval_steps):
            if record:  # the state the action is taken in (before the step)
                sim_pos.append(np.array(info["body_pos"][0]))
                ref_pos.append(np.array(info["ref_body_pos"][0]))
                sim_q.append(np.array(info["q"][0], np.float64))
                ref_times.append(float(info["ref_time"][0]))
                rec_err.append(float(info["pose_error"][0]))
            x = obs_norm(as_torch(obs).float())
            action = ppo.actor(x).numpy()
            if ref_action is not None:
                action = action + ref_action(obs)
            obs, _, _, _, info = env.step(action)
            past = t0 + (k + 1) * env.control_dt > end + 1e-6
            pose.append(np.where(past, np.nan, np.array(info["pose_error"], np.float64)))
            glob.append(np.where(past, np.nan, np.array(info["global_error"], np.float64)))
        ref_q = reference_q(env, int(clip_of_env[0]), ref_times) if record else None
    finally:
        env.close()
    return EvalResult(
        pose_error=np.stack(pose),
        global_error=np.stack(glob),
        clip_of_env=clip_of_env,
        clip_names=env.clip_names,
        control_dt=env.control_dt,
        clip_weights=clip_weights,
        start_times=t0,
        body_pos=np.stack(sim_pos) if record else None,
        ref_body_pos=np.stack(ref_pos) if record else None,
        body_names=env.body_names,
        q=np.stack(sim_q) if record else None,
        ref_q=ref_q,
        recorded_pose_error=np.array(rec_err) if record else None,
    )


# --------------------------------------------------------------------------------------------
# Poses for rendering
# --------------------------------------------------------------------------------------------


def reference_q(env, clip: int, times: list[float], chunk: int = 256) -> np.ndarray | None:
    """[T, nq] reference ``q`` of `clip` at clip `times` (s) from the server (QueryReference,
    the reference that ref_body_pos shows), or None for an unknown clip (-1)."""
    if clip < 0 or not times:
        return None
    parts = [
        to_numpy(env.session.query_reference(clip, times[i : i + chunk]).q)
        for i in range(0, len(times), chunk)
    ]
    return np.concatenate(parts).astype(np.float64)


def model_file(model: str) -> Path:
    """The MJCF of server model name `model`: models/<model>.xml (models/amp_humanoid.xml for
    the default, '')."""
    return REPO_ROOT / "models" / f"{model or 'amp_humanoid'}.xml"


def skeleton_parents(model: str, body_names: list[str]) -> list[int]:
    """Parent index (into `body_names`; -1 for none) of each body, from the MJCF of `model`
    (models/<model>.xml, or models/amp_humanoid.xml for the default); [] if not found."""
    path = model_file(model)
    if not path.is_file():
        return []
    parent_name: dict[str, str] = {}

    def walk(elem, parent: str) -> None:
        for child in elem.findall("body"):
            name = child.get("name", "")
            parent_name[name] = parent
            walk(child, name)

    walk(ET.parse(path).getroot().find("worldbody"), "")
    index = {n: i for i, n in enumerate(body_names)}
    return [index.get(parent_name.get(n, ""), -1) for n in body_names]


def render_gif(path: Path, sim: np.ndarray, ref: np.ndarray, parents: list[int], dt: float):
    """Stick figures of `sim` and `ref` body positions [T, B, 3], side by side, to a GIF (the
    fallback where MuJoCo cannot render, py_client/render.py), playing in real time."""
    import imageio.v2 as imageio
    import matplotlib

    from py_client.render import gif_durations_ms

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stride = max(1, len(sim) // 120)
    offset = np.array([0.0, 0.5, 0.0])
    frames = []
    fig = plt.figure(figsize=(5, 4), dpi=80)
    ax = fig.add_subplot(111, projection="3d")
    for t in range(0, len(sim), stride):
        ax.cla()
        for pos, colour, label, shift in (
            (sim[t], "tab:blue", "policy", -offset),
            (ref[t], "tab:orange", "reference", offset),
        ):
            centre = np.array([sim[t, 0, 0], sim[t, 0, 1], 0.0])  # follow the simulated root
            p = pos + shift - centre
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=colour, s=8, label=label)
            for b, par in enumerate(parents[: len(p)]):
                if par >= 0:
                    ax.plot(*zip(p[par], p[b], strict=True), c=colour, lw=2)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1.4, 1.4)
        ax.set_zlim(0, 1.8)
        ax.set_box_aspect((2, 2.8, 1.8))
        ax.view_init(elev=12, azim=-55)  # oblique: walking direction (+x) across the view
        ax.set_title(f"policy (blue) beside the reference (orange), t = {t * dt:.2f} s", fontsize=8)
        ax.legend(loc="upper left", fontsize=7)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    # imageio 2.38 takes GIF durations in milliseconds (seconds gave 0 ms, i.e. ~3x slow).
    imageio.mimsave(path, frames, duration=gif_durations_ms(len(frames), stride * dt), loop=0)
    return path


def export_rollout(
    cfg: Config, result: EvalResult, out: Path, gif: bool, glb: bool, mp4: bool | None = None
) -> dict:
    """Write env 0's recorded rollout (policy and reference) as rollout.glb (two skinned
    characters, through export-clip), rollout.mp4 and rollout.gif (MuJoCo's renderer,
    py_client/render.py; `mp4` defaults to `gif`). Where one cannot be made, one line says
    why and the fallback is written: the octahedra .glb, the matplotlib GIF (no MP4)."""
    from py_client import render
    from py_client.gltf_export import export_characters, write_glb

    mp4 = gif if mp4 is None else mp4
    sim, ref = result.body_pos, result.ref_body_pos
    dt = result.control_dt
    q, ref_q = result.q, result.ref_q
    model = model_file(cfg.env.model)
    usable = q is not None and ref_q is not None and model.is_file()
    why = "" if usable else f"no MJCF {model}" if q is not None else "no q recorded"
    clip = ""
    if result.clip_of_env.size and 0 <= result.clip_of_env[0] < len(result.clip_names):
        clip = result.clip_names[result.clip_of_env[0]]
    written = {}
    if glb:
        path = out / "rollout.glb"
        try:
            if not usable:
                raise RuntimeError(why)
            # Beside each other as in the video: the reference SIDE_M to the policy's left.
            shifted = ref_q.copy()
            shifted[:, :2] += render.side_offset(ref_q)
            chars = {"policy": q, "reference": shifted}
            written["glb"] = str(export_characters(path, model, chars, 1.0 / dt))
        except (OSError, RuntimeError) as e:
            print(f"rollout.glb: body positions only (octahedra), not skinned: {e}")
            chars = {"policy": sim, "reference": ref + np.array([0.0, 1.0, 0.0])}
            times = np.arange(len(sim)) * dt
            written["glb"] = str(write_glb(path, times, chars, result.body_names))
    if gif or mp4:
        try:
            if not usable:
                raise render.RenderUnavailable(why)
            err = result.recorded_pose_error
            written.update(
                render.render_rollout(out, model, q, ref_q, dt, clip, err, mp4=mp4, gif=gif)
            )
        except Exception as e:  # noqa: BLE001 (a picture must not cost the evaluation report)
            known = isinstance(e, render.RenderUnavailable)
            print(
                f"{e if known else render.one_line(e)}: no rollout.mp4"
                + ("; rollout.gif drawn with matplotlib instead" if gif else "")
            )
            if gif:
                parents = skeleton_parents(cfg.env.model, result.body_names)
                written["gif"] = str(render_gif(out / "rollout.gif", sim, ref, parents, dt))
    return written


def format_table(result: EvalResult) -> str:
    """The evaluation as a fixed-width text table (overall row, then one row per clip)."""
    s = result.summary()
    lines = [
        f"{'clip':<28} {'envs':>5} {'pose err (m)':>13} {'global err (m)':>15} {'success':>8}",
        f"{'(dataset)':<28} {len(result.clip_of_env):>5} {s['pose_error']:>13.4f} "
        f"{s['global_error']:>15.4f} {s['success_rate']:>8.2f}",
    ]
    for row in result.per_clip():
        lines.append(
            f"{row['clip'][:28]:<28} {row['envs']:>5} {row['pose_error']:>13.4f} "
            f"{row['global_error']:>15.4f} {row['success_rate']:>8.2f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("checkpoint", type=Path, help="checkpoint file or run directory")
    p.add_argument("--server", default="", help="HOST:PORT of a running server")
    p.add_argument(
        "--dataset",
        default="",
        help="dataset to evaluate on (datasets/NAME.yaml; default: the run's training dataset)",
    )
    p.add_argument("--envs", type=int, default=0, help="evaluation envs (0 = config eval_envs)")
    p.add_argument("--steps", type=int, default=0, help="control steps (0 = config eval_steps)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default <run>/eval)")
    p.add_argument("--no-gif", action="store_true", help="skip the GIF and the MP4")
    p.add_argument("--no-mp4", action="store_true", help="skip the MP4 (keep the GIF)")
    p.add_argument("--no-glb", action="store_true", help="skip the .glb export")
    args = p.parse_args(argv)
    for flag, value in (("--envs", args.envs), ("--steps", args.steps)):
        if value < 0:
            p.error(f"{flag} must be a count >= 1 (or 0 for the run's config), got {value}")

    state = ckpt.load(args.checkpoint)
    cfg = from_dict(state["config"])
    cfg.server = args.server or ""
    if args.dataset:
        cfg.eval_datasets = [args.dataset]
    if args.envs:
        cfg.eval_envs = args.envs
    if args.steps:
        cfg.eval_steps = args.steps
    out = args.out or ckpt.run_dir_of(args.checkpoint) / "eval"
    out.mkdir(parents=True, exist_ok=True)
    client, proc = connect_server(cfg)
    try:
        env = RolloutVecEnv(client, session_config(cfg, 1, True), writable=False)
        learner = build_learner(cfg, env)
        env.close()
        restore(learner, state)
        record = not (args.no_gif and args.no_glb)
        result = run_evaluation(
            client, cfg, learner.ppo, learner.obs_norm, record, dataset=args.dataset or None
        )
        print(f"checkpoint {state['path']} (iteration {state['iteration']})")
        print(f"dataset {result.dataset}: {len(result.clip_of_env)} episodes")
        print(format_table(result))
        report = {
            "checkpoint": state["path"],
            "iteration": state["iteration"],
            "dataset": result.dataset,
            **result.summary(),
            "per_clip": result.per_clip(),
        }
        if record:
            report["files"] = export_rollout(
                cfg,
                result,
                out,
                not args.no_gif,
                not args.no_glb,
                mp4=not (args.no_gif or args.no_mp4),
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
    from py_client import cli

    sys.exit(cli.run(main))
