"""The video's child process: `python -I video_render.py JOB.json` (sim/output/video.py starts it with
MUJOCO_GL and PYOPENGL_PLATFORM set, which MuJoCo and PyOpenGL read once, on import). It imports no
blindgrasp module (numpy, MuJoCo, Pillow, imageio-ffmpeg only: a light process): the job carries the numbers.

JOB.json: {"probe": true, "mjcf"} renders one small frame and exits (0: this GL works); else {"mjcf",
"frames" (an .npz of sim/output/video.py VIDEO_COLUMNS per frame), "out", "format" ("mp4" or "gif"),
"speed", "size", "fps", "gif_fps", "gif_size", "look_at", "offset", "fov_deg", "colors" (the frames'
RGB by name), "axes" (their (length, radius) by name), "nice"}. Prints "frame k n" per frame on
stdout; exits EXIT_NO_GL when no OpenGL context can be made (the reason on stderr), 1 on any other
failure.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

EXIT_NO_GL = 4  # sim/output/video.py reads it: no OpenGL context could be made
AXIS_RGB = ((0.85, 0.1, 0.1), (0.1, 0.7, 0.1), (0.1, 0.25, 0.9))  # the true frame's x, y, z
TRIANGLE_RGBA = (0.92, 0.67, 0.92, 1.0)
SKY = ((0.93, 0.94, 0.96), (0.72, 0.76, 0.82))  # the background's gradient, top and bottom
FONT_PX = 34
# More see-through than the model's own colours, so that the frames inside the object show.
ALPHA = {"object_geom": 0.3, "tip_index_geom": 0.55, "tip_middle_geom": 0.55, "tip_thumb_geom": 0.55}


def _rgba(rgb255, alpha: float = 1.0) -> np.ndarray:
    return np.array([*(c / 255.0 for c in rgb255), alpha], dtype=np.float32)


TIPS = ("tip_index_geom", "tip_middle_geom", "tip_thumb_geom")  # in the order of the page's finger colours


def load_model(mjcf: str, width: int, height: int, fov_deg: float = 45.0, finger_colors=None):
    """The hand and object of `mjcf` with a light background, an offscreen buffer of the video's size
    and the page's field of view; the fingertips in the page's finger colours (RGB 0-255), if given."""
    import mujoco

    spec = mujoco.MjSpec.from_file(mjcf)
    spec.add_texture(
        name="blindgrasp_sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=SKY[0],
        rgb2=SKY[1],
        width=256,
        height=256,
    )
    model = spec.compile()
    model.vis.global_.offwidth, model.vis.global_.offheight = width, height
    model.vis.global_.fovy = fov_deg
    for name, alpha in ALPHA.items():
        model.geom_rgba[model.geom(name).id, 3] = alpha
    for name, rgb in zip(TIPS, finger_colors or (), strict=False):
        model.geom_rgba[model.geom(name).id, :3] = [c / 255.0 for c in rgb]
    model.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
    model.vis.headlight.diffuse[:] = (0.6, 0.6, 0.6)
    return model


def camera_for(look_at, offset):
    """A free camera looking at `look_at` from `look_at + offset`, z up (a page's preset: sim/views.py)."""
    import mujoco

    offset = np.asarray(offset, dtype=float)
    forward = -offset / np.linalg.norm(offset)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = look_at
    cam.distance = float(np.linalg.norm(offset))
    cam.azimuth = float(np.degrees(np.arctan2(forward[1], forward[0])))
    cam.elevation = float(np.degrees(np.arcsin(forward[2])))
    return cam


class Overlay:
    """Extra geoms in the renderer's scene (mjv_initGeom / mjv_connector), added after update_scene."""

    def __init__(self, scene) -> None:
        import mujoco

        self.mj, self.scene = mujoco, scene

    def _next(self):
        if self.scene.ngeom >= self.scene.maxgeom:
            return None
        geom = self.scene.geoms[self.scene.ngeom]
        self.scene.ngeom += 1
        return geom

    def segment(self, p0, p1, radius: float, rgba) -> None:
        mj, geom = self.mj, self._next()
        if geom is not None:
            mj.mjv_initGeom(
                geom,
                mj.mjtGeom.mjGEOM_CAPSULE,
                np.zeros(3),
                np.zeros(3),
                np.eye(3).ravel(),
                np.asarray(rgba, dtype=np.float32),
            )
            mj.mjv_connector(geom, mj.mjtGeom.mjGEOM_CAPSULE, radius, np.asarray(p0, float), np.asarray(p1, float))

    def sphere(self, p, radius: float, rgba) -> None:
        mj, geom = self.mj, self._next()
        if geom is not None:
            mj.mjv_initGeom(
                geom,
                mj.mjtGeom.mjGEOM_SPHERE,
                np.array([radius, 0, 0]),
                np.asarray(p, float),
                np.eye(3).ravel(),
                np.asarray(rgba, dtype=np.float32),
            )

    def frame(self, origin, rotation, axes: tuple[float, float], colors, origin_rgba) -> None:
        """A frame's x, y, z axes (the rotation's columns) from its origin."""
        length, radius = axes
        for k in range(3):
            self.segment(origin, origin + rotation[:, k] * length, radius, colors[k])
        self.sphere(origin, 2.2 * radius + 0.0006, origin_rgba)


def draw_overlay(scene, f: dict, k: int, colors: dict, axes: dict) -> None:
    """The true frame (x, R), the virtual frame (x_M, R~), the target (x_d, R~_d), the estimate (x_est,
    R_est) where the samples have one, the fingertip triangle;
    axes: each frame's (length, radius) [m] by name."""
    overlay = Overlay(scene)
    x0 = f["x0"][k]
    for j in range(3):
        overlay.segment(x0[j], x0[(j + 1) % 3], 0.00035, TRIANGLE_RGBA)
    overlay.frame(f["x"][k], f["R"][k], axes["true"], [(*c, 1.0) for c in AXIS_RGB], _rgba(colors["true"]))
    virtual = _rgba(colors["virtual"])
    overlay.frame(f["x_m"][k], f["r_virtual"][k], axes["virtual"], [virtual] * 3, virtual)
    target = _rgba(colors["target"])
    overlay.frame(f["x_d"][k], f["r_d"][k], axes["target"], [target] * 3, target)
    if "x_est" in f and "R_est" in f and np.all(np.isfinite(f["x_est"][k])) and np.all(np.isfinite(f["R_est"][k])):
        estimated = _rgba(colors["estimated"])
        overlay.frame(f["x_est"][k], f["R_est"][k], axes["estimated"], [estimated] * 3, estimated)


class Caption:
    """The burnt-in text: "t = 1.23 s   0.25x" at the top left and the legend at the bottom left."""

    def __init__(self, width: int, height: int, speed: float, colors: dict) -> None:
        from PIL import ImageFont

        self.font = ImageFont.load_default(size=FONT_PX * height // 720)
        self.small = ImageFont.load_default(size=FONT_PX * 2 // 3 * height // 720)
        self.width, self.height, self.speed, self.colors = width, height, speed, colors

    def draw(self, pixels: np.ndarray, t: float) -> np.ndarray:
        from PIL import Image, ImageDraw

        image = Image.fromarray(pixels)
        pen = ImageDraw.Draw(image)
        pad = self.height // 40
        pen.text((pad, pad), f"t = {t:.2f} s   {self.speed:g}x", fill=(20, 20, 20), font=self.font)
        x, y = pad, self.height - pad - self.small.size
        for text, color in (
            ("true frame (x, R)", self.colors["true"]),
            ("virtual frame (x_M, R~)", self.colors["virtual"]),
            ("target (x_d, R~_d)", self.colors["target"]),
            ("estimated (x_est, R_est)", self.colors["estimated"]),
        ):
            pen.text((x, y), text, fill=tuple(color), font=self.small)
            x += int(pen.textlength(text, font=self.small)) + 2 * pad
        return np.asarray(image)


def encoder(job: dict) -> subprocess.Popen:
    """The ffmpeg that imageio-ffmpeg ships, reading raw RGB frames on its stdin."""
    import imageio_ffmpeg

    width, height = job["size"]
    source = ["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", str(job["fps"]), "-i", "-"]
    if job["format"] == "mp4":
        target = [
            "-c:v",
            "libx264",
            "-preset",
            "medium",
            "-crf",
            "23",
            "-pix_fmt",
            "yuv420p",
            "-movflags",
            "+faststart",
            "-f",
            "mp4",
        ]
    else:  # one palette for the whole clip, then the frames mapped onto it
        w, h = job["gif_size"]
        target = [
            "-filter_complex",
            f"fps={job['gif_fps']},scale={w}:{h}:flags=lanczos,split[a][b];"
            "[a]palettegen=max_colors=128:stats_mode=full[p];[b][p]paletteuse=dither=none",
            "-loop",
            "0",
            "-f",
            "gif",
        ]
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", *source, "-an", *target, job["out"]]
    return subprocess.Popen(cmd, stdin=subprocess.PIPE, preexec_fn=die_with_parent)  # this process has one thread


def renderer_for(model, width: int, height: int):
    """mujoco.Renderer, or exit EXIT_NO_GL with the reason (no EGL/OSMesa library, no PyOpenGL, a bad MUJOCO_GL)."""
    try:
        import mujoco

        return mujoco.Renderer(model, height, width)
    except Exception as exc:  # ImportError, RuntimeError, AttributeError from PyOpenGL's missing library ...
        raise no_gl(exc) from None


def no_gl(exc: Exception) -> SystemExit:
    print(f"cannot make an offscreen OpenGL context: {type(exc).__name__}: {exc}".replace("\n", " "), file=sys.stderr)
    return SystemExit(EXIT_NO_GL)


def render(job: dict) -> None:
    try:  # MuJoCo reads MUJOCO_GL on import (a name it does not know raises there)
        import mujoco
    except (ImportError, RuntimeError) as exc:
        raise no_gl(exc) from None

    if job.get("probe"):
        model = load_model(job["mjcf"], 64, 64)
        data = mujoco.MjData(model)
        r = renderer_for(model, 64, 64)
        mujoco.mj_forward(model, data)
        r.update_scene(data)
        r.render()
        return
    if job.get("nice"):
        os.nice(job["nice"])  # the simulation comes first
    width, height = job["size"]
    model = load_model(job["mjcf"], width, height, job["fov_deg"], job.get("finger_colors"))
    data = mujoco.MjData(model)
    renderer = renderer_for(model, width, height)
    with np.load(job["frames"]) as npz:
        f = {k: npz[k].astype(np.float64) for k in npz.files}
    obj = int(model.jnt_qposadr[model.joint("object_free").id])
    nq = f["q"].shape[1]
    cam, opt = camera_for(job["look_at"], job["offset"]), mujoco.MjvOption()
    colors = job["colors"]
    caption = Caption(width, height, job["speed"], colors)
    ffmpeg = encoder(job)
    quat = np.empty(4)
    n = len(f["t"])
    try:
        for k in range(n):
            data.qpos[:nq] = f["q"][k]
            data.qpos[obj : obj + 3] = f["x"][k]
            mujoco.mju_mat2Quat(quat, f["R"][k].ravel())
            data.qpos[obj + 3 : obj + 7] = quat
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            renderer.update_scene(data, cam, opt)
            draw_overlay(renderer.scene, f, k, colors, job["axes"])
            ffmpeg.stdin.write(caption.draw(renderer.render(), float(f["t"][k])).tobytes())
            print(f"frame {k + 1} {n}", flush=True)
        ffmpeg.stdin.close()
        if ffmpeg.wait() != 0:
            raise RuntimeError(f"ffmpeg failed (exit status {ffmpeg.returncode})")
    finally:
        if ffmpeg.poll() is None:
            ffmpeg.kill()
            ffmpeg.wait()
        renderer.close()
    if not Path(job["out"]).stat().st_size:
        raise RuntimeError("ffmpeg wrote an empty file")


def die_with_parent() -> None:
    """Linux: be killed when the process that started this one ends (a cancelled export kills its
    build child with SIGKILL, which runs no clean-up): no renderer or ffmpeg is left behind."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux
        pass


def main(argv: list[str]) -> int:
    die_with_parent()
    job = json.loads(Path(argv[0]).read_text())
    if job.get("parent") is not None and os.getppid() != job["parent"]:  # the parent went before the line above
        return 1
    render(job)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
