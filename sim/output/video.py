"""A run as a video for the slides: MuJoCo's own offscreen renderer, encoded by ffmpeg.

    render_video(samples, "step.mp4", view="Front", speed=0.25, window=(0.9, 2.4))

samples: the recorded columns by name (VIDEO_COLUMNS: a headless run's RunResult.data, trajectory.npz,
or the app's history); the rendering is the same for both backends (the paper's model has the
geometry of assets/hand.xml: its q and object pose are set as MuJoCo's qpos and drawn).

What the numbers mean:
- window (t0, t1): the simulated seconds shown, in the samples' own time `t` (default all of them);
- speed: simulated seconds per second of video (0.25: four times slower than real time), in SPEED_RANGE;
  a frame every speed / FPS simulated seconds, the samples interpolated between (q, positions linearly,
  rotations by their normalised mean), so a 10 ms history still moves smoothly in slow motion;
- so the video lasts (t1 - t0) / speed seconds, (t1 - t0) / speed * FPS + 1 frames (at most MAX_FRAMES).
Burnt in: "t = 1.23 s   0.25x" (the simulated time and the speed) and a legend; drawn over the model:
the true object frame (x, R: red, green and blue axes, a black origin), the virtual frame (x_M, R~,
magenta), the target (x_d, R~_d, orange) and the triangle of the fingertip centres.

.mp4: H.264 (yuv420p, crf 23) at 1280x720, 30 frames per second; .gif: 640x360 at 15 frames per second
with one palette made for the whole clip (ffmpeg's palettegen: small and without dithering noise).

The rendering runs in a light child process (sim/output/video_render.py) whose MUJOCO_GL is chosen before
MuJoCo is imported there: EGL first, then OSMesa, or only the one MUJOCO_GL names. Where neither works,
VideoUnavailable says what to install; the file is written whole or not at all (sim/output/atomic.py).
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.paths import HAND_XML
from blindgrasp.sim.output.atomic import atomic_path
from blindgrasp.sim.output.video_render import EXIT_NO_GL  # the child's exit status without an OpenGL context
from blindgrasp.sim.views import (
    ESTIMATED_AXES,
    FINGER_COLORS,
    FIRST_VIEW,
    FOV_DEG,
    FRAME_COLORS,
    GRASP_CENTRE,
    TARGET_AXES,
    TRUE_AXES,
    VIEWS,
    VIRTUAL_AXES,
    view_named,
)

FPS = 30
SIZE = (1280, 720)  # width, height [pixels]
GIF_FPS, GIF_SIZE = 15, (640, 360)
SPEED_RANGE = (0.01, 10.0)  # simulated seconds per video second
MAX_FRAMES = 9000  # 5 minutes of video (about 10 minutes of rendering on a laptop's CPU)
FORMATS = (".mp4", ".gif")
VIDEO_COLUMNS = ("t", "q", "x", "R", "x_m", "r_virtual", "x_d", "r_d", "x0")
ESTIMATE_COLUMNS = ("x_est", "R_est")  # drawn too where the samples have them (NaN before the observer starts)
# The camera: the page's preset's offset times this, from the grasp's centre: the hand and the object
# fill the frame (at the page's own distance the hand was a third of a 16:9 frame).
VIDEO_ZOOM = 0.7
GL_CHOICES = ("egl", "osmesa")  # tried in this order unless MUJOCO_GL names one
DEBIAN_PACKAGES = "libegl1 libopengl0 libgl1-mesa-dri"  # EGL with Mesa's software renderer (or libosmesa6)
INSTALL = (
    f"install an offscreen OpenGL: on Debian/Ubuntu `apt-get install {DEBIAN_PACKAGES}` (EGL) or "
    "`apt-get install libosmesa6` (OSMesa), and `pip install 'blindgrasp[video]'` (PyOpenGL, imageio-ffmpeg)"
)
# The frames' axes as the web scene draws them (sim/views.py), the thin ones thicker: a slide is seen from afar.
THICKER = 1.4
# The true axes as the page's: their red and green ends stand out of the object and the fingertips
# (sim/views.py), and the estimate's teal ends past them.
VIDEO_AXES = {
    "true": TRUE_AXES,
    "estimated": (ESTIMATED_AXES[0], THICKER * ESTIMATED_AXES[1]),
    "virtual": (VIRTUAL_AXES[0], THICKER * VIRTUAL_AXES[1]),
    "target": (TARGET_AXES[0], THICKER * TARGET_AXES[1]),
}
RENDERER = Path(__file__).with_name("video_render.py")


class VideoUnavailable(ConfigError):
    """No offscreen OpenGL (EGL or OSMesa) or no encoder here: nothing was written."""


@dataclass(frozen=True)
class VideoOptions:
    """What a video shows: a camera preset of sim/views.py, the speed (simulated s per video s) and
    the window [t0, t1] of simulated time (None: every sample)."""

    view: str = FIRST_VIEW
    speed: float = 1.0
    window: tuple[float, float] | None = None

    def checked(self) -> VideoOptions:
        """The same options with the view's own name, or a ConfigError naming the option."""
        try:
            view = view_named(str(self.view))
        except KeyError:
            raise ConfigError(f"view={self.view!r}: expected one of {', '.join(VIEWS)}") from None
        speed = self.speed
        if (
            isinstance(speed, bool)
            or not isinstance(speed, int | float)
            or not np.isfinite(speed)
            or not SPEED_RANGE[0] <= speed <= SPEED_RANGE[1]
        ):
            raise ConfigError(
                f"speed={speed!r}: expected simulated seconds per video second in "
                f"[{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}] (0.25: four times slower)"
            )
        window = self.window
        if window is not None:
            t0, t1 = (float(v) for v in window)
            if not (np.isfinite(t0) and 0.0 <= t0 < t1):  # t1 = inf: to the last sample
                raise ConfigError(f"window={window!r}: expected (t0, t1) with 0 <= t0 < t1 [s of simulated time]")
            window = (t0, t1)
        return VideoOptions(view, float(speed), window)

    def frames_for(self, t0: float, t1: float) -> int:
        """Frames of a clip of [t0, t1] (ConfigError past MAX_FRAMES)."""
        n = int(np.floor((t1 - t0) / self.speed * FPS + 1e-9)) + 1
        if n > MAX_FRAMES:
            raise ConfigError(
                f"a video of {t1 - t0:g} s of simulation at {self.speed:g}x lasts "
                f"{(t1 - t0) / self.speed:.0f} s: at most {MAX_FRAMES / FPS:.0f} s of video "
                f"({MAX_FRAMES} frames); choose a shorter window or a higher speed"
            )
        return n


