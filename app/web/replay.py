"""Standalone HTML replays: the scene of a run recorded with viser's own scene serializer.

viser 1.1 records a scene (`server.get_scene_serializer()`), advances its clock between frames
(`insert_sleep`) and writes a self-contained page that plays it with its own play, pause and
seek controls (`as_html()`: viser's web client with the recording embedded). The page opens
offline, from file://. The replay is drawn on a private server bound to 127.0.0.1 that no one
connects to: the serializer records what that server's scene is sent.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterable

import viser

from blindgrasp.app.web.scene import FIRST_VIEW, GRASP_CENTRE, VIEWS, HandScene
from blindgrasp.control.kinematics import HandKinematics
from blindgrasp.sim.backends.snapshot import Snapshot

REPLAY_FPS = 50.0  # frames per simulated second


def replay_html(
    frames: Iterable[dict[str, Snapshot]], kinematics: HandKinematics, grasp_frame, fps: float = REPLAY_FPS
) -> str:
    """The HTML page replaying `frames` (each {model name: Snapshot}, the primary first) at
    `fps` frames per simulated second: the hand, the object, the true, virtual and estimated
    frames, contacts, the target, and the face arrows of each contact point's roll since the
    first frame (the grasp, when the replay starts at t = 0)."""
    with contextlib.redirect_stdout(sys.stderr):  # viser's banner: stdout is for reports
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scenes: dict[str, HandScene] = {}
        first: dict[str, Snapshot] = {}  # each model's first frame: the roll's reference
        serializer = None
        for frame in frames:
            for k, (name, snap) in enumerate(frame.items()):
                if name not in scenes:
                    scenes[name] = HandScene(
                        server,
                        kinematics,
                        grasp_frame,
                        prefix="" if k == 0 else f"/{name}",
                        ghost=k > 0,
                        target_frame=k == 0,
                    )
                scenes[name].update(snap, reference=first.setdefault(name, snap))
            if serializer is None:
                server.initial_camera.position = tuple(GRASP_CENTRE + VIEWS[FIRST_VIEW])
                server.initial_camera.look_at = tuple(GRASP_CENTRE)
                server.initial_camera.up = (0.0, 0.0, 1.0)
                serializer = server.get_scene_serializer()  # the first frame is its snapshot
            serializer.insert_sleep(1.0 / fps)
        if serializer is None:
            raise ValueError("a replay needs at least one frame")
        return serializer.as_html()
    finally:
        with contextlib.redirect_stdout(sys.stderr):
            server.stop()


def frames_every(snapshots: list, sample_dt: float, fps: float = REPLAY_FPS) -> list:
    """Every k-th sample, k = the samples per replay frame (at least 1)."""
    k = max(1, round(1.0 / (fps * sample_dt)))
    return snapshots[::k]
