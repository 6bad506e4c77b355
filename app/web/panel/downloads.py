"""The Export folder: the recorded window as CSV, npz, a standalone HTML replay, a Rerun recording or
a video (sim/output/video.py: rendered offscreen by MuJoCo in a build child, never on the physics thread)."""

from __future__ import annotations

import viser

from blindgrasp.app.loop.simloop import EXPORT_CAP, SAMPLE_DT
from blindgrasp.app.web.export import VIDEO_S
from blindgrasp.app.web.panel import Folder
from blindgrasp.sim.output.rerun import INSTALL as RERUN_INSTALL
from blindgrasp.sim.output.rerun import available as rerun_available

FILES = {
    "csv": "blindgrasp_trajectory.csv",
    "npz": "blindgrasp_trajectory.npz",
    "html": "blindgrasp_replay.html",
    "rrd": "blindgrasp_recording.rrd",
    "mp4": "blindgrasp_video.mp4",
}
VIDEO_LABEL, VIDEO_BUSY = "Download video", "Rendering video ..."
EXPORT_ORDER = -1.0  # viser's display order within the Setup tab: before the folders built earlier


class ExportFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        # Built last (its last button is the panel's last element), shown first in its tab: above the fold.
        with gui.add_folder("Export", order=EXPORT_ORDER):
            gui.add_markdown(
                f"A sample every {SAMPLE_DT * 1e3:.0f} ms of simulated time; the last {EXPORT_CAP} "
                f"({EXPORT_CAP * SAMPLE_DT / 60:.0f} min) are kept. One download at a time."
            )
            self.buttons = {
                "csv": gui.add_button("Download CSV", icon=viser.Icon.DOWNLOAD),
                "npz": gui.add_button("Download npz", icon=viser.Icon.DOWNLOAD),
                "html": gui.add_button(
                    "Download replay (HTML)",
                    icon=viser.Icon.DOWNLOAD,
                    hint="the recorded window as a page that plays offline",
                ),
                "rrd": gui.add_button(
                    "Download Rerun recording (.rrd)",
                    icon=viser.Icon.DOWNLOAD,
                    hint="the recorded window for Rerun's viewer (needs the extra blindgrasp[rerun] on the server)",
                ),
                "mp4": gui.add_button(
                    VIDEO_LABEL,
                    icon=viser.Icon.DOWNLOAD,
                    hint=f"the newest {VIDEO_S:.0f} s of video of the recorded window, 1280x720 "
                    "at 30 frames/s, from the last Camera preset, at the simulation's speed "
                    "(needs the extra blindgrasp[video] and an offscreen OpenGL on the "
                    "server)",
                ),
            }
        for kind, button in self.buttons.items():
            button.on_click(self._clicked(kind))

    def _clicked(self, kind: str):
        async def callback(event) -> None:
            panel = self.panel
            if event.client is None or event.client.client_id != panel.client.client_id:
                return
            if kind == "rrd" and not rerun_available():
                panel.refuse(f"the Rerun recording needs rerun-sdk on the server: {RERUN_INSTALL}")
                return
            if kind == "mp4":
                self._start_video()
                return
            refusal = panel.app.start_export(panel.client, kind, FILES[kind])
            if refusal:
                panel.refuse(refusal)

        return callback

    def _start_video(self) -> None:
        """The video: its button says it is rendering until the file is sent (or failed)."""
        from blindgrasp.app.web.panel.camera import CameraFolder

        panel, button = self.panel, self.buttons["mp4"]
        camera = next((f for f in panel.folders if isinstance(f, CameraFolder)), None)

        def finished(error: str | None) -> None:
            button.label, button.disabled = VIDEO_LABEL, False

        button.label, button.disabled = VIDEO_BUSY, True  # before: a quick failure calls finished at once
        refusal = panel.app.start_export(
            panel.client, "mp4", FILES["mp4"], view=camera and camera.preset, finished=finished
        )
        if refusal:
            finished(refusal)
            panel.refuse(refusal)