def parse_window(text: str) -> tuple[float, float]:
    """'T0:T1' (seconds of simulated time; either side may be left empty: '1.5:' or ':3')."""
    parts = text.split(":")
    if len(parts) != 2:
        raise ConfigError(f"--video-window {text!r}: expected T0:T1 in simulated seconds, e.g. 0.9:2.4")
    try:
        t0 = float(parts[0]) if parts[0].strip() else 0.0
        t1 = float(parts[1]) if parts[1].strip() else float("inf")
    except ValueError:
        raise ConfigError(f"--video-window {text!r}: expected T0:T1 in simulated seconds, e.g. 0.9:2.4") from None
    if not (np.isfinite(t0) and 0.0 <= t0 < t1) or np.isnan(t1):
        raise ConfigError(f"--video-window {text!r}: expected 0 <= T0 < T1 [s]")
    return t0, t1


def check_video_path(path: Path | str) -> str:
    """The video's format from its suffix (.mp4 or .gif), or a ConfigError."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(f"--video {path}: expected a file ending in {' or '.join(FORMATS)}")
    return suffix[1:]


def clip_window(options: VideoOptions, t: np.ndarray) -> tuple[float, float]:
    """The window within the samples' time (an open end: the last sample), or a ConfigError."""
    first, last = float(t[0]), float(t[-1])
    t0, t1 = options.window if options.window is not None else (first, last)
    t1 = min(t1, last)
    if t0 < first - 1e-9 or t0 >= t1:
        raise ConfigError(f"window {t0:g}:{t1:g} s: the samples cover {first:g} to {last:g} s of simulated time")
    return max(t0, first), t1


