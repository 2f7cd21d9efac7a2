"""What evaluate.py shows of a rollout (issue 19, "the character, rendered"): frames rendered
by MuJoCo from the project's MJCF that show both characters on the floor, the MP4 (frame count
and rate), the GIF's frame durations as imageio 2.38 reads them, rollout.glb with two skinned
characters (skins, joints, rotation channels), the matplotlib fallback where MuJoCo cannot
render, and pose_error.png's markers and per-clip lines. No server: the rollouts are made up.

Like every test here, nothing skips: where this machine has no working EGL or OSMesa, or
export-clip is not built, the test that needs it fails and says what to do.
"""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v2 as imageio
import imageio.v3 as iio
import numpy as np
import pytest

from py_client import render
from py_client.gltf_export import EXPORT_CLIP, export_characters, read_glb

REPO_ROOT = Path(__file__).resolve().parent.parent
MODEL = REPO_ROOT / "models" / "amp_humanoid.xml"
NQ, NBODY = 35, 15  # models/amp_humanoid.xml: free joint (7) + 28 hinges; 15 bodies
DT = 1 / 30


def walk_q(frames: int, bend: float = 0.0) -> np.ndarray:
    """[T, 35] made-up qpos: standing at the model's initial height, moving 1 m/s along +x,
    the knees (qpos 7 + 17 = right_knee, 7 + 24 = left_knee) swinging, every hinge offset by
    `bend` rad."""
    q = np.zeros((frames, NQ))
    t = np.arange(frames) * DT
    q[:, 0], q[:, 2], q[:, 3] = t, 0.881416, 1.0
    q[:, 7:] = bend
    q[:, 7 + 17] = 0.6 + 0.5 * np.sin(6 * t)
    q[:, 7 + 24] = 0.6 - 0.5 * np.sin(6 * t)
    return q


def frames_or_fail(*args, **kwargs) -> np.ndarray:
    try:
        return render.render_frames(*args, **kwargs)
    except render.RenderUnavailable as e:
        pytest.fail(
            f"{e}. This machine needs EGL (libEGL, e.g. apt-get install libegl1) or OSMesa "
            "(MUJOCO_GL=osmesa, libosmesa6) for MuJoCo's headless renderer",
            pytrace=False,
        )


def colour_mask(frame: np.ndarray, rgba) -> np.ndarray:
    """Pixels of a character's colour `rgba` (policy blue or reference orange), lit anywhere
    from dim to bright: its strongest channel twice the weakest and 1.4 x the middle one (the
    sky, 110 137 165, and the grey floor are far from that)."""
    f = frame.astype(np.float64)
    order = np.argsort(rgba[:3])  # weakest, middle, strongest channel
    lo, mid, hi = (f[..., i] for i in order)
    return (hi > 60) & (hi > 2 * lo) & (hi > 1.4 * mid)


def colour_pixels(frame: np.ndarray, rgba) -> int:
    return int(colour_mask(frame, rgba).sum())


def test_frames_show_both_characters_on_the_floor():
    q = walk_q(3)
    ref = walk_q(3, bend=0.1)
    frames = frames_or_fail(MODEL, q, ref, DT, clip="walk", pose_error=np.full(3, 0.05))
    assert frames.shape == (3, render.HEIGHT, render.WIDTH, 3) and frames.dtype == np.uint8
    # The floor alone: the same camera (it follows the roots' xy, at a fixed height) with both
    # characters buried 50 m under the floor.
    hidden_q, hidden_ref = q.copy(), ref.copy()
    hidden_q[:, 2] = hidden_ref[:, 2] = -50.0
    floor = frames_or_fail(MODEL, hidden_q, hidden_ref, DT, clip="walk", pose_error=None)
    for k in range(3):
        assert frames[k].std() > 20, "a blank frame"
        changed = (np.abs(frames[k].astype(int) - floor[k]).max(-1) > 40).mean()
        assert changed > 0.02, f"frame {k}: the characters cover only {changed:.1%} of it"
        blue = colour_pixels(frames[k], render.POLICY_RGBA)
        orange = colour_pixels(frames[k], render.REFERENCE_RGBA)
        assert blue > 1500 and orange > 1500, (blue, orange)
        assert colour_pixels(floor[k], render.POLICY_RGBA) < 50
        assert colour_pixels(floor[k], render.REFERENCE_RGBA) < 50
    # The policy (blue) and the reference (orange) stand side by side, not on top of each
    # other: their mean columns are apart.
    cols = np.arange(frames.shape[2])[None, :]
    is_blue = colour_mask(frames[0], render.POLICY_RGBA)
    is_orange = colour_mask(frames[0], render.REFERENCE_RGBA)
    gap = abs((cols * is_orange).sum() / is_orange.sum() - (cols * is_blue).sum() / is_blue.sum())
    assert gap > 60, f"characters {gap:.0f} px apart"


