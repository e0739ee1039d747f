"""Rendered trials: one grasp trial captured off-screen with `mujoco.Renderer`, its outcome written in.

The trial is the batch's own (`run_trial` on the same scene, protocol and physics): frames are
taken in its `on_sample` callback whenever `1 / fps` of simulated time has passed, so a clip
plays in simulated real time through the approach, close, squeeze, lift and hold (float: hold and
pulls). The camera is fixed per clip: it looks along the hand's y axis, so both pads are seen
side by side with the object between them, tilted down, at the grasp point raised by half the
lift, and backs off until object, approach and lift fit the view. Text (phase, time, outcome) is
drawn with Pillow once the trial is classified. Output: GIF (Pillow), MP4 (imageio with
imageio-ffmpeg, when installed) or PNG (one still, the last frame: the object held or not).

Without an OpenGL context (no EGL / OSMesa / display) nothing is rendered: an `OpgraspWarning`
says so in one line and the functions return None.
"""
from __future__ import annotations

import math
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from opgrasp.errors import OpgraspError, OpgraspWarning

from .config import PhysicsConfig
from .outcome import classify
from .scene import Scene, build_scene
from .trial import PHASE_NAMES, run_trial, settle

DEG = math.pi / 180.0
FORMATS = (".gif", ".mp4", ".png")
OUTCOME_RGB = {"lifted": (40, 170, 70)}       # every other outcome is drawn red
FAIL_RGB = (210, 50, 40)


@dataclass(frozen=True)
class RenderConfig:
    """Size, pace and view of a rendered trial (SI; angles in rad)."""

    width: int = 320                 # px; small, so a clip renders in about a second
    height: int = 240                # px
    fps: float = 15.0                # frames per simulated second
    elevation: float = -25.0 * DEG   # camera pitch below the horizon
    fovy: float = 45.0 * DEG         # MuJoCo's default free-camera field of view
    margin: float = 1.0              # half the view's height = margin x the swept extent's radius
    end_hold: float = 1.5            # s the last frame stays on screen (time to read the outcome)
    font_px: int = 13                # text height
    shadow_px: int = 1024            # shadow map size; MuJoCo's 4096 doubles a frame's time in software GL

    def __post_init__(self):
        if int(self.width) < 32 or int(self.height) < 32:
            raise OpgraspError("render size must be at least 32 x 32 pixels")
        for name in ("fps", "fovy", "margin", "font_px", "shadow_px"):
            if not getattr(self, name) > 0:
                raise OpgraspError(f"render {name} must be > 0, got {getattr(self, name)}")
        if self.end_hold < 0:
            raise OpgraspError(f"render end_hold must be >= 0 s, got {self.end_hold}")


@dataclass
class Rendering:
    """A rendered trial: frames with and without the text, their times and phases, the outcome.

    frames, raw : (n, height, width, 3) uint8; times : (n,) s of simulated time; phases : n names
    result : the trial's classification (as in a results file); path : where it was written
    """

    frames: np.ndarray
    raw: np.ndarray
    times: np.ndarray
    phases: list
    result: dict
    path: Path | None = None


def decorate(config: RenderConfig | None = None):
    """A `build_scene(extend=...)` hook: sky, checkered table, off-screen buffer (visual only)."""
    config = config or RenderConfig()

    def apply(spec: mujoco.MjSpec) -> None:
        spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.55, 0.7, 0.9],
                         rgb2=[0.95, 0.95, 0.97], width=256, height=1536)
        spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.78, 0.78, 0.8],
                         rgb2=[0.68, 0.68, 0.72], width=256, height=256)
        mat = spec.add_material(name="grid")
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
        mat.texrepeat = [10.0, 10.0]     # 5 cm squares on the 1 m table: a scale in every frame
        table = spec.geom("table")
        if table is not None:
            table.material = "grid"
        glob = spec.visual.global_
        glob.offwidth = max(int(glob.offwidth), int(config.width))
        glob.offheight = max(int(glob.offheight), int(config.height))
        spec.visual.quality.shadowsize = int(config.shadow_px)

    return apply


