"""A rollout and its reference rendered by MuJoCo from the project's MJCF: rollout.mp4 and
rollout.gif.

    frames = render_frames(model_path, q_policy, q_reference, dt, clip="walk", pose_error=e)
    write_mp4(out / "rollout.mp4", frames, fps=1 / dt)
    write_gif(out / "rollout.gif", frames[::2], 2 * dt)

Scene. The MJCF (models/amp_humanoid.xml by default; any model whose ``qpos`` is the rollout's
``q``) is compiled through ``mujoco.MjSpec`` with a few things added for the picture only: a
checker floor material on the world's planes (or a drawn plane where the model has none), a
sky gradient, a directional light with shadows and an offscreen buffer of the frame's size.
Nothing is simulated: every frame sets ``qpos`` and runs ``mj_kinematics`` and
``mj_camlight``.

Layout. Policy and reference are drawn in ONE scene, so that their relative drift shows: the
policy's geoms from one ``MjData`` (``mjv_updateScene``), the reference's from a second
``MjData`` of the same model added to the same scene (``mjv_addGeoms``), shifted by
:data:`SIDE_M` metres to the characters' left, both recoloured (policy blue, reference orange,
the colours of rollout.glb). "Left" is fixed for the whole rollout: perpendicular to the
reference root's travel (or to the pelvis' initial facing when it travels under 0.5 m).

Camera. A free camera 135 degrees from that heading (in front of the characters, on the
policy's side, so that the policy is the nearer one and the gait is seen three-quarter on),
10 degrees above the horizon, aimed at the midpoint of the two roots at a fixed 0.8 m height.
The aim point and the distance (4 m, or more so that both roots stay in view when the policy
falls behind) follow the characters through a centred 1 s moving average, which takes out the
sway of the gait.

Overlay. Top left (MuJoCo's own ``mjr_overlay``): clip name, time in the clip's rollout (s)
and, when given, the policy's pose error at that frame (m); a label above each character, in
its colour (``mjr_text`` at the head's projected position).

OpenGL. ``MUJOCO_GL`` chooses the backend if set (``egl``, ``osmesa``, ``glfw``); otherwise
EGL is tried, then OSMesa (which only works if nothing in the process committed PyOpenGL to
another platform first). The context is made here, not by ``mujoco.Renderer``, because
``mujoco`` picks its backend once at import time and a process (pytest's, say) may have
imported it before. Where none works, :class:`RenderUnavailable` says why in one line, and the
caller falls back (evaluate.py draws its matplotlib figure).

Files. MP4: H.264 (yuv420p) through imageio's ffmpeg plugin (``imageio-ffmpeg``, pinned in
requirements.txt), every frame, at the control rate. GIF: about :data:`GIF_FPS` frames a
second (every second control step at 30 Hz), :data:`GIF_WIDTH` pixels wide, with per-frame
durations in milliseconds (what imageio 2.38's pillow writer takes) rounded to the GIF's 10 ms
ticks so that the total is exact (:func:`gif_durations_ms`): it plays in real time.
"""

from __future__ import annotations

import gc
import math
import os
import sys
from pathlib import Path

import numpy as np

WIDTH, HEIGHT = 640, 360
#: Frames a second (about: every round(1 / (GIF_FPS dt)) control step) and width (px) of the
#: GIF (a 5 s rollout: about 2.5 MB; the MP4 holds every frame at full size in a third).
GIF_FPS, GIF_WIDTH = 15.0, 400
#: Colours (RGBA) of the policy and the reference, as in rollout.glb.
POLICY_RGBA = (0.25, 0.5, 0.9, 1.0)
REFERENCE_RGBA = (0.95, 0.55, 0.15, 1.0)
#: Distance (m) of the reference beside the policy, to their left.
SIDE_M = 1.2
#: Camera azimuth from the heading (deg), elevation (deg), nearest distance (m), aim height (m).
CAMERA_AZIMUTH, CAMERA_ELEVATION, CAMERA_DISTANCE, CAMERA_HEIGHT = 135.0, -10.0, 4.0, 0.8
#: Window of the camera's moving average (s).
CAMERA_SMOOTHING_S = 1.0


class RenderUnavailable(RuntimeError):
    """No OpenGL backend can render here; the message says which were tried and why."""


def one_line(e: BaseException) -> str:
    """`e` as one line: its type and the first line of its message."""
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0] if text else ''}"


def gl_context(width: int, height: int):
    """A current offscreen OpenGL context of at least `width` x `height` (see the module docs
    for the backend chosen), or RenderUnavailable."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    backends = [chosen] if chosen else ["egl", "osmesa"]
    errors = []
    # A context whose constructor failed prints a traceback from its __del__ (mujoco's OSMesa
    # context has no _context then): the reason is already in `errors`.
    hook = sys.unraisablehook
    sys.unraisablehook = lambda u: None if "GLContext" in repr(u.object) else hook(u)
    try:
        return _first_context(backends, width, height, errors)
    finally:
        gc.collect()
        sys.unraisablehook = hook


def _first_context(backends: list[str], width: int, height: int, errors: list[str]):
    for backend in backends:
        try:
            if backend == "egl":
                from mujoco.egl import GLContext
            elif backend == "osmesa":
                from mujoco.osmesa import GLContext
            elif backend in ("glfw", "glx"):
                from mujoco.glfw import GLContext
            else:
                raise ValueError(f"MUJOCO_GL={backend!r} is not egl, osmesa or glfw")
            ctx = GLContext(width, height)
            ctx.make_current()
            return ctx
        except Exception as e:  # noqa: BLE001 (any failure means: this backend does not work)
            errors.append(f"{backend}: {one_line(e)}")
    raise RenderUnavailable("MuJoCo cannot render here (" + "; ".join(errors) + ")")


def render_model(model_path: Path, width: int = WIDTH, height: int = HEIGHT):
    """The MjModel of `model_path` with the floor, sky, light and offscreen size of the
    pictures (module docs); the character itself is unchanged."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(model_path))
    spec.add_texture(
        name="render_floor",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.55, 0.58, 0.62],
        rgb2=[0.42, 0.45, 0.5],
        width=512,
        height=512,
        mark=mujoco.mjtMark.mjMARK_EDGE,
        markrgb=[0.7, 0.7, 0.7],
    )
    spec.add_texture(
        name="render_sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.6, 0.75, 0.9],
        rgb2=[0.2, 0.25, 0.3],
        width=256,
        height=1536,
    )
    # One checker square per metre (texuniform: the repeat is per metre of the plane).
    floor = spec.add_material(name="render_floor", texrepeat=[1, 1], texuniform=True)
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "render_floor"
    planes = [g for g in spec.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
    if not planes:  # drawn only: no contact, no mass
        planes = [
            spec.worldbody.add_geom(
                type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1], contype=0, conaffinity=0
            )
        ]
    for g in planes:
        g.material = "render_floor"
    spec.worldbody.add_light(
        name="render_sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0, 0, 5],
        dir=[0.3, 0.4, -1],
        castshadow=True,
        diffuse=[0.6, 0.6, 0.6],
    )
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    g = spec.visual.global_
    g.offwidth, g.offheight = max(g.offwidth, width), max(g.offheight, height)
    # A 1024 shadow map and no multisampling: 4x faster than MuJoCo's defaults (4096, 4
    # samples) on a software renderer, and the picture is still clear at 640 x 360.
    spec.visual.quality.shadowsize = 1024
    spec.visual.quality.offsamples = 0
    return spec.compile()


def heading(q_reference: np.ndarray) -> np.ndarray:
    """Unit xy direction of the reference root's travel over the rollout, or (under 0.5 m of
    travel) of the pelvis' initial facing (its x axis, from the free joint's w, x, y, z)."""
    travel = q_reference[-1, :2] - q_reference[0, :2]
    if np.linalg.norm(travel) >= 0.5:
        return travel / np.linalg.norm(travel)
    w, x, y, z = q_reference[0, 3:7]
    fwd = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z)])  # R @ (1, 0, 0), x and y
    n = np.linalg.norm(fwd)
    return fwd / n if n > 1e-6 else np.array([1.0, 0.0])


def side_offset(q_reference: np.ndarray) -> np.ndarray:
    """World xy offset of the reference beside the policy: :data:`SIDE_M` to the left of the
    heading."""
    h = heading(q_reference)
    return SIDE_M * np.array([-h[1], h[0]])


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over `n` samples along axis 0, the ends padded with the edge."""
    if n <= 1 or len(x) < 2:
        return x
    pad = n // 2
    xp = np.concatenate([np.repeat(x[:1], pad, 0), x, np.repeat(x[-1:], n - 1 - pad, 0)])
    c = np.cumsum(np.concatenate([np.zeros_like(x[:1]), xp]), 0)
    return (c[n:] - c[:-n]) / n


def _max_filter(x: np.ndarray, n: int) -> np.ndarray:
    """Centred running maximum of `x` [T] over `n` samples, the ends padded with the edge."""
    if n <= 1 or len(x) < 2:
        return x
    pad = n // 2
    xp = np.concatenate([np.repeat(x[:1], pad), x, np.repeat(x[-1:], n - 1 - pad)])
    return np.lib.stride_tricks.sliding_window_view(xp, n).max(1)


def camera_track(
    root_a: np.ndarray,
    root_b: np.ndarray,
    dt: float,
    fovy_deg: float,
    aspect: float,
    azimuth_deg: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(aim points [T, 3], distances [T]) of the camera at `azimuth_deg` following roots
    `root_a`, `root_b` (world xy, [T, 2]): the smoothed midpoint at CAMERA_HEIGHT, and a
    distance (at least CAMERA_DISTANCE) at which the horizontal field of view holds both roots
    with 1 m to spare on either side, the nearer one included: with s = root_b - root_a split
    into its parts across (s_r) and along (s_f) the view, d >= (|s_r| / 2 + 1) / tan(fov_h / 2)
    + |s_f| / 2. The distance is a running maximum over the smoothing window before the
    average, so that it never falls below what a frame needs."""
    az = math.radians(azimuth_deg)
    fwd, right = np.array([math.cos(az), math.sin(az)]), np.array([math.sin(az), -math.cos(az)])
    s = root_b - root_a
    tan_h = math.tan(math.radians(fovy_deg) / 2) * aspect
    need = (0.5 * np.abs(s @ right) + 1.0) / tan_h + 0.5 * np.abs(s @ fwd)
    n = max(1, round(CAMERA_SMOOTHING_S / dt))
    dist = _moving_average(_max_filter(np.maximum(CAMERA_DISTANCE, need), n), n)
    mid = _moving_average(0.5 * (root_a + root_b), n)
    aim = np.concatenate([mid, np.full((len(mid), 1), CAMERA_HEIGHT)], 1)
    return aim, dist


def _project(cam, p: np.ndarray, aspect: float) -> tuple[float, float] | None:
    """Viewport coordinates in [0, 1]^2 of world point `p` seen by the scene's camera `cam`
    (an mjvGLCamera after mjv_updateScene), or None behind it."""
    pos, fwd, up = np.array(cam.pos), np.array(cam.forward), np.array(cam.up)
    right = np.cross(fwd, up)
    v = p - pos
    depth = v @ fwd
    if depth <= cam.frustum_near:
        return None
    scale = cam.frustum_near / depth
    height = cam.frustum_top - cam.frustum_bottom
    x = (v @ right * scale - cam.frustum_center) / (height * aspect) + 0.5
    y = (v @ up * scale - cam.frustum_bottom) / height
    return float(x), float(y)