def test_mp4_holds_every_frame_at_the_control_rate(tmp_path):
    rng = np.random.default_rng(0)
    frames = np.repeat(rng.integers(0, 255, (12, 1, 1, 3), np.uint8), 360 * 640, 1)
    frames = frames.reshape(12, 360, 640, 3)
    path = render.write_mp4(tmp_path / "a.mp4", frames, fps=30.0)
    reader = imageio.get_reader(path, "ffmpeg")
    meta = reader.get_meta_data()
    assert meta["fps"] == pytest.approx(30.0) and meta["size"] == (640, 360)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert reader.count_frames() == 12
    reader.close()
    # (not list(reader): it asks the length, which the ffmpeg reader gives as inf)
    back = np.stack([f for f in imageio.get_reader(path, "ffmpeg").iter_data()])
    assert back.shape == frames.shape
    # Flat colours survive H.264 to a few levels.
    assert np.abs(back.astype(int) - frames).mean(axis=(1, 2, 3)).max() < 8


def test_gif_frame_durations_are_real_time_in_milliseconds(tmp_path):
    # 15 fps: 66.7 ms a frame in 10 ms ticks, alternating so that 15 frames last 1 s exactly.
    d = render.gif_durations_ms(15, 2 / 30)
    assert set(d) == {60, 70} and sum(d) == 1000
    assert render.gif_durations_ms(5, 0.04) == [40] * 5
    frames = np.zeros((15, 36, 64, 3), np.uint8)
    frames[:, :, :, 0] = np.arange(15)[:, None, None] * 16  # distinct frames (none merged)
    path = render.write_gif(tmp_path / "a.gif", frames, 2 / 30, width=32)
    read = [iio.immeta(path, index=k)["duration"] for k in range(15)]
    assert read == d, read
    assert iio.imread(path, index=0).shape[:2] == (18, 32)


def test_glb_holds_two_skinned_characters_with_rotation_channels(tmp_path):
    if not EXPORT_CLIP.is_file():
        pytest.fail(f"{EXPORT_CLIP} not found: cargo build --release -p motion", pytrace=False)
    q = walk_q(6)
    ref = walk_q(6, bend=0.1)
    ref[:, 1] += 1.2
    path = export_characters(tmp_path / "r.glb", MODEL, {"policy": q, "reference": ref}, 30.0)
    doc, blob = read_glb(path)
    nodes = doc["nodes"]
    assert [s["name"] for s in doc["skins"]] == ["policy", "reference"]
    rotated = {
        c["target"]["node"]
        for c in doc["animations"][0]["channels"]
        if c["target"]["path"] == "rotation"
    }
    for skin, name in zip(doc["skins"], ("policy", "reference"), strict=True):
        assert len(skin["joints"]) == NBODY
        assert all(nodes[j]["name"].startswith(f"{name}_") for j in skin["joints"])
        assert set(skin["joints"]) <= rotated, "every joint has a rotation channel"
        assert "inverseBindMatrices" in skin
    meshes = [n for n in nodes if "mesh" in n]
    assert sorted(n["skin"] for n in meshes) == [0, 1]
    for m in doc["meshes"]:
        assert {"POSITION", "JOINTS_0", "WEIGHTS_0"} <= set(m["primitives"][0]["attributes"])
    # Six keys per channel, and the knee's rotation changes over them.
    time = doc["accessors"][doc["animations"][0]["samplers"][0]["input"]]
    assert time["count"] == 6
    knee = next(i for i, n in enumerate(nodes) if n["name"] == "policy_right_shin")
    sampler = next(
        doc["animations"][0]["samplers"][c["sampler"]]
        for c in doc["animations"][0]["channels"]
        if c["target"] == {"node": knee, "path": "rotation"}
    )
    acc = doc["accessors"][sampler["output"]]
    view = doc["bufferViews"][acc["bufferView"]]
    keys = np.frombuffer(blob, np.float32, 4 * 6, view["byteOffset"]).reshape(6, 4)
    np.testing.assert_allclose(np.linalg.norm(keys, axis=1), 1.0, atol=1e-6)
    assert np.ptp(keys[:, 2]) > 0.05  # glTF z = the model's -y, the knee's hinge axis


def made_up_result(frames: int):
    """An EvalResult with env 0 recorded, as _evaluate_session returns it."""
    from py_client.evaluate import EvalResult

    q, ref = walk_q(frames), walk_q(frames, bend=0.1)
    body = np.zeros((frames, NBODY, 3))
    body[:, :, 0] = q[:, :1]
    body[:, :, 2] = np.linspace(0.1, 1.6, NBODY)
    return EvalResult(
        pose_error=np.full((frames, 1), 0.05),
        global_error=np.full((frames, 1), 0.1),
        clip_of_env=np.array([0]),
        clip_names=["walk"],
        control_dt=DT,
        body_pos=body,
        ref_body_pos=body + [0, 0, 0.01],
        body_names=[f"b{i}" for i in range(NBODY)],
        q=q,
        ref_q=ref,
        recorded_pose_error=np.full(frames, 0.05),
    )


def test_export_rollout_writes_glb_mp4_and_gif(tmp_path, capsys):
    from py_client.config import Config
    from py_client.evaluate import export_rollout

    files = export_rollout(Config(), made_up_result(8), tmp_path, gif=True, glb=True)
    assert set(files) == {"glb", "mp4", "gif"}, capsys.readouterr().out
    assert capsys.readouterr().out == "", "no fallback"
    assert imageio.get_reader(files["mp4"], "ffmpeg").count_frames() == 8
    assert len(iio.imread(files["gif"], index=None)) == 4  # every second frame: 15 fps
    assert [s["name"] for s in read_glb(files["glb"])[0]["skins"]] == ["policy", "reference"]


def test_without_opengl_one_line_and_the_matplotlib_gif(tmp_path, capsys, monkeypatch):
    from py_client.config import Config
    from py_client.evaluate import export_rollout

    monkeypatch.setenv("MUJOCO_GL", "nonesuch")  # read when a context is made
    files = export_rollout(Config(), made_up_result(6), tmp_path, gif=True, glb=False)
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "MuJoCo cannot render here" in out[0] and "matplotlib" in out[0]
    assert set(files) == {"gif"} and not (tmp_path / "rollout.mp4").exists()
    # The fallback's frames play in real time too (6 frames at 30 Hz: 30/40 ms ticks).
    read = [iio.immeta(files["gif"], index=k)["duration"] for k in range(6)]
    assert read == render.gif_durations_ms(6, DT) and sum(read) == 200


def write_eval_run(run: Path, clips: list[str]) -> None:
    run.mkdir()
    (run / "config.yaml").write_text("algo: hier\n")
    with open(run / "eval.jsonl", "w") as f:
        for it in range(0, 101, 25):
            r = {"iteration": it, "eval/pose_error": 0.3 / (1 + it / 25)}
            for c, name in enumerate(clips):
                r[f"eval/clips/pose_error/{name}"] = 0.3 / (1 + it / 25) * (0.6 + 0.3 * c)
            f.write(json.dumps(r) + "\n")


def test_pose_error_plot_marks_evaluations_and_draws_every_clip(tmp_path):
    from py_client.evaluate import EvalResult
    from py_client.plot import figure, plot

    run = tmp_path / "run"
    write_eval_run(run, ["walk", "run", "jog"])
    fig = figure([run], "eval/pose_error", source="eval")
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    assert set(lines) == {"hier (1 run, dataset)", "walk", "run", "jog"}
    assert lines["hier (1 run, dataset)"].get_marker() == "o"
    assert list(lines["jog"].get_xdata()) == [0, 25, 50, 75, 100]
    np.testing.assert_allclose(lines["jog"].get_ydata()[0], 0.3 * 1.2)
    assert plot([run], tmp_path / "pose_error.png", "eval/pose_error", source="eval").stat()
    # One clip: no per-clip line.
    single = tmp_path / "single"
    write_eval_run(single, ["walk"])
    labels = [
        ln.get_label()
        for ln in figure([single], "eval/pose_error", source="eval").axes[0].get_lines()
    ]
    assert labels == ["hier (1 run)"]
    # The per-clip keys that evaluate.py gives train.py to log under eval/.
    res = EvalResult(
        pose_error=np.array([[0.1, 0.2, 0.4]]),
        global_error=np.array([[0.1, 0.2, 0.9]]),
        clip_of_env=np.array([0, 1, 1]),
        clip_names=["walk", "run"],
        control_dt=DT,
    )
    s = res.clip_scalars()
    assert s["clips/pose_error/walk"] == pytest.approx(0.1)
    assert s["clips/pose_error/run"] == pytest.approx(0.3)
    assert s["clips/success_rate/run"] == pytest.approx(0.5)
