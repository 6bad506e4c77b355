"""The video for the slides (sim/output/video.py): `run --video`, the missing-GL path, the app's Download video."""

from __future__ import annotations

import numpy as np
import pytest

from blindgrasp.app.tools.viser_client import wait_until
from blindgrasp.sim.output import video

W, H = video.SIZE


@pytest.fixture(scope="module")
def gl():
    """The offscreen GL the videos render with; the tests skip (saying why) where the machine has none."""
    try:
        return video.require_video()
    except video.VideoUnavailable as exc:
        pytest.skip(f"no offscreen OpenGL on this machine (`make test` installs it): {exc}")


def read_video(path) -> tuple[dict, list[np.ndarray]]:
    """The file's metadata and its frames, read back through imageio-ffmpeg's ffmpeg."""
    import imageio_ffmpeg

    frames = imageio_ffmpeg.read_frames(str(path))
    meta = next(frames)
    h_w = meta["size"][1], meta["size"][0]
    return meta, [np.frombuffer(f, np.uint8).reshape(*h_w, 3) for f in frames]


def object_pixels(frame: np.ndarray) -> int:
    """Pixels of the object's blue (hand.xml's rgba 0.35 0.65 0.95, seen through) in the middle third:
    blue well above red, unlike the grey links, the orange tips, the pale background and the palm."""
    mid = frame[H // 3 : 2 * H // 3, W // 3 : 2 * W // 3].astype(int)
    r, g, b = mid[..., 0], mid[..., 1], mid[..., 2]
    return int(np.count_nonzero((b - r > 60) & (b > 150) & (g > r)))


@pytest.fixture(scope="module")
def cli_video(gl, tmp_path_factory):
    """`blindgrasp run --video` of the first 3 mm step (t = 1 s), 0.3 s of it at 0.5x: 0.6 s of video."""
    from blindgrasp.app.cli import main

    folder = tmp_path_factory.mktemp("video")
    path = folder / "step.mp4"
    argv = [
        "run",
        "--scenario",
        "paper-steps",
        "--duration",
        "1.3",
        "--no-figures",
        "--out",
        str(folder / "run"),
        "--video",
        str(path),
        "--video-speed",
        "0.5",
        "--video-window",
        "1.0:1.3",
        "--video-view",
        "front",
    ]
    assert main(argv) == 0
    return path


def test_run_video_is_an_mp4_of_the_right_size_duration_and_frames_that_show_the_object(cli_video, tmp_path):
    meta, frames = read_video(cli_video)
    n = int(np.floor(0.3 / 0.5 * video.FPS + 1e-9)) + 1  # (T1 - T0) / speed * FPS + 1
    assert meta["size"] == (W, H) and meta["fps"] == video.FPS
    assert len(frames) == n
    assert meta["duration"] == pytest.approx(n / video.FPS, abs=0.05)
    assert all(f.shape == (H, W, 3) for f in frames)
    # The object is in the middle of every frame (the Front view looks at the grasp).
    assert min(object_pixels(f) for f in frames) > 2000
    # The page's colours: the index finger's red tip (sim/views.py FINGER_COLORS: 220, 80, 60; the
    # model's own is orange), and the teal estimated frame (issue 33).
    last = frames[-1].astype(int)
    r, g, b = last[..., 0], last[..., 1], last[..., 2]
    red = int(np.count_nonzero((r > 170) & (g < 130) & (b < 120) & (r - g > 90)))
    teal = int(np.count_nonzero((r < 70) & (g > 110) & (b > 110) & (np.abs(g - b) < 40)))
    assert red > 5000 and teal > 100, f"{red} pixels of the index finger's red, {teal} of the estimate's teal"
    # The scene moves over the step (below the caption, so the burnt-in time does not count) ...
    scene = [f[H // 8 :].astype(int) for f in frames]
    assert np.abs(scene[-1] - scene[0]).mean() > 0.5  # 2.4 measured; 0.03 with the pose frozen (the codec's noise)
    # ... and the caption's time changes with it.
    caption = [f[: H // 12, : W // 3].astype(int) for f in frames]
    assert np.abs(caption[-1] - caption[0]).sum() > 0
    for k in (0, n - 1):  # for a look (the tests keep it in their temporary folder)
        from PIL import Image

        Image.fromarray(frames[k]).save(tmp_path / f"frame{k}.png")


def test_frames_are_interpolated_between_samples():
    """Frames fall every speed / FPS simulated seconds; between two samples the pose is in between."""
    t = np.array([0.0, 0.01, 0.02])
    samples = {
        "t": t,
        "q": np.arange(3.0)[:, None] * np.ones((3, 13)),
        "x": np.zeros((3, 3)),
        "R": np.repeat(np.eye(3)[None], 3, axis=0),
        "x_m": np.zeros((3, 3)),
        "r_virtual": np.repeat(np.eye(3)[None], 3, axis=0),
        "x_d": np.zeros((3, 3)),
        "r_d": np.repeat(np.eye(3)[None], 3, axis=0),
        "x0": np.zeros((3, 3, 3)),
    }
    options = video.VideoOptions(speed=0.15).checked()  # 5 ms of simulation per frame
    times = video.frame_times(options, t)
    assert np.allclose(times, [0.0, 0.005, 0.01, 0.015, 0.02])
    f = video.frames_of(samples, times)
    assert np.allclose(f["q"][:, 0], [0.0, 0.5, 1.0, 1.5, 2.0])
    assert np.allclose(f["R"], np.eye(3))


@pytest.mark.parametrize(
    "flags, said",
    [
        (["--video-speed", "20"], "--video-speed"),
        (["--video-window", "2:1"], "--video-window"),
        (["--video-window", "0.5:"], "starts after"),
        (["--video-view", "diagonal"], "--video-view"),
    ],
)
def test_bad_video_options_are_refused_before_the_run(flags, said, tmp_path, capsys):
    from blindgrasp.app.cli import main

    argv = [
        "run",
        "--duration",
        "0.2",
        "--no-figures",
        "--out",
        str(tmp_path / "run"),
        "--video",
        str(tmp_path / "v.mp4"),
        *flags,
    ]
    assert main(argv) == 2
    assert said in capsys.readouterr().err
    assert not (tmp_path / "v.mp4").exists() and not (tmp_path / "run" / "trajectory.npz").exists()


def test_without_offscreen_gl_it_says_what_to_install_and_writes_nothing(tmp_path, capsys, monkeypatch):
    """MUJOCO_GL names a GL this machine cannot make (as on a server without EGL or OSMesa)."""
    from blindgrasp.app.cli import main

    monkeypatch.setenv("MUJOCO_GL", "invalid")
    video._probe.cache_clear()
    try:
        argv = [
            "run",
            "--duration",
            "0.2",
            "--no-figures",
            "--out",
            str(tmp_path / "run"),
            "--video",
            str(tmp_path / "v.mp4"),
        ]
        assert main(argv) == 2
    finally:
        video._probe.cache_clear()
    err = capsys.readouterr().err
    assert "no offscreen OpenGL" in err and "apt-get install libegl1" in err and "blindgrasp[video]" in err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["run"]  # the checked --out folder, empty


def still_samples(n: int = 11) -> dict:
    """n samples over 0.1 s of the object held still at its start (enough to render)."""
    eye = np.repeat(np.eye(3)[None], n, axis=0)
    return {
        "t": np.linspace(0.0, 0.1, n),
        "q": np.zeros((n, 13)),
        "x": np.tile([0.005, 0.025, 0.085], (n, 1)),
        "R": eye,
        "x_m": np.zeros((n, 3)),
        "r_virtual": eye,
        "x_d": np.zeros((n, 3)),
        "r_d": eye,
        "x0": np.zeros((n, 3, 3)),
    }


def test_a_render_that_loses_its_gl_leaves_no_partial_file(gl, tmp_path, monkeypatch):
    """The probe passed, but the renderer cannot make its context: VideoUnavailable, nothing under the name."""
    env = video._child_env
    monkeypatch.setattr(video, "_child_env", lambda g: env(g) | {"MUJOCO_GL": "invalid"})
    with pytest.raises(video.VideoUnavailable, match="apt-get install"):
        video.render_video(still_samples(), tmp_path / "v.mp4")
    assert list(tmp_path.iterdir()) == []


def test_a_render_interrupted_midway_leaves_no_partial_file(gl, tmp_path):
    """Ctrl+C (or a cancelled export) after frames were encoded: the child is stopped, nothing is left."""
    seen = []

    def progress(fraction: float) -> None:
        seen.append(fraction)
        if len(seen) == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        video.render_video(still_samples(), tmp_path / "v.mp4", speed=0.01, progress=progress)  # 301 frames
    assert len(seen) == 5 and list(tmp_path.iterdir()) == []


def test_the_app_downloads_a_video_of_the_recorded_window(gl, app, tmp_path, monkeypatch):
    """Download video: the button says it renders, the file arrives (1280x720, the object in it) and the
    button is back; the simulation went on meanwhile (rendered in a build child, not the physics thread)."""
    from blindgrasp.app.tools.viser_client import ViserTestClient
    from blindgrasp.app.web import export
    from blindgrasp.app.web.panel.downloads import FILES, VIDEO_BUSY, VIDEO_LABEL

    monkeypatch.setattr(export, "VIDEO_S", 0.5)  # the newest half second of video (16 frames at 1x): a short test

    loop = app.loop
    # more than the half second the video shows (on a fast machine the test reaches here sooner)
    assert wait_until(lambda: len(loop.view.recording) > 80, timeout=60)
    client = ViserTestClient(app.server.get_port())
    try:
        button = client.gui_uuid(VIDEO_LABEL)
        client.click(button)
        assert client.wait_for(lambda: client.props(VIDEO_LABEL).get("label") == VIDEO_BUSY)
        t_clicked = loop.view.t
        start, got = client.wait_for_download(timeout=300)
        assert start is not None and len(got) >= start["part_count"], "the download never completed"
        assert client.wait_for(lambda: client.props(VIDEO_LABEL).get("label") == VIDEO_LABEL)
        assert loop.view.t > t_clicked  # the physics ran while the video was made
        assert start["filename"] == FILES["mp4"]
        path = tmp_path / start["filename"]
        path.write_bytes(b"".join(bytes(m["content"]) for m in sorted(got, key=lambda m: m["part_index"])))
    finally:
        client.close()
    meta, frames = read_video(path)
    assert meta["size"] == (W, H) and len(frames) == round(0.5 * video.FPS) + 1
    assert object_pixels(frames[-1]) > 2000