def render_frames(
    model_path: Path,
    q_policy: np.ndarray,
    q_reference: np.ndarray | None,
    dt: float,
    clip: str = "",
    pose_error: np.ndarray | None = None,
    width: int = WIDTH,
    height: int = HEIGHT,
    labels: tuple[str, str] = ("policy", "reference"),
) -> np.ndarray:
    """RGB frames [T, height, width, 3] uint8 of `q_policy` (and `q_reference` beside it, when
    given), MuJoCo ``qpos`` rows [T, nq] of the model at `model_path`, one per `dt` seconds
    (module docs). Raises RenderUnavailable where no OpenGL backend works."""
    ctx = gl_context(width, height)  # first: it also reports a mujoco that cannot import
    import mujoco

    con = None
    try:
        q_policy = np.asarray(q_policy, np.float64)
        model = render_model(model_path, width, height)
        if q_policy.ndim != 2 or q_policy.shape[1] != model.nq:
            raise ValueError(f"q has shape {q_policy.shape}; {model_path} needs [T, {model.nq}]")
        con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
        if con.currentBuffer != mujoco.mjtFramebuffer.mjFB_OFFSCREEN:
            raise RenderUnavailable("MuJoCo cannot render here (no offscreen framebuffer)")
        return _draw(model, con, q_policy, q_reference, dt, clip, pose_error, width, height, labels)
    finally:
        if con is not None:
            con.free()
        ctx.free()


def _draw(model, con, q_policy, q_reference, dt, clip, pose_error, width, height, labels):
    import mujoco

    T = len(q_policy)
    two = q_reference is not None
    q_ref = np.array(q_reference, np.float64) if two else None
    if two:
        if q_ref.shape != q_policy.shape:
            raise ValueError(f"reference q {q_ref.shape} and policy q {q_policy.shape} differ")
        q_ref[:, :2] += side_offset(q_ref)
    aspect = width / height
    h = heading(q_reference if two else q_policy)
    azimuth = math.degrees(math.atan2(h[1], h[0])) + CAMERA_AZIMUTH
    root_b = q_ref[:, :2] if two else q_policy[:, :2]
    fovy = model.vis.global_.fovy
    aim, dist = camera_track(q_policy[:, :2], root_b, dt, fovy, aspect, azimuth)

    data = [mujoco.MjData(model) for _ in range(2 if two else 1)]
    scene = mujoco.MjvScene(model, maxgeom=2 * model.ngeom + 100)
    opt, pert = mujoco.MjvOption(), mujoco.MjvPerturb()
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.azimuth, cam.elevation = azimuth, CAMERA_ELEVATION
    rect = mujoco.MjrRect(0, 0, width, height)
    rgb = np.empty((height, width, 3), np.uint8)
    frames = np.empty((T, height, width, 3), np.uint8)
    geom_body = model.geom_bodyid
    head = _top_body(model)
    font = mujoco.mjtFont.mjFONT_NORMAL
    for t in range(T):
        data[0].qpos[:] = q_policy[t]
        if two:
            data[1].qpos[:] = q_ref[t]
        for d in data:
            mujoco.mj_kinematics(model, d)
            mujoco.mj_camlight(model, d)  # the light's world frame (not set by mj_kinematics)
        cam.lookat[:] = aim[t]
        cam.distance = dist[t]
        mujoco.mjv_updateScene(model, data[0], opt, pert, cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
        _recolour(scene, 0, geom_body, POLICY_RGBA)
        if two:
            n0 = scene.ngeom
            mujoco.mjv_addGeoms(model, data[1], opt, pert, mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
            _recolour(scene, n0, geom_body, REFERENCE_RGBA)
        mujoco.mjr_render(rect, scene, con)
        # Labels first: mjr_overlay leaves the viewport on its own box.
        for d, label, rgba in zip(data, labels, (POLICY_RGBA, REFERENCE_RGBA), strict=False):
            xy = _project(scene.camera[0], d.xpos[head] + [0, 0, 0.35], aspect)
            if xy is not None and 0 <= xy[0] <= 1 and 0 <= xy[1] <= 1:
                x, y = xy[0] - 0.0045 * len(label), xy[1]  # about centred (~6 px a letter)
                mujoco.mjr_text(font, label, con, x + 1 / width, y - 1 / height, 0, 0, 0)
                mujoco.mjr_text(font, label, con, x, y, *rgba[:3])
        names = ["clip", "time"]
        values = [clip or "-", f"{t * dt:.2f} s"]
        if pose_error is not None and t < len(pose_error) and np.isfinite(pose_error[t]):
            names.append("pose error")
            values.append(f"{pose_error[t]:.3f} m")
        mujoco.mjr_overlay(
            font, mujoco.mjtGridPos.mjGRID_TOPLEFT, rect, "\n".join(names), "\n".join(values), con
        )
        mujoco.mjr_readPixels(rgb, None, rect, con)
        frames[t] = rgb[::-1]
    return frames


def _top_body(model) -> int:
    """The body whose rest position is highest (the head of a humanoid): labels go above it."""
    import mujoco

    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    return int(np.argmax(d.xpos[1:, 2])) + 1 if model.nbody > 1 else 0


def _recolour(scene, start: int, geom_body: np.ndarray, rgba) -> None:
    """Colours `rgba` on the scene's geoms from `start` on that belong to a body other than
    the world (the character's), their material dropped."""
    import mujoco

    for i in range(start, scene.ngeom):
        g = scene.geoms[i]
        if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom_body[g.objid] != 0:
            g.rgba[:] = rgba
            g.matid = -1


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def write_mp4(path: Path, frames: np.ndarray, fps: float) -> Path:
    """H.264 MP4 (yuv420p, so that browsers and players show it) of `frames` [T, H, W, 3] at
    `fps` frames per second, through imageio's ffmpeg plugin."""
    import imageio.v2 as imageio

    h, w = frames.shape[1:3]
    block = math.gcd(16, math.gcd(int(h), int(w)))  # frames are not resized (both even)
    with imageio.get_writer(
        path,
        fps=fps,
        codec="libx264",
        quality=7,
        pixelformat="yuv420p",
        macro_block_size=block,
        ffmpeg_log_level="error",
    ) as writer:
        for frame in frames:
            writer.append_data(frame)
    return Path(path)


def gif_durations_ms(n: int, frame_dt: float) -> list[int]:
    """Durations (ms) of `n` GIF frames shown `frame_dt` seconds apart: GIF stores delays in
    10 ms ticks, so frame k lasts round(100 (k + 1) frame_dt) - round(100 k frame_dt) ticks and
    the whole animation lasts n * frame_dt to the nearest tick (15 fps: 70, 60, 70, 70, 60,
    ... ms)."""
    ticks = np.round(100.0 * frame_dt * np.arange(n + 1)).astype(np.int64)
    return [int(10 * d) for d in np.diff(ticks)]


def write_gif(path: Path, frames: np.ndarray, frame_dt: float, width: int = 0) -> Path:
    """Looping GIF of `frames` [T, H, W, 3] shown `frame_dt` seconds apart (real time),
    scaled to `width` pixels wide (0 = as they are)."""
    import imageio.v2 as imageio
    from PIL import Image

    frames = list(frames)
    if width and frames and frames[0].shape[1] != width:
        h, w = frames[0].shape[:2]
        size = (width, round(h * width / w))
        frames = [np.asarray(Image.fromarray(f).resize(size, Image.LANCZOS)) for f in frames]
    imageio.mimsave(path, frames, duration=gif_durations_ms(len(frames), frame_dt), loop=0)
    return Path(path)


def render_rollout(
    out: Path,
    model_path: Path,
    q_policy: np.ndarray,
    q_reference: np.ndarray | None,
    dt: float,
    clip: str = "",
    pose_error: np.ndarray | None = None,
    mp4: bool = True,
    gif: bool = True,
) -> dict[str, str]:
    """rollout.mp4 (every frame) and rollout.gif (about GIF_FPS frames a second, real time,
    GIF_WIDTH wide) in `out`; returns {"mp4": path, "gif": path} for those written. Raises
    RenderUnavailable."""
    frames = render_frames(model_path, q_policy, q_reference, dt, clip, pose_error)
    written = {}
    if mp4:
        written["mp4"] = str(write_mp4(Path(out) / "rollout.mp4", frames, 1.0 / dt))
    if gif:
        stride = max(1, round(1.0 / (GIF_FPS * dt)))
        path = write_gif(Path(out) / "rollout.gif", frames[::stride], stride * dt, GIF_WIDTH)
        written["gif"] = str(path)
    return written