def _hand_frame(scene: Scene, pose: np.ndarray):
    """World grasp point and hand rotation of `pose` once the object rests (as run_trial computes them)."""
    if scene.protocol == "table":
        obj_q = settle(scene)
        if obj_q is None:
            obj_q = np.array([0, 0, 0, 1, 0, 0, 0], dtype=float)
    else:
        obj_q = np.array([0, 0, 0, 1, 0, 0, 0], dtype=float)
    obj_rot = np.empty(9)
    mujoco.mju_quat2Mat(obj_rot, obj_q[3:])
    obj_rot = obj_rot.reshape(3, 3)
    return obj_q[:3] + obj_rot @ pose[:3, 3], obj_rot @ pose[:3, :3], obj_q


def frame_camera(scene: Scene, pose: np.ndarray, mesh, config: RenderConfig | None = None) -> mujoco.MjvCamera:
    """A free camera that sees the pads side by side (along the hand's y) and the whole trial.

    It looks at the middle of what the trial sweeps (object at rest and lifted, palm at the start
    and at the end) and backs off until all of it fits, `margin` to spare; mesh: the object's.
    """
    config = config or RenderConfig()
    p, g = scene.physics, scene.gripper
    grasp, hand_rot, obj_q = _hand_frame(scene, np.asarray(pose, dtype=float))
    obj_rot = np.empty(9)
    mujoco.mju_quat2Mat(obj_rot, obj_q[3:])
    centre = obj_q[:3] + obj_rot.reshape(3, 3) @ np.asarray(mesh.bounds, dtype=float).mean(axis=0)
    radius = 0.5 * float(np.linalg.norm(mesh.extents))
    up = np.array([0.0, 0.0, p.lift_height if scene.protocol == "table" else 0.0])
    back = hand_rot[:, 2] * (0.5 * g.finger_length + g.palm_clearance + g.palm_depth)   # to the palm's far face
    objects = np.array([centre, centre + up])
    hands = np.array([grasp - back - hand_rot[:, 2] * p.approach_distance, grasp + up - back])
    every = np.vstack([objects, hands])
    look = 0.5 * (every.min(axis=0) + every.max(axis=0))
    reach = max(np.linalg.norm(objects - look, axis=1).max() + radius, np.linalg.norm(hands - look, axis=1).max())
    sideways = hand_rot[:, 1].copy()
    sideways[2] = 0.0
    if np.linalg.norm(sideways) < 0.3:       # hand y nearly vertical: look across the closing axis instead
        sideways = hand_rot[:, 2].copy()
        sideways[2] = 0.0
    if np.linalg.norm(sideways) < 1e-6:
        sideways = np.array([1.0, 0.0, 0.0])
    sideways /= np.linalg.norm(sideways)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = look
    cam.distance = config.margin * reach / math.tan(0.5 * config.fovy)
    cam.azimuth = math.degrees(math.atan2(sideways[1], sideways[0]))    # MuJoCo's camera takes degrees
    cam.elevation = math.degrees(config.elevation)
    return cam


_GL_FAILURE: list = []    # the first failure's message: a second context attempt can abort the process


def open_renderer(model: mujoco.MjModel, config: RenderConfig | None = None):
    """A `mujoco.Renderer`, or None (with one OpgraspWarning line) where no GL context opens.

    A failure is remembered for the process: after one failed context, MuJoCo's next attempt
    aborts the interpreter (measured with GLFW and no display), so it is never retried.
    """
    config = config or RenderConfig()
    if not _GL_FAILURE:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")          # GLFW's own two-line warnings on a headless machine
                return mujoco.Renderer(model, height=int(config.height), width=int(config.width))
        except Exception as exc:   # no libEGL/OSMesa/display: ImportError, RuntimeError, mujoco.FatalError
            backend = os.environ.get("MUJOCO_GL") or "default (glfw)"
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            _GL_FAILURE.append(f"no OpenGL context with MUJOCO_GL={backend} ({reason[:100]})")
    warnings.warn(OpgraspWarning(f"rendering skipped: {_GL_FAILURE[0]}; install EGL or OSMesa, or set "
                                 "MUJOCO_GL before mujoco is imported"), stacklevel=2)
    return None


def gl_available() -> bool:
    """Whether off-screen rendering works in this process (tried once, on a tiny model)."""
    if _GL_FAILURE:
        return False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OpgraspWarning)
        renderer = open_renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), RenderConfig(width=32, height=32))
    if renderer is None:
        return False
    renderer.close()
    return True


def capture_trial(scene: Scene, pose, renderer, camera, config: RenderConfig | None = None, opening=None):
    """Run one trial (pads `opening` m apart on the way in, None fully open), grabbing a frame every
    1/fps of simulated time; returns (raw, times, record)."""
    config = config or RenderConfig()
    frames, times = [], []
    step = 1.0 / config.fps
    due = [0.0]

    def grab(sc):
        t = float(sc.data.time)
        if t + 1e-9 >= due[0]:
            renderer.update_scene(sc.data, camera)
            frames.append(renderer.render().copy())
            times.append(t)
            due[0] = t + step

    rec = run_trial(scene, np.asarray(pose, dtype=float), opening=opening, on_sample=grab)
    if rec.time.size and (not times or times[-1] < rec.time[-1] - 1e-9):
        renderer.update_scene(scene.data, camera)          # the trial's final state, always shown
        frames.append(renderer.render().copy())
        times.append(float(scene.data.time))
    raw = np.stack(frames) if frames else np.zeros((0, config.height, config.width, 3), np.uint8)
    return raw, np.asarray(times, dtype=float), rec


def _font(px: int):
    from matplotlib import font_manager
    from PIL import ImageFont
    try:
        return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), px)
    except OSError:
        return ImageFont.load_default()


def annotate(raw: np.ndarray, top: list[str], bottom: str, ok: bool,
             config: RenderConfig | None = None) -> np.ndarray:
    """Frames with a line of text at the top of each (`top[i]`) and the outcome banner at the bottom."""
    from PIL import Image, ImageDraw
    config = config or RenderConfig()
    font = _font(int(config.font_px))
    pad = max(2, config.font_px // 4)
    bar = config.font_px + 2 * pad
    colour = OUTCOME_RGB["lifted"] if ok else FAIL_RGB
    out = np.empty_like(raw)
    for i, frame in enumerate(raw):
        img = Image.fromarray(frame)
        draw = ImageDraw.Draw(img, "RGBA")
        w, h = img.size
        draw.rectangle([0, 0, w, bar], fill=(0, 0, 0, 140))
        draw.text((pad, pad - 1), top[i], fill=(255, 255, 255), font=font)
        draw.rectangle([0, h - bar, w, h], fill=(*colour, 220))
        draw.text((pad, h - bar + pad - 1), bottom, fill=(255, 255, 255), font=font)
        out[i] = np.asarray(img)
    return out


def _outcome_line(result: dict, title: str, protocol: str) -> str:
    outcome = str(result.get("outcome", "?"))
    extra = ""
    if protocol == "table" and outcome not in ("unstable", "collision", "missed"):
        extra = f", up {1000 * float(result.get('lift_m') or 0.0):.0f} mm"
    text = f"{outcome.upper()}{extra}"
    return f"{title}: {text}" if title else f"outcome: {text}"


def render_grasp(obj, gripper, pose, *, protocol: str = "table", physics: PhysicsConfig | None = None,
                 config: RenderConfig | None = None, title: str = "", scene: Scene | None = None, opening=None):
    """Simulate one grasp `pose` (4x4, gripper -> object, m) and render it; None without GL.

    scene : a scene built with `decorate(config)` to reuse (else one is built); its protocol wins.
    """
    config = config or RenderConfig()
    pose = np.asarray(pose, dtype=float)
    if scene is None:
        scene = build_scene(obj, gripper, physics, protocol, extend=decorate(config))
    renderer = open_renderer(scene.model, config)
    if renderer is None:
        return None
    try:
        camera = frame_camera(scene, pose, obj.mesh, config)
        raw, times, rec = capture_trial(scene, pose, renderer, camera, config, opening)
    finally:
        renderer.close()
    result = classify(rec, scene.physics)
    idx = np.clip(np.searchsorted(rec.time, times + 1e-9, side="right") - 1, 0, max(len(rec.time) - 1, 0))
    phases = [PHASE_NAMES[int(rec.phase[i])] if rec.time.size else "start" for i in idx]
    top = [f"{scene.protocol} | {ph} | t = {t:.2f} s" for ph, t in zip(phases, times)]
    frames = annotate(raw, top, _outcome_line(result, title, scene.protocol), bool(result.get("success")), config)
    return Rendering(frames=frames, raw=raw, times=times, phases=phases, result=result)


def write_frames(path, frames: np.ndarray, times: np.ndarray, config: RenderConfig | None = None) -> Path:
    """Write frames atomically as .gif (Pillow), .mp4 (imageio-ffmpeg) or .png (the last frame)."""
    config = config or RenderConfig()
    path = check_output(path)
    suffix = path.suffix.lower()
    if len(frames) == 0:
        raise OpgraspError("the trial produced no frame to write (it could not start); see its outcome")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=suffix)
    os.close(fd)
    try:
        if suffix == ".mp4":
            _write_mp4(tmp, frames, times, config)
        else:
            from PIL import Image
            images = [Image.fromarray(f) for f in frames]
            if suffix == ".png":
                images[-1].save(tmp, format="PNG", optimize=True)
            else:
                gaps = np.diff(np.append(times, times[-1] + 1.0 / config.fps))
                ms = [max(20, int(round(1000 * g))) for g in gaps]       # GIF delays are 10 ms units, >= 20
                ms[-1] = max(ms[-1], int(round(1000 * config.end_hold)))
                images = _shared_palette(frames)
                images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=ms,
                               loop=0, optimize=False)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _shared_palette(frames: np.ndarray, colours: int = 128):
    """Frames as palette images sharing one undithered palette (from 4 frames spread over the clip):
    a fifth of the size of per-frame dithered palettes, with no flicker between frames."""
    from PIL import Image
    picks = frames[np.linspace(0, len(frames) - 1, min(4, len(frames))).astype(int)]
    palette = Image.fromarray(np.concatenate(list(picks), axis=0)).quantize(
        colors=colours, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    return [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]


def check_output(path) -> Path:
    """Refuse an output the writers cannot make, before a trial is run."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise OpgraspError(f"cannot write '{path.name}': give -o a .gif, .mp4 or .png file")
    if not path.parent.exists():
        raise OpgraspError(f"output folder {path.parent} does not exist; create it or choose another -o")
    if path.suffix.lower() == ".mp4":
        try:
            import imageio.v2  # noqa: F401
            import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary imageio needs for MP4)
        except ImportError as exc:
            raise OpgraspError("writing .mp4 needs imageio and imageio-ffmpeg (pip install imageio-ffmpeg); "
                               "or give -o a .gif") from exc
    return path


def _write_mp4(tmp: str, frames: np.ndarray, times: np.ndarray, config: RenderConfig) -> None:
    """A constant-rate video: each frame repeated to cover its simulated time, the last held."""
    import imageio.v2 as imageio
    gaps = np.diff(np.append(times, times[-1] + config.end_hold))
    repeats = np.maximum(1, np.round(gaps * config.fps).astype(int))
    with imageio.get_writer(tmp, format="FFMPEG", fps=config.fps, codec="libx264", quality=7,
                            macro_block_size=2) as writer:
        for frame, k in zip(frames, repeats):
            for _ in range(k):
                writer.append_data(frame)


def render_trial(obj, gripper, pose, out_path, *, protocol: str = "table", physics: PhysicsConfig | None = None,
                 config: RenderConfig | None = None, title: str = "", opening=None):
    """Render one grasp's trial into `out_path` (.gif, .mp4 or .png); returns the Rendering or None (no GL)."""
    config = config or RenderConfig()
    out_path = check_output(out_path)       # before the trial is run
    rendering = render_grasp(obj, gripper, pose, protocol=protocol, physics=physics, config=config, title=title,
                             opening=opening)
    if rendering is not None:
        rendering.path = write_frames(out_path, rendering.frames, rendering.times, config)
    return rendering