def frame_times(options: VideoOptions, t: np.ndarray) -> np.ndarray:
    """The simulated time of each frame: t0, t0 + speed / FPS, ... up to t1."""
    t0, t1 = clip_window(options, t)
    return t0 + np.arange(options.frames_for(t0, t1)) * (options.speed / FPS)


def _orthonormal(m: np.ndarray) -> np.ndarray:
    """The rotation nearest to each (n, 3, 3) matrix (its polar factor)."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    flip = np.linalg.det(r) < 0
    u[flip, :, -1] *= -1
    return np.where(flip[:, None, None], u @ vt, r)


def frames_of(samples: dict, times: np.ndarray) -> dict[str, np.ndarray]:
    """The drawn columns at the frames' times: linear between the two samples around each,
    rotations by the nearest rotation to their weighted mean."""
    t = np.asarray(samples["t"], dtype=np.float64)
    i = np.clip(np.searchsorted(t, times, side="right") - 1, 0, max(len(t) - 2, 0))
    j = np.minimum(i + 1, len(t) - 1)
    span = np.where(t[j] > t[i], t[j] - t[i], 1.0)
    w = np.clip((times - t[i]) / span, 0.0, 1.0)
    out = {"t": times}
    for name in VIDEO_COLUMNS[1:] + tuple(k for k in ESTIMATE_COLUMNS if k in samples):
        v = np.asarray(samples[name], dtype=np.float64)
        ww = w.reshape(-1, *([1] * (v.ndim - 1)))
        out[name] = (1.0 - ww) * v[i] + ww * v[j]
        if name in ("R", "r_virtual", "r_d", "R_est"):
            out[name] = _orthonormal(out[name])
    return out


def _child_env(gl: str) -> dict[str, str]:
    return dict(os.environ, MUJOCO_GL=gl, PYOPENGL_PLATFORM=gl)


def _child(gl: str, job: Path, progress: Callable[[float], None] | None = None) -> tuple[int, str]:
    """Run the renderer on a job file with this GL; (exit status, its last words on stderr).
    An exception from progress (Ctrl+C, a cancelled export) kills the child and goes on up."""
    cmd = [sys.executable, "-I", str(RENDERER), str(job)]  # -I: its folder's modules do not shadow packages
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, env=_child_env(gl), stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            for line in proc.stdout:  # "frame k n" per frame
                parts = line.split()
                if progress is not None and len(parts) == 3 and parts[0] == "frame":
                    progress(int(parts[1]) / max(int(parts[2]), 1))
            proc.wait()
        except BaseException:  # Ctrl+C, or a cancelled export: the child goes too
            proc.kill()
            proc.wait()
            raise
        err.seek(0)
        return proc.returncode, err.read().decode(errors="replace").strip()


def _gl_choices() -> tuple[str, ...]:
    asked = os.environ.get("MUJOCO_GL", "").strip().lower()
    return (asked,) if asked else GL_CHOICES


@functools.cache
def _probe(choices: tuple[str, ...]) -> str:
    """The first of `choices` with which a child can render a small frame (VideoUnavailable if none)."""
    missing = [name for name in ("OpenGL", "imageio_ffmpeg") if importlib.util.find_spec(name) is None]
    if missing:
        raise VideoUnavailable(f"the video needs {' and '.join(missing)} (not installed): {INSTALL}")
    reasons = []
    with tempfile.TemporaryDirectory(prefix="blindgrasp-glprobe-") as folder:
        job = Path(folder) / "probe.json"
        job.write_text(json.dumps({"probe": True, "mjcf": str(HAND_XML), "parent": os.getpid()}))
        for gl in choices:
            status, said = _child(gl, job)
            if status == 0:
                return gl
            reasons.append(f"MUJOCO_GL={gl}: {said.splitlines()[-1] if said else f'exit status {status}'}")
    raise VideoUnavailable(f"no offscreen OpenGL for the video ({'; '.join(reasons)}): {INSTALL}")


def require_video() -> str:
    """The GL a video renders with ("egl" or "osmesa"), checked by rendering one small frame in a child
    (once per process and MUJOCO_GL); VideoUnavailable, with what to install, where none works."""
    return _probe(_gl_choices())


def render_video(
    samples: dict,
    path: Path | str,
    *,
    view: str = FIRST_VIEW,
    speed: float = 1.0,
    window: tuple[float, float] | None = None,
    mjcf: Path | str = HAND_XML,
    progress: Callable[[float], None] | None = None,
    nice: int = 0,
) -> dict:
    """Render `samples` (VIDEO_COLUMNS by name) to `path` (.mp4 or .gif), written whole or not at all.

    view: a preset of sim/views.py VIEWS (any case); speed: simulated s per video s in SPEED_RANGE;
    window: (t0, t1) simulated seconds (None: all; t1 past the last sample: to the end);
    progress(fraction) as the frames are made (an exception from it stops the rendering: nothing
    is written); nice: the renderer's niceness increment (the app's: the simulation comes first).
    Returns {"path", "frames", "duration_s", "bytes", "render_s", "cpu_s", "gl"}. ConfigError for bad options
    or samples, VideoUnavailable without offscreen GL."""
    started, cpu0 = time.perf_counter(), _children_cpu()
    fmt = check_video_path(path)
    options = VideoOptions(view, speed, window).checked()
    missing = [k for k in VIDEO_COLUMNS if k not in samples]
    if missing:
        raise ConfigError(f"a video needs the recorded columns {', '.join(missing)}")
    if len(samples["t"]) < 1:
        raise ConfigError("a video needs at least one sample")
    times = frame_times(options, np.asarray(samples["t"], dtype=np.float64))
    gl = require_video()
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="blindgrasp-video-") as folder:
        frames = Path(folder) / "frames.npz"
        np.savez(
            frames,
            **{k: v.astype(np.float32 if k != "t" else np.float64) for k, v in frames_of(samples, times).items()},
        )
        with atomic_path(path) as tmp:
            job = Path(folder) / "job.json"
            job.write_text(
                json.dumps(
                    {
                        "mjcf": str(mjcf),
                        "frames": str(frames),
                        "out": str(tmp),
                        "format": fmt,
                        "speed": options.speed,
                        "size": SIZE,
                        "fps": FPS,
                        "gif_fps": GIF_FPS,
                        "gif_size": GIF_SIZE,
                        "fov_deg": FOV_DEG,
                        "look_at": GRASP_CENTRE.tolist(),
                        "offset": (VIDEO_ZOOM * VIEWS[options.view]).tolist(),
                        "colors": FRAME_COLORS,
                        "finger_colors": [list(c) for c in FINGER_COLORS],
                        "axes": VIDEO_AXES,
                        "nice": nice,
                        "parent": os.getpid(),
                    }
                )
            )
            status, said = _child(gl, job, progress)
            if status == EXIT_NO_GL:
                raise VideoUnavailable(f"{path}: no offscreen OpenGL ({said.splitlines()[-1]}): {INSTALL}")
            if status != 0:
                raise RuntimeError(f"{path}: the renderer failed (exit status {status}): {said[-2000:]}")
    return {
        "path": str(path),
        "frames": len(times),
        "duration_s": len(times) / FPS,
        "bytes": path.stat().st_size,
        "render_s": time.perf_counter() - started,
        "cpu_s": _children_cpu() - cpu0,
        "gl": gl,
    }


def _children_cpu() -> float:
    """CPU seconds of this process's finished children (the renderer and its ffmpeg): a cost that
    does not depend on how loaded the machine is, as the wall time does."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime
