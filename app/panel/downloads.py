"""The Export folder: the recorded window as CSV, npz, a standalone HTML replay or a Rerun recording."""

from __future__ import annotations

import viser

from blindgrasp.app.loop import EXPORT_CAP, SAMPLE_DT
from blindgrasp.app.panel import Folder
from blindgrasp.sim.output.rerun import INSTALL as RERUN_INSTALL
from blindgrasp.sim.output.rerun import available as rerun_available

FILES = {"csv": "blindgrasp_trajectory.csv", "npz": "blindgrasp_trajectory.npz", "html": "blindgrasp_replay.html",
         "rrd": "blindgrasp_recording.rrd"}  # fmt: skip


class ExportFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Export"):
            gui.add_markdown(
                f"A sample every {SAMPLE_DT * 1e3:.0f} ms of simulated time; the last {EXPORT_CAP} "
                f"({EXPORT_CAP * SAMPLE_DT / 60:.0f} min) are kept. One download at a time."
            )
            self.buttons = {
                "csv": gui.add_button("Download CSV", icon=viser.Icon.DOWNLOAD),
                "npz": gui.add_button("Download npz", icon=viser.Icon.DOWNLOAD),
                "html": gui.add_button("Download replay (HTML)", icon=viser.Icon.DOWNLOAD,
                                       hint="the recorded window as a page that plays offline"),
                "rrd": gui.add_button("Download Rerun recording (.rrd)", icon=viser.Icon.DOWNLOAD,
                                      hint="the recorded window for Rerun's viewer (needs the extra "
                                           "blindgrasp[rerun] on the server)"),
            }  # fmt: skip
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
            refusal = panel.app.start_export(panel.client, kind, FILES[kind])
            if refusal:
                panel.refuse(refusal)

        return callback
